"""``acoustix arrivals`` / ``acoustix rays`` and the arrivals job with ``method = "rays"``."""

import json

import numpy as np
import pytest

from acoustix.rays.image import image_arrivals
from tests.conftest import reference_dir

SMALL_ENV = """'small iso'
25000.0
1
'CVW'
0  0.0  100.0
    0.0  1500.0 /
  100.0  1500.0 /
'A' 0.0
 100.0  1600.0  0.0  1.8  0.2  0.0 /
1
65.0 /
3
20.0 80.0 /
2
0.1 0.15 /
'A'
401
-60.0 60.0 /
10.0  110.0  0.21
"""


def test_arrivals_cli_json_and_arr(cli, tmp_path):
    (tmp_path / "small.env").write_text(SMALL_ENV)
    # 4 slots: fewer than some receivers' eigenrays, so the 4 earliest are kept, with a warning
    res = cli("arrivals", str(tmp_path / "small.env"), "--json", str(tmp_path / "a.json"), "--arr", str(tmp_path / "a.arr"),
              "--max-arrivals", "4", env={"ACOUSTIX_PROGRESS": "1"})  # every stage's line, however quick
    assert res.returncode == 0, res.stderr
    assert "acoustix: starting JAX ..." in res.stderr and "acoustix: tracing " in res.stderr  # stages say what they do
    data = json.loads((tmp_path / "a.json").read_text())
    assert set(data) == {"frequency_hz", "source_depth_m", "warnings", "receivers"}
    assert all(len(r["arrivals"]) == min(4, r["n_found"]) for r in data["receivers"])
    cut = [r["n_found"] - 4 for r in data["receivers"] if r["n_found"] > 4]
    assert cut and len(data["warnings"]) == 1
    assert f"{len(cut)} of 6 receivers" in data["warnings"][0] and f"{sum(cut)} eigenrays were dropped" in data["warnings"][0]
    assert "--max-arrivals" in data["warnings"][0] and data["warnings"][0] in res.stderr
    assert data["frequency_hz"] == 25000.0 and data["source_depth_m"] == 65.0
    assert len(data["receivers"]) == 6
    rec = data["receivers"][1]  # depth-major: depth 20 m, range 150 m
    assert (rec["range_m"], rec["depth_m"]) == (150.0, 20.0)
    a0 = rec["arrivals"][0]
    assert set(a0) == {"delay_s", "amplitude", "phase_rad", "launch_angle_deg", "arrival_angle_deg", "n_surface", "n_bottom"}
    delays = [a["delay_s"] for a in rec["arrivals"]]
    assert delays == sorted(delays)
    img = np.sort(np.asarray(image_arrivals(65.0, 150.0, 20.0, 100.0, 1500.0, max_bounces=2).delay_s))
    np.testing.assert_allclose(delays, img[:4], atol=1e-9)  # the 4 earliest: the image method's first 4
    from acoustix.io.bellhop import read_arr

    back = read_arr(tmp_path / "a.arr")
    assert back["receivers"][1]["arrivals"][0]["delay_s"] == pytest.approx(delays[0], rel=1e-9)


def test_cut_warnings_only_when_slots_were_too_few():
    from acoustix.cli.arrivals import cut_warnings

    assert cut_warnings(np.array([3, 5, 0]), 5, "--max-arrivals") == []
    (w,) = cut_warnings(np.array([3, 7, 9]), 5, "--max-arrivals")
    assert w.startswith("2 of 3 receivers") and "6 eigenrays were dropped" in w and "(up to 9)" in w and "--max-arrivals" in w


def test_arrivals_cli_bad_input_is_one_line_exit_2(cli, tmp_path):
    (tmp_path / "bad.env").write_text(SMALL_ENV.replace("'CVW'", "'CVX'"))
    res = cli("arrivals", str(tmp_path / "bad.env"), "--json", str(tmp_path / "a.json"))
    assert res.returncode == 2
    assert res.stderr.startswith("acoustix: error:") and "line 4" in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_rays_cli_writes_a_plot(cli, tmp_path):
    (tmp_path / "small.env").write_text(SMALL_ENV)
    res = cli("rays", str(tmp_path / "small.env"), "--plot", str(tmp_path / "rays.png"), "--n-rays", "21")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "rays.png").stat().st_size > 5000


def test_arrivals_job_with_rays_and_sweep(tmp_path):
    from acoustix.experiments.config import load_config
    from acoustix.experiments.runner import run_experiment

    cfg_path = tmp_path / "rays.toml"
    cfg_path.write_text(
        'name = "rays-sweep"\n[receivers]\nranges_m = [60.0, 120.0, 180.0]\ndepths_m = [20.0, 50.0]\n'
        '[arrivals]\nmethod = "rays"\nmax_bounces = 2\n[rays]\nangle_min_deg = -80.0\nangle_max_deg = 80.0\n'
        '[run]\nchunk_size = 4\n[output]\nfigures = false\n[sweep]\nray_amount = [121]\nds_m = [10.0, 5.0]\n'
    )
    cfg = load_config(cfg_path)
    res = run_experiment(cfg, out=tmp_path / "run", progress=False, log=lambda m: None)
    lines = (res.run_dir / "results.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert "amplitude" in header and "phase_rad" in header
    col = {h: i for i, h in enumerate(header)}
    rows = [ln.split(",") for ln in lines[1:]]
    # a coarse fan can miss an eigenray whose bracketing rays straddle a bounce (as Bellhop does)
    assert 0.95 * 2 * 6 * 5 <= len(rows) <= 2 * 6 * 5
    rng, dep = cfg.receivers.positions()
    for row in rows:
        i = int(row[col["receiver"]])
        img = image_arrivals(65.0, rng[i], dep[i], 100.0, 1500.0, max_bounces=2)
        sig = (np.asarray(img.n_surface) == int(row[col["n_surface"]])) & (np.asarray(img.n_bottom) == int(row[col["n_bottom"]])) \
            & (np.sign(np.asarray(img.launch_angle_rad)) == np.sign(float(row[col["launch_angle_deg"]])))
        assert sig.sum() == 1
        # Hermite interpolation between rays 1.3 deg apart
        assert float(row[col["delay_s"]]) == pytest.approx(float(np.asarray(img.delay_s)[sig][0]), abs=0.05e-6)


def test_arrivals_job_default_method_traces_rays_in_a_gradient(tmp_path):
    """Default ``arrivals.method = "auto"`` with a table profile runs the tracer. Truth: the direct path in
    a linear gradient c = c0 + g z, T = acosh(1 + g^2 d^2 / (2 c1 c2)) / |g| (d the chord)."""
    from acoustix.experiments.build import arrivals_method
    from acoustix.experiments.config import load_config
    from acoustix.experiments.jobs import get_job

    p = tmp_path / "grad.toml"
    p.write_text('[receivers]\nranges_m = [150.0]\ndepths_m = [30.0]\n'
                 '[environment.ssp]\nkind = "table"\ndepths_m = [0.0, 100.0]\nspeeds_m_s = [1500.0, 1520.0]\n'
                 '[rays]\nray_amount = 241\nangle_min_deg = -60.0\nangle_max_deg = 60.0\nds_m = 5.0\n')
    cfg = load_config(p)
    assert cfg.arrivals.method == "auto" and arrivals_method(cfg) == "rays"
    a = get_job("arrivals").compute(cfg, np.array([0]))
    first = float(np.min(a["delay_s"][0]))
    g, c1, c2 = 0.2, 1500.0 + 0.2 * 65.0, 1500.0 + 0.2 * 30.0
    exact = np.arccosh(1.0 + g**2 * (150.0**2 + 35.0**2) / (2.0 * c1 * c2)) / g
    assert first == pytest.approx(exact, abs=1e-8)
    straight = np.hypot(150.0, 35.0) / cfg.environment.sound_speed_m_s  # what the image method would say
    assert abs(first - straight) > 1e-6

"""``acoustix localise --estimate``: the environment object beside solutions, multi-ping input checks."""

from __future__ import annotations

import json

import numpy as np
import pytest


def image_delays(r, z, zs=65.0, D=101.0, c=1510.0):
    """Closed-form delays of the five paths in the TRUE ocean (the config says 1500 m/s, 100 m)."""
    return sorted(float(np.hypot(r, z - zi) / c) for zi in (zs, -zs, 2 * D - zs, zs - 2 * D, zs + 2 * D))


@pytest.fixture
def config(tmp_path):
    cfg = tmp_path / "nominal.toml"
    cfg.write_text("[environment]\nsound_speed_m_s = 1500.0\nwater_depth_m = 100.0\n[source]\ndepth_m = 65.0\n")
    return cfg


def test_estimate_sound_speed_and_depth_from_one_ping(tmp_path, cli, config):
    rng = np.random.default_rng(0)
    d = [x + rng.normal(0, 1e-6) for x in image_delays(120.0, 40.0)]
    (tmp_path / "d.json").write_text(json.dumps({"delays_s": d}))
    res = cli("localise", str(config), "--delays", str(tmp_path / "d.json"), "--estimate", "sound_speed,water_depth", "--sigma", "1e-6",
              "--json", str(tmp_path / "out.json"), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    out = json.loads((tmp_path / "out.json").read_text())
    assert out["converged"] is True
    env = out["environment"]
    assert {"sound_speed_m_s", "std_sound_speed_m_s", "water_depth_m", "std_water_depth_m"} <= set(env)
    assert env["identifiable"] is True
    assert abs(env["sound_speed_m_s"] - 1510.0) < 4 * env["std_sound_speed_m_s"] and env["std_sound_speed_m_s"] < 0.2
    assert abs(env["water_depth_m"] - 101.0) < 4 * env["std_water_depth_m"] and env["std_water_depth_m"] < 0.02
    # the ocean's distance from the default prior (25 m/s, 5 m): ((c - 1500)/25)^2 + ((D - 100)/5)^2, 2 dof
    chi2 = ((env["sound_speed_m_s"] - 1500.0) / 25.0) ** 2 + ((env["water_depth_m"] - 100.0) / 5.0) ** 2
    assert abs(env["prior_chi2"] - chi2) < 1e-9 and abs(env["prior_chi2_p"] - np.exp(-chi2 / 2)) < 1e-9
    best = out["solutions"][0]
    assert abs(best["range_m"] - 120.0) < 0.02 and abs(best["depth_m"] - 40.0) < 0.02
    assert best["std_range_m"] >= best["std_range_known_environment_m"] > 0


BAD_ESTIMATES = [
    ({"pings": []}, ["--estimate", "sound_speed"], "pings: expected a non-empty list"),
    ({"pings": [{"delay": [0.1]}]}, ["--estimate", "sound_speed"], "pings[0]: expected an object"),
    ({"delays_s": [0.1, 0.2, 0.3]}, ["--estimate", "salinity"], "unknown parameter 'salinity'"),
    ({"delays_s": [0.1, 0.2, 0.3]}, ["--estimate", "sound_speed,water_depth", "--prior-std", "5"], "--prior-std: expected 2 values"),
]


@pytest.mark.parametrize("payload, flags, expect", BAD_ESTIMATES)
def test_bad_estimate_input_is_one_line_and_exit_2(tmp_path, cli, cli_here, config, payload, flags, expect):
    (tmp_path / "d.json").write_text(json.dumps(payload))
    args = ("localise", str(config), "--delays", str(tmp_path / "d.json"), *flags)
    # the first case in a fresh process as a user runs it, the others in this one (same code and message;
    # the suite runs with ACOUSTIX_PROGRESS=0)
    if (payload, flags, expect) == BAD_ESTIMATES[0]:
        res = cli(*args, cwd=tmp_path, env={"ACOUSTIX_PROGRESS": "0"})
    else:
        res = cli_here(*args, cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert expect in res.stderr and len(res.stderr.strip().splitlines()) == 1


# A Bellhop .env with the nominal ocean (isovelocity 1500 m/s, flat 100 m, source 65 m, RBOX 0.3 km).
NOMINAL_ENV = """'nominal'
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
1
40.0 /
1
0.12 /
'R'
51
-89.0 89.0 /
0.0  110.0  0.3
"""


def test_estimate_from_a_bellhop_env(tmp_path, cli):
    """--estimate with a .env: the .env's ocean is the nominal one; the same environment block."""
    (tmp_path / "nominal.env").write_text(NOMINAL_ENV)
    rng = np.random.default_rng(1)
    d = [x + rng.normal(0, 1e-6) for x in image_delays(120.0, 40.0)]
    (tmp_path / "d.json").write_text(json.dumps({"delays_s": d}))
    res = cli("localise", str(tmp_path / "nominal.env"), "--delays", str(tmp_path / "d.json"), "--estimate", "sound_speed,water_depth",
              "--sigma", "1e-6", "--json", str(tmp_path / "out.json"), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    out = json.loads((tmp_path / "out.json").read_text())
    env = out["environment"]
    assert env["nominal"]["sound_speed_m_s"] == 1500.0 and env["nominal"]["water_depth_m"] == 100.0
    assert env["source_depth_m"] == 65.0 and env["std_source_depth_m"] == 0.0
    assert out["search_box"]["ranges_m"] == [1.0, 300.0] and out["search_box"]["depths_m"] == [0.0, 100.0]
    assert out["converged"] is True
    assert abs(env["sound_speed_m_s"] - 1510.0) < 4 * env["std_sound_speed_m_s"] and env["std_sound_speed_m_s"] < 0.2
    assert abs(env["water_depth_m"] - 101.0) < 4 * env["std_water_depth_m"]
    best = out["solutions"][0]
    assert abs(best["range_m"] - 120.0) < 0.02 and abs(best["depth_m"] - 40.0) < 0.02


def test_estimate_refuses_a_refracting_env(tmp_path, cli):
    (tmp_path / "sdown.env").write_text(NOMINAL_ENV.replace("  100.0  1500.0 /", "  100.0  1480.0 /"))
    (tmp_path / "d.json").write_text(json.dumps({"delays_s": image_delays(120.0, 40.0)}))
    res = cli("localise", str(tmp_path / "sdown.env"), "--delays", str(tmp_path / "d.json"), "--estimate", "sound_speed",
              cwd=tmp_path, env={"ACOUSTIX_PROGRESS": "0"})
    assert res.returncode == 2, res.stderr
    assert "sdown.env" in res.stderr and "isovelocity" in res.stderr and len(res.stderr.strip().splitlines()) == 1

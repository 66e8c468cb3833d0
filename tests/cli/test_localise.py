"""``acoustix localise``: the JSON contract, non-convergence, and one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.conftest import ROOT


def image_delays(r, z, zs=65.0, D=100.0, c=1500.0):
    return sorted(float(np.hypot(r, z - zi) / c) for zi in (zs, -zs, 2 * D - zs, zs - 2 * D, zs + 2 * D))


@pytest.fixture
def config(tmp_path):
    cfg = tmp_path / "scene.toml"
    cfg.write_text('[source]\ndepth_m = 65.0\n[localise]\nexhaustive_ray_amount = 100\nexhaustive_ds_m = 2.0\n')
    return cfg


def write(tmp_path, name, obj):
    p = tmp_path / name
    p.write_text(json.dumps(obj))
    return p


def test_gradient_fix_and_output_names(tmp_path, cli, config):
    delays = write(tmp_path, "d.json", {"delays_s": image_delays(140.0, 25.0)})
    out = tmp_path / "out.json"
    res = cli("localise", str(config), "--delays", str(delays), "--json", str(out), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    data = json.loads(out.read_text())
    assert {"solutions", "ambiguous", "converged", "runtime_s"} <= set(data)
    assert data["converged"] is True and data["ambiguous"] is False
    best = data["solutions"][0]
    assert {"range_m", "depth_m", "cost", "std_range_m", "std_depth_m"} <= set(best)
    assert abs(best["range_m"] - 140.0) < 1e-3 and abs(best["depth_m"] - 25.0) < 1e-3
    assert 0 < best["std_range_m"] < 0.01


def test_unsynchronised_and_exhaustive(tmp_path, cli, config):
    d = image_delays(90.0, 70.0)
    rel = write(tmp_path, "rel.json", {"delays_s": [x - d[0] + 12.5 for x in d]})
    res = cli("localise", str(config), "--delays", str(rel), "--unsynchronised", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    best = json.loads(res.stdout)["solutions"][0]
    assert abs(best["range_m"] - 90.0) < 1e-3 and abs(best["depth_m"] - 70.0) < 1e-3
    assert abs(best["emission_offset_s"] - (12.5 - d[0])) < 1e-8
    absd = write(tmp_path, "abs.json", {"delays_s": d})
    res = cli("localise", str(config), "--delays", str(absd), "--method", "exhaustive", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert data["converged"] is True
    assert abs(data["solutions"][0]["range_m"] - 90.0) < 5 and abs(data["solutions"][0]["depth_m"] - 70.0) < 5
    # the exhaustive search with the emission time unknown as well
    res = cli("localise", str(config), "--delays", str(rel), "--method", "exhaustive", "--unsynchronised", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert data["converged"] is True, data
    best = data["solutions"][0]
    assert abs(best["range_m"] - 90.0) < 5 and abs(best["depth_m"] - 70.0) < 5
    assert abs(best["emission_offset_s"] - (12.5 - d[0])) < 5 / 1500.0


def test_impossible_delays_report_non_convergence(tmp_path, cli, config):
    bad = write(tmp_path, "bad.json", {"delays_s": [0.05, 0.0501, 0.2, 0.31]})
    res = cli("localise", str(config), "--delays", str(bad), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert data["converged"] is False and data["solutions"] == []
    assert "explains" in data["message"]


BAD_DELAYS = [
    ({"delay": [0.1]}, [], "expected an object"),
    ({"delays_s": [0.1, "x", 0.2]}, [], "delays_s[1]"),
    ({"delays_s": [0.1, 0.2]}, [], "at least 3"),
    ({"delays_s": [0.1, -0.12, 0.13, 0.2]}, ["--method", "exhaustive"], "delay since emission >= 0"),
]


@pytest.mark.parametrize("payload, flags, expect", BAD_DELAYS)
def test_bad_input_is_one_line_and_exit_2(tmp_path, cli, cli_here, config, payload, flags, expect):
    p = write(tmp_path, "p.json", payload)
    # the first case in a fresh process as a user runs it, the others in this one (same code and message)
    run = cli if (payload, flags, expect) == BAD_DELAYS[0] else cli_here
    res = run("localise", str(config), "--delays", str(p), *flags, cwd=tmp_path)
    assert res.returncode == 2
    assert expect in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_wav_recording_to_position(tmp_path, cli):
    """Waveform -> matched filter -> peaks -> position, from a WAV the channel simulator writes."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from acoustix.experiments.config import load_config
    from acoustix.experiments.jobs.signal_study import chips_for, template_for
    from acoustix.io.wav import write_wav
    from acoustix.signals import channel

    fs = 101_562.0
    cfg_path = tmp_path / "rec.toml"
    cfg_path.write_text("[signal]\nsample_rate_hz = 101562.0\n[signal.code]\nkind = \"gold\"\ntaps = [7, 1]\ntaps2 = [7, 5, 3, 1]\n"
                        "n_chips = 127\n")
    sig = load_config(cfg_path).signal
    x = template_for(sig, chips_for(sig.code), sig.modulation)
    d = image_delays(120.0, 45.0)[:4]
    amp = [1.0, -0.8, 0.5, -0.4]  # surface reflections flip the sign
    y = channel.synthesize(jnp.asarray(x), fs, jnp.asarray(d), jnp.asarray(amp), n_out=int((max(d) + 0.03) * fs), method="fft")
    y = np.asarray(channel.add_noise(jax.random.PRNGKey(1), y, 20.0, channel.reference_power(jnp.asarray(x), jnp.asarray(amp))))
    write_wav(tmp_path / "rec.wav", y / np.max(np.abs(y)) * 0.9, fs, bits=16)
    res = cli("localise", str(cfg_path), "--wav", str(tmp_path / "rec.wav"), "--sigma", "2e-6", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert data["converged"], data
    best = data["solutions"][0]
    assert abs(best["range_m"] - 120.0) < 0.05 and abs(best["depth_m"] - 45.0) < 0.05
    assert len(data["peaks"]) >= 3


# Bellhop 2-D .env: 100 m of isovelocity water, source at 65 m, receivers 100-150 m x 20-80 m, RBOX
# 0.2 km (the search box: the water column out to RBOX), STEP 0 (Bellhop's default, depth / 10). Both
# .env tests search the same box, so the second one loads the first one's compiled programs.
ISO_ENV = """'localise iso'
25000.0
1
'CVW'
0  0.0  100.0
    0.0  1500.0 /
  100.0  1500.0 /
'R' 0.0
1
65.0 /
3
20.0 80.0 /
3
0.1 0.15 /
'A'
181
-80.0 80.0 /
0.0  110.0  0.2
"""


def test_bellhop_env_gradient_fix_to_centimetres(tmp_path, cli):
    """A Bellhop .env in (isovelocity, flat bottom: the image model, exact there), and delays from the
    image method for a receiver off the coarse grid."""
    from acoustix.rays.image import image_arrivals

    (tmp_path / "iso.env").write_text(ISO_ENV)
    r, z = 127.3, 43.6
    d = np.sort(np.asarray(image_arrivals(65.0, r, z, 100.0, 1500.0, max_bounces=2).delay_s)).tolist()
    delays = write(tmp_path, "d.json", {"delays_s": d})
    out = tmp_path / "out.json"
    res = cli("localise", str(tmp_path / "iso.env"), "--delays", str(delays), "--json", str(out), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    data = json.loads(out.read_text())
    assert {"solutions", "ambiguous", "converged", "runtime_s"} <= set(data)
    assert data["converged"] is True and data["ambiguous"] is False
    best = data["solutions"][0]
    assert {"range_m", "depth_m", "cost", "std_range_m", "std_depth_m"} <= set(best)
    assert abs(best["range_m"] - r) < 0.01 and abs(best["depth_m"] - z) < 0.01
    assert 0 < best["std_range_m"] < 0.01 and 0 < best["std_depth_m"] < 0.01
    assert data["runtime_s"] > 0


# One receiver at (100 m, 40 m): the search box must still be the whole water column out to RBOX
# (0.2 km), not that single receiver.
ONE_RECEIVER_ENV = ISO_ENV.replace("3\n20.0 80.0 /\n3\n0.1 0.15 /", "1\n40.0 /\n1\n0.1 /")


def test_bellhop_env_search_box_is_the_water_column_to_rbox(tmp_path, cli):
    from acoustix.rays.image import image_arrivals

    assert "1\n40.0 /\n1\n0.1 /" in ONE_RECEIVER_ENV
    (tmp_path / "one.env").write_text(ONE_RECEIVER_ENV)
    r, z = 99.6, 25.0
    d = np.sort(np.asarray(image_arrivals(65.0, r, z, 100.0, 1500.0, max_bounces=2).delay_s)).tolist()
    delays = write(tmp_path, "d.json", {"delays_s": d})
    res = cli("localise", str(tmp_path / "one.env"), "--delays", str(delays), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert data["search_box"]["ranges_m"] == [1.0, 200.0] and data["search_box"]["depths_m"] == [0.0, 100.0]
    assert data["converged"] is True
    best = data["solutions"][0]
    assert abs(best["range_m"] - r) < 0.01 and abs(best["depth_m"] - z) < 0.01
    # an explicit box replaces it (checked here without a second fix: see test_bellhop_search_box_options)
    res = cli("localise", str(tmp_path / "one.env"), "--delays", str(delays), "--search-ranges", "180,120", cwd=tmp_path)
    assert res.returncode == 2 and "--search-ranges: expected 0 <= min < max, got 180,120" in res.stderr


def test_bellhop_search_box_options(tmp_path):
    from acoustix.experiments.build import bellhop_search_box
    from acoustix.io.bellhop import read_env

    (tmp_path / "one.env").write_text(ONE_RECEIVER_ENV)
    case = read_env(tmp_path / "one.env")
    box = bellhop_search_box(case, 5.0)
    assert (float(box.range_min_m), float(box.range_max_m), float(box.depth_min_m), float(box.depth_max_m)) == (1.0, 200.0, 0.0, 100.0)
    assert (box.n_range, box.n_depth) == (41, 21)
    box = bellhop_search_box(case, 5.0, ranges_m=(120.0, 180.0), depths_m=(10.0, 60.0))
    assert (float(box.range_min_m), float(box.range_max_m), float(box.depth_min_m), float(box.depth_max_m)) == (120.0, 180.0, 10.0, 60.0)


# A refracting Bellhop .env (c-linear, 1520 m/s at the surface to 1490 m/s at 100 m: downward
# refraction, a flat bottom), source at 20 m, RBOX 0.3 km: the closed-form layered delay model.
REFRACTING_ENV = ISO_ENV.replace("    0.0  1500.0 /\n  100.0  1500.0 /", "    0.0  1520.0 /\n  100.0  1490.0 /").replace(
    "1\n65.0 /", "1\n20.0 /").replace("0.0  110.0  0.2", "1.0  110.0  0.3")


def _linear_gradient_delay_s(r, zs, z, c0=1520.0, g=-0.3):
    """Travel time of the direct path in c(z) = c0 + g z (a circular arc): arccosh(1 + g^2 d^2 /
    (2 c(zs) c(z))) / |g|, d the straight-line distance (closed form)."""
    c1, c2 = c0 + g * zs, c0 + g * z
    return float(np.arccosh(1.0 + g * g * (r * r + (z - zs) ** 2) / (2.0 * c1 * c2)) / abs(g))


def test_bellhop_refracting_env_fix_to_centimetres(tmp_path, cli):
    """Refracting C-linear water: the layered model's delays match the closed-form direct path, and
    the CLI finds a receiver off the coarse grid from exact delays."""
    import jax

    from acoustix.experiments.build import bellhop_delay_model, bellhop_search_box
    from acoustix.io.bellhop import read_env
    from acoustix.localisation.layered import LayeredDelayModel

    assert "1490.0" in REFRACTING_ENV and "20.0 /" in REFRACTING_ENV and "0.3\n" in REFRACTING_ENV
    path = tmp_path / "refr.env"
    path.write_text(REFRACTING_ENV)
    r, z = 212.7, 47.9
    with jax.enable_x64(True):  # as the CLI runs a .env
        case = read_env(path)
        model = bellhop_delay_model(case, bellhop_search_box(case, 5.0), max_bounces=2)
        assert isinstance(model, LayeredDelayModel)
        rays = jax.jit(type(model).eigenrays)
        for rr, zz in ((37.0, 61.0), (180.5, 33.3), (290.0, 8.0)):
            e = jax.device_get(rays(model, rr, zz))
            direct = e["valid"] & (e["n_surface"] == 0) & (e["n_bottom"] == 0)
            assert direct.sum() == 1
            assert abs(float(e["delay_s"][direct][0]) - _linear_gradient_delay_s(rr, 20.0, zz)) < 1e-11
        e = jax.device_get(rays(model, r, z))
    d = np.sort(e["delay_s"][e["valid"]])[:5].tolist()
    assert len(d) == 5
    delays = write(tmp_path, "d.json", {"delays_s": d})
    res = cli("localise", str(path), "--delays", str(delays), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert data["converged"] is True and data["search_box"]["ranges_m"] == [1.0, 300.0]
    best = data["solutions"][0]
    assert abs(best["range_m"] - r) < 0.01 and abs(best["depth_m"] - z) < 0.01
    assert data["coarse_grid_s"] > 0


@pytest.mark.slow
def test_bellhop_refracting_pchip_env_shooting_model(tmp_path):
    """The same water as a PCHIP table ('P': two nodes, so c is still linear): not C-linear, so the
    shooting model (its own step rule, not the .env's STEP), whose direct paths match the closed form."""
    import jax

    from acoustix.experiments.build import bellhop_delay_model, bellhop_search_box
    from acoustix.io.bellhop import read_env
    from acoustix.localisation.models import ShootingDelayModel, shooting_step_m

    path = tmp_path / "refr_pchip.env"
    path.write_text(REFRACTING_ENV.replace("'CVW'", "'PVW'"))
    case = read_env(path)
    model = bellhop_delay_model(case, bellhop_search_box(case, 5.0), max_bounces=2)
    assert isinstance(model, ShootingDelayModel)
    # kappa = 0.3 / 1490 per m: 0.02 / kappa = 99 m; a tenth of the 100 m depth is the smaller
    assert float(model.ds_m) == shooting_step_m(case.environment) == 10.0
    rays = jax.jit(type(model).rays)
    for r, z in ((37.0, 61.0), (180.5, 33.3), (290.0, 8.0)):
        rr = rays(model, r, z)
        direct = np.asarray(rr.valid & (rr.n_surface == 0) & (rr.n_bottom == 0))
        assert direct.sum() == 1
        assert abs(float(np.asarray(rr.delay_s)[direct][0]) - _linear_gradient_delay_s(r, 20.0, z)) < 1e-8

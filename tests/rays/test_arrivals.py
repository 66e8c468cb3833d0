"""Batched arrivals against the exact image method, the closed-form linear gradient and Bellhop."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from acoustix.environment import make_environment, ssp as ssp_mod
from acoustix.environment.boundaries import boundary, rayleigh_reflection
from acoustix.rays.arrivals import grid_arrivals, receiver_arrivals
from acoustix.rays.image import image_arrivals
from acoustix.rays.trace import steps_for
from tests.conftest import load_reference


@pytest.fixture(autouse=True)
def x64():
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", False)


def _env_of(ref):
    e = ref["environment"]
    prof = ssp_mod.tabulated(e["ssp"]["z_m"], e["ssp"]["c_mps"], "c-linear")
    b = e["bottom"]
    bottom = boundary("fluid", b["cp_mps"], b["density_g_per_cm3"], b["attenuation_p"])
    return make_environment(prof, e["water_depth_m"], bottom=bottom, frequency_hz=e["frequency_hz"]), e


def _receivers(ref):
    return (np.array([r["range_m"] for r in ref["receivers"]]), np.array([r["depth_m"] for r in ref["receivers"]]))


def _merged_bellhop_groups(arrivals, tol_s):
    """Bellhop's strongest eigenray per (n_top, n_bot, launch sign), its duplicates (same eigenray
    listed by two beams, delays within tol_s) summed coherently, as the reference README advises."""
    groups = {}
    for a in arrivals:
        groups.setdefault((a["n_top_bounces"], a["n_bot_bounces"], np.sign(a["src_angle_deg"])), []).append(a)
    out = {}
    for key, g in groups.items():
        g = sorted(g, key=lambda a: a["delay_s"])
        clusters = [[g[0]]]
        for a in g[1:]:
            (clusters[-1].append(a) if a["delay_s"] - clusters[-1][-1]["delay_s"] < tol_s else clusters.append([a]))
        amp = lambda c: abs(sum(x["amp_abs"] * np.exp(1j * x["amp_phase_rad"]) for x in c))  # noqa: E731
        best = max(clusters, key=amp)
        strongest = max(best, key=lambda x: x["amp_abs"])
        out[key] = dict(delay_s=strongest["delay_s"], amp_abs=amp(best), n=len(best))
    return out


def _compare(ref, e, tol_s):
    d = {k: np.asarray(getattr(e, k)) for k in ("delay_s", "amplitude", "launch_angle_rad", "n_surface", "n_bottom", "valid")}
    delay_err, amp_err = [], []
    for i, rec in enumerate(ref["receivers"]):
        if not rec["arrivals"]:
            continue
        groups = _merged_bellhop_groups(rec["arrivals"], tol_s)
        strongest = max(g["amp_abs"] for g in groups.values())
        for (ns, nb, sign), g in groups.items():
            m = d["valid"][i] & (d["n_surface"][i] == ns) & (d["n_bottom"][i] == nb) & (np.sign(d["launch_angle_rad"][i]) == sign)
            if not m.any():
                continue
            j = np.argmin(np.where(m, np.abs(d["delay_s"][i] - g["delay_s"]), np.inf))
            delay_err.append(abs(d["delay_s"][i][j] - g["delay_s"]))
            if g["amp_abs"] >= 0.1 * strongest:  # within 20 dB of the strongest
                amp_err.append(abs(20 * np.log10(d["amplitude"][i][j] / g["amp_abs"])))
    return np.array(delay_err), np.array(amp_err)


def test_thesis_case_all_receivers_match_image_method():
    """3116 receivers x 2001 rays: D, S, B, SB, BS delays within 0.05 us, amplitudes within 0.1 dB.

    At the benchmark's setting: a 1 km step, so every step ends at an event (straight rays: RK4 with
    exact events is exact, and receiver ranges are dense output)."""
    ref = load_reference("thesis_isovelocity_step1m.json.gz")
    env, e = _env_of(ref)
    ranges = np.arange(50.0, 200.0 + 1e-9, 2.0)
    depths = np.arange(10.0, 90.0 + 1e-9, 2.0)
    fan = jnp.radians(jnp.linspace(-89.0, 89.0, 2001))
    ns = steps_for(env, 65.0, 200.0, 1000.0, np.radians(89.0))
    arr, n_found = grid_arrivals(env, 65.0, ranges, depths, launch_angles_rad=fan, ds_m=1000.0, n_steps=ns, n_max=48,
                                 min_boundary_amplitude=0.005)
    assert int(n_found.max()) <= 48
    d, r = np.meshgrid(depths, ranges, indexing="ij")
    img = image_arrivals(65.0, r.ravel(), d.ravel(), 100.0, 1500.0, max_bounces=2)
    got = {k: np.asarray(getattr(arr, k)) for k in ("delay_s", "amplitude", "phase_rad", "launch_angle_rad", "n_surface", "n_bottom", "valid")}
    for k in range(5):
        ns_k, nb_k = np.asarray(img.n_surface[:, k]), np.asarray(img.n_bottom[:, k])
        sign = np.sign(np.asarray(img.launch_angle_rad[:, k]))
        m = got["valid"] & (got["n_surface"] == ns_k[:, None]) & (got["n_bottom"] == nb_k[:, None]) & (np.sign(got["launch_angle_rad"]) == sign[:, None])
        assert np.all(m.sum(axis=1) == 1), f"path {k}: each eigenray must be found exactly once"
        j = np.argmax(m, axis=1)
        pick = lambda a: np.take_along_axis(a, j[:, None], axis=1)[:, 0]  # noqa: E731
        assert np.max(np.abs(pick(got["delay_s"]) - np.asarray(img.delay_s[:, k]))) < 0.05e-6
        # image-method spreading 1/L times the Rayleigh coefficient per bottom bounce, -1 per surface bounce
        graze = np.abs(np.asarray(img.arrival_angle_rad[:, k]))
        rb = np.asarray(rayleigh_reflection(graze, 1500.0, 1.0, 1600.0, 1.8, 0.2))
        want = rb**nb_k * (-1.0) ** ns_k / np.asarray(img.path_length_m[:, k])
        err_db = 20 * np.log10(pick(got["amplitude"]) / np.abs(want))
        assert np.max(np.abs(err_db)) < 0.1
        dphase = np.angle(np.exp(1j * (pick(got["phase_rad"]) - np.angle(want))))
        assert np.max(np.abs(dphase)) < 1e-3  # phase is interpolated linearly between the bracketing rays


def test_shallow_downward_closed_form_and_bellhop():
    ref = load_reference("shallow_downward_step1m.json.gz")
    env, e = _env_of(ref)
    rng, dep = _receivers(ref)
    fan = jnp.radians(jnp.linspace(-89.0, 89.0, 2001))
    ns = steps_for(env, 20.0, 2000.0, 10.0, np.radians(89.0))
    arr, _ = receiver_arrivals(env, 20.0, rng, dep, launch_angles_rad=fan, ds_m=10.0, n_steps=ns, n_max=64, min_boundary_amplitude=0.005)
    # direct path: circle arcs in c = c0 + g z (Jensen et al. 2011, sec. 3.3), within 0.1 us
    c0, g = 1520.0, -0.3
    delay, launch = np.asarray(arr.delay_s), np.asarray(arr.launch_angle_rad)
    direct = np.asarray(arr.valid) & (np.asarray(arr.n_surface) == 0) & (np.asarray(arr.n_bottom) == 0)
    a = np.cos(launch) / (c0 + g * 20.0)
    sin_rx = np.sin(launch) - a * g * rng[:, None]
    closed = (np.arctanh(np.sin(launch)) - np.arctanh(np.clip(sin_rx, -1, 1))) / g
    assert direct.sum() > 150
    assert np.max(np.abs(delay[direct] - closed[direct])) < 0.1e-6
    # Bellhop: strongest arrival per (n_surface, n_bottom, launch sign)
    delay_err, amp_err = _compare(ref, arr, tol_s=5e-6)
    assert np.median(delay_err) < 0.5e-6
    assert np.median(amp_err) < 0.1
    assert np.mean(amp_err < 1.0) > 0.97  # the rest: near caustics / shadow edges, where beams smear


@pytest.mark.slow
def test_munk_delays_match_bellhop():
    ref = load_reference("munk_deep_fine.json")
    env, e = _env_of(ref)
    rng, dep = _receivers(ref)
    fan = jnp.radians(jnp.linspace(-25.0, 25.0, 2001))
    ns = steps_for(env, 1000.0, 100e3, 500.0, np.radians(25.0))
    arr, _ = receiver_arrivals(env, 1000.0, rng, dep, launch_angles_rad=fan, ds_m=500.0, n_steps=ns, n_max=64, min_boundary_amplitude=0.005)
    delay_err, amp_err = _compare(ref, arr, tol_s=20e-6)
    assert len(delay_err) > 80
    assert np.median(delay_err) < 20e-6


def _mirror(r, z, d0, slope):
    """Mirror (r, z) across the line z = d0 + slope r (the sloping bottom)."""
    n = np.array([slope, -1.0]) / np.hypot(slope, 1.0)
    dist = (slope * r - z + d0) / np.hypot(slope, 1.0)
    return r - 2 * dist * n[0], z - 2 * dist * n[1]


def test_sloping_bottom_bottom_paths_match_mirror_images():
    """A wedge (isovelocity water, plane bottom sloping up from 100 m to 70 m over 300 m): the bottom-
    reflected eigenray (B) is the straight line from the source's mirror image across the bottom plane,
    and the bottom-then-surface one (BS) from the surface mirror of that image. Delays within 0.05 us,
    arrival angles within 1e-6 rad, every path found exactly once."""
    from acoustix.environment.bathymetry import piecewise_linear

    c, d0, d1, r_end, zs = 1500.0, 100.0, 70.0, 300.0, 40.0
    slope = (d1 - d0) / r_end
    env = make_environment(ssp_mod.isovelocity(c, 200.0), piecewise_linear([0.0, r_end], [d0, d1]), bottom=boundary("rigid"))
    rng = np.array([60.0, 120.0, 180.0, 240.0, 120.0, 200.0])
    dep = np.array([30.0, 50.0, 20.0, 60.0, 10.0, 45.0])
    fan = jnp.radians(jnp.linspace(-80.0, 80.0, 1601))
    arr, _ = receiver_arrivals(env, zs, rng, dep, launch_angles_rad=fan, ds_m=1000.0,
                               n_steps=steps_for(env, zs, 250.0, 1000.0, np.radians(80.0)), n_max=32)
    got = {k: np.asarray(getattr(arr, k)) for k in ("delay_s", "arrival_angle_rad", "launch_angle_rad", "n_surface", "n_bottom", "valid")}
    ri, zi = _mirror(0.0, zs, d0, slope)  # image of the source in the bottom
    for i, (r, z) in enumerate(zip(rng, dep)):
        for n_s, (ir, iz) in ((0, (ri, zi)), (1, (ri, -zi))):
            # B: from the bottom image; BS: from that image mirrored in the surface (bottom first, then surface)
            want_delay = np.hypot(r - ir, z - iz) / c
            m = got["valid"][i] & (got["n_bottom"][i] == 1) & (got["n_surface"][i] == n_s) & (got["launch_angle_rad"][i] > 0)
            assert m.sum() == 1, f"receiver {i}, n_surface {n_s}: found {m.sum()} B-type eigenrays"
            k = np.flatnonzero(m)[0]
            assert abs(got["delay_s"][i][k] - want_delay) < 0.05e-6
            # arrival direction: along the line from the image to the receiver (the last leg is real)
            want_angle = np.arctan2(z - iz, r - ir)
            assert abs(got["arrival_angle_rad"][i][k] - want_angle) < 1e-6


def test_float32_either_works_or_says_float32_is_the_cause(tmp_path):
    from acoustix.errors import AcoustixError
    from acoustix.experiments.build import bellhop_tracer_settings
    from acoustix.io.bellhop import read_env
    from tests.conftest import reference_dir

    src = reference_dir() / "bellhop" / "munk_A_fine.env"
    if not src.exists():
        pytest.skip(f"Bellhop reference data not found at {src}")
    # Bellhop's 51-node Munk table, cut to 11 beams and one range (10 km)
    text = src.read_text().replace("3\t\t\t! NR", "1\t\t\t! NR").replace("10.0 50.0 100.0 /", "10.0 /").replace("10001\t", "11\t")
    (tmp_path / "munk.env").write_text(text)

    def run():
        case = read_env(tmp_path / "munk.env")
        kw = bellhop_tracer_settings(case).arrivals_kwargs()
        assert len(kw["launch_angles_rad"]) == 11 and list(case.receiver_ranges_m) == [10e3]
        return receiver_arrivals(case.environment, 1000.0, np.array([10e3]), np.array([1000.0]), **kw)

    jax.config.update("jax_enable_x64", False)
    try:
        arr32, _ = run()
    except AcoustixError as err:  # today: rays stall in float32
        assert "float32 precision is the cause" in str(err) and 'run.precision = "float64"' in str(err)
        return
    jax.config.update("jax_enable_x64", True)
    arr64, _ = run()
    np.testing.assert_allclose(np.asarray(arr32.delay_s, float), np.asarray(arr64.delay_s), rtol=1e-6)


def test_straight_ray_step_ends_every_step_at_an_event():
    """In isovelocity water over a flat bottom the step is lengthened past the domain's diagonal, so every
    step ends at an event: each ray takes exactly its boundary hits before the last range (counted from
    the geometry) plus one step. The budget is the most events of any ray, a power of two, never above
    the given one; with a boundary-amplitude threshold (the tracer stops such rays) it shrinks to the
    hits the steepest rays survive, and still no ray runs out of steps."""
    from acoustix.environment import make_environment, ssp as ssp_mod
    from acoustix.environment.boundaries import boundary
    from acoustix.rays.arrivals import straight_ray_step
    from acoustix.rays.trace import trace_sampled

    depth, zs, rng = 100.0, 65.0, 200.0
    env = make_environment(ssp_mod.isovelocity(1500.0, depth), depth, bottom=boundary("fluid", 1600.0, 1.8, 0.2))
    fan = np.radians(np.linspace(-89.0, 89.0, 401))
    # boundary hits before the last range, from the geometry: the first after the source's distance to the
    # boundary it heads for, then one per water depth of vertical travel
    vert = rng * np.tan(np.abs(fan))
    first = np.where(fan > 0, depth - zs, zs)
    hits = np.where(vert < first, 0, 1 + np.floor((vert - first) / depth))
    budgets = []
    for amp in (0.0, 0.005):
        step, budget = straight_ray_step(env, rng, 1.0, fan, 100_000, min_boundary_amplitude=amp)
        assert step >= np.hypot(rng, depth) and budget & (budget - 1) == 0  # a power of two
        f = trace_sampled(env, zs, jnp.asarray(fan), step, budget, jnp.asarray([rng]), stop_range_m=rng, min_boundary_amplitude=amp)
        taken = np.asarray(f.steps_taken)
        assert not np.any(np.asarray(f.final.active) & (np.asarray(f.final.range_m) < rng))  # none ran out of steps
        assert budget < 2 * max(taken.max(), 8)
        if amp == 0.0:
            np.testing.assert_array_equal(taken, hits + 1)
        budgets.append(budget)
    assert budgets[1] < budgets[0]  # steep rays die at the lossy bottom long before the range
    assert straight_ray_step(env, rng, 1.0, fan, 8) == (step, 8)
    assert straight_ray_step(env, rng, 5000.0, np.radians(10.0), 100_000)[0] == 5000.0  # a longer step is kept

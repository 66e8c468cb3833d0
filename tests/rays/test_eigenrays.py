"""Eigenrays of single receivers: bracketing + Newton refinement, IFT gradients vs finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from acoustix.environment import isovelocity_waveguide, make_environment, ssp as ssp_mod
from acoustix.environment.boundaries import boundary
from acoustix.rays.eigenrays import eigenrays, receive_radius_eigenrays
from acoustix.rays.image import image_arrivals
from acoustix.rays.trace import steps_needed, trace_fan


@pytest.fixture(autouse=True)
def x64():
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", False)


FAN = np.radians(np.linspace(-60.0, 60.0, 121))
# isovelocity water: the rays are straight, so RK4 with exactly located events is exact at any step, and a
# long step only saves steps (every step then ends at a boundary or the receiver range)
ISO_DS_M = 1000.0


# One compiled program for the isovelocity checks below (a receiver batch under jit(vmap)): the refined
# eigenrays of one receiver and the batch over candidate positions.
BATCH_R_M, BATCH_Z_M = np.array([100.0, 150.0, 200.0]), np.array([20.0, 30.0, 80.0])


@pytest.fixture(scope="module")
def iso_batch():
    jax.config.update("jax_enable_x64", True)
    env = isovelocity_waveguide(100.0, 1500.0, bottom=boundary("fluid", 1600.0, 1.8, 0.2))
    ns = steps_needed(200.0, ISO_DS_M, np.radians(60.0), 100.0)
    f = jax.jit(jax.vmap(lambda r, z: eigenrays(env, 65.0, r, z, launch_angles_rad=jnp.asarray(FAN), ds_m=ISO_DS_M, n_steps=ns, n_max=12)))
    e = f(jnp.asarray(BATCH_R_M), jnp.asarray(BATCH_Z_M))
    return {k: np.asarray(getattr(e, k)) for k in ("delay_s", "valid")}


def test_refined_eigenrays_match_image_method_once_each(iso_batch):
    """(150 m, 30 m): every image-method path launched inside the fan found once, delays to 1e-12 s."""
    img = image_arrivals(65.0, 150.0, 30.0, 100.0, 1500.0, max_bounces=8)
    v = iso_batch["valid"][1]
    inside = np.abs(np.asarray(img.launch_angle_rad)) < np.radians(60.0)
    want = np.sort(np.asarray(img.delay_s)[inside])
    assert v.sum() == len(want)  # no duplicates, none missing
    np.testing.assert_allclose(iso_batch["delay_s"][1][v], want, atol=1e-12)


def test_too_few_slots_keep_the_earliest_eigenrays():
    """n_max smaller than the eigenray count: the earliest by delay are kept (the direct path first),
    not the first bracketing pairs in launch-angle order (the steep negative angles here)."""
    env = isovelocity_waveguide(100.0, 1500.0, bottom=boundary("fluid", 1600.0, 1.8, 0.2))
    ns = steps_needed(150.0, ISO_DS_M, np.radians(60.0), 100.0)
    e = eigenrays(env, 65.0, 150.0, 30.0, launch_angles_rad=jnp.asarray(FAN), ds_m=ISO_DS_M, n_steps=ns, n_max=2, refine=False)
    img = np.sort(np.asarray(image_arrivals(65.0, 150.0, 30.0, 100.0, 1500.0, max_bounces=8).delay_s))
    assert np.asarray(e.valid).all()
    np.testing.assert_allclose(np.asarray(e.delay_s), img[:2], atol=1e-9)


def _sdown_env(c_top):
    prof = ssp_mod.tabulated([0.0, 50.0, 100.0], jnp.stack([c_top, jnp.asarray(1505.0), jnp.asarray(1490.0)]), "c-linear")
    return make_environment(prof, 100.0, bottom=boundary("fluid", 1600.0, 1.8, 0.2), frequency_hz=10e3)


def _gradient_case_delays(params):
    """Delays [6] and valid [6] of the gradient test's case, params = (receiver range, receiver depth,
    source depth, SSP value at the surface). A 20 m step: the refined eigenrays need no finer one for a
    gradient check (finite differences see the same step)."""
    r, z, zs, c_top = params
    ns = steps_needed(600.0, 20.0, np.radians(60.0), 100.0, 1.03, n_samples=0)
    e = eigenrays(_sdown_env(c_top), zs, r, z, launch_angles_rad=jnp.asarray(FAN), ds_m=20.0, n_steps=ns, n_max=6)
    return e.delay_s, e.valid


@pytest.mark.slow
def test_delay_gradients_reverse_forward_and_central_differences():
    """d delay / d (receiver range, receiver depth, source depth, one SSP value) of the direct and the third
    (a reflected) arrival: forward mode (IFT) equals central differences to 1e-4 relative; reverse mode
    (``jax.grad`` through the checkpointed scan) of the third is finite (a masked sqrt at 0 once made it
    NaN) and equals forward mode to 1e-8. Two compiled programs (jacfwd, whose aux output is the delays
    the central differences use, and grad)."""
    delays = _gradient_case_delays
    p0 = jnp.asarray([600.0, 40.0, 20.0, 1520.0])
    fwd = jax.jit(jax.jacfwd(lambda p: (lambda out: (out[0], out))(delays(p)), has_aux=True))
    f = lambda p: fwd(p)[1]  # noqa: E731  (the delays and valid flags at p)
    jac, (d0, valid) = fwd(p0)
    jac = np.asarray(jac)  # [n_max, 4]
    k = int(np.argmax(np.asarray(valid).cumsum() == 3))  # the third arrival (a reflected path)
    assert bool(valid[0]) and bool(valid[k])
    g = np.asarray(jax.jit(jax.grad(lambda p: delays(p)[0][k]))(p0))
    assert np.all(np.isfinite(g)), g
    np.testing.assert_allclose(g, jac[k], rtol=1e-8, atol=1e-15)
    h = 1e-3
    for i in range(4):
        dp = jnp.zeros(4).at[i].set(h)
        fd = (np.asarray(f(p0 + dp)[0]) - np.asarray(f(p0 - dp)[0])) / (2 * h)
        for idx in (0, k):
            assert jac[idx, i] == pytest.approx(fd[idx], rel=1e-4, abs=1e-12), (idx, i, jac[idx, i], fd[idx])


def test_vmap_over_candidate_positions(iso_batch):
    """The batch's first four arrivals (earliest first) at each receiver are the image method's."""
    img = np.sort(np.asarray(image_arrivals(65.0, jnp.asarray(BATCH_R_M), jnp.asarray(BATCH_Z_M), 100.0, 1500.0, max_bounces=2).delay_s), axis=1)
    np.testing.assert_allclose(iso_batch["delay_s"][:, :4], img[:, :4], atol=1e-12)  # the 5th of the nearest receiver lies outside the fan


def test_receive_radius_method_finds_the_direct_ray():
    env = isovelocity_waveguide(100.0, 1500.0)
    fan = jnp.radians(jnp.linspace(-30.0, 30.0, 601))
    tr = trace_fan(env, 65.0, fan, 1.0, 200, mode="trajectories", stop_range_m=160.0).trajectories
    hits = receive_radius_eigenrays(tr, fan, 150.0, 50.0, radius_m=2.0, n_max=64)
    v = np.asarray(hits["valid"])
    direct = v & (np.asarray(hits["n_surface"]) == 0) & (np.asarray(hits["n_bottom"]) == 0)
    assert direct.sum() >= 1
    exact = float(image_arrivals(65.0, 150.0, 50.0, 100.0, 1500.0, max_bounces=0).delay_s[0])
    # within the radius: the delay is off by at most radius / c
    assert np.all(np.abs(np.asarray(hits["delay_s"])[direct] - exact) < 2.0 / 1500.0)


def test_critical_launch_angles_include_a_sound_speed_maximum():
    """Snell's grazing angles: the surface, the bottom and an interior local maximum of c (cos(theta) =
    c_source / c there), both signs; 0 for a boundary or node slower than the source."""
    from acoustix.environment import make_environment, ssp as ssp_mod
    from acoustix.rays.eigenrays import NODE_GRAZING_SLOTS, critical_launch_angles

    z, c = [0.0, 25.0, 60.0, 100.0], [1505.0, 1506.5, 1494.0, 1492.0]
    env = make_environment(ssp_mod.tabulated(z, c, "c-linear"), 100.0)
    got = np.asarray(critical_launch_angles(env, 15.0))
    cs = 1505.0 + 1.5 * 15.0 / 25.0
    half = len(got) // 2
    assert len(got) == 2 * (2 + NODE_GRAZING_SLOTS)
    # the source (15 m) is faster than the surface and the bottom: only the maximum at 25 m is grazed
    np.testing.assert_allclose(got[:half], [0.0, 0.0, np.arccos(cs / 1506.5)] + [0.0] * (NODE_GRAZING_SLOTS - 1), atol=1e-6)
    np.testing.assert_allclose(got[half:], -got[:half])
    # the source below the maximum (in the thermocline): the rays rising to it graze it too
    got2 = np.asarray(critical_launch_angles(env, 40.0))
    cs2 = 1506.5 - 12.5 * 15.0 / 35.0
    assert np.isclose(got2[2], np.arccos(cs2 / 1506.5), atol=1e-6) and np.isclose(got2[0], np.arccos(cs2 / 1505.0), atol=1e-6)

"""The batched tracer against the exact image method and the closed-form linear-gradient ray."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from acoustix.environment import isovelocity_waveguide, make_environment
from acoustix.environment import ssp as ssp_mod
from acoustix.environment.boundaries import boundary
from acoustix.rays.image import image_arrivals
from acoustix.rays.trace import steps_needed, trace_fan, trace_final, trace_sampled, trace_trajectories


@pytest.fixture(autouse=True)
def x64():
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", False)


def _fold(z_unfolded, depth):
    zf = np.mod(z_unfolded, 2 * depth)
    return np.where(zf > depth, 2 * depth - zf, zf)


@pytest.mark.parametrize("ds", [10.0, 1.0])
def test_isovelocity_fan_matches_unfolded_straight_lines(ds):
    env = isovelocity_waveguide(100.0, 1500.0, bottom=boundary("fluid", 1600.0, 1.8, 0.2))
    ang = np.radians(np.linspace(-75.0, 75.0, 31))
    ranges = np.arange(50.0, 201.0, 10.0)
    n_steps = steps_needed(200.0, ds, np.radians(75.0), 100.0, n_samples=len(ranges))
    fan = trace_fan(env, 65.0, jnp.asarray(ang), ds, n_steps, mode="carry", stop_range_m=200.0, sample_ranges_m=ranges)
    s = fan.samples
    assert bool(np.all(s.active))
    zu = 65.0 + ranges[None, :] * np.tan(ang)[:, None]
    np.testing.assert_allclose(np.asarray(s.depth_m), _fold(zu, 100.0), atol=1e-9)
    # exact delays: the unfolded length / c, no step-size error from boundary hits
    np.testing.assert_allclose(np.asarray(s.time_s), np.hypot(ranges[None, :], zu - 65.0) / 1500.0, rtol=0, atol=1e-13)
    # bounce counts: boundaries (depths 100 k) crossed by the unfolded straight line
    n_cross = np.where(zu >= 0, np.floor(zu / 100.0), np.floor(-zu / 100.0) + 1)
    assert np.array_equal(np.asarray(s.n_surface + s.n_bottom), n_cross.astype(int))
    # every ray stopped exactly at 200 m
    np.testing.assert_allclose(np.asarray(fan.final.range_m), 200.0, atol=1e-12)


def test_straight_mode_matches_unfolded_lines_and_rayleigh_losses():
    """``trace_sampled(straight=True)`` (isovelocity water over a flat bottom: closed-form steps, each ray's
    losses once) against the unfolded straight line and the Rayleigh coefficient at the ray's grazing angle,
    on a three-node table of one sound speed (its nodes are no events), with the boundary-loss stop; and the
    same samples as the general C-linear tracer."""
    from acoustix.environment.boundaries import reflection_log_amp_phase

    bottom = boundary("fluid", 1600.0, 1.8, 0.5)
    env = make_environment(ssp_mod.tabulated([0.0, 40.0, 100.0], [1500.0] * 3), 100.0, bottom=bottom, frequency_hz=25e3)
    ang = np.radians(np.linspace(-80.0, 80.0, 41))
    ranges = np.array([37.0, 120.0, 333.0, 500.0])
    smp = {}
    for straight, ds, n in ((True, 2000.0, 64), (False, 5.0, 400)):
        fan = trace_sampled(env, 30.0, jnp.asarray(ang), ds, n, jnp.asarray(ranges), stop_range_m=500.0,
                            min_boundary_amplitude=0.05, straight=straight)
        smp[straight] = fan.samples
    s = smp[True]
    zu = 30.0 + ranges[None, :] * np.tan(ang)[:, None]
    length = np.hypot(ranges[None, :], zu - 30.0)
    # the unfolded line crosses the surface's images at z = 200 k and the bottom's at 100 + 200 k
    hits_s = np.where(zu < 0, np.floor((200.0 - zu) / 200.0), np.floor(zu / 200.0))
    hits_b = np.where(zu < 0, np.floor((100.0 - zu) / 200.0), np.floor((zu + 100.0) / 200.0))
    grazing = jnp.asarray(np.abs(ang))
    la_t, ph_t = (np.asarray(v) for v in reflection_log_amp_phase(env.surface, grazing, 1500.0, 25e3))
    la_b, ph_b = (np.asarray(v) for v in reflection_log_amp_phase(bottom, grazing, 1500.0, 25e3))
    log_amp = hits_s * la_t[:, None] + hits_b * la_b[:, None]
    reached = np.asarray(s.active)
    # the boundary-loss stop: a ray ends at the hit where its product of |R| first falls below 0.05
    np.testing.assert_array_equal(reached, log_amp >= np.log(0.05) - 1e-12)
    assert reached.sum() > 40 and (~reached).sum() > 20
    r = reached
    np.testing.assert_allclose(np.asarray(s.depth_m)[r], _fold(zu, 100.0)[r], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(s.time_s)[r], (length / 1500.0)[r], rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.asarray(s.length_m)[r], length[r], rtol=1e-13)
    np.testing.assert_allclose(np.asarray(s.q)[r], length[r], rtol=1e-12)  # q = c p0 s, p0 = 1/c
    np.testing.assert_array_equal(np.asarray(s.n_surface)[r], hits_s[r])
    np.testing.assert_array_equal(np.asarray(s.n_bottom)[r], hits_b[r])
    np.testing.assert_allclose(np.asarray(s.log_amp)[r], log_amp[r], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.asarray(s.phase_rad)[r], (hits_s * ph_t[:, None] + hits_b * ph_b[:, None])[r], rtol=1e-12, atol=1e-12)
    g = smp[False]
    np.testing.assert_array_equal(np.asarray(g.active), reached)
    # straight=True where the rays curve is refused, not silently wrong
    curved = make_environment(ssp_mod.tabulated([0.0, 100.0], [1500.0, 1510.0]), 100.0, bottom=bottom, frequency_hz=25e3)
    with pytest.raises(ValueError, match="straight"):
        trace_sampled(curved, 30.0, jnp.asarray(ang), ds, n, jnp.asarray(ranges), straight=True)
    for f in ("depth_m", "time_s", "q", "zeta", "log_amp", "phase_rad"):
        np.testing.assert_allclose(np.asarray(getattr(g, f))[r], np.asarray(getattr(s, f))[r], rtol=1e-10, atol=1e-11, err_msg=f)


def test_trajectories_mode_shapes_and_image_method_eigenray():
    """A ray launched at the image method's S-path angle passes through the receiver."""
    env = isovelocity_waveguide(100.0, 1500.0)
    img = image_arrivals(65.0, 150.0, 30.0, 100.0, 1500.0, max_bounces=2)
    ang = img.launch_angle_rad  # [5]
    n_steps = 300
    fan = trace_fan(env, 65.0, ang, 1.0, n_steps, mode="trajectories", stop_range_m=150.0)
    assert fan.trajectories.range_m.shape == (5, n_steps + 1)
    assert fan.trajectories.n_surface.shape == (5, n_steps + 1)
    np.testing.assert_allclose(np.asarray(fan.final.depth_m), 30.0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(fan.final.time_s), np.asarray(img.delay_s), atol=1e-13)
    assert np.array_equal(np.asarray(fan.final.n_surface), np.asarray(img.n_surface))
    assert np.array_equal(np.asarray(fan.final.n_bottom), np.asarray(img.n_bottom))


@pytest.mark.parametrize("order", [2, 4])
def test_linear_gradient_matches_closed_form_circle(order):
    """c = c0 + g z: a ray is a circle; r, z, t along it in closed form (Jensen et al. 2011, sec. 3.3)."""
    c0, g = 1520.0, -0.3
    prof = ssp_mod.tabulated([0.0, 100.0], [c0, c0 + 100.0 * g], "c-linear")
    env = make_environment(prof, 100.0)
    zs = 20.0
    th0 = np.radians(np.array([-4.0, -2.0, 0.0, 2.0, 5.0, 8.0]))
    ranges = np.array([100.0, 200.0, 300.0, 400.0])
    fan = trace_fan(env, zs, jnp.asarray(th0), 1.0, 1000, mode="carry", stop_range_m=400.0, sample_ranges_m=ranges, order=order)
    s = fan.samples
    cs = c0 + g * zs
    a = np.cos(th0) / cs
    # dtheta/ds = -g a: r = (sin th0 - sin th)/(g a), z = (cos th / a - c0)/g, t = (atanh sin th0 - atanh sin th)/g
    sin_th = np.sin(th0)[:, None] - a[:, None] * g * ranges[None, :]
    th = np.arcsin(sin_th)
    z = (np.cos(th) / a[:, None] - c0) / g
    t = (np.arctanh(np.sin(th0))[:, None] - np.arctanh(sin_th)) / g
    direct = (np.asarray(s.n_surface) == 0) & (np.asarray(s.n_bottom) == 0)
    assert direct.sum() > 15
    tol_t = 2e-9 if order == 4 else 5e-8
    np.testing.assert_allclose(np.asarray(s.time_s)[direct], t[direct], atol=tol_t)
    np.testing.assert_allclose(np.asarray(s.depth_m)[direct], z[direct], atol=1e-4)
    # the arc length: dtheta/ds = -g a
    np.testing.assert_allclose(np.asarray(s.length_m)[direct], ((th0[:, None] - th) / (g * a[:, None]))[direct], atol=1e-6)
    if order == 4:
        # path_length=False: the same samples, their length not computed (zeros)
        lean = trace_sampled(env, zs, jnp.asarray(th0), 1.0, 1000, jnp.asarray(ranges), stop_range_m=400.0, path_length=False).samples
        for k in ("range_m", "depth_m", "time_s", "q", "zeta", "n_caustic", "active"):
            np.testing.assert_allclose(np.asarray(getattr(lean, k)), np.asarray(getattr(s, k)), rtol=1e-14, atol=1e-12)
        assert not np.any(np.asarray(lean.length_m))


def test_float32_runs():
    jax.config.update("jax_enable_x64", False)
    env = isovelocity_waveguide(100.0, 1500.0)
    fan = trace_fan(env, 65.0, jnp.radians(jnp.linspace(-30.0, 30.0, 5, dtype=jnp.float32)), 5.0, 100, mode="carry",
                    stop_range_m=150.0)
    assert fan.final.time_s.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(fan.final.range_m), 150.0, rtol=1e-6)


def test_the_three_modes_are_one_ray():
    """trace_trajectories' last column, trace_final and trace_sampled at the stop range are the same
    rays (refracting water, reflections), and trace_fan dispatches to them."""
    env = make_environment(ssp_mod.tabulated([0.0, 40.0, 100.0], [1500.0, 1490.0, 1510.0]), 100.0)
    ang = jnp.radians(jnp.asarray([-20.0, -3.0, 4.0, 25.0]))
    args = (env, 30.0, ang, 5.0, 200)
    tr = trace_trajectories(*args, stop_range_m=300.0)
    ee = trace_final(*args, stop_range_m=300.0, early_exit=True)
    smp = trace_sampled(*args, jnp.asarray([300.0]), stop_range_m=300.0)
    assert tr.samples is None and ee.trajectories is None and smp.trajectories is None
    for other in (ee.final, jax.tree_util.tree_map(lambda a: a[:, 0], smp.samples)):
        for k in ("range_m", "depth_m", "time_s", "q", "n_surface", "n_bottom"):
            np.testing.assert_allclose(np.asarray(getattr(other, k)), np.asarray(getattr(tr.trajectories, k)[:, -1]), rtol=0, atol=1e-9)
    assert bool(np.all(np.asarray(tr.final.range_m) == 300.0)) and int(np.sum(np.asarray(tr.final.n_surface + tr.final.n_bottom))) > 0
    np.testing.assert_array_equal(np.asarray(ee.steps_taken), np.asarray(smp.steps_taken))
    # trace_fan is a plain dispatcher: the same compiled programs, the same numbers
    np.testing.assert_array_equal(np.asarray(trace_fan(*args, mode="carry", stop_range_m=300.0, early_exit=True).final.time_s),
                                  np.asarray(ee.final.time_s))
    np.testing.assert_array_equal(np.asarray(trace_fan(*args, mode="trajectories", stop_range_m=300.0).trajectories.time_s),
                                  np.asarray(tr.trajectories.time_s))


@pytest.mark.parametrize("kw", [dict(mode="trajectories", sample_ranges_m=[10.0]), dict(mode="trajectories", early_exit=True),
                                dict(mode="carry", early_exit=True, sample_ranges_m=[10.0]), dict(mode="carry", ray_chunk=4),
                                dict(mode="carry", devices=1)])
def test_options_of_other_modes_are_refused_not_ignored(kw):
    env = isovelocity_waveguide(100.0, 1500.0)
    if "sample_ranges_m" in kw:
        kw = {**kw, "sample_ranges_m": jnp.asarray(kw["sample_ranges_m"])}
    with pytest.raises(ValueError):
        trace_fan(env, 50.0, jnp.zeros(3), 5.0, 10, **kw)

"""Navigation: mission geometry, the dead-reckoning error model against closed forms, the arrival
fixed point, and the EKF against truth (errors vs its own covariance, NEES) on small missions."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from acoustix.localisation.models import ImageDelayModel
from acoustix.navigation import (
    PingModel, SensorModel, filter_settings, make_mission, nees_bounds, ping_times_s, position_at, simulate,
)
from acoustix.navigation.mission import received_delays, rotate_heading
from acoustix.navigation.montecarlo import run_batch, run_keys

# plain floats: arrays made at import time would be float32 (x64 is switched on per test, conftest.py)
MODEL = ImageDelayModel(65.0, 100.0, 1500.0, max_bounces=2)
# a small survey: two legs and a turn, 80..170 m from the beacon, about 3.3 min at 1.5 m/s
WAYPOINTS = [[60.0, -80.0, 30.0], [160.0, -80.0, 30.0], [160.0, -50.0, 40.0], [60.0, -50.0, 40.0]]


def _short():
    return make_mission(WAYPOINTS, 1.5, 2.0, duration_s=60.0)  # the first, straight minute


QUIET = SensorModel(dvl_noise_m_s=0.0, heading_bias_rad=0.0, scale_factor=0.0, random_walk_m_s_per_sqrt_s=0.0,
                    initial_position_sigma_m=0.0)


def test_position_along_waypoints():
    m = make_mission(WAYPOINTS, 2.0, 1.0)
    assert m.n_pings == int((100 + np.hypot(30, 10) + 100) / 2.0)
    np.testing.assert_allclose(position_at(m, 25.0), [110.0, -80.0, 30.0], atol=1e-12)
    s = 100.0 + 0.5 * np.hypot(30, 10)
    np.testing.assert_allclose(position_at(m, s / 2.0), [160.0, -65.0, 35.0], atol=1e-12)
    np.testing.assert_allclose(position_at(m, 1e4), WAYPOINTS[-1], atol=1e-12)  # stays at the end


_simulate_jit = jax.jit(simulate)


@jax.jit
def _final_dr_errors(m, sens, keys):
    def one(k):
        truth, meas = simulate(MODEL, m, sens, PingModel(), k)
        return (meas.dead_reckoning_m() - truth.position_m)[-1]
    return jax.vmap(one)(keys)


def test_dead_reckoning_constant_errors_closed_form():
    """With only a scale factor, a heading bias and a wrong start, dead reckoning is exactly
    ``p_dr - p = e0 + ((1 + s) R(beta) - I)(p - p0)``."""
    sens = dataclasses.replace(QUIET, heading_bias_rad=0.02, scale_factor=0.03, initial_position_sigma_m=3.0)
    truth, meas = _simulate_jit(MODEL, _short(), sens, PingModel(), jax.random.PRNGKey(3))
    p0 = jnp.asarray(WAYPOINTS[0])
    want = (meas.dr_start_m - p0) + (1 + truth.scale_factor) * rotate_heading(truth.position_m - p0, truth.heading_bias_rad) - (truth.position_m - p0)
    np.testing.assert_allclose(meas.dead_reckoning_m() - truth.position_m, want, atol=1e-9)
    assert abs(float(truth.scale_factor)) > 1e-4 and abs(float(truth.heading_bias_rad)) > 1e-5


def test_dead_reckoning_noise_statistics():
    """White DVL noise: per-axis DR error variance ``sigma^2 dt T``; bias random walk: ``q T^3 / 3``
    (Monte-Carlo over 400 runs, 15 % tolerance ~ 3 standard errors of a variance)."""
    keys = run_keys(0, jnp.arange(400))
    f = lambda v: jnp.asarray(v, dtype=float)  # noqa: E731
    T, dt = 60.0, 2.0 / 10
    e = np.asarray(_final_dr_errors(_short(), dataclasses.replace(QUIET, dvl_noise_m_s=f(0.05), random_walk_m_s_per_sqrt_s=f(0.0)), keys))
    np.testing.assert_allclose(np.var(e, axis=0), 0.05**2 * dt * T, rtol=0.15)
    e = np.asarray(_final_dr_errors(_short(), dataclasses.replace(QUIET, dvl_noise_m_s=f(0.0), random_walk_m_s_per_sqrt_s=f(1e-3)), keys))
    np.testing.assert_allclose(np.var(e, axis=0), 1e-6 * T**3 / 3, rtol=0.15)


def test_received_delays_solve_the_moving_receiver_fixed_point():
    """Each path's delay is the time at which it meets the moving vehicle: |p(t + tau) - image| = c tau
    (checked with the direct path's straight line), and the first-order form agrees to 0.1 us."""
    m = make_mission(WAYPOINTS, 1.5, 2.0)
    t = ping_times_s(m)[5]
    d, _ = jax.jit(received_delays, static_argnums=3)(MODEL, m, t, 3)
    p = position_at(m, t + d[0])
    direct = np.sqrt(p[0] ** 2 + p[1] ** 2 + (p[2] - 65.0) ** 2) / 1500.0
    np.testing.assert_allclose(d[0], direct, atol=1e-12)
    static, _ = MODEL(np.hypot(*position_at(m, t)[:2]), position_at(m, t)[2])
    assert np.all(np.abs(d - static) > 1e-5)  # motion during flight matters at 10 us noise ...
    d1, _ = jax.jit(received_delays, static_argnums=3)(MODEL, m, t, 0)
    np.testing.assert_allclose(d1, d, atol=1e-7)  # ... and the filter's first-order form captures it


def _nav(sync: bool, ping_loss=0.0, n_spurious=0, runs=6):
    m = make_mission(WAYPOINTS, 1.5, 2.0)
    sens = SensorModel(dvl_noise_m_s=0.02, heading_bias_rad=np.radians(0.1), scale_factor=0.01, random_walk_m_s_per_sqrt_s=5e-4,
                       initial_position_sigma_m=3.0, synchronised=sync)
    pings = PingModel(delay_sigma_s=10e-6, ping_loss=ping_loss, n_spurious=n_spurious)
    st = filter_settings(sens, 10e-6, 2.0, m.n_sub, n_starts=6, n_iterations=2)
    out = run_batch(MODEL, MODEL, m, sens, pings, st, run_keys(1, jnp.arange(runs)))
    return m, {k: np.asarray(v) for k, v in out.items()}


def test_ekf_tracks_truth_consistently():
    """Unsynchronised clock (1 ms offset, 1 ppm drift), 20 % lost pings, one spurious peak per ping:
    after its first minute the filter is within 1 m horizontally and 0.1 m in depth, its errors lie
    within 3 sigma of its own covariance at least 95 % of the time, the clock offset is recovered to a
    few microseconds, and dead reckoning alone is worse. NEES: the Monte-Carlo mean (over pings after
    the first minute) lies inside the 95 % chi-square interval of a consistent filter's mean, chi2(3 M) / M
    (a filter whose motion-during-flight model took the velocity of the interval before the ping was
    overconfident: NEES 6-7 on configs/navigation.toml, where turns fall at emissions)."""
    sync = False
    m, out = _nav(sync, ping_loss=0.2, n_spurious=1)
    late = ping_times_s(m) > 60.0
    e = (out["filter_m"] - out["truth_m"])[:, late]
    h = np.hypot(e[..., 0], e[..., 1])
    assert np.sqrt(np.mean(h**2)) < 1.0
    assert np.sqrt(np.mean(e[..., 2] ** 2)) < 0.1
    sig = np.sqrt(np.diagonal(out["covariance_m2"][:, late], axis1=-2, axis2=-1))
    assert np.mean(np.abs(e) < 3 * sig) > 0.95
    lo, hi = nees_bounds(3, out["nees"].shape[0], 0.95)
    assert lo < np.mean(out["nees"][:, late]) < hi, (np.mean(out["nees"][:, late]), lo, hi)
    dr = (out["dead_reckoning_m"] - out["truth_m"])[:, -1]
    assert np.mean(np.hypot(dr[:, 0], dr[:, 1])) > 2 * np.mean(h[:, -1])
    if not sync:
        heard = out["n_used"][:, late] > 0
        clk = np.abs(out["clock_offset_est_s"] - out["clock_offset_s"])[:, late][heard]
        assert np.median(clk) < 5e-6


def test_nees_bounds_closed_form():
    """chi2(3 M) / M: mean 3, bounds tighten as 1/sqrt(M)."""
    lo, hi = nees_bounds(3, 50)
    assert lo < 3.0 < hi and abs((hi - lo) - 2 * 1.96 * np.sqrt(6 / 50)) < 0.05


def test_navigate_job_rejects_a_waypoint_below_the_bottom():
    from acoustix.errors import ConfigError
    from acoustix.experiments.config import config_from_mapping
    from acoustix.experiments.jobs import get_job

    cfg = config_from_mapping({"job": "navigate", "navigation": {"waypoints_m": [[50, 0, 10], [80, 0, 120]]}})
    with pytest.raises(ConfigError, match=r"navigation.waypoints_m\[1\].*0\.\.100 m"):
        get_job("navigate").n_items(cfg)

"""Exhaustive localiser: the vectorised search against a literal loop transcription of thesis 7.1,
and on the thesis scenario against the known receiver positions."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from acoustix.localisation import exhaustive as ex

jax.config.update("jax_enable_x64", True)


def image_delays(r, z, zs=65.0, D=100.0, c=1500.0):
    return np.sort([np.hypot(r, z - zi) / c for zi in (zs, -zs, 2 * D - zs, zs - 2 * D, zs + 2 * D)])


def thesis_loop(fan, delays, d_t, x_t):
    """Thesis section 7.1 pseudo-code, sequential, with its 'trace ray until |d_n - d| < d_t'."""
    t, r, z, act, valid = (np.asarray(a) for a in (fan.time_s, fan.range_m, fan.depth_m, fan.active, fan.ray_valid))
    n_rays = t.shape[0]

    def point(n, d):
        for k in range(t.shape[1]):  # trace ray n step by step
            if not act[n, k]:
                return None
            if abs(t[n, k] - d) < d_t:
                return r[n, k], z[n, k]
        return None

    delays = sorted(delays)
    for n in range(n_rays):
        if not valid[n]:
            continue
        xn = point(n, delays[0])
        if xn is None:
            continue
        members, visited = [xn], {n}
        for d in delays[1:]:
            hit = None
            for i in range(n_rays):
                if i in visited or not valid[i]:
                    continue
                xi = point(i, d)
                if xi is not None and math.hypot(xi[0] - xn[0], xi[1] - xn[1]) < x_t:
                    hit = (i, xi)
                    break
            if hit is None:
                break
            visited.add(hit[0])
            members.append(hit[1])
        else:
            return n, np.mean(members, axis=0)
    return None, None


@pytest.fixture(scope="module")
def small_fan():
    from acoustix.environment.environment import isovelocity_waveguide

    env = isovelocity_waveguide(100.0, 1500.0)
    ang, valid = ex.launch_fan(40, (-math.radians(80), math.radians(80)), pad_to=42)
    n_steps = ex.fan_steps(0.16, 2.0, 1500.0, 100.0, math.radians(80))
    return ex.fan_table(env, jnp.asarray(65.0), jnp.asarray(ang), jnp.asarray(2.0), n_steps, jnp.asarray(valid))


def test_vectorised_search_equals_thesis_loop(small_fan):
    rng = np.random.default_rng(11)
    d_t, x_t = 1.0 / 1500.0, 4.0
    st = ex.ExhaustiveSettings(intersection_threshold_m=jnp.asarray(x_t), delay_threshold_s=jnp.asarray(d_t),
                               mirror_separation_m=jnp.asarray(1e9))
    outcomes = []
    for _ in range(40):
        r, z = rng.uniform(40.0, 120.0), rng.uniform(5.0, 95.0)
        delays = image_delays(r, z)[:4] + rng.choice([0.0, 0.0, 1.5e-3], 4) * rng.normal(size=4)
        delays = np.sort(delays)
        n_ref, est_ref = thesis_loop(small_fan, delays, d_t, x_t)
        fix = ex.localise_one_jit(small_fan, st, jnp.asarray(delays), jnp.ones(4, bool))
        assert bool(fix.converged) == (n_ref is not None)
        outcomes.append(n_ref is not None)
        if n_ref is not None:
            assert int(fix.first_ray[0]) == n_ref
            np.testing.assert_allclose([float(fix.range_m[0]), float(fix.depth_m[0])], est_ref, atol=1e-4)
    assert 5 <= sum(outcomes) <= 35  # both outcomes were exercised


@pytest.fixture(scope="module")
def thesis_fan():
    from acoustix.environment.environment import isovelocity_waveguide

    env = isovelocity_waveguide(100.0, 1500.0)
    ang, valid = ex.launch_fan(200, (-math.radians(89), math.radians(89)))
    n_steps = ex.fan_steps(0.2, 1.0, 1500.0, 100.0, math.radians(89))
    return ex.fan_table(env, jnp.asarray(65.0), jnp.asarray(ang), jnp.asarray(1.0), n_steps, jnp.asarray(valid))


def test_thesis_scenario_fixes_within_intersection_threshold(thesis_fan):
    st = ex.ExhaustiveSettings(jnp.asarray(3.0), jnp.asarray(1.0 / 3000.0), jnp.asarray(10.0))
    truth = np.array([[60.0, 20.0], [100.0, 50.0], [150.0, 80.0], [190.0, 30.0]])
    obs = jnp.asarray([image_delays(r, z) for r, z in truth])
    fix = ex.localise_batch(thesis_fan, st, obs, jnp.ones(obs.shape, bool), batch_size=4)
    assert np.all(np.asarray(fix.converged))
    err = np.hypot(np.asarray(fix.range_m[:, 0]) - truth[:, 0], np.asarray(fix.depth_m[:, 0]) - truth[:, 1])
    # every member of E' lies within x_t of the first one, so the mean lies within x_t of it too,
    # and the first one is a ray point at the direct-path delay, within a step of the receiver
    assert np.all(err < 3.0 + 1.0)


def test_fan_points_lie_on_image_geometry(thesis_fan):
    # Isovelocity: a ray point at travel time t is at unfolded distance c t from the source along
    # a straight line, folded into the water column (exact image geometry).
    t = np.asarray(thesis_fan.time_s)
    r, z = np.asarray(thesis_fan.range_m), np.asarray(thesis_fan.depth_m)
    ang = np.asarray(thesis_fan.launch_angle_rad)[:, None]
    s = 1500.0 * t
    np.testing.assert_allclose(r, s * np.cos(ang), atol=1e-6)
    zu = 65.0 + s * np.sin(ang)
    folded = np.abs((zu + 200.0) % 200.0)
    folded = np.where(folded > 100.0, 200.0 - folded, folded)
    np.testing.assert_allclose(z, folded, atol=1e-6)


def test_spurious_delay_means_no_complete_set(thesis_fan):
    st = ex.ExhaustiveSettings(jnp.asarray(3.0), jnp.asarray(1.0 / 3000.0), jnp.asarray(10.0))
    d = image_delays(120.0, 40.0)
    obs = jnp.asarray([d, np.sort(np.append(d[:4], d[0] + 0.5e-3 * 7.3))])
    fix = ex.localise_batch(thesis_fan, st, obs, jnp.ones(obs.shape, bool), batch_size=2)
    assert bool(fix.converged[0]) and not bool(fix.converged[1])
    assert np.isnan(float(fix.range_m[1, 0]))


def test_unsynchronised_search_recovers_position_and_emission_time(thesis_fan):
    """An arbitrary unknown emission offset: position within the method's resolution (x_t), the
    emission time within a few trajectory steps, the same receivers as the synchronised search."""
    st = ex.ExhaustiveSettings(jnp.asarray(3.0), jnp.asarray(1.0 / 3000.0), jnp.asarray(10.0))
    truth = np.array([[60.0, 20.0], [100.0, 50.0], [150.0, 80.0], [120.0, 30.0]])
    offset = np.array([0.37, 12.5, 3.3, 0.0])
    obs = jnp.asarray([image_delays(r, z) + o for (r, z), o in zip(truth, offset)])
    n_offsets = ex.offset_candidates(0.14, 2.0 / 3000.0)
    fix = ex.localise_batch(thesis_fan, st, obs, jnp.ones(obs.shape, bool), n_offsets=n_offsets)
    assert np.all(np.asarray(fix.converged))
    err = np.hypot(np.asarray(fix.range_m[:, 0]) - truth[:, 0], np.asarray(fix.depth_m[:, 0]) - truth[:, 1])
    assert np.all(err < 3.0), err
    # a metre of path is 1/1500 s; the emission estimate is as good as the position
    np.testing.assert_allclose(np.asarray(fix.emission_s[:, 0]), offset, atol=3.0 / 1500.0)
    assert not np.any(np.asarray(fix.ambiguous))


def test_unsynchronised_mirror_case_returns_both():
    """Thesis fig. 7.5: transmitter at mid-depth, receiver at (r, z) and its mirror (r, 100 - z)
    explain the same delays; with the emission time unknown too, both come back."""
    from acoustix.environment.environment import isovelocity_waveguide

    env = isovelocity_waveguide(100.0, 1500.0)
    ang, valid = ex.launch_fan(200, (-math.radians(89), math.radians(89)))
    fan = ex.fan_table(env, jnp.asarray(50.0), jnp.asarray(ang), jnp.asarray(1.0), ex.fan_steps(0.2, 1.0, 1500.0, 100.0, math.radians(89)),
                       jnp.asarray(valid))
    st = ex.ExhaustiveSettings(jnp.asarray(3.0), jnp.asarray(1.0 / 3000.0), jnp.asarray(10.0))
    d = image_delays(120.0, 30.0, zs=50.0) + 0.3
    fix = ex.localise_one_unsynchronised_jit(fan, st, jnp.asarray(d), jnp.ones(5, bool), n_offsets=ex.offset_candidates(0.14, 2.0 / 3000.0))
    assert bool(fix.converged) and bool(fix.ambiguous)
    got = sorted(zip(np.asarray(fix.depth_m).tolist(), np.asarray(fix.range_m).tolist()))
    assert abs(got[0][0] - 30.0) < 3 and abs(got[1][0] - 70.0) < 3
    assert abs(got[0][1] - 120.0) < 3 and abs(got[1][1] - 120.0) < 3

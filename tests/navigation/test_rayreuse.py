"""Ray reuse between pings (thesis 7.4): eigenrays Newton-started from the previous ping's launch
angles are the eigenrays of a fresh search (fan, bracketing, Newton), in refracting water; in
isovelocity water both are the image method's; a lost path forces a fresh search."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.environment import make_environment
from acoustix.environment.ssp import tabulated
from acoustix.localisation.models import EigenrayDelayModel, ImageDelayModel
from acoustix.navigation.rayreuse import ReuseSettings, WarmEigenrayModel, fresh_launch_angles, reuse_step, reuse_step_budget
from acoustix.rays.trace import steps_needed

SPAN = math.radians(70)
DEPTHS = [0.0, 20.0, 50.0, 100.0]
# a vehicle track: 3 m per ping, slowly climbing, 90..105 m from the beacon
TRACK = [(90.0 + 3.0 * k, 40.0 - 0.4 * k) for k in range(6)]
RS = ReuseSettings(n_keep=8, refresh_every=4, n_steps=reuse_step_budget(130.0, 100.0, 4.0, 2, 1520.0 / 1495.0, 2))


def _model(speeds):
    """The bracket model (refine=False, as the navigate job's) in a table profile (isovelocity: equal
    speeds, so both environments share one set of compiled programs)."""
    env = make_environment(tabulated(jnp.asarray(DEPTHS), jnp.asarray(speeds, dtype=float)), 100.0)
    return EigenrayDelayModel(env, jnp.asarray(65.0), jnp.linspace(-SPAN, SPAN, 91), jnp.asarray(4.0),
                              n_steps=steps_needed(130.0, 4.0, SPAN, 100.0, c_ratio=1.02, ssp_depths_m=DEPTHS),
                              n_max=12, max_bounces=2, refine=False)


_fresh_angles = jax.jit(lambda base, r, z: fresh_launch_angles(base, r, z, RS.n_keep))
_warm = jax.jit(lambda base, th, ok, r, z: WarmEigenrayModel(base, th, ok, RS.newton_iters, RS.n_steps).eigenrays(r, z))
_fresh_newton = jax.jit(lambda base, r, z: dataclasses.replace(base, refine=True)(r, z))
_step = jax.jit(lambda base, th, ok, r, z, k: reuse_step(base, th, ok, r, z, k, RS))


def _valid_delays(d, v):
    d, v = np.asarray(d), np.asarray(v)
    return np.sort(d[v])


def test_warm_start_equals_fresh_search_and_the_image_method():
    image = ImageDelayModel(65.0, 100.0, 1500.0, max_bounces=2)
    for speeds in ([1520.0, 1518.0, 1500.0, 1495.0], [1500.0] * 4):
        base = _model(speeds)
        th, ok = _fresh_angles(base, *TRACK[0])
        for r, z in TRACK[1:]:
            e = _warm(base, th, ok, r, z)
            th, ok = e.launch_angle_rad, e.valid
            got, want = _valid_delays(e.delay_s, e.valid), _valid_delays(*_fresh_newton(base, r, z))
            assert len(got) == 5 and len(want) == 5, (got, want)  # direct, S, B, SB, BS
            np.testing.assert_allclose(got, want, atol=1e-11)
            if speeds[0] == speeds[-1]:
                np.testing.assert_allclose(got, np.sort(np.asarray(image(r, z)[0])), atol=1e-11)


def test_lost_path_and_refresh_force_a_fresh_search():
    base = _model([1520.0, 1518.0, 1500.0, 1495.0])
    th, ok = _fresh_angles(base, *TRACK[0])
    e, fresh = _step(base, th, ok, *TRACK[1], 1)
    assert not bool(fresh) and int(e.valid.sum()) == 5
    _, fresh = _step(base, th, ok, *TRACK[1], 4)  # the periodic refresh
    assert bool(fresh)
    bad = th.at[0].set(th[0] + 0.3)  # one carried angle far from its path: Newton cannot reach it
    e2, fresh = _step(base, bad, ok, *TRACK[1], 1)
    assert bool(fresh)
    np.testing.assert_allclose(_valid_delays(e2.delay_s, e2.valid), _valid_delays(e.delay_s, e.valid), atol=1e-11)

"""Ray reuse between pings (thesis 7.4): eigenrays carried from ping to ping (paraxial launch-angle
prediction, early-exit Newton shooting) are those of a fresh search at each position (a fan,
bracketing, Newton), in refracting water; in isovelocity water both they and their local travel-time
field are the image method's; in refracting water the field 0.6 m away is a fresh search's there; a
lost path forces a fresh search. One compiled program (the carried step; a fresh search is the
step from no paths)."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.environment import make_environment
from acoustix.environment.ssp import tabulated
from acoustix.localisation.models import EigenrayDelayModel, ImageDelayModel
from acoustix.navigation.rayreuse import LocalRayModel, carry_step, reuse_settings
from acoustix.navigation.shoot import empty_rays
from acoustix.rays.trace import steps_needed

SPAN = math.radians(70)
DEPTHS = [0.0, 20.0, 50.0, 100.0]
REFRACTING = [1520.0, 1518.0, 1500.0, 1495.0]
# a vehicle track: 3 m per ping, slowly climbing, 90..105 m from the beacon
TRACK = [(90.0 + 3.0 * k, 40.0 - 0.4 * k) for k in range(6)]
RS = reuse_settings(130.0, 100.0, 4.0, 2, 1520.0 / 1495.0, 2, n_keep=8, refresh_every=4)


def _model(speeds):
    """The navigate job's kind of model (bracket-interpolated, slowness Jacobian) in a table profile
    (isovelocity: equal speeds, so both environments share one set of compiled programs)."""
    env = make_environment(tabulated(jnp.asarray(DEPTHS), jnp.asarray(speeds, dtype=float)), 100.0)
    return EigenrayDelayModel(env, jnp.asarray(65.0), jnp.linspace(-SPAN, SPAN, 91), jnp.asarray(4.0),
                              n_steps=steps_needed(130.0, 4.0, SPAN, 100.0, c_ratio=1.02, ssp_depths_m=DEPTHS),
                              n_max=12, max_bounces=2, refine=False, jacobian="slowness")


_carry = jax.jit(lambda base, rays, r, z, k: carry_step(base, rays, r, z, k, RS))


def _fresh(base, r, z):
    """A fresh search: the carried step from no paths (one compiled program for both)."""
    return _carry(base, empty_rays(base.env, base.source_depth_m, RS.n_keep), r, z, 0)[0]


def _valid(d, v):
    d, v = np.asarray(d), np.asarray(v)
    return np.sort(d[v])


def test_carried_eigenrays_equal_a_fresh_search_and_the_image_method():
    image = ImageDelayModel(65.0, 100.0, 1500.0, max_bounces=2)
    for speeds in (REFRACTING, [1500.0] * 4):
        base = _model(speeds)
        rays = _fresh(base, *TRACK[0])
        for r, z in TRACK[1:]:
            rays, fresh = _carry(base, rays, r, z, 1)
            assert not bool(fresh)
            assert int(rays.n_traces) <= 2  # the paraxial prediction lands within the Newton tolerance
            fresh_there = _fresh(base, r, z)
            got, want = _valid(rays.delay_s, rays.valid), _valid(fresh_there.delay_s, fresh_there.valid)
            assert len(got) == 5 and len(want) == 5, (got, want)  # direct, S, B, SB, BS
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-11)
        if speeds[0] == speeds[-1]:
            np.testing.assert_allclose(got, np.sort(np.asarray(image(r, z)[0])), rtol=0, atol=1e-11)
            # the local travel-time field 0.6 m away (value and gradient) is the image method's
            model = LocalRayModel(rays)
            d, v, jac = model.delays_and_jacobian(r + 0.5, z - 0.3)
            want_d = np.asarray(image(r + 0.5, z - 0.3)[0])
            want_j = np.asarray(jax.jacfwd(lambda x: image(x[0], x[1])[0])(jnp.asarray([r + 0.5, z - 0.3])))
            order, ref = np.argsort(np.asarray(d)[np.asarray(v)]), np.argsort(want_d)
            np.testing.assert_allclose(np.asarray(d)[np.asarray(v)][order], want_d[ref], rtol=0, atol=2e-9)
            np.testing.assert_allclose(np.asarray(jac)[np.asarray(v)][order], want_j[ref], rtol=0, atol=1e-8)


def test_local_travel_time_field_in_refracting_water():
    """The carried eigenrays' second-order field 0.6 m from their receiver (its Hessian from the
    dynamic-ray q and p, sound-speed gradient terms included: without them it is off by 1e-8 s here)
    against a fresh search traced there."""
    base = _model(REFRACTING)
    r, z = TRACK[1]
    rays = _fresh(base, r, z)
    got = _valid(*LocalRayModel(rays)(r + 0.5, z - 0.3))
    there = _fresh(base, r + 0.5, z - 0.3)
    want = _valid(there.delay_s, there.valid)
    assert len(got) == 5 and len(want) == 5, (got, want)
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-9)


def test_lost_path_and_refresh_force_a_fresh_search():
    base = _model(REFRACTING)
    rays = _fresh(base, *TRACK[0])
    good, fresh = _carry(base, rays, *TRACK[1], 1)
    assert not bool(fresh) and int(good.valid.sum()) == 5
    _, fresh = _carry(base, rays, *TRACK[1], 4)  # the periodic refresh
    assert bool(fresh)
    # one carried angle far from its path: its shot misses (or takes another signature)
    bad = dataclasses.replace(rays, launch_rad=rays.launch_rad.at[0].add(0.3))
    again, fresh = _carry(base, bad, *TRACK[1], 1)
    assert bool(fresh)
    np.testing.assert_allclose(_valid(again.delay_s, again.valid), _valid(good.delay_s, good.valid), rtol=0, atol=1e-11)

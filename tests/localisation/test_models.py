"""Delay models: the ray-traced eigenray model against the exact image model (independent truth)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from acoustix.localisation.models import EigenrayDelayModel, ImageDelayModel
from acoustix.localisation.uncertainty import delay_jacobian

jax.config.update("jax_enable_x64", True)


def test_image_model_is_the_closed_form():
    m = ImageDelayModel(jnp.asarray(65.0), jnp.asarray(100.0), jnp.asarray(1500.0), max_bounces=2, source_range_m=10.0)
    d, valid = m(160.0, 30.0)
    expect = [np.hypot(150.0, 30.0 - zi) / 1500.0 for zi in (65.0, -65.0, 135.0, -135.0, 265.0)]
    np.testing.assert_allclose(np.sort(np.asarray(d)), np.sort(expect), rtol=1e-14)
    assert np.all(np.asarray(valid))


@pytest.mark.slow
def test_eigenray_model_delays_and_jacobian_match_image_model():
    from acoustix.environment import isovelocity_waveguide
    from acoustix.rays.trace import steps_needed

    env = isovelocity_waveguide(100.0, 1500.0)
    m = EigenrayDelayModel(env, jnp.asarray(65.0), jnp.linspace(-math.radians(80), math.radians(80), 181), jnp.asarray(2.0),
                           n_steps=steps_needed(200.0, 2.0, math.radians(80), 100.0), n_max=12, max_bounces=2)
    d, valid, J = jax.jit(lambda r, z: delay_jacobian(m, r, z))(120.0, 40.0)
    img = ImageDelayModel(jnp.asarray(65.0), jnp.asarray(100.0), jnp.asarray(1500.0))
    d0, _, J0 = jax.jit(lambda r, z: delay_jacobian(img, r, z))(120.0, 40.0)  # one program, not ~50 eager ones
    v = np.asarray(valid)
    assert v.sum() == 5
    o, o0 = np.argsort(np.asarray(d)[v]), np.argsort(np.asarray(d0))
    np.testing.assert_allclose(np.asarray(d)[v][o], np.asarray(d0)[o0], atol=5e-8)
    np.testing.assert_allclose(np.asarray(J)[v][o], np.asarray(J0)[o0], atol=1e-9)  # IFT gradients vs closed form


@pytest.mark.slow
def test_slowness_model_and_batched_grid_match_image_model():
    """Bracket-interpolated eigenrays with the slowness Jacobian (Fermat: grad tau = slowness), and the
    one-fan grid evaluation, against the closed-form image model and its autodiff Jacobian."""
    from acoustix.environment import isovelocity_waveguide
    from acoustix.rays.trace import steps_needed

    env = isovelocity_waveguide(100.0, 1500.0)
    span = math.radians(80)
    m = EigenrayDelayModel(env, jnp.asarray(65.0), jnp.linspace(-span, span, 181), jnp.asarray(10.0),
                           n_steps=steps_needed(200.0, 10.0, span, 100.0), n_max=12, max_bounces=2, refine=False,
                           jacobian="slowness")
    img = ImageDelayModel(jnp.asarray(65.0), jnp.asarray(100.0), jnp.asarray(1500.0))
    d, valid, J = jax.jit(lambda r, z: delay_jacobian(m, r, z))(120.0, 40.0)
    d0, _, J0 = jax.jit(lambda r, z: delay_jacobian(img, r, z))(120.0, 40.0)
    v = np.asarray(valid)
    assert v.sum() == 5
    o, o0 = np.argsort(np.asarray(d)[v]), np.argsort(np.asarray(d0))
    np.testing.assert_allclose(np.asarray(d)[v][o], np.asarray(d0)[o0], atol=5e-8)
    np.testing.assert_allclose(np.asarray(J)[v][o], np.asarray(J0)[o0], atol=1e-9)
    # jacfwd through the model's value gives the same slowness
    Jf = jax.jit(jax.jacfwd(lambda x: m(x[0], x[1])[0]))(jnp.asarray([120.0, 40.0]))
    np.testing.assert_allclose(np.asarray(Jf)[v], np.asarray(J)[v], rtol=1e-12)
    # (away from the boundaries: a fan bracket next to a reflection at a steep angle can be missed)
    ranges, depths = np.array([80.0, 120.0, 170.0]), np.array([30.0, 50.0, 70.0])
    gd, gv = m.grid_delays(ranges, depths)
    zz, rr = np.meshgrid(depths, ranges, indexing="ij")
    expect = np.asarray(jax.jit(jax.vmap(lambda r, z: img(r, z)[0]))(jnp.asarray(rr.ravel()), jnp.asarray(zz.ravel())))
    for k in range(rr.size):
        got = np.sort(np.asarray(gd[k])[np.asarray(gv[k])])
        np.testing.assert_allclose(got, np.sort(expect[k]), atol=5e-8)

"""The refracting variant of joint estimation: sound-speed-profile coefficients (offset, linear
gradient) estimated with three receivers' positions through the ray-traced eigenrays (forward-mode
Jacobian, ``jax.jacfwd`` through the tracer).

Truth: the eigenray model itself in a different ocean (nominal profile + known coefficients) -- the
estimator is tested here, the tracer's physics elsewhere (image method, Bellhop). The Fisher
information the fit reports is checked against one built from central finite differences of the
model's delays (an independent derivative of the same model), the recovery against its CRLB over
noise realisations, and an under-determined case must be reported as not identifiable.

Two compiled programs: the model's delays (truth and finite differences in one batch) and the
multi-receiver fit (every case one call of it).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from acoustix.environment import make_environment
from acoustix.environment import ssp as S
from acoustix.localisation import joint as J
from acoustix.localisation.gradient import GradientSettings, search_box
from acoustix.localisation.identifiability import schur_covariance
from acoustix.localisation.models import EigenrayDelayModel
from acoustix.rays.trace import steps_needed

jax.config.update("jax_enable_x64", True)

DEPTHS = (0.0, 120.0)
C_NOMINAL = np.array([1500.0, 1488.0])  # downward refracting
P_TRUE = np.array([4.0, 0.05])  # +4 m/s, +0.05 1/s: the true ocean
SIGMA = 1e-5
R = np.array([120.0, 150.0, 180.0])
Z = np.array([40.0, 45.0, 50.0])
N_NOISY = 3


def _param():
    span = math.radians(70.0)
    env = make_environment(S.tabulated(np.array(DEPTHS), jnp.asarray(C_NOMINAL)), 100.0)
    model = EigenrayDelayModel(env=env, source_depth_m=jnp.asarray(65.0), launch_angles_rad=jnp.linspace(-span, span, 61),
                               ds_m=jnp.asarray(4.0), n_steps=steps_needed(220.0, 4.0, span, 100.0), n_max=8, max_bounces=2,
                               refine=False, jacobian="autodiff")
    basis, names, units = J.linear_profile_basis(DEPTHS, ("ssp_offset", "ssp_gradient"))
    return J.ProfileParametrisation(model=model, nominal_speed_m_s=jnp.asarray(C_NOMINAL), basis=jnp.asarray(basis),
                                    prior_std=jnp.full(2, jnp.inf), depths_m=DEPTHS, names=names, units=units)


@jax.jit
def _delays(param, p, r, z):
    """Delays [n, n_paths] of rows (p [n, K], r [n], z [n]): the model's primal only."""
    return jax.vmap(lambda pp, a, b: param.apply(pp)(a, b))(p, r, z)


# The fit runs five times (its Gauss-Newton loop through the tracer's forward-mode Jacobian), so it is the
# one program of the suite compiled at LLVM -O1 whatever the suite's level (ACOUSTIX_TEST_XLA_OPT, -O0 in
# make test): measured alone, -O0 compiles it in 18.5 s and runs each fit in 4.2-4.6 s, -O1 in 21.0 s
# and 1.0-1.2 s (the whole test about 40 -> 27 s); the checks are the same at every level.
_fit = jax.jit(J.joint_refine_pings, compiler_options={"xla_backend_optimization_level": 1})


@pytest.mark.slow  # compiling the tracer's forward-mode Jacobian inside the fit: about a minute
def test_profile_coefficients_recovered_within_crlb_through_the_ray_tracer():
    param = _param()
    # --- truth, and the Fisher information from central finite differences of the model's delays
    x0 = np.concatenate([np.stack([R, Z], 1), np.tile(P_TRUE, (3, 1))], axis=1)  # [3, 2 + K]
    h = np.array([1e-3, 1e-3, 1e-3, 1e-5])
    rows = [x0]
    for i in range(4):
        for sgn in (1.0, -1.0):
            x = x0.copy()
            x[:, i] += sgn * h[i]
            rows.append(x)
    X = np.concatenate(rows)
    dd, vv = (np.asarray(a) for a in _delays(param, jnp.asarray(X[:, 2:]), jnp.asarray(X[:, 0]), jnp.asarray(X[:, 1])))
    dd, vv = dd.reshape(9, 3, -1), vv.reshape(9, 3, -1)
    d, valid = dd[0], vv[0]
    assert np.all(valid.sum(axis=1) == 5)  # direct, S, B, SB, BS at every receiver
    assert np.all(vv == valid[None])  # the same paths at every perturbed point
    fd = np.stack([(dd[1 + 2 * i] - dd[2 + 2 * i]) / (2 * h[i]) for i in range(4)], axis=-1)  # [3, n_paths, 4]
    fd = np.where(valid[..., None], fd, 0.0)
    _, _, env_cov_fd = schur_covariance(jnp.asarray(fd[..., :2]), jnp.asarray(fd[..., 2:]), jnp.asarray(valid, float), SIGMA)
    env_std_fd = np.sqrt(np.diag(np.asarray(env_cov_fd)))

    # --- the fit: exact delays, N_NOISY noise realisations, and an under-determined case --------
    rng = np.random.default_rng(7)
    obs = [np.where(valid, d, 0.0)] + [np.where(valid, d + rng.normal(0, SIGMA, d.shape), 0.0) for _ in range(N_NOISY)]
    masks = [valid] * (1 + N_NOISY)
    few = valid & (np.cumsum(valid, axis=1) <= 2)  # two delays per receiver: 6 observations, 8 unknowns
    obs.append(np.where(few, d, 0.0))
    masks.append(few)
    start = np.stack([R + 1.5, Z - 1.0, np.zeros(3)], 1)  # the nominal ocean's fixes are ~1 m off
    box = search_box((1.0, 300.0), (0.0, 100.0), 5.0)
    st = GradientSettings(sigma_s=jnp.asarray(SIGMA))
    fits = [_fit(param, box, st, J.JointSettings(), jnp.asarray(o), jnp.asarray(m), jnp.asarray(start), param.nominal())
            for o, m in zip(obs, masks)]
    fx = jax.tree_util.tree_map(lambda *a: np.stack([np.asarray(v) for v in a]), *fits)

    # exact delays: the truth, and a full-rank, well-conditioned Fisher information
    np.testing.assert_allclose(fx.environment[0], P_TRUE, rtol=1e-6)
    np.testing.assert_allclose(fx.range_m[0], R, atol=1e-5)
    np.testing.assert_allclose(fx.depth_m[0], Z, atol=1e-5)
    assert fx.identifiable[0] and fx.rank[0] == 3 * 2 + 2 and np.isfinite(fx.condition_number[0]) and np.all(fx.converged[0])
    # the fit's CRLB (jacfwd through the tracer) is the finite-difference one
    env_std = np.sqrt(np.diag(fx.environment_covariance[0]))
    np.testing.assert_allclose(env_std, env_std_fd, rtol=2e-2)

    # noisy: every realisation within 4 sigma, and the scatter consistent with the CRLB
    noisy = slice(1, 1 + N_NOISY)
    assert np.all(fx.converged[noisy]) and np.all(fx.identifiable[noisy])
    z = (fx.environment[noisy] - P_TRUE) / env_std_fd
    assert np.all(np.abs(z) < 4.0), z
    assert np.any(np.abs(z) > 0.05)  # the noise moved the estimates (not a noise-free fit twice)
    assert np.all(np.abs(fx.environment[noisy][:, 0] - P_TRUE[0]) < 0.5)  # the nominal ocean was 4 m/s off

    # under-determined: reported, not fitted
    last = len(obs) - 1
    assert not fx.identifiable[last] and fx.rank[last] < 8 and not np.any(fx.converged[last])
    assert np.all(np.isnan(fx.environment_covariance[last]))

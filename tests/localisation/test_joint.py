"""Joint (position + environment) localisation against closed-form image delays of a known ocean.

Truth: the image method written out here (independent of acoustix.rays.image), in water of 1510 m/s
and 101 m; the localiser's nominal model says 1500 m/s and 100 m. Every single-ping test uses the
same batch shape, so :func:`joint_localise_batch` compiles once.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from acoustix.localisation import joint as J
from acoustix.localisation.gradient import GradientSettings, search_box
from acoustix.localisation.identifiability import describe_null_direction, identifiability_of, joint_fisher, schur_covariance
from acoustix.localisation.models import ImageDelayModel

jax.config.update("jax_enable_x64", True)

ZS, C_TRUE, D_TRUE = 65.0, 1510.0, 101.0
BOX = search_box((1.0, 250.0), (0.0, 100.0), 5.0)
N_ROWS = 64  # one batch shape for every single-ping test
SIGMA = 1e-5


def exact_delays(r, z, c=C_TRUE, D=D_TRUE, zs=ZS):
    """Closed-form delays of the five paths with at most two reflections: direct, S, B, SB, BS."""
    images = [zs, -zs, 2 * D - zs, zs - 2 * D, zs + 2 * D]
    return np.array([np.hypot(r, z - zi) / c for zi in images])


PRIOR = (25.0, 5.0)  # weak prior (m/s, m): rules out the exact rival oceans of one ping


def nominal_param(names=("sound_speed", "water_depth"), prior_std=PRIOR):
    model = ImageDelayModel(jnp.asarray(ZS), jnp.asarray(100.0), jnp.asarray(1500.0), max_bounces=2)
    return J.image_parametrisation(model, names, prior_std)


def settings(sigma=SIGMA, unsynchronised=False):
    return GradientSettings(sigma_s=sigma, n_iterations=20, unsynchronised=unsynchronised)


def batch(rows):
    obs = np.array([np.sort(r) for r in rows] + [np.sort(rows[-1])] * (N_ROWS - len(rows)))
    return jnp.asarray(obs), jnp.ones(obs.shape, bool)


_batch = jax.jit(J.joint_localise_batch, static_argnames=("batch_size",))
# one compiled program each (eagerly, every small operation would be compiled on its own)
_jacobian = jax.jit(J.delays_and_joint_jacobian)
_fisher = jax.jit(joint_fisher)
_schur = jax.jit(schur_covariance)
_ident = jax.jit(identifiability_of)


@pytest.fixture(scope="module")
def fit():
    def run(obs, mask, st, param=None):
        param = nominal_param() if param is None else param
        return jax.tree_util.tree_map(np.asarray, _batch(param, BOX, st, J.JointSettings(), obs, mask, batch_size=16))
    return run


RECEIVERS = [(60.0, 15.0), (120.0, 40.0), (190.0, 88.0), (100.0, 64.0), (75.0, 80.0), (160.0, 25.0)]


def test_recovers_position_and_ocean_from_exact_delays(fit):
    obs, mask = batch([exact_delays(r, z) for r, z in RECEIVERS])
    fx = fit(obs, mask, settings())
    n = len(RECEIVERS)
    r, z = np.array(RECEIVERS).T
    assert fx.converged[:n, 0].all()
    np.testing.assert_allclose(fx.range_m[:n, 0], r, atol=2e-3)
    np.testing.assert_allclose(fx.depth_m[:n, 0], z, atol=2e-3)
    np.testing.assert_allclose(fx.environment[:n, 0], C_TRUE, atol=0.02)
    np.testing.assert_allclose(fx.environment[:n, 1], D_TRUE, atol=2e-3)
    # the environment-unknown bound is never tighter than the known-environment one
    assert np.all(fx.covariance_m2[:n, 0, 0, 0] >= fx.covariance_known_m2[:n, 0, 0, 0] * (1 - 1e-9))
    assert np.all(fx.covariance_m2[:n, 0, 1, 1] >= fx.covariance_known_m2[:n, 0, 1, 1] * (1 - 1e-9))


def test_single_ping_rival_ocean_is_exact_without_prior(fit):
    """One ping's delays have an exact rival: another position in another (implausible) ocean
    explains them to rounding. Without a prior the fix reports it as ambiguous; with the weak prior
    the right ocean wins."""
    obs, mask = batch([exact_delays(140.0, 30.0)])
    fx = fit(obs, mask, settings(), nominal_param(prior_std=None))
    assert fx.ambiguous[0, 0]
    sols = {(round(float(fx.range_m[0, 0]), 1), round(float(fx.environment[0, 0]))), (round(float(fx.alt_range_m[0, 0]), 1), round(float(fx.alt_environment[0, 0])))}
    assert (140.0, 1510) in sols and len(sols) == 2
    rival_env = fx.alt_environment[0] if round(float(fx.range_m[0, 0]), 1) == 140.0 else fx.environment[0]
    rival_pos = (fx.alt_range_m[0, 0], fx.alt_depth_m[0, 0]) if round(float(fx.range_m[0, 0]), 1) == 140.0 else (fx.range_m[0, 0], fx.depth_m[0, 0])
    # independent check of the rival with the closed form: same sorted delays to 1 ns
    np.testing.assert_allclose(np.sort(exact_delays(*rival_pos, c=rival_env[0], D=rival_env[1])), np.sort(exact_delays(140.0, 30.0)), atol=1e-9)
    with_prior = fit(obs, mask, settings())
    assert abs(with_prior.range_m[0, 0] - 140.0) < 1e-3 and abs(with_prior.environment[0, 0] - C_TRUE) < 0.01


def test_crlb_matches_monte_carlo_rmse(fit):
    """At 10 us noise the joint estimator is efficient: its RMSE is the joint CRLB (within the
    Monte-Carlo scatter of 64 draws, about 9 %)."""
    r0, z0 = 120.0, 40.0
    rng = np.random.default_rng(7)
    true = exact_delays(r0, z0)
    obs, mask = batch([true + rng.normal(0.0, SIGMA, 5) for _ in range(N_ROWS)])
    fx = fit(obs, mask, settings())
    assert fx.converged.all()
    bound_c = np.sqrt(np.median(fx.environment_covariance[:, 0, 0]))
    bound_pos = np.sqrt(np.median(fx.covariance_m2[:, 0, 0, 0] + fx.covariance_m2[:, 0, 1, 1]))
    rmse_c = np.sqrt(np.mean((fx.environment[:, 0] - C_TRUE) ** 2))
    rmse_pos = np.sqrt(np.mean((fx.range_m[:, 0] - r0) ** 2 + (fx.depth_m[:, 0] - z0) ** 2))
    assert 0.7 < rmse_c / bound_c < 1.35, (rmse_c, bound_c)
    assert 0.7 < rmse_pos / bound_pos < 1.35, (rmse_pos, bound_pos)


def test_fisher_matches_finite_differences():
    """The joint Fisher information from the model's autodiff Jacobian equals J^T J / sigma^2 with J
    from central differences of the closed form; the Schur-complement bounds equal the dense inverse."""
    param = nominal_param()
    r, z = 130.0, 55.0
    p = param.nominal()
    d, valid, jac = _jacobian(param, p, r, z)
    x0 = np.array([r, z, 1500.0, 100.0])
    fd = np.zeros((5, 4))
    for i in range(4):
        h = np.zeros(4)
        h[i] = 1e-4 * max(1.0, abs(x0[i]))
        fd[:, i] = (exact_delays(*(x0 + h)[:2], c=(x0 + h)[2], D=(x0 + h)[3]) - exact_delays(*(x0 - h)[:2], c=(x0 - h)[2], D=(x0 - h)[3])) / (2 * h[i])
    # match the model's path order to the closed form's by delay
    order = np.argsort(np.asarray(d))
    fd = fd[np.argsort(exact_delays(r, z, c=1500.0, D=100.0))]
    jac = np.asarray(jac)[order]
    F = np.asarray(_fisher(jnp.asarray(jac[None, :, :2]), jnp.asarray(jac[None, :, 2:]), jnp.ones((1, 5)), SIGMA))
    F_fd = fd.T @ fd / SIGMA**2
    np.testing.assert_allclose(F, F_fd, rtol=1e-6)
    pos_cov, known, env_cov = _schur(jnp.asarray(jac[None, :, :2]), jnp.asarray(jac[None, :, 2:]), jnp.ones((1, 5)), SIGMA)
    inv = np.linalg.inv(F_fd)
    np.testing.assert_allclose(np.asarray(pos_cov[0]), inv[:2, :2], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(env_cov), inv[2:, 2:], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(known[0]), np.linalg.inv(F_fd[:2, :2]), rtol=1e-6)


def test_inseparable_parameters_are_reported():
    """Sound speed, water depth and source depth together with the position: scaling every length and
    c by one factor leaves every delay unchanged, so the Fisher information is singular and its null
    direction is that scaling (components proportional to r, z, c, D, zs in unscaled units)."""
    param = nominal_param(("sound_speed", "water_depth", "source_depth"), None)
    r, z = 120.0, 40.0
    _, _, jac = _jacobian(param, param.nominal(), r, z)
    Jp, Je = jac[None, :, :2], jac[None, :, 2:]
    ident = _ident(Jp, Je, jnp.ones((1, 5)), SIGMA)
    assert int(ident.rank) == 4
    assert not np.isfinite(float(ident.condition_number))
    # back to unscaled units: the null vector is proportional to (r, z, c, D, zs)
    F = np.asarray(_fisher(Jp, Je, jnp.ones((1, 5)), SIGMA))
    v = np.asarray(ident.null_direction) / np.sqrt(np.diag(F))
    expected = np.array([r, z, 1500.0, 100.0, ZS])
    np.testing.assert_allclose(v / v[2], expected / expected[2], rtol=1e-4)
    names = ["range_m", "depth_m", "sound_speed", "water_depth", "source_depth"]
    assert {n for n, _ in describe_null_direction(ident.null_direction, names)} >= {"sound_speed", "water_depth"}
    # without the source depth the same delays separate everything
    ok = _ident(Jp, Je[..., :2], jnp.ones((1, 5)), SIGMA)
    assert int(ok.rank) == 4 and float(ok.condition_number) < 1e6


def test_multi_ping_environment_shares_information():
    """Eight pings along a track: the joint fit recovers every position and the ocean, and its
    environment std is below the single-ping one by about sqrt(8) (exactly for repeated geometry)."""
    rng = np.random.default_rng(3)
    P = 8
    r = np.linspace(60.0, 180.0, P)
    z = np.linspace(20.0, 80.0, P)
    obs = np.array([np.sort(exact_delays(a, b) + rng.normal(0, SIGMA, 5)) for a, b in zip(r, z)])
    param, st, js = nominal_param(), settings(), J.JointSettings()
    # starts 2 m off, nominal environment (the search of joint_localise_pings is tested in the CLI tests)
    pos0 = np.stack([r + 2.0, z - 2.0, np.zeros(P)], axis=1)
    fx = jax.tree_util.tree_map(np.asarray, jax.jit(J.joint_refine_pings)(param, BOX, st, js, jnp.asarray(obs), jnp.ones(obs.shape, bool),
                                                                          jnp.asarray(pos0), param.nominal()))
    assert fx.converged.all() and bool(fx.identifiable)
    std = np.sqrt(np.diag(fx.environment_covariance))
    assert abs(fx.environment[0] - C_TRUE) < 4 * std[0] and abs(fx.environment[1] - D_TRUE) < 4 * std[1]
    np.testing.assert_allclose(fx.range_m, r, atol=0.2)
    np.testing.assert_allclose(fx.depth_m, z, atol=0.2)
    # 1/sqrt(N) for N copies of one ping's geometry: the Schur complement of N identical blocks
    _, _, jac = _jacobian(param, param.nominal(), 120.0, 40.0)
    one = _schur(jac[None, :, :2], jac[None, :, 2:], jnp.ones((1, 5)), SIGMA)[2]
    many = _schur(jnp.tile(jac[None, :, :2], (9, 1, 1)), jnp.tile(jac[None, :, 2:], (9, 1, 1)), jnp.ones((9, 5)), SIGMA)[2]
    np.testing.assert_allclose(np.sqrt(np.diag(np.asarray(one)) / np.diag(np.asarray(many))), 3.0, rtol=1e-9)


@pytest.mark.slow
def test_profile_parametrisation_gradients_through_the_ray_tracer():
    """Joint Jacobian through ray-traced eigenrays (bracket interpolants) in isovelocity water, against
    closed forms: d tau / d(range, depth, water depth, constant offset) of the image method, and for the
    direct path d tau / d(linear gradient g) = -(L / c^2) ((zs + z) / 2 - z_mid) (Fermat: the ray does
    not move to first order)."""
    import math

    from acoustix.environment import make_environment
    from acoustix.environment import ssp as S
    from acoustix.localisation.models import EigenrayDelayModel
    from acoustix.rays.trace import steps_needed

    depths = (0.0, 50.0, 100.0)
    c0, D, r, z = 1500.0, 100.0, 120.0, 40.0
    env = make_environment(S.tabulated(np.array(depths), jnp.full(3, c0)), D)
    span = math.radians(80.0)
    model = EigenrayDelayModel(env=env, source_depth_m=jnp.asarray(ZS), launch_angles_rad=jnp.linspace(-span, span, 91),
                               ds_m=jnp.asarray(4.0), n_steps=steps_needed(140.0, 4.0, span, D), n_max=8, max_bounces=2,
                               refine=False, jacobian="autodiff")
    basis, names, units = J.linear_profile_basis(depths, ("ssp_offset", "ssp_gradient"))
    param = J.ProfileParametrisation(model=model, nominal_speed_m_s=jnp.full(3, c0), basis=jnp.asarray(basis),
                                     prior_std=jnp.full(3, jnp.inf), depths_m=depths, names=names + ("water_depth",),
                                     units=units + ("m",), water_depth=True)
    d, valid, jac = jax.jit(J.delays_and_joint_jacobian)(param, param.nominal(), r, z)
    d, jac = np.asarray(d)[np.asarray(valid)], np.asarray(jac)[np.asarray(valid)]
    assert len(d) == 5
    # closed-form image Jacobian in (r, z, c, D), sorted like the tracer's (by delay)
    x0 = np.array([r, z, c0, D])
    fd = np.zeros((5, 4))
    for i in range(4):
        h = np.zeros(4)
        h[i] = 1e-4 * max(1.0, abs(x0[i]))
        hi, lo = x0 + h, x0 - h
        fd[:, i] = (exact_delays(hi[0], hi[1], c=hi[2], D=hi[3]) - exact_delays(lo[0], lo[1], c=lo[2], D=lo[3])) / (2 * h[i])
    order = np.argsort(exact_delays(r, z, c=c0, D=D))
    fd = fd[order]
    np.testing.assert_allclose(d, np.sort(exact_delays(r, z, c=c0, D=D)), rtol=1e-6)
    np.testing.assert_allclose(jac[:, 0], fd[:, 0], rtol=1e-3, atol=1e-8)
    np.testing.assert_allclose(jac[:, 1], fd[:, 1], rtol=1e-3, atol=1e-8)
    np.testing.assert_allclose(jac[:, 2], fd[:, 2], rtol=1e-4)  # a constant offset is the isovelocity speed
    np.testing.assert_allclose(jac[:, 4], fd[:, 3], rtol=1e-3, atol=1e-8)
    L = math.hypot(r, z - ZS)
    np.testing.assert_allclose(jac[0, 3], -(L / c0**2) * ((ZS + z) / 2 - 50.0), rtol=1e-3)

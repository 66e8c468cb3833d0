"""Bottom sound speed from arrival amplitudes, jointly with position, sound speed and water depth.

Truth: the image geometry and the Rayleigh reflection coefficient written out here in complex numpy
(independent of acoustix.rays.image and acoustix.environment.boundaries). The fit's Fisher information
is checked against one from central finite differences of that closed form; recovery against its
CRLB; a lossless bottom seen only below its critical angle must be reported as not identifiable.
One compiled fit (every case has the same shapes).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.environment import boundaries as B
from acoustix.localisation import amplitudes as A
from acoustix.localisation.models import ImageDelayModel

jax.config.update("jax_enable_x64", True)

ZS, F_HZ, RHO_B = 65.0, 25000.0, 1.8
TRUE = dict(c=1510.0, D=101.0, cb=1650.0)
SIGMA_S, SIGMA_A = 1e-5, 0.5 / (20.0 / np.log(10.0))  # 10 us, 0.5 dB


def closed_form(r, z, c, D, cb, alpha_db=0.2, zs=ZS):
    """(delays, ln|A|, phase) of direct, S, B, SB, BS: image lengths, vacuum surface, Rayleigh bottom."""
    images = np.array([zs, -zs, 2 * D - zs, zs - 2 * D, zs + 2 * D])
    ns, nb = np.array([0, 1, 0, 1, 1]), np.array([0, 0, 1, 1, 1])
    dz = z - images
    L = np.hypot(r, dz)
    th = np.arctan2(np.abs(dz), r)
    delta = alpha_db / (40.0 * np.pi * np.log10(np.e))
    c2 = cb / (1.0 + 1j * delta)
    k1 = np.sin(th) / c
    k2 = np.sqrt(1.0 / c2**2 - (np.cos(th) / c) ** 2 + 0j)
    k2 = np.where(k2.imag < 0, -k2, k2)
    R = np.conj((RHO_B * k1 - 1.0 * k2) / (RHO_B * k1 + 1.0 * k2))
    amp = (-1.0) ** ns * R**nb / L
    return L / c, np.log(np.abs(amp)), np.angle(amp)


def _param(alpha_db=0.2, prior_std=None):
    model = ImageDelayModel(jnp.asarray(ZS), jnp.asarray(100.0), jnp.asarray(1500.0), max_bounces=2)
    bottom = B.boundary("fluid", 1600.0, RHO_B, alpha_db)
    return A.amplitude_parametrisation(model, B.boundary("vacuum"), bottom, F_HZ, ("sound_speed", "water_depth", "bottom_sound_speed"),
                                       prior_std)


_fit = jax.jit(A.joint_fit_with_amplitudes, static_argnames=("unsynchronised", "n_iterations"))


def test_amplitude_model_is_the_closed_form():
    param = _param()
    m = param.apply(jnp.asarray([TRUE["c"], TRUE["D"], TRUE["cb"]]))
    d, la, ph = (np.asarray(a) for a in jax.jit(lambda r, z: m.arrivals(r, z))(120.0, 40.0))
    d0, la0, ph0 = closed_form(120.0, 40.0, **TRUE)
    np.testing.assert_allclose(d, d0, rtol=1e-12)
    np.testing.assert_allclose(la, la0, rtol=0, atol=1e-10)
    np.testing.assert_allclose(np.angle(np.exp(1j * (ph - ph0))), 0.0, atol=1e-9)
    assert la0[2] < la0[0] - np.log(np.hypot(120, 40 - 135) / np.hypot(120, 25)) - 0.1  # the bottom loses energy (above critical)


def test_bottom_speed_from_amplitudes_recovered_within_crlb_and_unresolvable_case_reported():
    param = _param()
    r, z = np.array([120.0]), np.array([40.0])
    d0, la0, _ = closed_form(r[0], z[0], **TRUE)
    gain = 3.0  # unknown source level / receiver gain (nepers)
    start = np.array([[r[0] + 1.0, z[0] - 0.8, 0.0]])
    p0 = param.nominal()

    # Fisher information at the truth by central finite differences of the closed form
    x0 = np.array([r[0], z[0], gain, TRUE["c"], TRUE["D"], TRUE["cb"]])

    def resid(x):
        d, la, _ = closed_form(x[0], x[1], x[3], x[4], x[5])
        return np.concatenate([d / SIGMA_S, (la + x[2]) / SIGMA_A])

    h = np.array([1e-4, 1e-4, 1e-6, 1e-4, 1e-5, 1e-3])
    Jfd = np.stack([(resid(x0 + h[i] * np.eye(6)[i]) - resid(x0 - h[i] * np.eye(6)[i])) / (2 * h[i]) for i in range(6)], axis=1)
    std_fd = np.sqrt(np.diag(np.linalg.inv(Jfd.T @ Jfd)))

    rng = np.random.default_rng(3)
    fits = []
    for k in range(4):  # k = 0: exact data
        nt = rng.normal(0, SIGMA_S, 5) if k else 0.0
        na = rng.normal(0, SIGMA_A, 5) if k else 0.0
        fx = _fit(param, jnp.asarray(d0 + nt)[None], jnp.asarray(la0 + gain + na)[None], jnp.ones((1, 5), bool), jnp.asarray(start), p0,
                  SIGMA_S, SIGMA_A, n_iterations=20)
        fits.append(jax.tree_util.tree_map(np.asarray, fx))
    exact = fits[0]
    assert bool(exact.identifiable) and bool(exact.converged[0]) and int(exact.rank) == 6
    np.testing.assert_allclose(exact.environment, [TRUE["c"], TRUE["D"], TRUE["cb"]], rtol=1e-7)
    np.testing.assert_allclose([exact.range_m[0], exact.depth_m[0], exact.log_gain[0]], [r[0], z[0], gain], atol=1e-6)
    # the reported CRLB is the finite-difference Fisher information's
    np.testing.assert_allclose(exact.std_environment, std_fd[3:], rtol=1e-3)
    np.testing.assert_allclose([exact.std_range_m[0], exact.std_depth_m[0]], std_fd[:2], rtol=1e-3)
    assert exact.std_range_m[0] > exact.std_range_known_m[0] > 0
    for fx in fits[1:]:
        assert bool(fx.converged[0])
        zsc = (fx.environment - np.array([TRUE["c"], TRUE["D"], TRUE["cb"]])) / std_fd[3:]
        assert np.all(np.abs(zsc) < 4.0), zsc
    # one ping at 0.5 dB: about 30 m/s, finer than the nominal's 50 m/s error (pings add information)
    assert 0 < std_fd[5] < TRUE["cb"] - 1600.0

    # a lossless bottom seen only below its critical angle (|R| = 1): the amplitudes cannot see c_b
    # (priors on c and D so that the three remaining delays leave c_b the only unresolved direction)
    lossless = _param(alpha_db=0.0, prior_std=[1.0, 0.1, np.inf])
    rf, zf = 200.0, 90.0  # B path grazing 12.7 deg < acos(1500/1600) = 20.4 deg; SB and BS masked off
    df, laf, _ = closed_form(rf, zf, TRUE["c"], TRUE["D"], TRUE["cb"], alpha_db=0.0)
    mask = np.array([[True, True, True, False, False]])
    fx = _fit(lossless, jnp.asarray(df)[None], jnp.asarray(laf)[None], jnp.asarray(mask), jnp.asarray([[rf + 0.5, zf - 0.5, 0.0]]), p0,
              SIGMA_S, SIGMA_A, n_iterations=20)
    fx = jax.tree_util.tree_map(np.asarray, fx)
    assert not bool(fx.identifiable) and int(fx.rank) < 6 and not bool(fx.converged[0])
    assert np.all(np.isnan(fx.std_environment))
    assert abs(fx.null_direction[5]) > 0.9  # the unresolved direction is the bottom speed

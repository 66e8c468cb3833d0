"""Bottom sound speed from arrival amplitudes, estimated with the position and the ocean.

Delays see the geometry and the water's sound speed, never the seabed below it; the amplitude of a
bottom-reflected arrival does: ``|R_b(theta)|`` of a fluid half-space (Rayleigh, Jensen et al. 2011
eq. 1.56; :func:`acoustix.environment.boundaries.reflection_log_amp_phase`) drops from ~1 below the
critical grazing angle ``acos(c_water / c_bottom)`` to ``|(rho_b k1z - rho_w k2z) / (rho_b k1z + rho_w
k2z)|`` above it, and where the critical angle lies is the bottom sound speed.

**Model** (:class:`ImageAmplitudeModel`): in isovelocity water between flat boundaries every eigenray
is an image path (:func:`acoustix.rays.image.image_arrivals`) with one grazing angle ``theta`` at
every reflection, so its pressure amplitude re 1 m is exactly

    ln|A| = n_s ln|R_s(theta)| + n_b ln|R_b(theta)| - ln L            (spherical spreading)

with ``L`` the unfolded path length, and its phase ``n_s arg R_s + n_b arg R_b``. Observed
log-amplitudes carry an unknown common log-gain per ping (source level, receiver sensitivity,
processing gain): ``a_ij = g_j + ln|A|_path(ij) + n``, ``n ~ N(0, sigma_a^2)`` (``sigma_a`` in nepers:
0.5 dB is 0.058 Np).

**Estimator** (:func:`joint_fit_with_amplitudes`): all unknowns -- per ping the position (and
emission time), the log-gain; shared, the parameters of an :class:`AmplitudeParametrisation`
(``sound_speed``, ``water_depth``, ``source_depth``, ``bottom_sound_speed``, ``bottom_density``) -- by
damped Gauss-Newton (Levenberg-Marquardt) on the stacked normalised residuals ``[delay / sigma_t,
log-amplitude / sigma_a]``, each observation associated with its nearest predicted delay at every
iteration (:func:`acoustix.localisation.association.associate`) and Cauchy-weighted with a scale
annealed down to the inlier gate (as :mod:`acoustix.localisation.gradient`). The problem is small and dense (a
few pings, a few parameters), so the Jacobian is ``jax.jacfwd`` of the whole residual vector and the
step a dense solve; it starts from a delay-only fix (:mod:`acoustix.localisation.joint`), which sets
the basin. Observations outside the gate after the fit are dropped from the information.

**Fisher information** ``F = J^T J`` of the normalised residuals (delays and amplitudes) over all
unknowns; its inverse is the CRLB (environment unknown), and the known-ocean position bound is the
inverse of the position-gain block alone. Identifiability is the rank and condition number of the
Jacobi-scaled ``F`` (:func:`~acoustix.localisation.identifiability.scaled_identifiability`): e.g. with
every bottom grazing angle below the critical angle of a lossless bottom ``|R_b| = 1`` whatever the
bottom speed, and the fit reports it as not identifiable instead of returning a number.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.environment import boundaries as _bnd
from acoustix.localisation.association import associate
from acoustix.localisation.identifiability import scaled_identifiability
from acoustix.rays.image import image_arrivals

_static = dict(static=True)

AMPLITUDE_PARAMETERS = ("sound_speed", "water_depth", "source_depth", "bottom_sound_speed", "bottom_density")

__all__ = ["AMPLITUDE_PARAMETERS", "AmplitudeJointFix", "AmplitudeParametrisation", "ImageAmplitudeModel", "amplitude_parametrisation",
           "amplitude_fisher", "joint_fit_with_amplitudes"]


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ImageAmplitudeModel:
    """Image-method delays, log-amplitudes and phases (isovelocity water, flat boundaries).

    Attributes:
        delays: :class:`~acoustix.localisation.models.ImageDelayModel` (source depth, water depth,
            sound speed; paths in :func:`~acoustix.rays.image.image_path_signatures` order).
        surface, bottom: :class:`~acoustix.environment.boundaries.Boundary` (the bottom's
            ``sound_speed_m_s``, ``density_g_cm3`` are differentiable leaves).
        frequency_hz, water_density_g_cm3: scalars.
    """

    delays: object
    surface: _bnd.Boundary
    bottom: _bnd.Boundary
    frequency_hz: jnp.ndarray
    water_density_g_cm3: jnp.ndarray

    @property
    def n_paths(self) -> int:
        return self.delays.n_paths

    def arrivals(self, range_m, depth_m):
        """(delay_s, log_amplitude (ln|A| re 1 m), phase_rad) [n_paths] at one position."""
        m = self.delays
        arr = image_arrivals(m.source_depth_m, jnp.asarray(range_m) - m.source_range_m, depth_m, m.water_depth_m, m.sound_speed_m_s,
                             max_bounces=m.max_bounces)
        grazing = jnp.abs(arr.arrival_angle_rad)
        la_s, ph_s = _bnd.reflection_log_amp_phase(self.surface, grazing, m.sound_speed_m_s, self.frequency_hz, self.water_density_g_cm3)
        la_b, ph_b = _bnd.reflection_log_amp_phase(self.bottom, grazing, m.sound_speed_m_s, self.frequency_hz, self.water_density_g_cm3)
        log_amp = arr.n_surface * la_s + arr.n_bottom * la_b - jnp.log(arr.path_length_m)
        return arr.delay_s, log_amp, arr.n_surface * ph_s + arr.n_bottom * ph_b

    def __call__(self, range_m, depth_m):
        """The :class:`~acoustix.localisation.models.DelayModel` interface (delays, valid)."""
        d, _, _ = self.arrivals(range_m, depth_m)
        return d, jnp.ones(d.shape, bool)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class AmplitudeParametrisation:
    """An :class:`ImageAmplitudeModel` with some of its environment unknown.

    Attributes:
        model: the nominal model. prior_std [K]: Gaussian prior std (``inf``: none).
        names: static, a subset of :data:`AMPLITUDE_PARAMETERS` (units m/s, m, m, m/s, g/cm^3).
    """

    model: ImageAmplitudeModel
    prior_std: jnp.ndarray
    names: tuple[str, ...] = dataclasses.field(default=("sound_speed", "water_depth", "bottom_sound_speed"), metadata=_static)

    def __post_init__(self):
        bad = [n for n in self.names if n not in AMPLITUDE_PARAMETERS]
        if bad or len(set(self.names)) != len(self.names):
            raise ValueError(f"AmplitudeParametrisation.names: expected distinct names from {AMPLITUDE_PARAMETERS}, got {self.names!r}")

    @property
    def n_params(self) -> int:
        return len(self.names)

    def _get(self, n):
        m = self.model
        return {"sound_speed": m.delays.sound_speed_m_s, "water_depth": m.delays.water_depth_m, "source_depth": m.delays.source_depth_m,
                "bottom_sound_speed": m.bottom.sound_speed_m_s, "bottom_density": m.bottom.density_g_cm3}[n]

    def nominal(self):
        dt = jnp.result_type(float)
        return jnp.stack([jnp.asarray(self._get(n), dt) for n in self.names])

    def apply(self, p) -> ImageAmplitudeModel:
        m = self.model
        v = {n: p[i] for i, n in enumerate(self.names)}
        delays = dataclasses.replace(m.delays, **{f: v[n] for n, f in (("sound_speed", "sound_speed_m_s"), ("water_depth", "water_depth_m"),
                                                                       ("source_depth", "source_depth_m")) if n in v})
        bottom = dataclasses.replace(m.bottom, **{f: v[n] for n, f in (("bottom_sound_speed", "sound_speed_m_s"),
                                                                       ("bottom_density", "density_g_cm3")) if n in v})
        return dataclasses.replace(m, delays=delays, bottom=bottom)


def amplitude_parametrisation(delay_model, surface, bottom, frequency_hz, names=("sound_speed", "water_depth", "bottom_sound_speed"),
                              prior_std=None, water_density_g_cm3=1.0) -> AmplitudeParametrisation:
    """An :class:`AmplitudeParametrisation` of an image delay model and its boundaries; ``prior_std``
    [K] or None (no prior)."""
    names = tuple(names)
    dt = jnp.result_type(float)
    std = np.full(len(names), np.inf) if prior_std is None else np.asarray(prior_std, dtype=float)
    if std.shape != (len(names),):
        raise ValueError(f"amplitude_parametrisation: expected {len(names)} prior stds (one per {names}), got {std.shape}")
    model = ImageAmplitudeModel(delays=delay_model, surface=surface, bottom=bottom, frequency_hz=jnp.asarray(frequency_hz, dt),
                                water_density_g_cm3=jnp.asarray(water_density_g_cm3, dt))
    return AmplitudeParametrisation(model=model, prior_std=jnp.asarray(std, dt), names=names)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class AmplitudeJointFix:
    """A joint fix of ``P`` pings from delays and log-amplitudes.

    Attributes:
        range_m, depth_m, emission_s, log_gain [P]; environment [K] (parametrisation order/units).
        covariance [n, n]: inverse Fisher information of all unknowns (order: per ping range, depth,
            [emission,] log-gain; then the environment); NaN when not identifiable.
        std_environment [K], std_range_m, std_depth_m [P] (environment unknown), std_range_known_m,
        std_depth_known_m [P] (environment known); NaN when not identifiable.
        cost []: chi-square of the inlier residuals (delays and amplitudes) plus the prior's.
        n_inliers [P]; converged [P] bool; identifiable [] bool; rank [] int; condition_number [];
        null_direction [n] (Jacobi-scaled, the least-determined combination).
    """

    range_m: jnp.ndarray
    depth_m: jnp.ndarray
    emission_s: jnp.ndarray
    log_gain: jnp.ndarray
    environment: jnp.ndarray
    covariance: jnp.ndarray
    std_environment: jnp.ndarray
    std_range_m: jnp.ndarray
    std_depth_m: jnp.ndarray
    std_range_known_m: jnp.ndarray
    std_depth_known_m: jnp.ndarray
    cost: jnp.ndarray
    n_inliers: jnp.ndarray
    converged: jnp.ndarray
    identifiable: jnp.ndarray
    rank: jnp.ndarray
    condition_number: jnp.ndarray
    null_direction: jnp.ndarray


def _seen(F, magnitude, rtol):
    """[n] bool: unknowns whose information per relative change, ``F_kk * magnitude_k^2``, is above
    ``rtol`` times the largest (the rest are unseen by the data, up to rounding)."""
    info = jnp.diag(F) * magnitude**2
    return info > rtol * jnp.max(info)


def _unpack(theta, P: int, n_pos: int, K: int):
    per = theta[:P * (n_pos + 1)].reshape(P, n_pos + 1)
    return per, theta[P * (n_pos + 1):P * (n_pos + 1) + K]


def _residuals(param, theta, observed_s, observed_log_amp, weight, path, sigma_s, sigma_a, unsynchronised: bool):
    """Normalised residuals [P, 2, n_obs] (delay, log-amplitude) for fixed associations ``path``."""
    P = observed_s.shape[0]
    n_pos = 3 if unsynchronised else 2
    per, p = _unpack(theta, P, n_pos, param.n_params)
    model = param.apply(p)

    def one(x, obs_t, obs_a, w, pth):
        d, la, _ = model.arrivals(x[0], x[1])
        t0 = x[2] if unsynchronised else 0.0
        rt = (obs_t - d[pth] - t0) / sigma_s
        ra = (obs_a - la[pth] - x[-1]) / sigma_a
        return jnp.stack([rt, ra]) * jnp.sqrt(w)[None]

    return jax.vmap(one)(per, observed_s, observed_log_amp, weight, path)


def amplitude_fisher(param, theta, observed_s, observed_log_amp, weight, path, sigma_s, sigma_a, unsynchronised: bool = False):
    """Fisher information ``J^T J`` [n, n] of the normalised delay and log-amplitude residuals, plus
    the prior on the environment (see the module docstring for the order of the unknowns)."""
    def flat(t):
        return _residuals(param, t, observed_s, observed_log_amp, weight, path, sigma_s, sigma_a, unsynchronised).reshape(-1)

    Jm = jax.jacfwd(flat)(theta)
    F = Jm.T @ Jm
    K = param.n_params
    prior = jnp.where(jnp.isfinite(param.prior_std), 1.0 / param.prior_std**2, 0.0)
    return F.at[-K:, -K:].add(jnp.diag(prior))


def joint_fit_with_amplitudes(param, observed_s, observed_log_amp, observed_mask, pos0, p0, sigma_s, sigma_a, *,
                              unsynchronised: bool = False, n_iterations: int = 20, gate_sigmas: float = 5.0,
                              anneal_start_s: float = 2e-3, max_condition: float = 1e10, rank_rtol: float = 1e-10) -> AmplitudeJointFix:
    """Joint fit of ``P`` pings' positions, emission times and log-gains with the environment from
    delays and log-amplitudes (traceable; ``unsynchronised`` and ``n_iterations`` are static under jit).

    Args:
        param: :class:`AmplitudeParametrisation`.
        observed_s, observed_log_amp, observed_mask [P, n_obs]: delays (s), ln of the arrival
            amplitudes (any common gain per ping), which entries are real.
        pos0 [P, 3]: starting (range, depth, emission) -- e.g. a delay-only joint fix; p0 [K].
        sigma_s, sigma_a: delay std (s) and log-amplitude std (nepers).
        gate_sigmas: an observation whose delay lies within ``gate_sigmas * sigma_s`` of its path at
            the fit is an inlier (its delay and amplitude count in the information; the rest do not).
        anneal_start_s: the Cauchy weights' first scale (annealed down to the gate).
    Returns:
        :class:`AmplitudeJointFix`.
    """
    observed_s = jnp.asarray(observed_s, dtype=jnp.result_type(float))
    mask = jnp.asarray(observed_mask, bool) & jnp.isfinite(observed_s) & jnp.isfinite(observed_log_amp)
    observed_s = jnp.where(mask, observed_s, 0.0)
    observed_log_amp = jnp.where(mask, observed_log_amp, 0.0)
    P = observed_s.shape[0]
    n_pos = 3 if unsynchronised else 2
    K = param.n_params
    pos0 = jnp.asarray(pos0, observed_s.dtype)
    # a starting log-gain per ping: the mean amplitude residual of the start
    model0 = param.apply(jnp.asarray(p0, observed_s.dtype))

    def gain0(x, obs_t, obs_a, m):
        d, la, _ = model0.arrivals(x[0], x[1])
        pth, _ = associate(obs_t, d, jnp.ones(d.shape, bool), x[2] if unsynchronised else 0.0)
        return jnp.sum(jnp.where(m, obs_a - la[pth], 0.0)) / jnp.maximum(jnp.sum(m), 1)

    g0 = jax.vmap(gain0)(pos0, observed_s, observed_log_amp, mask)
    per0 = jnp.concatenate([pos0[:, :n_pos], g0[:, None]], axis=1)
    theta0 = jnp.concatenate([per0.reshape(-1), jnp.asarray(p0, observed_s.dtype)])
    p_nom = param.nominal()
    prior = jnp.where(jnp.isfinite(param.prior_std), 1.0 / param.prior_std, 0.0)
    # natural magnitudes of the unknowns (m, m, [1 ms,] 1 Np per ping; |p0|): see _seen
    per_mag = jnp.concatenate([jnp.maximum(jnp.abs(pos0[:, :2]), 1.0), jnp.full((P, n_pos - 2), 1e-3, pos0.dtype),
                               jnp.ones((P, 1), pos0.dtype)], axis=1)
    mag = jnp.concatenate([per_mag.reshape(-1), jnp.maximum(jnp.abs(jnp.asarray(p0, pos0.dtype)), 1e-12)])

    def assoc(theta):
        per, p = _unpack(theta, P, n_pos, K)
        model = param.apply(p)

        def one(x, obs_t):
            d, _, _ = model.arrivals(x[0], x[1])
            return associate(obs_t, d, jnp.ones(d.shape, bool), x[2] if unsynchronised else 0.0)

        path, res = jax.vmap(one)(per, observed_s)
        return path, res

    def weights(res, scale_s):
        # Cauchy (IRLS) weights of the delay residual; the amplitude row of an observation shares them
        return jnp.where(mask, 1.0 / (1.0 + (res / scale_s) ** 2), 0.0)

    def full_res(theta, path, w):
        r = _residuals(param, theta, observed_s, observed_log_amp, w, path, sigma_s, sigma_a, unsynchronised).reshape(-1)
        _, p = _unpack(theta, P, n_pos, K)
        return jnp.concatenate([r, prior * (p - p_nom)])

    gate = gate_sigmas * sigma_s
    # the start may be metres and m/s off: the Cauchy scale anneals from anneal_start_s down to the gate
    n_anneal = max(1, (2 * n_iterations) // 3)
    scales = jnp.maximum(anneal_start_s * (gate / anneal_start_s) ** jnp.minimum(jnp.arange(n_iterations) / n_anneal, 1.0), gate)

    def step(carry, scale):
        theta, lam = carry
        path, res = assoc(theta)
        w = weights(res, scale)
        r = full_res(theta, path, w)
        Jm = jax.jacfwd(full_res)(theta, path, w)
        H = Jm.T @ Jm
        g = Jm.T @ r
        # a direction the data do not see (a column that is zero up to rounding) is not stepped along
        active = _seen(H, mag, rank_rtol)
        d = jnp.where(active, jnp.sqrt(jnp.maximum(jnp.diag(H), 1e-300)), 1.0)
        both = active[:, None] & active[None, :]
        Hs = jnp.where(both, H / d[:, None] / d[None, :], 0.0) + jnp.diag(jnp.where(active, lam, 1.0))
        delta = jnp.where(active, -jnp.linalg.solve(Hs, jnp.where(active, g / d, 0.0)) / d, 0.0)
        t_new = theta + jnp.where(jnp.isfinite(delta), delta, 0.0)
        # judged with this iteration's associations and gate (re-associated at the next one)
        r_new = full_res(t_new, path, w)
        better = jnp.isfinite(jnp.sum(r_new**2)) & (jnp.sum(r_new**2) <= jnp.sum(r**2) * (1.0 + 1e-12))
        theta = jnp.where(better & jnp.all(jnp.isfinite(t_new)), t_new, theta)
        lam = jnp.clip(jnp.where(better, lam / 3.0, lam * 4.0), 1e-9, 1e6)
        return (theta, lam), None

    (theta, _), _ = jax.lax.scan(step, (theta0, jnp.asarray(1e-3, observed_s.dtype)), scales)
    path, res = assoc(theta)
    w = jnp.where(mask & (jnp.abs(res) <= gate), 1.0, 0.0)  # inliers count, the rest is dropped
    F = amplitude_fisher(param, theta, observed_s, observed_log_amp, w, path, sigma_s, sigma_a, unsynchronised)
    ident = scaled_identifiability(F, rank_rtol)
    n = F.shape[0]
    # Jacobi scaling would blow a column that is zero up to rounding (e.g. d ln|R| / d c_b of a
    # lossless bottom below its critical angle, ~1e-19) up to unit size: such columns are judged on
    # the information per relative change of their unknown instead, and count as unresolved
    seen = _seen(F, mag, rank_rtol)
    weakest = jnp.argmin(jnp.where(seen, jnp.inf, jnp.diag(F) * mag**2))
    ident = dataclasses.replace(ident, rank=jnp.where(jnp.all(seen), ident.rank, jnp.minimum(ident.rank, jnp.sum(seen).astype(ident.rank.dtype))),
                           condition_number=jnp.where(jnp.all(seen), ident.condition_number, jnp.inf),
                           null_direction=jnp.where(jnp.all(seen), ident.null_direction, jax.nn.one_hot(weakest, n, dtype=F.dtype)))
    identifiable = jnp.all(seen) & (ident.rank == n) & (ident.condition_number < max_condition)
    d = jnp.sqrt(jnp.maximum(jnp.diag(F), 1e-300))
    cov = jnp.linalg.inv(F / d[:, None] / d[None, :]) / d[:, None] / d[None, :]
    nan = jnp.asarray(jnp.nan, F.dtype)
    cov = jnp.where(identifiable, cov, nan)
    per, p = _unpack(theta, P, n_pos, K)
    # the known-environment bound: the inverse of the per-ping block (positions, emission, gain)
    m = P * (n_pos + 1)
    Fi = F[:m, :m].reshape(P, n_pos + 1, P, n_pos + 1)
    blocks = jnp.stack([Fi[j, :, j, :] for j in range(P)])
    known = jnp.linalg.inv(blocks)
    stds = jnp.sqrt(jnp.diag(cov))
    per_std = stds[:m].reshape(P, n_pos + 1)
    r_fin = full_res(theta, path, w)
    n_in = jnp.sum(w, axis=1).astype(jnp.int32)
    n_obs = jnp.sum(mask, axis=1).astype(jnp.int32)
    converged = identifiable & (n_in >= n_obs - 1) & (n_in >= n_pos + 1) & jnp.all(jnp.isfinite(theta))
    return AmplitudeJointFix(range_m=per[:, 0], depth_m=per[:, 1], emission_s=per[:, 2] if unsynchronised else jnp.zeros(P, theta.dtype),
                             log_gain=per[:, -1], environment=p, covariance=cov, std_environment=stds[m:], std_range_m=per_std[:, 0],
                             std_depth_m=per_std[:, 1], std_range_known_m=jnp.sqrt(known[:, 0, 0]), std_depth_known_m=jnp.sqrt(known[:, 1, 1]),
                             cost=jnp.sum(r_fin**2), n_inliers=n_in, converged=converged, identifiable=identifiable, rank=ident.rank,
                             condition_number=ident.condition_number, null_direction=ident.null_direction)

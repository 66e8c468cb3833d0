"""Particle filter for the start: an unknown initial bearing (and the mirror ambiguity).

One beacon gives horizontal range and depth per ping; the bearing is observable only from the vehicle's
motion (how the range changes along the dead-reckoned displacement), and a straight leg leaves the
mirror image across the line through the beacon parallel to it equally likely until the vehicle turns.
A Gaussian filter cannot hold a ring or two modes; a bootstrap particle filter (Gordon, Salmond & Smith
1993) can. It uses the EKF's state, prediction map and process noise
(:func:`acoustix.navigation.ekf.propagate_mean`, :func:`~acoustix.navigation.ekf.process_noise`), and
weights each particle by a robust delay likelihood (:func:`acoustix.localisation.association.associate`:
nearest path per peak, the squared normalised residual capped at ``gate^2`` so a spurious peak costs a
constant). The likelihood is tempered to ``sigma_floor_s`` (particles are metres apart, the delay noise
is centimetres), and after systematic resampling the particles are roughened by a fraction of their
spread. :func:`particle_then_ekf` hands the converged cloud (mean, covariance) to the EKF.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from acoustix.localisation.association import associate
from acoustix.navigation.ekf import CLOCK, N_STATE, POS, US, FilterSettings, dvl_velocity, process_noise, propagate_mean, run_ekf
from acoustix.navigation.mission import Measurements, model_delays_and_gradient

_static = dict(static=True)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ParticleSettings:
    """Attributes:
        sigma_floor_s: the likelihood's delay sigma is ``sqrt(sigma^2 + floor^2)`` (tempering).
        roughening: jitter after resampling, as a fraction of the cloud's standard deviation.
        n_particles: static.
    """

    sigma_floor_s: jnp.ndarray = 1e-3
    roughening: jnp.ndarray = 0.05
    n_particles: int = dataclasses.field(default=4000, metadata=_static)


def ring_prior(key, start_m, range_sigma_m, depth_sigma_m, P0, n: int):
    """Particles with an unknown bearing: horizontal range ``|start_xy| + N(0, range_sigma^2)``, bearing
    uniform on [0, 2 pi), depth ``start_z + N(0, depth_sigma^2)``; the other states from ``P0``'s diagonal.
    Returns particles [n, 10]."""
    k1, k2, k3, k4 = jax.random.split(key, 4)
    r = jnp.hypot(start_m[0], start_m[1]) + range_sigma_m * jax.random.normal(k1, (n,))
    phi = jax.random.uniform(k2, (n,), maxval=2 * jnp.pi)
    z = start_m[2] + depth_sigma_m * jax.random.normal(k3, (n,))
    rest = jax.random.normal(k4, (n, N_STATE)) * jnp.sqrt(jnp.diag(P0))[None, :]
    return rest.at[:, 0].set(r * jnp.cos(phi)).at[:, 1].set(r * jnp.sin(phi)).at[:, 2].set(z)


def _log_likelihood(model, x, velocity, obs_us, mask, sigma_us, gate):
    d, valid, g = model_delays_and_gradient(model, x[POS])
    pred = d / (1.0 - g @ velocity) * US
    _, res = associate(obs_us, pred, valid, x[CLOCK])
    z2 = jnp.minimum((res / sigma_us) ** 2, gate**2)  # a spurious peak costs at most gate^2
    return -0.5 * jnp.sum(jnp.where(mask, z2, 0.0))


def _systematic(key, w):
    n = w.shape[0]
    u = (jax.random.uniform(key) + jnp.arange(n)) / n
    return jnp.clip(jnp.searchsorted(jnp.cumsum(w), u), 0, n - 1)


def run_particle(model, st: FilterSettings, ps: ParticleSettings, meas: Measurements, particles, key, n_pings: int):
    """The particle filter over the first ``n_pings`` pings (static). Returns (particles [N, 10] and
    weights [N] at the end, mean [n_pings, 10], covariance [n_pings, 10, 10])."""
    Q = process_noise(st)
    L = jnp.linalg.cholesky(Q + 1e-18 * jnp.eye(N_STATE))
    sigma_us = jnp.sqrt(st.delay_sigma_s**2 + ps.sigma_floor_s**2) * US
    n = ps.n_particles

    def step(carry, inp):
        X, logw, k = carry
        inc, dvl, obs, mask, surf = inp
        k, k1, k2, k3 = jax.random.split(k, 4)
        Xp = jax.vmap(lambda x: propagate_mean(x, inc, st.ping_interval_s))(X) + jax.random.normal(k1, (n, N_STATE)) @ L.T
        vel = jax.vmap(lambda x: dvl_velocity(x, dvl))(Xp)
        if not st.synchronised:
            r = jax.random.normal(k3, (n,)) * st.resync_sigma_s * US
            Xp = jnp.where(surf, Xp.at[:, CLOCK].set(r), Xp)
        ll = jax.vmap(lambda x, v: _log_likelihood(model, x, v, obs * US, mask, sigma_us, st.gate_sigmas))(Xp, vel)
        logw = logw + ll
        logw = logw - jax.scipy.special.logsumexp(logw)
        w = jnp.exp(logw)
        mean = w @ Xp
        dev = Xp - mean
        cov = (dev * w[:, None]).T @ dev
        ess = 1.0 / jnp.sum(w**2)
        idx = _systematic(k2, w)
        spread = jnp.sqrt(jnp.maximum(jnp.diag(cov), 0.0))
        Xr = Xp[idx] + ps.roughening * spread[None, :] * jax.random.normal(k3, (n, N_STATE))
        resample = ess < 0.5 * n
        X = jnp.where(resample, Xr, Xp)
        logw = jnp.where(resample, jnp.full(n, -jnp.log(n)), logw)
        return (X, logw, k), (mean, cov)

    inputs = (meas.dr_increment_m[:n_pings], meas.dvl_after_m_s[:n_pings], meas.delay_s[:n_pings], meas.mask[:n_pings], meas.surfaced[:n_pings])
    (X, logw, _), (means, covs) = jax.lax.scan(step, (particles, jnp.full(n, -jnp.log(n)), key), inputs)
    return X, jnp.exp(logw), means, covs


def particle_then_ekf(model, st: FilterSettings, ps: ParticleSettings, meas: Measurements, particles, key, n_particle_pings: int):
    """Particle filter for the first ``n_particle_pings`` pings, then the EKF from the cloud's mean and
    covariance. Returns (particle means [n_pf, 10], particle covariances, the EKF's
    :class:`~acoustix.navigation.ekf.FilterTrack` over the remaining pings)."""
    _, _, means, covs = run_particle(model, st, ps, meas, particles, key, n_particle_pings)
    track = run_ekf(model, st, meas, means[-1], covs[-1] + 1e-12 * jnp.eye(N_STATE), start=n_particle_pings)
    return means, covs, track


__all__ = ["ParticleSettings", "particle_then_ekf", "ring_prior", "run_particle"]

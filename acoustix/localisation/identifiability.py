"""Fisher information, Cramer-Rao bounds and identifiability of joint (position + environment) fixes.

Observed delays ``d_ij = tau_a(ij)(r_j, z_j; p) [+ t0_j] + n_ij`` of ``P`` pings with independent
Gaussian noise ``n_ij ~ N(0, sigma^2)`` have the Fisher information ``F = J^T J / sigma^2`` (Kay 1993,
*Fundamentals of Statistical Signal Processing: Estimation Theory*, eq. 3.33) over the unknowns
``theta = (r_1, z_1[, t0_1], ..., r_P, z_P[, t0_P], p_1..p_K)``; a Gaussian prior on ``p`` with std
``s_k`` adds ``diag(1/s_k^2)`` (the Bayesian information, Van Trees 1968). The Cramer-Rao bound is
``cov(theta) >= F^-1``:

* **environment unknown**: the position bound is the ping's block of ``F^-1``: the information left on
  ``(r_j, z_j)`` after the environment (and ``t0_j``) are marginalised -- what a self-calibrating
  localiser can at best achieve;
* **environment known**: the inverse of the ping's own block ``U_j`` alone (what a localiser with the
  exact ocean achieves; :func:`acoustix.localisation.uncertainty.crlb` for one ping).

``F`` is arrow-shaped (pings couple only through ``p``), so both come from the Schur complement
``S = V - sum_j W_j^T U_j^-1 W_j``: ``cov(p) = S^-1`` and
``cov(pos_j) = U_j^-1 + U_j^-1 W_j S^-1 W_j^T U_j^-1`` (:func:`schur_covariance`).

**Identifiability.** A parameter combination the delays cannot see (e.g. scaling sound speed, range,
depth, source depth and water depth together leaves every delay unchanged) makes ``F`` singular; a
nearly invisible one makes it ill-conditioned. :func:`identifiability_of` reports the numerical rank and
the condition number of the Jacobi-scaled ``F`` (unit diagonal, so columns of different units -- 1 s/s,
1/c s/m, tau/c s per m/s -- compare) and the eigenvector of its smallest eigenvalue (the combination
that is worst determined), so callers report such parameters as inseparable instead of fitting them.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.localisation.uncertainty import inv_small


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Identifiability:
    """Rank [] int, condition_number [], eigenvalues [n] (ascending) of the Jacobi-scaled Fisher
    information, and null_direction [n]: the unit eigenvector of the smallest eigenvalue, in scaled
    units (positions ping by ping, then the environment)."""

    rank: jnp.ndarray
    condition_number: jnp.ndarray
    eigenvalues: jnp.ndarray
    null_direction: jnp.ndarray


def joint_fisher(Jp, Je, weight, sigma_s, prior_info=None):
    """The dense Fisher information of all unknowns.

    Args:
        Jp [P, n_obs, n_pos]: d delay / d (range, depth[, emission]) of the matched paths, per ping.
        Je [P, n_obs, K]: d delay / d environment.
        weight [P, n_obs]: 1 for an observation that counts, 0 for one that does not.
        sigma_s []: delay noise std. prior_info [K] (1/std^2 of a prior; 0 = none), optional.
    Returns:
        F [P * n_pos + K, P * n_pos + K] (ping blocks first, environment last).
    """
    P, n, n_pos = Jp.shape
    K = Je.shape[-1]
    # the block-diagonal position part of the full Jacobian [P * n_obs, P * n_pos]
    eye = jnp.eye(P, dtype=Jp.dtype)
    Jpos = jnp.einsum("pia,pq->piqa", Jp, eye).reshape(P * n, P * n_pos)
    J = jnp.concatenate([Jpos, Je.reshape(P * n, K)], axis=1)
    w = weight.reshape(-1)
    F = (J * w[:, None]).T @ J / sigma_s**2
    if prior_info is not None and K:
        F = F.at[P * n_pos:, P * n_pos:].add(jnp.diag(prior_info))
    return F


def identifiability_of(Jp, Je, weight, sigma_s, prior_info=None, rank_rtol=1e-10) -> Identifiability:
    """Rank, condition number and weakest direction of :func:`joint_fisher` (Jacobi-scaled)."""
    F = joint_fisher(Jp, Je, weight, sigma_s, prior_info)
    return scaled_identifiability(F, rank_rtol)


def scaled_identifiability(F, rank_rtol=1e-10) -> Identifiability:
    """:class:`Identifiability` of a Fisher information matrix ``F [n, n]``."""
    d = jnp.sqrt(jnp.maximum(jnp.diag(F), 0.0))
    safe = jnp.where(d > 0, d, 1.0)
    Fs = jnp.where((d[:, None] > 0) & (d[None, :] > 0), F / safe[:, None] / safe[None, :], 0.0)
    ev, vec = jnp.linalg.eigh(Fs)
    top = jnp.maximum(ev[-1], 1e-300)
    rank = jnp.sum(ev > rank_rtol * top).astype(jnp.int32)
    cond = jnp.where(ev[0] > rank_rtol * top, top / ev[0], jnp.inf)
    return Identifiability(rank=rank, condition_number=cond, eigenvalues=ev, null_direction=vec[:, 0])


def schur_covariance(Jp, Je, weight, sigma_s, prior_info=None):
    """Cramer-Rao bounds of a joint fix by the Schur complement (see the module docstring).

    Args: as :func:`joint_fisher`.
    Returns:
        pos_cov [P, n_pos, n_pos] (environment unknown), pos_cov_known [P, n_pos, n_pos]
        (environment known), env_cov [K, K]. Entries are NaN (or inf) where the information is singular.
    """
    K = Je.shape[-1]
    w = weight / sigma_s**2
    U = jnp.einsum("pia,pi,pib->pab", Jp, w, Jp)
    Wm = jnp.einsum("pia,pi,pib->pab", Jp, w, Je)
    V = jnp.einsum("pia,pi,pib->ab", Je, w, Je)
    if prior_info is not None and K:
        V = V + jnp.diag(prior_info)
    du = jnp.sqrt(jnp.maximum(jnp.diagonal(U, axis1=1, axis2=2), 1e-300))
    Ui = jax.vmap(inv_small)(U / du[:, :, None] / du[:, None, :]) / du[:, :, None] / du[:, None, :]
    if not K:
        return Ui, Ui, jnp.zeros((0, 0), Jp.dtype)
    S = V - jnp.einsum("pak,pab,pbl->kl", Wm, Ui, Wm)
    dv = jnp.sqrt(jnp.maximum(jnp.diag(S), 1e-300))
    Ss = S / dv[:, None] / dv[None, :]
    Si = (inv_small(Ss) if K <= 3 else jnp.linalg.inv(Ss)) / dv[:, None] / dv[None, :]
    UiW = jnp.einsum("pab,pbk->pak", Ui, Wm)
    pos_cov = Ui + jnp.einsum("pak,kl,pbl->pab", UiW, Si, UiW)
    return pos_cov, Ui, Si


def describe_null_direction(direction, names, threshold: float = 0.2) -> list[tuple[str, float]]:
    """The parameters that dominate a weakest direction (host-side helper for reports):
    ``[(name, component), ...]`` for the components with ``|component| >= threshold``, largest first.

    Args:
        direction [n]: :attr:`Identifiability.null_direction` (concrete values).
        names [n]: one name per unknown (e.g. ``"range_m[0]"``, ``"sound_speed"``).
    """

    v = np.asarray(direction, dtype=float)
    order = np.argsort(-np.abs(v))
    return [(names[i], float(v[i])) for i in order if abs(v[i]) >= threshold]


__all__ = ["Identifiability", "describe_null_direction", "identifiability_of", "joint_fisher", "scaled_identifiability", "schur_covariance"]

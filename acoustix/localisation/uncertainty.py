"""Uncertainty of a position fix from delays: Gauss-Newton covariance and the Cramer-Rao bound.

With observed delays ``d_i = tau_i(r, z) [+ t0] + n_i`` and independent Gaussian noise
``n_i ~ N(0, sigma^2)``, the Fisher information of ``theta = (r, z[, t0])`` is
``F = J^T J / sigma^2`` with ``J_ij = d tau_i / d theta_j`` (e.g. Kay, *Fundamentals of Statistical
Signal Processing: Estimation Theory*, 1993, eq. 3.33 for a Gaussian model with known covariance).
The Cramer-Rao bound is ``cov >= F^-1``, and ``F^-1`` evaluated at the estimate with the associated
paths is also the Gauss-Newton covariance of the least-squares estimate. With an unknown emission
time ``t0`` (unsynchronised clocks) its column of ones joins ``J`` and the bound on (r, z) is the
(r, z) block of the 3 x 3 inverse, i.e. the information left after ``t0`` is marginalised.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp


def delay_jacobian(model, range_m, depth_m):
    """Predicted delays and their gradient with respect to position: the model's own
    ``delays_and_jacobian`` when it has one (e.g. a closed form), else one forward-mode evaluation.

    Returns:
        delay_s [n_paths], valid [n_paths] bool, jacobian_s_per_m [n_paths, 2] (d/d range, d/d depth).
    """
    own = getattr(model, "delays_and_jacobian", None)
    if own is not None:
        return own(range_m, depth_m)
    return autodiff_delay_jacobian(model, range_m, depth_m)


def autodiff_delay_jacobian(model, range_m, depth_m):
    """:func:`delay_jacobian` by ``jax.jacfwd`` through the model."""

    def delays(x):
        d, v = model(x[0], x[1])
        return d, (d, v)

    x = jnp.stack([jnp.asarray(range_m, dtype=float), jnp.asarray(depth_m, dtype=float)])
    jac, (delay, valid) = jax.jacfwd(delays, has_aux=True)(x)
    return delay, valid, jac


def inv_small(a):
    """Inverse of a 1x1, 2x2 or 3x3 matrix by its adjugate (Cramer's rule).

    The localisers invert thousands of tiny matrices per batch; a closed form is several times
    cheaper than a batched LU and, for the unit-diagonal (Jacobi-scaled) symmetric matrices it gets
    here, as accurate. A singular matrix gives non-finite entries.
    """
    n = a.shape[-1]
    if n == 1:
        return 1.0 / a
    if n == 2:
        det = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
        adj = jnp.stack([jnp.stack([a[1, 1], -a[0, 1]]), jnp.stack([-a[1, 0], a[0, 0]])])
        return adj / det
    if n != 3:
        raise ValueError(f"inv_small: expected a 1x1, 2x2 or 3x3 matrix, got {a.shape}")
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = a[0], a[1], a[2]
    adj = jnp.stack([
        jnp.stack([b1 * c2 - b2 * c1, a2 * c1 - a1 * c2, a1 * b2 - a2 * b1]),
        jnp.stack([b2 * c0 - b0 * c2, a0 * c2 - a2 * c0, a2 * b0 - a0 * b2]),
        jnp.stack([b0 * c1 - b1 * c0, a1 * c0 - a0 * c1, a0 * b1 - a1 * b0]),
    ])
    det = a0 * adj[0, 0] + a1 * adj[1, 0] + a2 * adj[2, 0]
    return adj / det


def position_covariance(jacobian_s_per_m, weight, sigma_s, unsynchronised: bool = False):
    """``(J^T W J / sigma^2)^-1`` restricted to (range, depth).

    Args:
        jacobian_s_per_m [n, 2]: rows of the used paths (others get ``weight`` 0).
        weight [n]: 1 for a path that contributes, 0 for one that does not.
        sigma_s []: delay noise standard deviation.
        unsynchronised: static; add the emission-time column and marginalise it.
    Returns:
        covariance_m2 [2, 2] (NaN where fewer paths than unknowns make it singular).
    """
    J = jacobian_s_per_m
    if unsynchronised:
        J = jnp.concatenate([J, jnp.ones_like(J[:, :1])], axis=1)
    n_params = J.shape[1]
    info = (J * weight[:, None]).T @ J / sigma_s**2
    # Scale to unit diagonal before inverting: the emission column (1) and the position columns
    # (~1/c ~ 7e-4 s/m) differ by orders of magnitude.
    d = jnp.sqrt(jnp.maximum(jnp.diag(info), 1e-300))
    cov = inv_small(info / d[:, None] / d[None, :]) / d[:, None] / d[None, :]
    enough = jnp.sum(weight > 0) >= n_params
    return jnp.where(enough, cov[:2, :2], jnp.nan)


def crlb(model, range_m, depth_m, sigma_s, path_mask=None, unsynchronised: bool = False):
    """Cramer-Rao bound on (range, depth) at a true position, from every valid path of ``model``.

    Args:
        path_mask [n_paths] bool, optional: only these paths are observed.
    Returns:
        covariance_m2 [2, 2]; ``sqrt(diag)`` are the bounds on the standard deviations.
    """
    _, valid, J = delay_jacobian(model, range_m, depth_m)
    use = valid if path_mask is None else valid & path_mask
    return position_covariance(J, use.astype(J.dtype), sigma_s, unsynchronised)


@partial(jax.jit, static_argnames=("unsynchronised",))
def crlb_batch(model, range_m, depth_m, sigma_s, path_mask, unsynchronised: bool = False):
    """:func:`crlb` at many true positions in one compiled call.

    Args:
        range_m, depth_m [n]; path_mask [n, n_paths] bool.
    Returns:
        covariance_m2 [n, 2, 2].
    """
    return jax.vmap(lambda r, z, m: crlb(model, r, z, sigma_s, m, unsynchronised))(range_m, depth_m, path_mask)

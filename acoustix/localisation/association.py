"""Associating observed arrival delays with predicted eigenray delays.

Observed peaks carry no labels: a peak may be missing (a path too weak to detect), or spurious (noise,
a sidelobe, an unmodelled reflector). Each observed delay is therefore matched to the *nearest* valid
predicted delay, which makes a missing path harmless (a prediction nobody claims costs nothing), and
the residuals are scored with a bounded loss so that a spurious peak adds at most a constant (the
localisers cap each observation's squared normalised residual at ``gate_sigmas**2``).
:func:`unique_inliers` finally keeps at most one observation per predicted path, so two peaks can
never both be explained by the same eigenray.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["associate", "residual_matrix", "unique_inliers"]

_FAR_S = 1e3  # a residual no real delay produces: marks an invalid prediction or observation


def residual_matrix(observed_s, predicted_s, predicted_valid, emission_s=0.0):
    """All pairwise residuals ``observed - (predicted + emission)``.

    Args:
        observed_s [n_obs], predicted_s [n_paths], predicted_valid [n_paths] bool, emission_s [].
    Returns:
        residual_s [n_obs, n_paths], with invalid predictions pushed far away.
    """
    res = observed_s[:, None] - (predicted_s[None, :] + emission_s)
    return jnp.where(predicted_valid[None, :], res, _FAR_S)


def associate(observed_s, predicted_s, predicted_valid, emission_s=0.0):
    """Nearest-prediction association.

    Returns:
        path [n_obs] int (index of the matched predicted path), residual_s [n_obs].
    """
    res = residual_matrix(observed_s, predicted_s, predicted_valid, emission_s)
    path = jnp.argmin(jnp.abs(res), axis=1)
    return path, jnp.take_along_axis(res, path[:, None], axis=1)[:, 0]


def unique_inliers(path, residual_s, observed_mask, gate_s):
    """Observations within ``gate_s`` of their path, at most one (the closest) per predicted path.

    Args:
        path [n_obs], residual_s [n_obs], observed_mask [n_obs] bool, gate_s [].
    Returns:
        inlier [n_obs] bool.
    """
    a = jnp.abs(residual_s)
    ok = observed_mask & (a < gate_s)
    n = a.shape[0]
    idx = jnp.arange(n)
    same = path[:, None] == path[None, :]
    # observation i' beats i when it is closer, or equally close with a smaller index
    better = (a[None, :] < a[:, None]) | ((a[None, :] == a[:, None]) & (idx[None, :] < idx[:, None]))
    beaten = jnp.any(same & better & ok[None, :], axis=1)
    return ok & ~beaten

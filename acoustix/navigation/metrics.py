"""Navigation error statistics: errors against truth, NEES and its Monte-Carlo bounds.

NEES (normalised estimation error squared, Bar-Shalom, Li & Kirubarajan 2001, sec. 5.4.2):
``e_k^T P_k^-1 e_k`` for the position error ``e_k`` and the filter's position covariance ``P_k``. For a
consistent filter it is chi-square with 3 degrees of freedom; the mean over ``M`` independent runs at
one time is ``chi2(3 M) / M``, whose two-sided 95 % interval is :func:`nees_bounds`.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np


def nees(error_m, covariance_m2):
    """``e^T P^-1 e`` over the trailing axes: error [..., n], covariance [..., n, n] -> [...]."""
    return jnp.einsum("...i,...i->...", error_m, jnp.linalg.solve(covariance_m2, error_m[..., None])[..., 0])


def nees_bounds(n_dof: int, n_runs: int, probability: float = 0.95) -> tuple[float, float]:
    """Two-sided interval of the Monte-Carlo mean NEES of a consistent filter: ``chi2(n M) / M``."""
    from scipy.stats import chi2

    a = (1.0 - probability) / 2.0
    k = n_dof * n_runs
    return float(chi2.ppf(a, k) / n_runs), float(chi2.ppf(1.0 - a, k) / n_runs)


def rms_after(values, times_s, after_s: float):
    """Root mean square over the trailing time axis of ``values [..., n_t]`` where ``times_s > after_s``
    (per leading index). NaN entries are skipped."""
    keep = np.asarray(times_s) > after_s
    v = np.asarray(values)[..., keep]
    return np.sqrt(np.nanmean(v**2, axis=-1))

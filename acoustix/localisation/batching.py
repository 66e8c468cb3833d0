"""Many fixes in one compiled call: a localiser's single-fix function mapped over rows of delays."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def map_in_batches(fn, observed_s, observed_mask, batch_size: int):
    """``fn(observed_s [n_obs], observed_mask [n_obs])`` over the leading axis, vmapped ``batch_size``
    at a time (``lax.map``). The rows are padded to a multiple of ``batch_size`` (copies of the first
    row, dropped again): a remainder would make ``lax.map`` compile the whole body a second time."""
    n = observed_s.shape[0]
    pad = -n % batch_size
    if pad:
        observed_s = jnp.concatenate([observed_s, jnp.broadcast_to(observed_s[:1], (pad, *observed_s.shape[1:]))])
        observed_mask = jnp.concatenate([observed_mask, jnp.broadcast_to(observed_mask[:1], (pad, *observed_mask.shape[1:]))])
    out = jax.lax.map(lambda a: fn(a[0], a[1]), (observed_s, observed_mask), batch_size=batch_size)
    return jax.tree_util.tree_map(lambda a: a[:n], out) if pad else out

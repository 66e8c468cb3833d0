"""Bathymetry: water depth as a piecewise-linear function of range (Bellhop ``.bty`` layout, 'L').

Beyond the first and last points the depth stays constant (as Bellhop extends its bathymetry). A flat
bottom is a two-point table. Depths may be traced (gradients w.r.t. water depth flow through them);
the ranges are concrete, because they fix the segment structure.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.errors import AcoustixError
from acoustix.precision import as_float_array


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Bathymetry:
    """Bottom depth ``depth_m [n]`` at ranges ``range_m [n]`` (strictly increasing), linear between."""

    range_m: jnp.ndarray
    depth_m: jnp.ndarray


def flat(depth_m) -> Bathymetry:
    """A flat bottom at ``depth_m`` (differentiable)."""
    if not isinstance(depth_m, jax.Array):  # a host number: no compiled conversion programs
        d = float(np.asarray(depth_m))
        return Bathymetry(as_float_array([0.0, 1.0]), as_float_array([d, d]))
    d = jnp.asarray(depth_m, dtype=jnp.result_type(float))
    return Bathymetry(jnp.asarray([0.0, 1.0], dtype=d.dtype), jnp.stack([d, d]))


def piecewise_linear(range_m, depth_m) -> Bathymetry:
    """Range-dependent bathymetry from points (range [m] increasing, depth [m] > 0)."""
    r = np.asarray(range_m, dtype=float)
    d = jnp.asarray(depth_m, dtype=jnp.result_type(float))
    if r.ndim != 1 or r.size < 1 or d.shape != r.shape:
        raise AcoustixError(f"bathymetry: expected matching 1-D ranges and depths, got {r.shape} and {d.shape}")
    if r.size == 1:
        return flat(d[0])
    if np.any(np.diff(r) <= 0):
        raise AcoustixError(f"bathymetry: ranges must increase strictly, got {r.tolist()}")
    if np.any(np.asarray(jax.device_get(d)) <= 0) if not isinstance(d, jax.core.Tracer) else False:
        raise AcoustixError("bathymetry: depths must be > 0")
    return Bathymetry(jnp.asarray(r, dtype=d.dtype), d)


def depth_at(bathy: Bathymetry, range_m):
    """(bottom depth [m], slope dD/dr [-]) at ``range_m`` (any shape)."""
    r = jnp.asarray(range_m)
    n = bathy.range_m.shape[0]
    if n == 2:  # one segment (static): its ends directly, no search or gather
        r0, r1, d0, d1 = bathy.range_m[0], bathy.range_m[1], bathy.depth_m[0], bathy.depth_m[1]
    else:
        k = jnp.clip(jnp.searchsorted(bathy.range_m, r, side="right", method="compare_all") - 1, 0, n - 2)
        r0, r1 = bathy.range_m[k], bathy.range_m[k + 1]
        d0, d1 = bathy.depth_m[k], bathy.depth_m[k + 1]
    slope = (d1 - d0) / (r1 - r0)
    inside = (r >= bathy.range_m[0]) & (r <= bathy.range_m[-1])
    slope = jnp.where(inside, slope, 0.0)
    depth = jnp.where(r < bathy.range_m[0], bathy.depth_m[0], jnp.where(r > bathy.range_m[-1], bathy.depth_m[-1], d0 + slope * (r - r0)))
    return depth, slope


def kinks(bathy: Bathymetry):
    """[n] bool: the slope changes at each point (the tracer makes those ranges step events). Beyond the
    ends the bottom is flat, so an end point is a kink unless its segment is flat too."""
    d = bathy.depth_m
    seg = (d[1:] - d[:-1]) / (bathy.range_m[1:] - bathy.range_m[:-1])
    zero = jnp.zeros((1,), seg.dtype)
    left, right = jnp.concatenate([zero, seg]), jnp.concatenate([seg, zero])
    return left != right

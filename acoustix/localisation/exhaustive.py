"""The thesis's exhaustive ray-matching localiser (section 7.1), vectorised.

Thesis algorithm (parameters ``d_t``, ``x_t``, ``ray_amount``; observed delays ``E`` in order): for each
traced ray ``n`` (index order over the angle span), take its point at the first observed delay
``d_0``; then for every following delay ``d_k`` take the *first* ray ``i`` (index order, ``i != n``, not
used for an earlier delay) whose point at ``d_k`` lies within ``x_t`` of ray ``n``'s point. If every
delay finds a ray, the set ``E'`` is complete and the estimate is the mean of its points; otherwise
the search moves to ray ``n + 1``. No complete set for any ``n`` is a failure. "The point of a ray at
delay d" is where "trace ray until ``|t - d| < d_t``" stops: the first trajectory sample within ``d_t``
of ``d`` (with ``d_t`` half the time step, the nearest one).

What changes is only the schedule, as section 7.4 proposes: the fan is traced **once** per parameter
set (:func:`fan_table`) and reused for every receiver, and the loop over ``n`` is a vector operation,
so every ``n`` is tried at once and the first complete one is chosen, which is exactly the sequential
result. Beyond the thesis, the first complete set whose estimate lies farther than ``mirror_separation_m``
from the first is returned too, and the fix is flagged ambiguous (the mirror case of fig. 7.5).

Only synchronised delays (since emission) are supported: with an unknown emission time the ray
points "at delay d" are undefined, and searching the offset as well multiplies the work by the
number of trajectory samples; the gradient localiser handles that case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

_static = dict(static=True)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class FanTable:
    """Trajectories of a traced fan, as the exhaustive localiser reads them.

    range_m, depth_m, time_s [n_rays, n_points]: trajectory samples (time non-decreasing along a ray);
    active [n_rays, n_points] bool: the sample was reached; ray_valid [n_rays] bool: False for
    padding rays (fans are padded to one shape so a parameter sweep compiles once);
    launch_angle_rad [n_rays].
    """

    range_m: jnp.ndarray
    depth_m: jnp.ndarray
    time_s: jnp.ndarray
    active: jnp.ndarray
    ray_valid: jnp.ndarray
    launch_angle_rad: jnp.ndarray


def fan_steps(max_delay_s: float, ds_m: float, sound_speed_max_m_s: float, water_depth_m: float,
              max_angle_rad: float) -> int:
    """Static step count so every ray reaches ``max_delay_s`` of travel time (boundary hits each use
    one extra step of :func:`acoustix.rays.trace_fan`)."""
    path = max_delay_s * sound_speed_max_m_s
    bounces = path * math.sin(min(max_angle_rad, math.pi / 2)) / water_depth_m + 2
    return int(math.ceil(path / ds_m + bounces + 2))


@partial(jax.jit, static_argnames=("n_steps",))
def fan_table(env, source_depth_m, launch_angles_rad, ds_m, n_steps: int, ray_valid=None) -> FanTable:
    """Trace the fan once with :func:`acoustix.rays.trace_fan` (exact boundary hits) and keep what the
    exhaustive search reads (one compiled call per shape).

    Args:
        env: :class:`acoustix.environment.environment.Environment`.
        source_depth_m: transmitter depth.
        launch_angles_rad [n_rays]: from horizontal, positive down.
        ds_m: arc-length step (the thesis's ``ds``).
        n_steps: static step budget (see :func:`fan_steps`).
        ray_valid [n_rays] bool, optional: padding mask.
    Returns:
        :class:`FanTable` with ``n_points = n_steps + 1``.
    """
    from acoustix.rays import trace_fan

    fan = trace_fan(env, source_depth_m, launch_angles_rad, ds_m, n_steps, mode="trajectories")
    tr = fan.trajectories
    first = jax.tree_util.tree_map(lambda a: a[:, None], _initial(env, source_depth_m, launch_angles_rad))
    cat = lambda a, b: jnp.concatenate([a, b], axis=1)  # noqa: E731
    n = fan.launch_angle_rad.shape[0]
    valid = jnp.ones(n, bool) if ray_valid is None else jnp.asarray(ray_valid)
    return FanTable(
        range_m=cat(first.range_m, tr.range_m), depth_m=cat(first.depth_m, tr.depth_m),
        time_s=cat(first.time_s, tr.time_s),
        active=cat(jnp.ones((n, 1), bool), tr.active),
        ray_valid=valid, launch_angle_rad=fan.launch_angle_rad,
    )


def _initial(env, source_depth_m, launch_angles_rad):
    from acoustix.rays.trace import initial_state

    return initial_state(env, source_depth_m, launch_angles_rad)


def launch_fan(ray_amount: int, angle_span_rad: tuple[float, float], pad_to: int | None = None):
    """``ray_amount`` launch angles evenly over the span (ends included), padded to ``pad_to`` rays by
    repeating the last angle. Returns angles [pad_to], ray_valid [pad_to] (numpy)."""
    lo, hi = angle_span_rad
    ang = np.linspace(lo, hi, ray_amount)
    n = ray_amount if pad_to is None else pad_to
    if n < ray_amount:
        raise ValueError(f"pad_to={pad_to} is smaller than ray_amount={ray_amount}")
    out = np.concatenate([ang, np.full(n - ray_amount, ang[-1])])
    return out, np.arange(n) < ray_amount


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ExhaustiveSettings:
    """intersection_threshold_m: the thesis's ``x_t``; delay_threshold_s: its ``d_t``;
    mirror_separation_m: a second complete set this far from the first is reported as an alternative."""

    intersection_threshold_m: jnp.ndarray = 3.0
    delay_threshold_s: jnp.ndarray = 1e-3 / 3.0
    mirror_separation_m: jnp.ndarray = 10.0


class ExhaustiveFix(NamedTuple):
    """range_m, depth_m [2]: first complete set's mean point, then the alternative (NaN if none);
    found [2] bool; first_ray [2] int (the ``n`` that completed, -1 if none); n_complete [] int (rays
    ``n`` with a complete set); converged [] bool (= found[0]); ambiguous [] bool (= found[1])."""

    range_m: jnp.ndarray
    depth_m: jnp.ndarray
    found: jnp.ndarray
    first_ray: jnp.ndarray
    n_complete: jnp.ndarray
    converged: jnp.ndarray
    ambiguous: jnp.ndarray


def _points_at(fan: FanTable, delay_s, d_t):
    """Each ray's first sample within ``d_t`` of ``delay_s``: range, depth [n_rays], ok [n_rays]."""

    def one(t, r, z, act):
        # first index with t >= d - d_t; it is the stop of "trace until |t - d| < d_t" if t < d + d_t
        i = jnp.searchsorted(t, delay_s - d_t, side="right")
        i = jnp.clip(i, 0, t.shape[0] - 1)
        ok = act[i] & (jnp.abs(t[i] - delay_s) < d_t)
        return r[i], z[i], ok

    r, z, ok = jax.vmap(one)(fan.time_s, fan.range_m, fan.depth_m, fan.active)
    return r, z, ok & fan.ray_valid


def localise_one(fan: FanTable, st: ExhaustiveSettings, observed_s, observed_mask=None) -> ExhaustiveFix:
    """Thesis section 7.1 on one set of observed delays.

    Args:
        fan: the traced fan (:func:`fan_table`).
        st: thresholds.
        observed_s [n_obs]: delays since emission; taken in increasing order, as received.
        observed_mask [n_obs] bool, optional: False for padding.
    Returns:
        :class:`ExhaustiveFix`.
    """
    observed_s = jnp.asarray(observed_s, dtype=fan.time_s.dtype)
    if observed_mask is None:
        observed_mask = jnp.ones(observed_s.shape, bool)
    observed_mask = observed_mask & jnp.isfinite(observed_s)
    order = jnp.argsort(jnp.where(observed_mask, observed_s, jnp.inf))
    d = jnp.where(observed_mask[order], observed_s[order], 0.0)
    m = observed_mask[order]
    n_obs = d.shape[0]
    n_rays = fan.ray_valid.shape[0]

    pr, pz, ok = jax.vmap(lambda dk: _points_at(fan, dk, st.delay_threshold_s))(d)  # [n_obs, n_rays]
    # The n x i proximity tests dominate the cost; metres in float32 are exact enough for a 3 m test.
    out_dtype = pr.dtype
    pr, pz = pr.astype(jnp.float32), pz.astype(jnp.float32)
    xr, xz = pr[0], pz[0]  # each candidate n's point at the first delay
    idx_row = jnp.arange(n_rays, dtype=jnp.int32)[None, :]
    visited = jnp.eye(n_rays, dtype=bool)  # ray n itself is the member for d_0
    complete = ok[0] & m[0]
    sum_r, sum_z, count = jnp.where(complete, xr, 0.0), jnp.where(complete, xz, 0.0), complete.astype(jnp.float32)
    x_t2 = jnp.asarray(st.intersection_threshold_m, jnp.float32) ** 2
    for k in range(1, n_obs):
        near = (pr[k][None, :] - xr[:, None]) ** 2 + (pz[k][None, :] - xz[:, None]) ** 2 < x_t2  # [n, i]
        cand = near & ok[k][None, :] & ~visited
        # the first i in index order (a min-reduction vectorises better than argmax)
        first = jnp.min(jnp.where(cand, idx_row, n_rays), axis=1)
        hit = first < n_rays
        first = jnp.minimum(first, n_rays - 1)
        use = hit & m[k]
        visited = visited | ((idx_row == first[:, None]) & use[:, None])
        sum_r = sum_r + jnp.where(use, pr[k][first], 0.0)
        sum_z = sum_z + jnp.where(use, pz[k][first], 0.0)
        count = count + use
        complete = complete & (hit | ~m[k])
    est_r = (sum_r / jnp.maximum(count, 1.0)).astype(out_dtype)
    est_z = (sum_z / jnp.maximum(count, 1.0)).astype(out_dtype)
    idx = jnp.arange(n_rays)
    n1 = jnp.argmax(complete)
    found1 = complete[n1]
    far = (est_r - est_r[n1]) ** 2 + (est_z - est_z[n1]) ** 2 > st.mirror_separation_m**2
    alt = complete & far & found1
    n2 = jnp.argmax(alt)
    found2 = alt[n2]
    nan = jnp.asarray(jnp.nan, dtype=d.dtype)
    return ExhaustiveFix(
        range_m=jnp.stack([jnp.where(found1, est_r[n1], nan), jnp.where(found2, est_r[n2], nan)]),
        depth_m=jnp.stack([jnp.where(found1, est_z[n1], nan), jnp.where(found2, est_z[n2], nan)]),
        found=jnp.stack([found1, found2]),
        first_ray=jnp.stack([jnp.where(found1, idx[n1], -1), jnp.where(found2, idx[n2], -1)]).astype(jnp.int32),
        n_complete=jnp.sum(complete).astype(jnp.int32),
        converged=found1, ambiguous=found2,
    )


localise_one_jit = jax.jit(localise_one)


@partial(jax.jit, static_argnames=("batch_size",))
def localise_batch(fan: FanTable, st: ExhaustiveSettings, observed_s, observed_mask, batch_size: int = 32) -> ExhaustiveFix:
    """Many receivers against one traced fan: ``observed_s``, ``observed_mask`` [n_fixes, n_obs]."""
    return jax.lax.map(lambda a: localise_one(fan, st, a[0], a[1]), (observed_s, observed_mask), batch_size=batch_size)

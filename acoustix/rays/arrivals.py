"""Arrivals for many receivers in one batched call: one fan, sampled exactly at every receiver range.

:func:`receiver_arrivals` traces a single fan and samples every ray exactly at the receivers'
distinct ranges (dense output between the tracer's steps, :func:`~acoustix.rays.trace.trace_fan`).
Receivers are grouped by range into columns: in each column, every adjacent ray pair with one bounce
signature covers the receiver depths between its two rays' depths (a binary search in the column's
sorted depths, so the cost grows with rays x columns, not rays x receivers), and each covered
(pair, receiver) entry is solved for its eigenray on the cubic Hermite interpolant in launch angle
(:func:`~acoustix.rays.eigenrays.interpolate_brackets`). Every physical eigenray is reported once,
each receiver's sorted by delay. :func:`grid_arrivals` does the same for a rectilinear grid,
depth-major like Bellhop. For Newton refinement with IFT gradients of single receivers see
:func:`~acoustix.rays.eigenrays.eigenrays`.
"""

from __future__ import annotations

import warnings
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.environment.environment import Environment
from acoustix.errors import AcoustixError
from acoustix.rays.eigenrays import Eigenrays, interpolate_brackets, pair_signature
from acoustix.rays.trace import trace_fan


@partial(jax.jit, static_argnames=("n_steps", "order", "min_boundary_amplitude", "ray_chunk", "devices"))
def _fan_columns(env, source_depth_m, launch, ds_m, column_ranges, column_depths, *, n_steps, order, min_boundary_amplitude,
                 ray_chunk, devices):
    """Trace the fan, sample it at every column range, and find which receivers each ray pair covers.

    Per column, an adjacent ray pair (i, i+1) with one bounce signature brackets the receiver depths in
    (min z, max z] of the two rays there, found by binary search in the column's sorted depths: the cost
    grows with rays x columns, not rays x receivers. Returns (samples [n_rays, J], first covered
    receiver a [J, n_rays-1], entry offset start [J, n_rays-1], entries per column total [J], pairs
    covering each receiver n_cover [J, M]).
    """
    fan = trace_fan(env, source_depth_m, launch, ds_m, n_steps, mode="carry", stop_range_m=column_ranges[-1],
                    sample_ranges_m=column_ranges, order=order, min_boundary_amplitude=min_boundary_amplitude,
                    ray_chunk=ray_chunk, devices=devices)
    s = fan.samples
    n_slots = column_depths.shape[1]
    sig = pair_signature(s).T  # [J, n_rays-1]
    z = s.depth_m.T  # [J, n_rays]
    lo, hi = jnp.minimum(z[:, :-1], z[:, 1:]), jnp.maximum(z[:, :-1], z[:, 1:])
    ss = jax.vmap(lambda d, v: jnp.searchsorted(d, v, side="right"))
    a = ss(column_depths, lo).astype(jnp.int32)
    b = ss(column_depths, hi).astype(jnp.int32)
    cnt = jnp.where(sig, b - a, 0)  # receivers covered by each pair
    start = jnp.cumsum(cnt, axis=1) - cnt
    total = start[:, -1] + cnt[:, -1]
    cover = jax.vmap(lambda a_, b_, v: jnp.zeros(n_slots + 1, jnp.int32).at[a_].add(v).at[b_].add(-v))(a, b, sig.astype(jnp.int32))
    n_cover = jnp.cumsum(cover, axis=1)[:, :n_slots]
    # rays still travelling when the step budget ran out (their later samples are missing)
    unfinished = jnp.sum(fan.final.active & (fan.final.range_m < column_ranges[-1]))
    return s, a, start, total, n_cover, unfinished


@partial(jax.jit, static_argnames=("n_entries",))
def _column_entries(env, source_depth_m, launch, s, column_depths, a, start, total, *, n_entries):
    """The covered (pair, receiver) entries of each column, listed pair by pair (``n_entries`` per
    column, padding marked invalid), each solved for its eigenray on the cubic Hermite interpolant in
    launch angle. Returns (Eigenrays [J, E], receiver slot m [J, E])."""
    n_cols, n_slots = column_depths.shape
    e = jnp.arange(n_entries, dtype=jnp.int32)
    pair = jnp.maximum(jax.vmap(lambda st: jnp.searchsorted(st, e, side="right"))(start).astype(jnp.int32) - 1, 0)  # [J, E]
    ok = e[None, :] < total[:, None]
    m = jnp.take_along_axis(a, pair, axis=1) + e[None, :] - jnp.take_along_axis(start, pair, axis=1)
    m = jnp.where(ok, m, n_slots)
    zr = jnp.take_along_axis(column_depths, jnp.minimum(m, n_slots - 1), axis=1)
    col = jnp.arange(n_cols)[:, None]
    st0 = jax.tree_util.tree_map(lambda f: f[pair, col], s)
    st1 = jax.tree_util.tree_map(lambda f: f[pair + 1, col], s)
    return interpolate_brackets(env, source_depth_m, (launch[pair], launch[pair + 1]), st0, st1, jnp.where(ok, zr, 0.0), ok), m


def _gather_receivers(eig: Eigenrays, m, n_slots: int, rx_column, rx_slot, n_max: int) -> Eigenrays:
    """Group the entries by receiver, each receiver's sorted by delay, and keep the earliest ``n_max``
    (host-side NumPy: one float64 argsort whatever JAX's precision, far cheaper than XLA's CPU sort)."""
    f = {k: np.asarray(getattr(eig, k)) for k in Eigenrays.__dataclass_fields__}
    m = np.asarray(m)
    n_cols, n_entries = m.shape
    ok = f["valid"]
    d = np.where(ok, f["delay_s"], np.nan).astype(np.float64)
    lo = np.nanmin(d) if ok.any() else 0.0
    span = (np.nanmax(d) - lo if ok.any() else 0.0) * 2.0 + 1.0
    group = np.arange(n_cols)[:, None] * (n_slots + 1) + m  # receivers of a column, then columns; padding last
    key = group * span + np.where(ok, d - lo, span * 0.999)
    order = np.argsort(key, axis=None, kind="stable")
    g_sorted = group.ravel()[order]
    rx = np.asarray(rx_column, np.int64) * (n_slots + 1) + np.asarray(rx_slot, np.int64)
    first = np.searchsorted(g_sorted, rx, side="left")
    n_kept = np.searchsorted(g_sorted, rx, side="right") - first
    k = np.arange(n_max)
    valid = k[None, :] < np.minimum(n_kept, n_max)[:, None]
    src = order[np.minimum(first[:, None] + k[None, :], order.size - 1)]
    out = {name: v.ravel()[src] for name, v in f.items()}
    # padding: delay +inf, everything else zero
    out = {name: np.where(valid, v, np.inf if name == "delay_s" else 0) for name, v in out.items()}
    out["valid"] = valid
    return Eigenrays(**{name: jnp.asarray(v) for name, v in out.items()})


def column_layout(receiver_range_m, receiver_depth_m, sample_ranges_m=None):
    """Group receivers by range: (column_ranges [J], column_depths [J, M] ascending, padded with +inf,
    rx_column [n], rx_slot [n]). ``M`` is rounded up to a multiple of 8 so calls on chunks of one
    receiver set compile to few shapes. ``sample_ranges_m``: a fixed column set containing every range."""
    r = np.asarray(receiver_range_m, dtype=float).ravel()
    z = np.asarray(receiver_depth_m, dtype=float).ravel()
    if r.shape != z.shape:
        raise ValueError(f"receiver ranges and depths differ in size: {r.size} and {z.size}")
    if np.any(r <= 0):
        raise ValueError("receiver ranges must be > 0 (the source is at range 0)")
    if not np.all(np.isfinite(z)):
        raise ValueError("receiver depths must be finite")
    if sample_ranges_m is None:
        cols, col = np.unique(r, return_inverse=True)
    else:
        cols = np.asarray(sample_ranges_m, dtype=float)
        col = np.searchsorted(cols, r)
        if np.any(col >= len(cols)) or not np.allclose(cols[np.minimum(col, len(cols) - 1)], r, rtol=0, atol=1e-9):
            raise ValueError("sample_ranges_m must contain every receiver range")
    order = np.lexsort((z, col))
    counts = np.bincount(col, minlength=len(cols))
    n_slots = 8 * -(-max(int(counts.max()), 1) // 8)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.empty(r.size, dtype=np.int64)
    slot[order] = np.arange(r.size) - first[col[order]]
    depths = np.full((len(cols), n_slots), np.inf)
    depths[col, slot] = z
    return cols, depths, col, slot


def receiver_arrivals(env: Environment, source_depth_m, receiver_range_m, receiver_depth_m, *, launch_angles_rad,
                      ds_m: float, n_steps: int, n_max: int = 32, order: int = 4, min_boundary_amplitude: float = 0.0,
                      sample_ranges_m=None, ray_chunk: int | None = 256, devices: int | None = None) -> tuple[Eigenrays, jnp.ndarray]:
    """Eigenrays of a list of receivers from one fan (source at range 0).

    Args:
        receiver_range_m [n], receiver_depth_m [n]: receivers (concrete numbers: their distinct ranges
            become the columns at which the fan is sampled exactly).
        launch_angles_rad [n_rays]: the fan (from horizontal, positive down).
        ds_m, n_steps: arc-length step and static step budget (:func:`~acoustix.rays.trace.steps_for`); if
            rays are still travelling when it runs out, the fan is traced again with twice the budget
            (with a warning), twice at most, then an error.
            Receiver ranges cost no steps (dense output), so ``ds_m`` may be long where the sound speed is
            smooth: RK4 with exact events is exact for straight rays.
        n_max: static number of eigenray slots per receiver; the earliest ``n_max`` are kept.
        min_boundary_amplitude: rays whose product of |R| falls below this stop (Bellhop uses 0.005).
        sample_ranges_m: optional fixed, increasing set of ranges containing every receiver range (keeps
            the compiled shape the same across chunks of receivers).
        ray_chunk: rays traced per loop (see :func:`~acoustix.rays.trace.trace_fan`).
        devices: local devices the ray chunks are split over (default all; see :mod:`acoustix.parallel`).

    Returns:
        (:class:`Eigenrays` [n, n_max] sorted by delay, n_found [n]); ``n_found > n_max`` means slots
        were too few and the latest eigenrays were dropped.
    """
    cols, depths, col, slot = column_layout(receiver_range_m, receiver_depth_m, sample_ranges_m)
    launch = jnp.asarray(launch_angles_rad)
    dt = launch.dtype
    depths = jnp.asarray(depths, dt)
    col, slot = jnp.asarray(col, jnp.int32), jnp.asarray(slot, jnp.int32)
    budget = int(n_steps)
    single = np.dtype(dt) != np.float64
    before = None
    for attempt in range(3):
        s, a, start, total, n_cover, unfinished = _fan_columns(
            env, source_depth_m, launch, jnp.asarray(ds_m, dt), jnp.asarray(cols, dt), depths, n_steps=budget, order=order,
            min_boundary_amplitude=min_boundary_amplitude, ray_chunk=ray_chunk, devices=devices)
        if not int(unfinished):
            break
        if single and before is not None and int(unfinished) >= before:
            # twice the budget finished no more rays: they stall (steps and event roots below the resolution
            # of single precision), which no budget cures
            raise AcoustixError(
                f"ray tracer: {int(unfinished)} of {launch.shape[0]} rays stall before {float(cols[-1]):g} m in {np.dtype(dt).name}: "
                f"twice the step budget (n_steps={budget}) finished no more of them; {np.dtype(dt).name} precision is the cause. "
                "Use float64: run.precision = \"float64\" in a config, acoustix.precision.set_precision(\"float64\") in a script")
        before = int(unfinished)
        msg = (f"ray tracer: n_steps={budget} was too small: {int(unfinished)} of {launch.shape[0]} rays had not reached "
               f"{float(cols[-1]):g} m when the budget ran out (each step, boundary hit and sound-speed node uses one)")
        if attempt == 2:
            hint = f"; in {np.dtype(dt).name}, precision may be the cause: use run.precision = \"float64\"" if single else ""
            raise AcoustixError(msg + "; raise n_steps (rays.max_steps in a config) or ds_m" + hint)
        warnings.warn(msg + f"; tracing again with n_steps={2 * budget}", RuntimeWarning, stacklevel=2)
        budget *= 2
    # The entry list is sized to this call's largest column (one small device-to-host read), rounded up
    # so that repeated calls compile to few shapes; beyond M * n_max entries nothing could be kept anyway.
    need = max(int(jnp.max(total)), 1)
    n_entries = min(64 * -(-need // 64) if need <= 1024 else 1 << (need - 1).bit_length(), depths.shape[1] * n_max)
    n_entries = max(n_entries, 1)
    eig, m = _column_entries(env, source_depth_m, launch, s, depths, a, start, total, n_entries=n_entries)
    return _gather_receivers(eig, m, depths.shape[1], col, slot, n_max), jnp.asarray(np.asarray(n_cover)[np.asarray(col), np.asarray(slot)])


def grid_arrivals(env: Environment, source_depth_m, ranges_m, depths_m, **kw) -> tuple[Eigenrays, jnp.ndarray]:
    """:func:`receiver_arrivals` on the grid ``depths_m [n_z] x ranges_m [n_r]``, depth-major (Bellhop's
    order): returns fields ``[n_z * n_r, n_max]`` and n_found ``[n_z * n_r]``."""
    d, rr = np.meshgrid(np.asarray(depths_m, float), np.asarray(ranges_m, float), indexing="ij")
    return receiver_arrivals(env, source_depth_m, rr.ravel(), d.ravel(), **kw)

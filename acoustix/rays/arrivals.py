"""Arrivals for many receivers in one batched call: one fan, sampled exactly at every receiver range.

:func:`receiver_arrivals` traces a single fan and samples every ray exactly at the receivers'
distinct ranges (dense output between the tracer's steps, :func:`~acoustix.rays.trace.trace_sampled`).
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

import math
import warnings
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.cache import persistent_jit
from acoustix.environment import bathymetry as _bathy
from acoustix.environment import ssp as _ssp
from acoustix.environment.environment import Environment
from acoustix.errors import AcoustixError
from acoustix.rays.eigenrays import (Eigenrays, depth_slope, interpolate_brackets, isovelocity_flat, mirror_pairs, mirror_test,
                                     pair_signature, refine_eigenrays, seeded_fan)
from acoustix.rays.trace import RayState, count_sorted, straight_losses, trace_sampled


def _split(s: RayState):
    """Both ends of every adjacent pair: (st0, st1), fields [n_rays-1, ...]."""
    return jax.tree_util.tree_map(lambda f: f[:-1], s), jax.tree_util.tree_map(lambda f: f[1:], s)


def _candidates(env, s: RayState, n_mirror_slots: int):
    """Every candidate bracket of each column, [C, J] with C = P + 2 K (P = n_rays - 1 adjacent pairs,
    K = ``n_mirror_slots``): the adjacent ray pairs with one signature (kind 0, candidate c = pair i), then,
    compacted per column, the pairs that differ by a reflection just before the range, twice: as
    (ray i, ray i+1 mirrored) (kind 1) and (ray i mirrored, ray i+1) (kind 2)
    (:func:`~acoustix.rays.eigenrays.mirror_pairs`). Such pairs are few (a reflection front crossing the
    column), so listing them compactly instead of 3 P candidates a column cuts the scan by two thirds.

    Returns (z0, z1 [C, J] the depths of both ends, valid [C, J], pair [C, J] the ray pair i of each
    candidate, n_mirror [J] the mirrored pairs of each column: more than K means some were not listed).
    """
    st0, st1 = _split(s)  # [P, J]
    n_pairs, n_cols = st0.depth_m.shape
    # the boundary at each column's range (the columns are ranges: [J], not one per ray)
    d, _ = _bathy.depth_at(env.bathymetry, s.range_m[0])
    ok_m, top = mirror_test(st0, st1, _ssp.sound_speed(env.ssp, jnp.zeros((), d.dtype)), _ssp.sound_speed(env.ssp, d))
    k = n_mirror_slots
    col = jnp.broadcast_to(jnp.arange(n_cols, dtype=jnp.int32)[None, :], (n_pairs, n_cols))
    ray = jnp.broadcast_to(jnp.arange(n_pairs, dtype=jnp.int32)[:, None], (n_pairs, n_cols))
    rank = jnp.cumsum(ok_m, axis=0, dtype=jnp.int32) - 1
    slot = jnp.where(ok_m & (rank < k), rank, k)  # k: not listed (dropped by the scatter)
    mpair = jnp.zeros((k, n_cols), jnp.int32).at[slot, col].set(ray, mode="drop")
    n_mirror = jnp.sum(ok_m, axis=0, dtype=jnp.int32)
    mvalid = jnp.arange(k, dtype=jnp.int32)[:, None] < n_mirror[None, :]
    take = lambda f: jnp.take_along_axis(f, mpair, axis=0)  # noqa: E731
    z0m, z1m, topm = take(st0.depth_m), take(st1.depth_m), take(top)
    mirror = lambda z: jnp.where(topm, -z, 2.0 * d - z)  # noqa: E731
    z0 = jnp.concatenate([st0.depth_m, z0m, mirror(z0m)])
    z1 = jnp.concatenate([st1.depth_m, mirror(z1m), z1m])
    valid = jnp.concatenate([pair_signature(s), mvalid, mvalid])
    pair = jnp.concatenate([ray, mpair, mpair])
    return z0, z1, valid, pair, n_mirror


def _candidate_states(env, s: RayState, cand, pair, col):
    """The bracket ends (st0, st1) and ray pair i of candidates ``cand`` (indices into the C list of
    :func:`_candidates`, whose ``pair`` [C, J] it is) in columns ``col``, and each one's kind (0, 1, 2)."""
    n_pairs = s.range_m.shape[0] - 1
    k = (pair.shape[0] - n_pairs) // 2
    kind = (cand >= n_pairs).astype(jnp.int32) + (cand >= n_pairs + k).astype(jnp.int32)
    i = pair[cand, col]
    # (field by field: stacking the samples to gather whole rows copies them all, which costs more than the gathers)
    st0 = jax.tree_util.tree_map(lambda f: f[i, col], s)
    st1 = jax.tree_util.tree_map(lambda f: f[i + 1, col], s)
    _, m0, m1 = mirror_pairs(env, st0, st1)
    pick = lambda use, a, b: jax.tree_util.tree_map(lambda x, y: jnp.where(use, x, y), a, b)  # noqa: E731
    return pick(kind == 2, m0, st0), pick(kind == 1, m1, st1), i, kind


# a stored program: a new process loads it instead of tracing the seeding again
_seeded_fan = persistent_jit(seeded_fan)

# Mirrored pairs listed per column (:func:`_candidates`): a first guess, raised (to a power of two, and
# remembered per fan size in this process) when a column holds more.
_MIRROR_SLOTS_DEFAULT = 64
_MIRROR_SLOTS: dict[int, int] = {}

# the default most receiver_arrivals lets the fan's per-step knot buffers take (bytes, all devices)
MEMORY_BUDGET_BYTES = 1 << 30


def _chunk_for_memory(n_rays: int, ray_chunk, n_steps: int, itemsize: int, devices, memory_budget_bytes: int) -> int:
    """The ray chunk whose knot buffers (every step's state of each ray, ``(n_steps + 1) x 16`` values a
    ray, one chunk at a time on each device) fit ``memory_budget_bytes``: the requested chunk, or the
    largest power of two that fits. Raises AcoustixError when not even one ray fits."""
    per_ray = (n_steps + 1) * (len(RayState.__dataclass_fields__) + 2) * itemsize
    n_dev = jax.local_device_count() if devices is None else max(1, min(int(devices), jax.local_device_count()))
    fit = int(memory_budget_bytes) // (per_ray * n_dev)
    if fit < 1:
        raise AcoustixError(
            f"ray tracer: a step budget of n_steps={n_steps} needs {per_ray * n_dev / 2**20:.0f} MiB of knot memory for one ray per "
            f"device, more than the memory budget of {int(memory_budget_bytes) / 2**20:.0f} MiB; use a longer step ds_m (fewer steps) "
            "or raise memory_budget_bytes")
    want = n_rays if ray_chunk is None else max(1, int(ray_chunk))
    return want if want <= fit else 1 << (fit.bit_length() - 1)


def _fan_columns_impl(env, source_depth_m, launch, ds_m, column_ranges, column_depths, *, n_steps, order, min_boundary_amplitude,
                      ray_chunk, devices, n_mirror_slots, straight=False):
    """Trace the fan, sample it at every column range, and find which receivers each bracket covers.

    Per column, a candidate bracket (an adjacent ray pair (i, i+1) with one bounce signature, or one of
    the two mirrored pairs of a pair that differs by a reflection just before the range,
    :func:`_candidates`) covers the receiver depths in (min z, max z] of its two ends there, found by
    binary search in the column's sorted depths: the cost grows with rays x columns, not rays x
    receivers. Returns (samples [n_rays, J], first covered receiver a [C, J], entry offset start [C, J],
    entries per column total [J], the candidates' ray pairs [C, J], rays still travelling when the budget
    ran out, the most mirrored pairs of a column: above ``n_mirror_slots`` some were not listed),
    C = n_rays - 1 + 2 ``n_mirror_slots``.
    """
    fan = trace_sampled(env, source_depth_m, launch, ds_m, n_steps, column_ranges, stop_range_m=column_ranges[-1],
                        order=order, min_boundary_amplitude=min_boundary_amplitude, ray_chunk=ray_chunk, devices=devices,
                        straight=straight)
    s = fan.samples
    z0, z1, sig, pair, n_mirror = _candidates(env, s, n_mirror_slots)  # [C, J]
    lo, hi = jnp.minimum(z0, z1), jnp.maximum(z0, z1)
    col = jnp.arange(column_depths.shape[0], dtype=jnp.int32)[None, :]
    a = count_sorted(column_depths, lo, rows=col)
    b = count_sorted(column_depths, hi, rows=col)
    cnt = jnp.where(sig, b - a, 0)  # receivers covered by each candidate
    start = jnp.cumsum(cnt, axis=0, dtype=jnp.int32) - cnt
    total = start[-1] + cnt[-1]
    # rays still travelling when the step budget ran out (their later samples are missing)
    unfinished = jnp.sum(fan.final.active & (fan.final.range_m < column_ranges[-1]))
    return s, a, start, total, pair, unfinished, jnp.max(n_mirror)


_FAN_STATIC = ("n_steps", "order", "min_boundary_amplitude", "ray_chunk", "devices", "n_mirror_slots", "straight")
# Two stored programs of one function: XLA:CPU's older fusion emitters (the process default,
# acoustix.cache.request_fast_cpu_compiles) compile a tracer program ~30 % faster, its newer ones run a long
# trace ~30 % faster (Munk's 10001-ray fan on two devices 0.71-0.95 s -> 0.50-0.64 s). A fan whose step
# budget holds more than FAST_RUN_RAY_STEPS ray steps is compiled for its run, a smaller one for its compile.
_fan_columns = persistent_jit(_fan_columns_impl, static_argnames=_FAN_STATIC)
_fan_columns_for_run = persistent_jit(_fan_columns_impl, static_argnames=_FAN_STATIC, compiler_options={"xla_cpu_use_fusion_emitters": True})
FAST_RUN_RAY_STEPS = 1 << 21


@partial(persistent_jit, static_argnames=("n_entries", "newton_iters"))
def _column_entries(env, source_depth_m, launch, s, column_depths, a, start, total, pair, *, n_entries, newton_iters=6):
    """The covered (candidate, receiver) entries of each column, listed candidate by candidate (``n_entries``
    per column, padding marked invalid), each solved for its eigenray on the cubic Hermite interpolant in
    launch angle (``newton_iters`` Newton steps). Returns (Eigenrays [J, E], receiver slot m [J, E], the
    brackets: dict of [J, E] arrays for :func:`_refine_suspects`)."""
    n_cols, n_slots = column_depths.shape
    e = jnp.arange(n_entries, dtype=jnp.int32)
    cand = jnp.maximum(count_sorted(start, jnp.broadcast_to(e, (n_cols, n_entries)), sorted_axis=0) - 1, 0)  # [J, E]
    ok = e[None, :] < total[:, None]
    col = jnp.arange(n_cols)[:, None]
    m = a[cand, col] + e[None, :] - start[cand, col]
    m = jnp.where(ok, m, n_slots)
    zr = jnp.take_along_axis(column_depths, jnp.minimum(m, n_slots - 1), axis=1)
    st0, st1, i, kind = _candidate_states(env, s, cand, pair, col)
    zr = jnp.where(ok, zr, 0.0)
    eig = interpolate_brackets(env, source_depth_m, (launch[i], launch[i + 1]), st0, st1, zr, ok, newton_iters=newton_iters)
    # Brackets where the cubic Hermite may be poor: mirrored pairs, and pairs whose end slopes disagree
    # with each other by more than a fraction of the depth step (a wavefront folding or turning between
    # the two rays, a grazing ray beside them). Their eigenrays are re-solved on real rays.
    dth = launch[i + 1] - launch[i]
    m0, m1 = depth_slope(env, st0) * dth, depth_slope(env, st1) * dth
    dz = st1.depth_m - st0.depth_m
    suspect = ok & ((kind > 0) | (jnp.abs(m1 - m0) > _SLOPE_MISMATCH * jnp.abs(dz)))
    bracket = dict(lo=launch[i], hi=launch[i + 1], n_surface=st0.n_surface, n_bottom=st0.n_bottom, lo_deeper=st0.depth_m > zr,
                   good_lo=kind < 2, depth_m=zr, suspect=suspect)
    return eig, m, bracket


# a pair is re-solved on real rays where its end slopes (m1 - m0) differ by more than this fraction of its depth step
_SLOPE_MISMATCH = 0.05


@partial(jax.jit, static_argnames=("n_steps", "order", "newton_iters"))
def _refine_entries(env, source_depth_m, range_m, br, guess_rad, valid, ds_m, *, n_steps, order, newton_iters):
    """Re-solve bracketed entries [K] on real rays (:func:`~acoustix.rays.eigenrays.refine_eigenrays`, kept in order)."""
    return refine_eigenrays(env, source_depth_m, range_m, br["depth_m"], guess_rad, valid, ds_m=ds_m, n_steps=n_steps,
                            newton_iters=newton_iters, order=order, bracket_rad=(br["lo"], br["hi"]),
                            signature=(br["n_surface"], br["n_bottom"]), lo_deeper=br["lo_deeper"], good_lo=br["good_lo"], sort=False)


def _refine_suspects(env, source_depth_m, cols, eig: Eigenrays, br, ds_m, n_steps, order, newton_iters):
    """Re-solve the suspect entries of ``eig [J, E]`` on real rays, in one batch padded to a power of two
    (few compiled shapes). Returns (Eigenrays, failed [J, E]: suspect entries whose re-solve failed; they
    keep their Hermite solution)."""
    sus = np.asarray(br["suspect"])
    jj, ee = np.nonzero(sus)
    k = jj.size
    if k == 0:
        return eig, np.zeros(sus.shape, bool)
    size = max(64, 1 << (k - 1).bit_length())
    pad = lambda a: np.concatenate([a, np.repeat(a[-1:], size - k, axis=0)])  # noqa: E731
    sel = {name: pad(np.asarray(v)[jj, ee]) for name, v in br.items() if name != "suspect"}
    dt = np.asarray(eig.delay_s).dtype
    rng = pad(np.asarray(cols, dt)[jj])
    valid = np.arange(size) < k
    ref = _refine_entries(env, source_depth_m, jnp.asarray(rng), {n: jnp.asarray(v) for n, v in sel.items()},
                          jnp.asarray(pad(np.asarray(eig.launch_angle_rad)[jj, ee])), jnp.asarray(valid), jnp.asarray(ds_m, dt),
                          n_steps=n_steps, order=order, newton_iters=newton_iters)
    good = np.asarray(ref.valid)[:k]
    out = {}
    for name in Eigenrays.__dataclass_fields__:
        a = np.array(getattr(eig, name))
        a[jj[good], ee[good]] = np.asarray(getattr(ref, name))[:k][good]
        out[name] = a
    failed = np.zeros(sus.shape, bool)
    failed[jj[~good], ee[~good]] = True
    return Eigenrays(**out), failed


def _gather_receivers(eig: Eigenrays, m, n_slots: int, rx_column, rx_slot, n_max: int):
    """Group the entries by receiver, each receiver's sorted by delay, drop copies of one eigenray, and keep
    the earliest ``n_max`` (host-side NumPy: one float64 argsort whatever JAX's precision, far cheaper
    than XLA's CPU sort). Returns (Eigenrays [n, n_max], n_found [n]: eigenrays found before the cut), as
    NumPy arrays (host results: putting them on the device cost more than the sort, and a JAX function
    takes them as they are)."""
    f = {k: np.asarray(getattr(eig, k)) for k in Eigenrays.__dataclass_fields__}
    m = np.asarray(m)
    n_cols, n_entries = m.shape
    ok = f["valid"]
    d = np.where(ok, f["delay_s"], np.nan).astype(np.float64)
    lo = np.nanmin(d) if ok.any() else 0.0
    span = (np.nanmax(d) - lo if ok.any() else 0.0) * 2.0 + 1.0
    # receivers of a column, then columns; invalid entries (padding, failed re-solves) after each column's receivers
    group = np.arange(n_cols)[:, None] * (n_slots + 1) + np.where(ok, m, n_slots)
    key = group * span + np.where(ok, d - lo, span * 0.999)
    order = np.argsort(key, axis=None, kind="stable")
    order = order[ok.ravel()[order]]  # the valid entries, by receiver then delay
    # one physical eigenray found from two brackets (a fan pair and a mirrored pair beside it): the same
    # receiver, signature, delay (1 ns) and launch angle (1e-6 rad) -- the later copy is dropped
    gk = group.ravel()[order]
    same = gk[1:] == gk[:-1]
    for name, tol in (("n_surface", None), ("n_bottom", None), ("n_caustic", None), ("delay_s", 1e-9), ("launch_angle_rad", 1e-6)):
        v = f[name].ravel()[order]
        same &= (v[1:] == v[:-1]) if tol is None else (np.abs(v[1:] - v[:-1]) < tol)
    if same.any():
        keep = np.ones(order.size, bool)
        keep[1:] = ~same
        order, gk = order[keep], gk[keep]
    rx = np.asarray(rx_column, np.int64) * (n_slots + 1) + np.asarray(rx_slot, np.int64)
    first = np.searchsorted(gk, rx, side="left")
    n_kept = np.searchsorted(gk, rx, side="right") - first
    k = np.arange(n_max)
    valid = k[None, :] < np.minimum(n_kept, n_max)[:, None]
    src = order[np.minimum(first[:, None] + k[None, :], max(order.size - 1, 0))] if order.size else np.zeros(valid.shape, np.int64)
    pad = ~valid
    out = {}
    for name, v in f.items():
        if name == "valid":
            continue
        o = v.ravel()[src]
        o[pad] = np.inf if name == "delay_s" else 0  # padding: delay +inf, everything else zero
        out[name] = o
    out["valid"] = valid
    return Eigenrays(**out), n_kept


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


def straight_ray_step(env: Environment, max_range_m: float, ds_m: float, launch_angles_rad, n_steps: int, *,
                      min_boundary_amplitude: float = 0.0) -> tuple[float, int]:
    """The step and step budget of a fan in isovelocity water over a flat bottom (host-side).

    There the rays are straight lines between boundary hits and every tracer step is exact whatever its
    length (the fan is traced ``straight``: :func:`~acoustix.rays.trace.trace_sampled`), so the step
    only sets the cost: it is lengthened to the domain's diagonal (``2 (max_range_m + water depth)``),
    so every step ends at an event (a reflection or the last range; table nodes of one sound speed are
    no events there). The budget is then the events of the ray that has most of them: its boundary hits
    before ``max_range_m`` (its vertical travel ``max_range_m tan|theta|`` over the depth, plus one), or,
    with ``min_boundary_amplitude``, the hit at which its product of |R| drops below that (where the
    tracer stops it: the same angle at every bounce, so the count is closed-form, from the tracer's own
    reflection losses), plus the last range; rounded up to a power of two
    (few compiled shapes), never above ``n_steps``. ``launch_angles_rad``: the fan (or one angle, its
    steepest). Returns ``(ds_m, n_steps)``; the results are those of the given step to rounding (dense
    output between the events is exact for straight rays, as is the Hermite root in launch angle)."""
    depth = float(np.max(np.asarray(env.bathymetry.depth_m)))
    rng = float(max_range_m)
    step = max(float(ds_m), 2.0 * (rng + depth))
    th = np.abs(np.atleast_1d(np.asarray(launch_angles_rad, dtype=float)))
    th = np.minimum(th, 0.5 * np.pi - 1e-9)
    hits = np.floor(rng * np.tan(th) / depth) + 1.0  # boundary hits before the last range (at most)
    if min_boundary_amplitude > 0:
        la = np.asarray(_straight_losses(env, jax.device_put(th)), dtype=float)  # the tracer's own (ln|R|, arg R)
        la_top, la_bot = la[0], la[2]
        hits = np.minimum(hits, _hits_to_stop(la_top, la_bot, math.log(min_boundary_amplitude)))
    need = float(np.max(hits)) + 3.0  # + the last range, slack
    return step, min(int(n_steps), 1 << max(int(need) - 1, 1).bit_length())


# a stored program: the budget of a straight fan reads the losses its tracer stops rays by
_straight_losses = persistent_jit(straight_losses)


def _hits_to_stop(la_top, la_bot, log_min):
    """The boundary hit (1, 2, ...) at which a ray whose hits alternate between the surface and the bottom
    (either first) has its sum of ln|R| first fall below ``log_min`` (inf where it never does): the later
    of the two orders, so a bound for both. After ``2 j`` hits the sum is ``j P`` (``P`` = both losses),
    after ``2 j + 1`` it is ``j P + first``."""
    pair = la_top + la_bot
    ks = []
    for first in (la_top, la_bot):
        with np.errstate(divide="ignore", invalid="ignore"):
            j_odd = np.where(first < log_min, 0.0, np.floor((log_min - first) / pair) + 1.0)
            j_even = np.maximum(np.floor(log_min / pair) + 1.0, 1.0)
        ks.append(np.where(pair < 0, np.minimum(2.0 * j_odd + 1.0, 2.0 * j_even), np.where(first < log_min, 1.0, np.inf)))
    return np.maximum(*ks)


def receiver_arrivals(env: Environment, source_depth_m, receiver_range_m, receiver_depth_m, *, launch_angles_rad,
                      ds_m: float, n_steps: int, n_max: int = 32, order: int = 4, min_boundary_amplitude: float = 0.0,
                      sample_ranges_m=None, ray_chunk: int | None = 256, devices: int | None = None,
                      seed_grazing: bool = True, refine: bool | str = True, memory_budget_bytes: int = MEMORY_BUDGET_BYTES) -> tuple[Eigenrays, jnp.ndarray]:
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
        ray_chunk: rays traced per loop (see :func:`~acoustix.rays.trace.trace_sampled`); lowered (to a
            power of two) where the chunk's knot buffers would exceed ``memory_budget_bytes``.
        devices: local devices the ray chunks are split over (default all; see :mod:`acoustix.parallel`).
        seed_grazing: add rays clustered around the surface- and bottom-grazing launch angles
            (:func:`~acoustix.rays.eigenrays.seeded_fan`, 8 per side of each; not in isovelocity water over
            a flat bottom, which has no grazing rays), so eigenrays beside a
            grazing ray are bracketed; eigenrays just past a reflection are bracketed by mirrored pairs
            (:func:`~acoustix.rays.eigenrays.mirror_pairs`) whatever this setting.
        refine: True (default): re-solve every eigenray on real rays (Newton on the launch angle through
            the tracer, :func:`~acoustix.rays.eigenrays.refine_eigenrays`), so delays are exact to the
            integrator (the Hermite root in launch angle alone was off by up to 0.3 us on steep
            bottom-reflected Munk paths with a 2001-ray fan); ``"suspect"``: only those whose bracket the
            cubic Hermite may resolve poorly (mirrored pairs, pairs whose end slopes disagree: turning,
            folding or grazing rays between them), the rest keep the Hermite root; False: none. Never in
            isovelocity water over a flat bottom, where the rays are straight and the Hermite root exact
            to 1e-10 s.
        memory_budget_bytes: the most the fan's knot buffers may take (all devices together; default
            1 GiB); a step budget that cannot fit even one ray per device is an AcoustixError.

    Returns:
        (:class:`Eigenrays` [n, n_max] sorted by delay, n_found [n]), NumPy arrays (the grouping by
        receiver is host-side); ``n_found > n_max`` means slots were too few and the latest eigenrays
        were dropped.
    """
    cols, depths, col, slot = column_layout(receiver_range_m, receiver_depth_m, sample_ranges_m)
    launch = jnp.asarray(launch_angles_rad)
    plain = isovelocity_flat(env)
    if seed_grazing and not plain:
        launch = _seeded_fan(env, source_depth_m, launch)
    dt = launch.dtype
    depths = jax.device_put(np.asarray(depths, dt))
    budget = int(n_steps)
    if plain:
        ds_m, budget = straight_ray_step(env, float(cols[-1]), ds_m, np.asarray(launch), budget, min_boundary_amplitude=min_boundary_amplitude)
    single = np.dtype(dt) != np.float64
    mirror_slots = _MIRROR_SLOTS.get(launch.shape[0], min(_MIRROR_SLOTS_DEFAULT, launch.shape[0] - 1))
    before = None
    for attempt in range(3):
        chunk = _chunk_for_memory(launch.shape[0], ray_chunk, budget, np.dtype(dt).itemsize, devices, memory_budget_bytes)
        while True:
            fan_columns = _fan_columns_for_run if launch.shape[0] * budget > FAST_RUN_RAY_STEPS else _fan_columns
            s, a, start, total, pair, unfinished, n_mirror = fan_columns(
                env, source_depth_m, launch, np.asarray(ds_m, dt), jax.device_put(np.asarray(cols, dt)), depths, n_steps=budget, order=order,
                min_boundary_amplitude=min_boundary_amplitude, ray_chunk=chunk, devices=devices, n_mirror_slots=mirror_slots,
                straight=plain)
            if int(n_mirror) <= mirror_slots:
                break
            # more mirrored pairs in a column than listed: again with room for all of them (remembered for this fan size)
            mirror_slots = min(1 << (int(n_mirror) - 1).bit_length(), launch.shape[0] - 1)
            _MIRROR_SLOTS[launch.shape[0]] = mirror_slots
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
    need = max(int(np.max(np.asarray(total))), 1)
    n_entries = min(64 * -(-need // 64) if need <= 1024 else 1 << (need - 1).bit_length(), depths.shape[1] * n_max)
    n_entries = max(n_entries, 1)
    # straight rays: z(theta) at a range is tan-shaped, nearly linear over a fan pair, so three Newton steps
    # from the chord's root converge to rounding; elsewhere the root may sit near a turn of z(theta)
    eig, m, br = _column_entries(env, source_depth_m, launch, s, depths, a, start, total, pair, n_entries=n_entries,
                                 newton_iters=3 if plain else 6)
    if refine and not plain:
        if refine != "suspect":
            br = {**br, "suspect": np.asarray(eig.valid)}  # every eigenray, in one batch (one compiled program)
        eig, failed = _refine_suspects(env, source_depth_m, cols, eig, br, ds_m, budget, order, newton_iters=4)
        if refine != "suspect":
            if failed.any():
                # where z(theta) turns fast between the two rays (near a caustic) the Hermite root can be far off:
                # safeguarded Newton (bisection inside the fan pair) with more iterations; an entry that still
                # finds no real ray is no eigenray (a root of the interpolant only) and is dropped
                eig, still = _refine_suspects(env, source_depth_m, cols, eig, {**br, "suspect": failed}, ds_m, budget, order,
                                              newton_iters=24)
                if still.any():
                    eig = Eigenrays(**{**{n: np.asarray(getattr(eig, n)) for n in Eigenrays.__dataclass_fields__},
                                       "valid": np.asarray(eig.valid) & ~still})
    return _gather_receivers(eig, m, depths.shape[1], col, slot, n_max)


def grid_arrivals(env: Environment, source_depth_m, ranges_m, depths_m, **kw) -> tuple[Eigenrays, jnp.ndarray]:
    """:func:`receiver_arrivals` on the grid ``depths_m [n_z] x ranges_m [n_r]``, depth-major (Bellhop's
    order): returns fields ``[n_z * n_r, n_max]`` and n_found ``[n_z * n_r]``."""
    d, rr = np.meshgrid(np.asarray(depths_m, float), np.asarray(ranges_m, float), indexing="ij")
    return receiver_arrivals(env, source_depth_m, rr.ravel(), d.ravel(), **kw)

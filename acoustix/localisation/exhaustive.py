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

**Unsynchronised** (unknown emission time, beyond the thesis): the ray points "at delay d" need the
delays since emission, so :func:`localise_one_unsynchronised` searches the emission time too. The
observed delays become differences to the first arrival, ``d_k - d_0``; every candidate travel time
``tau`` of the first arrival on a grid of ``offset_step_s`` (default one trajectory step, ``2 d_t``)
turns them into delays since emission ``tau + d_k - d_0``, and the synchronised search runs on each.
Neighbouring candidates around the true one all complete (their points move by at most a step along
each ray), so the candidate whose set E' is *tightest* (smallest RMS distance of its members from
their mean) is kept; its emission time is ``d_0 - tau``. The work is the synchronised search times
the number of candidates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from acoustix.environment.ssp import sound_speed
from acoustix.localisation.batching import map_in_batches
from acoustix.rays import trace_fan
from acoustix.rays.trace import initial_state

_static = dict(static=True)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class FanTable:
    """Trajectories of a traced fan, as the exhaustive localiser reads them.

    range_m, depth_m, time_s [n_rays, n_points]: trajectory samples (time non-decreasing along a ray);
    active [n_rays, n_points] bool: the sample was reached; ray_valid [n_rays] bool: False for
    padding rays (fans are padded to one shape so a parameter sweep compiles once);
    launch_angle_rad [n_rays]; velocity_r_m_s, velocity_z_m_s [n_rays, n_points]: the ray's velocity
    ``d(r, z)/dt = c^2 (xi, zeta)`` there (unsynchronised mode).
    """

    range_m: jnp.ndarray
    depth_m: jnp.ndarray
    time_s: jnp.ndarray
    active: jnp.ndarray
    ray_valid: jnp.ndarray
    launch_angle_rad: jnp.ndarray
    velocity_r_m_s: jnp.ndarray
    velocity_z_m_s: jnp.ndarray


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

    fan = trace_fan(env, source_depth_m, launch_angles_rad, ds_m, n_steps, mode="trajectories")
    tr = fan.trajectories
    first = jax.tree_util.tree_map(lambda a: a[:, None], _initial(env, source_depth_m, launch_angles_rad))
    cat = lambda a, b: jnp.concatenate([a, b], axis=1)  # noqa: E731
    n = fan.launch_angle_rad.shape[0]
    valid = jnp.ones(n, bool) if ray_valid is None else jnp.asarray(ray_valid)

    depth = cat(first.depth_m, tr.depth_m)
    c2 = sound_speed(env.ssp, depth) ** 2
    return FanTable(
        range_m=cat(first.range_m, tr.range_m), depth_m=depth,
        time_s=cat(first.time_s, tr.time_s),
        active=cat(jnp.ones((n, 1), bool), tr.active),
        ray_valid=valid, launch_angle_rad=fan.launch_angle_rad,
        velocity_r_m_s=c2 * cat(first.xi, tr.xi), velocity_z_m_s=c2 * cat(first.zeta, tr.zeta),
    )


def _initial(env, source_depth_m, launch_angles_rad):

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
    mirror_separation_m: a second complete set this far from the first is reported as an alternative;
    offset_step_s: spacing of the candidate emission times in unsynchronised mode (None: ``2 d_t``)."""

    intersection_threshold_m: jnp.ndarray | float = 3.0
    delay_threshold_s: jnp.ndarray | float = 1e-3 / 3.0
    mirror_separation_m: jnp.ndarray | float = 10.0
    offset_step_s: jnp.ndarray | float | None = None


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ExhaustiveFix:
    """range_m, depth_m [2]: first complete set's mean point, then the alternative (NaN if none);
    found [2] bool; first_ray [2] int (the ``n`` that completed, -1 if none); n_complete [] int (rays
    ``n`` with a complete set; unsynchronised: candidate emission times with one); converged [] bool
    (= found[0]); ambiguous [] bool (= found[1]); spread_m [2]: RMS distance of the members of each
    set from their mean (NaN if none); emission_s [2]: the emission time of each (0 when
    synchronised, NaN if none)."""

    range_m: jnp.ndarray
    depth_m: jnp.ndarray
    found: jnp.ndarray
    first_ray: jnp.ndarray
    n_complete: jnp.ndarray
    converged: jnp.ndarray
    ambiguous: jnp.ndarray
    spread_m: jnp.ndarray
    emission_s: jnp.ndarray


def _points_at(fan: FanTable, delay_s, d_t):
    """Each ray's first sample within ``d_t`` of ``delay_s``: range, depth [n_rays], ok [n_rays],
    velocity (r, z) [n_rays]."""

    def one(t, r, z, act, vr, vz):
        # first index with t >= d - d_t; it is the stop of "trace until |t - d| < d_t" if t < d + d_t
        i = jnp.searchsorted(t, delay_s - d_t, side="right")
        i = jnp.clip(i, 0, t.shape[0] - 1)
        ok = act[i] & (jnp.abs(t[i] - delay_s) < d_t)
        return r[i], z[i], ok, vr[i], vz[i]

    r, z, ok, vr, vz = jax.vmap(one)(fan.time_s, fan.range_m, fan.depth_m, fan.active, fan.velocity_r_m_s, fan.velocity_z_m_s)
    return r, z, ok & fan.ray_valid, vr, vz


# Rows (candidate rays n) still complete after the second delay are few (the rays passing within x_t
# of the receiver, and of the other crossings of two wavefronts): they are finished in blocks of this
# many, in index order, by a while loop that stops after the last one.
_BLOCK = 32


def localise_one(fan: FanTable, st: ExhaustiveSettings, observed_s, observed_mask=None) -> ExhaustiveFix:
    """Thesis section 7.1 on one set of observed delays.

    Two phases with the sequential algorithm's result: the second delay is matched for every
    candidate ray ``n`` at once (an ``[n_rays, n_rays]`` proximity test); the remaining delays only
    for the candidates that survived it, a block at a time. Every survivor is finished, so
    ``n_complete`` is exact too.

    Args:
        fan: the traced fan (:func:`fan_table`).
        st: thresholds.
        observed_s [n_obs]: delays since emission; taken in increasing order, as received.
        observed_mask [n_obs] bool, optional: False for padding.
    Returns:
        :class:`ExhaustiveFix`.
    """
    return _search(fan, st, observed_s, observed_mask, shift=False)


def _search(fan: FanTable, st: ExhaustiveSettings, observed_s, observed_mask, shift: bool) -> ExhaustiveFix:
    """:func:`localise_one`; with ``shift`` (static) each complete set's estimate is corrected for a
    common time shift ``e`` of its members: member ``j`` lies near ``x + e v_j`` (``v_j`` its ray's
    velocity) when the delays are ``e`` late, so ``(x, e)`` are fitted by least squares, the spread is
    the fit's RMS residual, and ``emission_s`` holds ``e``."""
    observed_s = jnp.asarray(observed_s, dtype=fan.time_s.dtype)
    if observed_mask is None:
        observed_mask = jnp.ones(observed_s.shape, bool)
    observed_mask = observed_mask & jnp.isfinite(observed_s)
    order = jnp.argsort(jnp.where(observed_mask, observed_s, jnp.inf))
    d = jnp.where(observed_mask[order], observed_s[order], 0.0)
    m = observed_mask[order]
    n_obs = d.shape[0]
    n_rays = fan.ray_valid.shape[0]
    out_dtype = fan.range_m.dtype

    pr, pz, ok, vr, vz = jax.vmap(lambda dk: _points_at(fan, dk, st.delay_threshold_s))(d)  # [n_obs, n_rays]
    vr, vz = vr.astype(jnp.float32), vz.astype(jnp.float32)
    # Members are accumulated as offsets from ray n's own point (small numbers), in float32: the
    # n x i proximity tests dominate the cost, and metres in float32 are exact enough for a 3 m test.
    xr0, xz0 = pr[0], pz[0]
    pr, pz = pr.astype(jnp.float32), pz.astype(jnp.float32)
    xr, xz = pr[0], pz[0]  # each candidate n's point at the first delay
    x_t2 = jnp.asarray(st.intersection_threshold_m, jnp.float32) ** 2
    idx = jnp.arange(n_rays, dtype=jnp.int32)

    def first_near(k, rows, taken):
        """For candidate rows ``rows [A]``: the first ray i (index order, not in ``taken [A, *]``)
        whose point at delay k lies within x_t of the row's point. Returns i [A] (n_rays: none)."""
        near = (pr[k][None, :] - xr[rows][:, None]) ** 2 + (pz[k][None, :] - xz[rows][:, None]) ** 2 < x_t2
        cand = near & ok[k][None, :]
        for j in range(taken.shape[1]):
            cand = cand & (idx[None, :] != taken[:, j : j + 1])
        # the first i in index order (a min-reduction vectorises better than argmax)
        return jnp.min(jnp.where(cand, idx[None, :], n_rays), axis=1)

    # Phase 1: delays 0 and 1 for every n.
    alive = ok[0] & m[0]
    if n_obs > 1:
        first1 = first_near(1, idx, idx[:, None])
        alive = alive & ((first1 < n_rays) | ~m[1])
    else:
        first1 = jnp.full(n_rays, n_rays, jnp.int32)
    n_alive = jnp.sum(alive)
    survivors = jnp.nonzero(alive, size=n_rays + _BLOCK, fill_value=n_rays)[0].astype(jnp.int32)

    nan = jnp.asarray(jnp.nan, dtype=out_dtype)
    zero = jnp.zeros((), out_dtype)

    # Phase 2: the remaining delays for the survivors, a block at a time in index order.
    def finish(rows):
        """Complete sets of candidate rows [A]: complete [A], offsets of the mean from the row's
        point (dr, dz) [A], spread [A]."""
        valid_row = rows < n_rays
        rows_c = jnp.minimum(rows, n_rays - 1)
        f1 = first1[rows_c]
        taken = [rows_c]
        use1 = (f1 < n_rays) & m[1] if n_obs > 1 else jnp.zeros(rows.shape, bool)
        f1c = jnp.minimum(f1, n_rays - 1)
        o_r = [jnp.where(use1, pr[1][f1c] - xr[rows_c], 0.0)] if n_obs > 1 else []
        o_z = [jnp.where(use1, pz[1][f1c] - xz[rows_c], 0.0)] if n_obs > 1 else []
        used = [use1] if n_obs > 1 else []
        chosen = [f1c] if n_obs > 1 else []
        if n_obs > 1:
            taken.append(jnp.where(use1, f1c, n_rays))
        complete = valid_row
        for k in range(2, n_obs):
            f = first_near(k, rows_c, jnp.stack(taken, axis=1))
            hit = f < n_rays
            use = hit & m[k]
            fc = jnp.minimum(f, n_rays - 1)
            o_r.append(jnp.where(use, pr[k][fc] - xr[rows_c], 0.0))
            o_z.append(jnp.where(use, pz[k][fc] - xz[rows_c], 0.0))
            used.append(use)
            chosen.append(fc)
            taken.append(jnp.where(use, fc, n_rays))
            complete = complete & (hit | ~m[k])
        count = 1.0 + sum(u.astype(jnp.float32) for u in used)
        zero = jnp.zeros(rows.shape, jnp.float32)
        mr = sum(o_r) / count if o_r else zero
        mz = sum(o_z) / count if o_z else zero
        # members: ray n's own point (offset 0) and the chosen ones
        members = [(jnp.ones(rows.shape, bool), zero, zero, vr[0][rows_c], vz[0][rows_c])]
        members += [(u, a, b, vr[k + 1][c], vz[k + 1][c]) for k, (u, a, b, c) in enumerate(zip(used, o_r, o_z, chosen))]
        e = zero
        if shift:
            wr = sum(jnp.where(u, v, 0.0) for u, _, _, v, _ in members) / count
            wz = sum(jnp.where(u, w, 0.0) for u, _, _, _, w in members) / count
            num = sum(jnp.where(u, (a - mr) * (v - wr) + (b - mz) * (w - wz), 0.0) for u, a, b, v, w in members)
            den = sum(jnp.where(u, (v - wr) ** 2 + (w - wz) ** 2, 0.0) for u, _, _, v, w in members)
            e = jnp.where(den > 0, num / jnp.where(den > 0, den, 1.0), 0.0)
            mr, mz = mr - e * wr, mz - e * wz
        else:
            wr = wz = zero
        # RMS distance of the members from the estimate (minus the fitted shift)
        ss = sum(jnp.where(u, (a - e * (v - wr) - mr) ** 2 + (b - e * (w - wz) - mz) ** 2, 0.0) for u, a, b, v, w in members) \
            if shift else sum(jnp.where(u, (a - mr) ** 2 + (b - mz) ** 2, 0.0) for u, a, b, _, _ in members)
        return complete, mr, mz, jnp.sqrt(ss / count), e

    def cond(c):
        return c[0] * _BLOCK < n_alive

    def body(c):
        b, n_done, found1, best1, found2, best2 = c
        rows = jax.lax.dynamic_slice(survivors, (b * _BLOCK,), (_BLOCK,))
        complete, mr, mz, spread, e = finish(rows)
        rows_c = jnp.minimum(rows, n_rays - 1)
        er = xr0[rows_c] + mr.astype(out_dtype)
        ez = xz0[rows_c] + mz.astype(out_dtype)
        cand = (rows, er, ez, spread.astype(out_dtype), e.astype(out_dtype))
        j1 = jnp.argmax(complete)
        take1 = ~found1 & complete[j1]
        best1 = tuple(jnp.where(take1, a[j1], b_) for a, b_ in zip(cand, best1))
        found1 = found1 | take1
        far = complete & found1 & ((er - best1[1]) ** 2 + (ez - best1[2]) ** 2 > st.mirror_separation_m**2)
        j2 = jnp.argmax(far)
        take2 = ~found2 & far[j2]
        best2 = tuple(jnp.where(take2, a[j2], b_) for a, b_ in zip(cand, best2))
        return (b + 1, n_done + jnp.sum(complete).astype(jnp.int32), found1, best1, found2 | take2, best2)

    none = (jnp.int32(-1), nan, nan, nan, nan)
    init = (jnp.int32(0), jnp.int32(0), jnp.asarray(False), none, jnp.asarray(False), none)
    _, n_complete, found1, best1, found2, best2 = jax.lax.while_loop(cond, body, init)
    del zero
    two = lambda i: jnp.stack([best1[i], best2[i]])  # noqa: E731
    found = jnp.stack([found1, found2])
    return ExhaustiveFix(
        range_m=two(1), depth_m=two(2), found=found, first_ray=two(0).astype(jnp.int32), n_complete=n_complete,
        converged=found1, ambiguous=found2, spread_m=two(3), emission_s=jnp.where(found, two(4), nan),
    )


_ALT_SUPPORT_FRACTION = 0.5


def offset_candidates(max_delay_s: float, offset_step_s: float) -> int:
    """Static number of candidate emission times: first-arrival travel times ``0 .. max_delay_s``
    (how far the fan is traced) in steps of ``offset_step_s``."""
    return int(math.ceil(max_delay_s / offset_step_s)) + 1


def localise_one_unsynchronised(fan: FanTable, st: ExhaustiveSettings, observed_s, observed_mask=None, *, n_offsets: int,
                                offset_batch: int = 16) -> ExhaustiveFix:
    """The exhaustive search with an unknown emission time (see the module docstring).

    Args:
        fan, st: as :func:`localise_one`; ``st.offset_step_s`` spaces the candidates.
        observed_s [n_obs]: delays with an unknown common offset; observed_mask [n_obs] bool.
        n_offsets: static number of candidates (:func:`offset_candidates`).
        offset_batch: static; candidates searched together (memory vs speed).
    Returns:
        :class:`ExhaustiveFix`: the tightest complete set over all candidates, then the tightest one
        farther than ``mirror_separation_m`` from it; ``emission_s`` is each one's emission time.
    """
    observed_s = jnp.asarray(observed_s, dtype=fan.time_s.dtype)
    if observed_mask is None:
        observed_mask = jnp.ones(observed_s.shape, bool)
    observed_mask = observed_mask & jnp.isfinite(observed_s)
    d0 = jnp.min(jnp.where(observed_mask, observed_s, jnp.inf))
    rel = jnp.where(observed_mask, observed_s - d0, 0.0)
    step = 2.0 * st.delay_threshold_s if st.offset_step_s is None else st.offset_step_s
    taus = jnp.arange(n_offsets, dtype=rel.dtype) * step
    fixes = jax.lax.map(lambda tau: _search(fan, st, rel + tau, observed_mask, shift=True), taus, batch_size=min(offset_batch, n_offsets))
    # every complete set of every candidate (each candidate's first one and its alternative)
    found = fixes.found.reshape(-1)
    r, z = fixes.range_m.reshape(-1), fixes.depth_m.reshape(-1)
    spread = jnp.where(found, fixes.spread_m.reshape(-1), jnp.inf)
    ray = fixes.first_ray.reshape(-1)
    # the set's fitted shift e says the delays since emission were tau + e late: t0 = d_0 - tau + e
    emission = d0 - jnp.repeat(taus, 2) + fixes.emission_s.reshape(-1)
    # Support of a set: how many candidates' sets agree with it within x_t. Around the true emission
    # time a run of neighbouring candidates complete and agree; a loose set that completes by chance
    # at a wrong candidate stands nearly alone. The best has the most support (then the tightest fit);
    # an alternative farther than mirror_separation_m needs comparable support (a true mirror image,
    # fig. 7.5, explains the same delays just as well).
    close = ((r[:, None] - r[None, :]) ** 2 + (z[:, None] - z[None, :]) ** 2 < st.intersection_threshold_m**2) & found[None, :]
    support = jnp.where(found, jnp.sum(close, axis=1), 0)
    score = jnp.where(found, support - spread / (1.0 + spread), -1.0)  # support first, then the tighter fit
    k1 = jnp.argmax(score)
    found1 = found[k1]
    far = found & found1 & ((r - r[k1]) ** 2 + (z - z[k1]) ** 2 > st.mirror_separation_m**2)
    far = far & (support >= _ALT_SUPPORT_FRACTION * support[k1])
    k2 = jnp.argmax(jnp.where(far, score, -1.0))
    found2 = far[k2]
    nan = jnp.asarray(jnp.nan, dtype=r.dtype)
    pick = lambda a, fill: jnp.stack([jnp.where(found1, a[k1], fill), jnp.where(found2, a[k2], fill)])  # noqa: E731
    return ExhaustiveFix(
        range_m=pick(r, nan), depth_m=pick(z, nan), found=jnp.stack([found1, found2]), first_ray=pick(ray, -1).astype(jnp.int32),
        n_complete=jnp.sum(fixes.found[:, 0]).astype(jnp.int32), converged=found1, ambiguous=found2,
        spread_m=pick(jnp.where(found, spread, nan), nan), emission_s=pick(emission, nan),
    )


localise_one_jit = jax.jit(localise_one)
localise_one_unsynchronised_jit = jax.jit(localise_one_unsynchronised, static_argnames=("n_offsets", "offset_batch"))


@partial(jax.jit, static_argnames=("batch_size", "n_offsets"))
def localise_batch(fan: FanTable, st: ExhaustiveSettings, observed_s, observed_mask, batch_size: int = 32,
                   n_offsets: int | None = None) -> ExhaustiveFix:
    """Many receivers against one traced fan: ``observed_s``, ``observed_mask`` [n_fixes, n_obs].
    With ``n_offsets`` the delays are unsynchronised (:func:`localise_one_unsynchronised`; each fix
    then batches its candidates, so the fixes go one at a time)."""

    if n_offsets is not None:
        return map_in_batches(lambda o, m: localise_one_unsynchronised(fan, st, o, m, n_offsets=n_offsets), observed_s,
                              observed_mask, 1)
    return map_in_batches(lambda o, m: localise_one(fan, st, o, m), observed_s, observed_mask, batch_size)


"""Eigenrays carried from ping to ping by shooting (thesis 7.4): early-exit traces, a paraxial
launch-angle update and the local travel-time field around the receiver.

A vehicle moves a few metres between pings, so each eigenray's launch angle changes by a fraction of
a degree, predictably. Three things make a ping cost about one trace of its few paths:

* **Early-exit shooting** (:func:`shoot_rays`): the rays are stepped by the tracer's own step
  (:func:`acoustix.rays.trace.step_rays`: exact events, RK4) in a ``lax.while_loop`` that stops once
  every ray has reached the receiver's range (or has more reflections than any kept path may have),
  so a trace costs its longest path's steps, not a static budget.
* **Paraxial launch-angle prediction** (:func:`predicted_guesses`): the eigenray of the last ping ends
  at the old receiver with slope ``dz/dr = tan(alpha)`` along the ray and ``dz/dtheta`` across rays
  (the dynamic-ray ``q``), so the launch angle of the eigenray to the new receiver is
  ``theta + (dz - tan(alpha) dr) / (dz/dtheta)`` to first order in the move. One trace from it
  misses the receiver depth by millimetres; Newton re-traces (``dtheta = -miss / (dz/dtheta)``) only
  while a miss exceeds ``depth_tol_m``.
* **The local travel-time field** (:class:`ReceiverRays`): the last miss is closed, and the delay at
  any nearby point evaluated, by the second-order expansion of the eigenray's travel time about the
  receiver: the gradient is the slowness ``(xi, zeta)`` (Fermat), the Hessian comes from the
  dynamic-ray ``q`` and ``p`` (see :func:`receiver_rays`). Its error is third order: ~1e-13 s for a
  1 cm miss, ~1e-9 s a metre away at a few hundred metres' range.

A warm start cannot see a path that *appears* (a new bounce path, a caustic pair), and loses one that
disappears: a fresh search (:func:`fan_guesses`: a fan, bracketing by
:func:`acoustix.rays.eigenrays.candidate_brackets`, then the same Newton shooting) starts the set, and
:func:`carry_eigenrays` redoes it when a path is lost (and when its caller asks: periodically). Everything is for a range-independent environment (a depth-only sound speed over a flat
bottom: the horizontal slowness of a ray is its launch value, ``cos(theta_0) / c_source``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from acoustix.environment import ssp as _ssp
from acoustix.rays.trace import RayState, initial_state, step_rays

_static = dict(static=True)


def second_order_delays(f, range_m, depth_m):
    """Delays [n] at a nearby point by the second-order expansion of a travel-time field ``f`` about
    ``(f.range_m, f.depth_m)``: delay ``f.delay_s``, slowness ``(f.xi, f.zeta)``, second derivatives
    ``f.t_rr, f.t_rz, f.t_zz`` (unmasked; :class:`ReceiverRays`, the layered model's field)."""
    dr, dz = range_m - f.range_m, depth_m - f.depth_m
    return f.delay_s + f.xi * dr + f.zeta * dz + 0.5 * (f.t_rr * dr**2 + 2.0 * f.t_rz * dr * dz + f.t_zz * dz**2)


def second_order_slowness(f, range_m, depth_m):
    """The gradient ``(d tau/d range, d tau/d depth)`` [n, 2] of :func:`second_order_delays`' expansion
    at a nearby point (unmasked)."""
    dr, dz = range_m - f.range_m, depth_m - f.depth_m
    return jnp.stack([f.xi + f.t_rr * dr + f.t_rz * dz, f.zeta + f.t_rz * dr + f.t_zz * dz], axis=-1)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ReceiverRays:
    """Eigenrays at one receiver with their local travel-time field; fields ``[n]`` unless noted.

    Attributes:
        range_m [], depth_m []: the receiver (range from the source, depth), the expansion point.
        launch_rad: launch angle (from the horizontal, positive down).
        delay_s: travel time to the receiver.
        xi, zeta: horizontal and vertical slowness at the receiver (s/m): the travel time's gradient.
        t_rr, t_rz, t_zz: its second derivatives (s/m^2) in (range, depth).
        dz_dtheta: depth change per radian of launch angle at constant range (m/rad).
        amplitude, phase_rad: pressure amplitude re 1 m and phase (as :class:`~acoustix.rays.eigenrays.Eigenrays`).
        n_surface, n_bottom, n_caustic: counts (int). valid: real paths (bool).
        n_traces []: traces this evaluation took (int; diagnostics).
    """

    range_m: jnp.ndarray
    depth_m: jnp.ndarray
    launch_rad: jnp.ndarray
    delay_s: jnp.ndarray
    xi: jnp.ndarray
    zeta: jnp.ndarray
    t_rr: jnp.ndarray
    t_rz: jnp.ndarray
    t_zz: jnp.ndarray
    dz_dtheta: jnp.ndarray
    amplitude: jnp.ndarray
    phase_rad: jnp.ndarray
    n_surface: jnp.ndarray
    n_bottom: jnp.ndarray
    n_caustic: jnp.ndarray
    valid: jnp.ndarray
    n_traces: jnp.ndarray

    @property
    def n_paths(self) -> int:
        return self.launch_rad.shape[-1]

    def delays(self, range_m, depth_m):
        """Delays [n] at a nearby point by the second-order expansion (0 where not valid), and
        ``valid``. Differentiable (the gradient is that of the expansion)."""
        return jnp.where(self.valid, second_order_delays(self, range_m, depth_m), 0.0), self.valid

    def slowness(self, range_m, depth_m):
        """The expansion's gradient ``(d tau/d range, d tau/d depth)`` [n, 2] at a nearby point."""
        return jnp.where(self.valid[..., None], second_order_slowness(self, range_m, depth_m), 0.0)

    @property
    def arrival_angle_rad(self):
        """Direction of travel at the receiver (from the horizontal, positive down)."""
        return jnp.arctan2(self.zeta, self.xi)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ShootSettings:
    """How eigenrays are shot (all static).

    Attributes:
        max_steps: the step budget of one trace (:func:`acoustix.navigation.rayreuse.reuse_step_budget`);
            a ray that has not reached the receiver's range within it is no eigenray.
        max_bounces: paths with at most this many reflections are kept; a traced ray is stopped once it
            has two more (no kept path's Newton iterate or bracketing neighbour gets there).
        depth_tol_m: Newton re-traces while a valid ray misses the receiver depth by more than this;
            the rest is closed by the local travel-time field (error ~ (miss)^3, 1e-13 s at 5 cm).
        accept_m: a ray that still misses by more than this after ``max_iter`` traces is lost.
        max_iter: traces per evaluation at most (the first one included).
        bracket_rad: Newton iterates of a carried ray stay within this of its predicted angle
            (bisection beyond).
        order: the tracer's Runge-Kutta order (4 or 2).
    """

    max_steps: int = dataclasses.field(default=400, metadata=_static)
    max_bounces: int = dataclasses.field(default=2, metadata=_static)
    depth_tol_m: float = dataclasses.field(default=0.05, metadata=_static)
    accept_m: float = dataclasses.field(default=0.5, metadata=_static)
    max_iter: int = dataclasses.field(default=6, metadata=_static)
    bracket_rad: float = dataclasses.field(default=0.05, metadata=_static)
    order: int = dataclasses.field(default=4, metadata=_static)


def shoot_rays(env, source_depth_m, launch_rad, stop_range_m, ds_m, max_steps: int, max_reflections: int | None = None,
          order: int = 4):
    """Trace rays from the source to ``stop_range_m``, stopping the loop once every ray is done.

    Args:
        env: a range-independent :class:`~acoustix.environment.Environment`; source_depth_m: scalar.
        launch_rad [n]; stop_range_m: scalar or [n] (m from the source); ds_m: the arc-length step.
        max_steps: static cap of the ``while_loop``.
        max_reflections: static; a ray with more reflections than this stops (None: never).
    Returns:
        (:class:`~acoustix.rays.trace.RayState` [n] with ``active`` = reached the range, steps taken []).
        Forward-mode differentiable only (a ``while_loop``).
    """
    st = initial_state(env, source_depth_m, launch_rad)
    dt = st.range_m.dtype
    stop = jnp.broadcast_to(jnp.asarray(stop_range_m, dt), st.range_m.shape)
    ds = jnp.asarray(ds_m, dt)

    def going(s):
        return s.active & (s.range_m < stop)

    def body(c):
        i, s = c
        s = step_rays(env, ds, order, 0.0, stop, s)[0]
        if max_reflections is not None:
            s = dataclasses.replace(s, active=s.active & (s.n_surface + s.n_bottom <= max_reflections))
        return i + 1, s

    n, st = jax.lax.while_loop(lambda c: (c[0] < max_steps) & jnp.any(going(c[1])), body, (jnp.asarray(0), st))
    reached = st.active & (jnp.abs(st.range_m - stop) <= 1e-9 * (1.0 + jnp.abs(stop)))
    return dataclasses.replace(st, active=reached), n


def range_derivatives(env, source_depth_m, launch_rad, st: RayState):
    """Derivatives across the ray family at constant range, from the dynamic-ray ``q``, ``p``.

    With ``alpha`` the ray's direction (``cos alpha = c xi``), ``sigma = (-1)^reflections`` (the ray
    normal flips at each reflection), ``q_t = sigma q`` and ``p_t = sigma p`` the perturbations of
    position and slowness along the wavefront per radian, moving back to the range along the ray
    gives ``dz/dtheta = q_t / cos(alpha)`` and
    ``dzeta/dtheta = p_t cos(alpha) - (c_z q_t / c^2) (sin(alpha) cos(alpha) + tan(alpha))``
    (the slowness' tangential change ``-grad c . dx / c^2`` and its change along the ray,
    ``dzeta/ds = -c_z / c^2``); ``dxi/dtheta = -sin(theta_0) / c_source`` (Snell). The ray-centred
    perturbations ``q``, ``p`` are those of Cerveny (2001), *Seismic Ray Theory*, sec. 4.1.

    Returns:
        dz_dtheta, dzeta_dtheta, dxi_dtheta (shapes of ``st``).
    """
    c, cz, _ = _ssp.evaluate(env.ssp, st.depth_m)
    cosa, sina = c * st.xi, c * st.zeta
    sigma = 1.0 - 2.0 * ((st.n_surface + st.n_bottom) % 2)
    qt, pt = sigma * st.q, sigma * st.p
    dz = qt / cosa
    dzeta = pt * cosa - cz * qt / c**2 * (sina * cosa + sina / cosa)
    dxi = -jnp.sin(launch_rad) / _ssp.sound_speed(env.ssp, jnp.asarray(source_depth_m, st.depth_m.dtype))
    return dz, dzeta, dxi


def receiver_rays(env, source_depth_m, launch_rad, st: RayState, range_m, depth_m, valid, n_traces) -> ReceiverRays:
    """Rays ``st`` at the receiver's range (ending near ``depth_m``) as :class:`ReceiverRays`: the
    miss ``h = depth_m - z`` is closed by the travel time's expansion (``tau + zeta h + t_zz h^2 / 2``,
    ``theta + h / (dz/dtheta)``, the slowness moved by the Hessian), with
    ``t_zz = (dzeta/dtheta) / (dz/dtheta)``, ``t_rz = (dxi/dtheta) / (dz/dtheta)`` and
    ``t_rr = -(zeta / xi) t_rz`` (the eikonal ``xi^2 + zeta^2 = c^-2`` differentiated in range)."""
    from acoustix.rays.eigenrays import amplitude_of, phase_of

    dz, dzeta, dxi = range_derivatives(env, source_depth_m, launch_rad, st)
    ok = valid & (dz != 0)
    dz_s = jnp.where(ok, dz, 1.0)
    t_zz, t_rz = dzeta / dz_s, dxi / dz_s
    h = jnp.where(ok, depth_m - st.depth_m, 0.0)
    xi, zeta = st.xi + t_rz * h, st.zeta + t_zz * h
    z = lambda a: jnp.where(ok, a, 0.0)  # noqa: E731
    return ReceiverRays(
        range_m=jnp.asarray(range_m, st.range_m.dtype), depth_m=jnp.asarray(depth_m, st.range_m.dtype),
        launch_rad=launch_rad + h / dz_s, delay_s=z(st.time_s + st.zeta * h + 0.5 * t_zz * h**2), xi=z(xi), zeta=z(zeta),
        t_rr=z(-zeta / xi * t_rz), t_rz=z(t_rz), t_zz=z(t_zz), dz_dtheta=z(dz),
        amplitude=z(amplitude_of(env, source_depth_m, launch_rad, st)), phase_rad=z(phase_of(st)),
        n_surface=st.n_surface, n_bottom=st.n_bottom, n_caustic=st.n_caustic, valid=ok, n_traces=jnp.asarray(n_traces))


def newton_shoot(env, source_depth_m, theta0, valid, range_m, depth_m, ds_m, settings: ShootSettings, *, lo, hi, anchor,
                 signature):
    """Eigenrays to one receiver by Newton's method on shot rays, from ``theta0 [n]``.

    Each iteration traces every ray once (:func:`shoot_rays`) and moves the launch angle by
    ``-miss / (dz/dtheta)``, kept inside the shrinking bracket ``[lo, hi]`` (bisection otherwise);
    an iterate with another reflection signature than ``signature`` (n_surface, n_bottom) moves the
    bracket end on the far side of ``anchor`` (an angle known to have the signature). The loop ends
    once every valid ray misses the receiver depth by at most ``settings.depth_tol_m``.

    Returns:
        :class:`ReceiverRays` [n] at (range_m, depth_m); ``valid``: the ray reached the range with
        the signature, missing by at most ``settings.accept_m``.
    """
    s = settings
    sig = signature[0] * 4096 + signature[1]

    def done(st, same, f):
        return ~valid | (same & (jnp.abs(f) <= s.depth_tol_m))

    def body(c):
        i, th, lo, hi, st, same, f = c
        # from the second pass on, a Newton (or bisection) step from the last trace
        slope = range_derivatives(env, source_depth_m, th, st)[0]
        below = (f < 0) == (slope > 0)  # th is below the root
        lo = jnp.where(same & below, jnp.maximum(lo, th), lo)
        hi = jnp.where(same & ~below, jnp.minimum(hi, th), hi)
        hi = jnp.where(~same & (th > anchor), jnp.minimum(hi, th), hi)
        lo = jnp.where(~same & (th <= anchor), jnp.maximum(lo, th), lo)
        newton = th - f / jnp.where(slope != 0, slope, 1.0)
        inside = same & (slope != 0) & (newton > lo) & (newton < hi)
        th = jnp.where((i == 0) | done(st, same, f), th, jnp.where(inside, newton, 0.5 * (lo + hi)))
        # the one trace of the loop (one compiled copy of the tracer's step)
        st, _ = shoot_rays(env, source_depth_m, th, range_m, ds_m, s.max_steps, s.max_bounces + 2, s.order)
        same = st.active & (st.n_surface * 4096 + st.n_bottom == sig)
        return i + 1, th, lo, hi, st, same, st.depth_m - depth_m

    theta0 = jnp.asarray(theta0)
    st0 = initial_state(env, source_depth_m, theta0)
    c0 = (jnp.asarray(0), theta0, lo, hi, st0, jnp.zeros(theta0.shape, bool), jnp.zeros_like(theta0))
    n, th, _, _, st, same, f = jax.lax.while_loop(lambda c: (c[0] == 0) | ((c[0] < s.max_iter) & ~jnp.all(done(*c[4:]))), body, c0)
    ok = valid & same & (jnp.abs(f) <= s.accept_m)
    return receiver_rays(env, source_depth_m, th, st, range_m, depth_m, ok, n)


def dedupe_slots(rr: ReceiverRays, angle_tol_rad: float = 1e-7) -> ReceiverRays:
    """Invalidate every slot that repeats an earlier valid slot's eigenray (same signature and launch
    angle within ``angle_tol_rad``): two slots that converged to one path."""
    n = rr.n_paths
    same = ((rr.n_surface[:, None] == rr.n_surface[None, :]) & (rr.n_bottom[:, None] == rr.n_bottom[None, :])
            & (jnp.abs(rr.launch_rad[:, None] - rr.launch_rad[None, :]) < angle_tol_rad) & rr.valid[:, None] & rr.valid[None, :])
    earlier = jnp.arange(n)[None, :] < jnp.arange(n)[:, None]
    dup = jnp.any(same & earlier, axis=1)
    return dataclasses.replace(rr, valid=rr.valid & ~dup)


def sort_slots(rr: ReceiverRays, n_keep: int) -> ReceiverRays:
    """The ``n_keep`` earliest valid slots (by delay), valid first."""
    order = jnp.argsort(jnp.where(rr.valid, rr.delay_s, jnp.inf))[:n_keep]
    return jax.tree_util.tree_map(lambda a: a[order] if a.ndim == 1 else a, rr)


def _pad(a, n: int, fill):
    return jnp.concatenate([a, jnp.full((n - a.shape[0],), fill, a.dtype)]) if n > a.shape[0] else a


def predicted_guesses(prev: ReceiverRays, range_m, depth_m, bracket_rad: float, n: int):
    """Newton's start for ``prev``'s eigenrays at a new receiver: each launch angle predicted
    paraxially, ``theta + (dz - tan(alpha) dr) / (dz/dtheta)``, bracket ``+-bracket_rad`` about it,
    anchor the old angle, the old signature; padded (invalid) to ``n`` slots.

    Returns:
        theta [n], valid [n], (lo [n], hi [n]), anchor [n], (n_surface [n], n_bottom [n]).
    """
    dr, dz = range_m - prev.range_m, depth_m - prev.depth_m
    ok = prev.valid & (prev.dz_dtheta != 0) & (prev.xi != 0)
    pred = prev.launch_rad + jnp.where(ok, (dz - prev.zeta / jnp.where(ok, prev.xi, 1.0) * dr) / jnp.where(ok, prev.dz_dtheta, 1.0), 0.0)
    p = lambda a, fill=0: _pad(a, n, fill)  # noqa: E731
    return (p(pred), p(prev.valid, False), (p(pred - bracket_rad), p(pred + bracket_rad)), p(prev.launch_rad),
            (p(prev.n_surface), p(prev.n_bottom)))


def fan_guesses(env, source_depth_m, fan_rad, range_m, depth_m, ds_m, n: int, settings: ShootSettings, seed_grazing: bool = True):
    """Newton's start for a fresh search at one receiver: the fan ``fan_rad`` (plus rays clustered
    about the grazing angles, :func:`acoustix.rays.eigenrays.seeded_fan`) shot to the receiver's
    range, every bracket (:func:`acoustix.rays.eigenrays.candidate_brackets`: same-signature pairs
    and mirrored pairs) and its Hermite root; the ``n`` earliest with at most
    ``settings.max_bounces`` reflections (as :func:`predicted_guesses`)."""
    from acoustix.rays.eigenrays import candidate_brackets, interpolate_brackets, isovelocity_flat, seeded_fan

    s = settings
    th = jnp.asarray(fan_rad)
    if seed_grazing and not isovelocity_flat(env):
        th = seeded_fan(env, source_depth_m, th)
    st, _ = shoot_rays(env, source_depth_m, th, range_m, ds_m, s.max_steps, s.max_bounces + 1, s.order)
    (a, b), (lo, hi), ok, good_lo = candidate_brackets(env, st, th)
    straddle = ((a.depth_m >= depth_m) != (b.depth_m >= depth_m)) & ok & (a.n_surface + a.n_bottom <= s.max_bounces)
    pre = interpolate_brackets(env, source_depth_m, (lo, hi), a, b, depth_m, straddle)
    idx = jnp.argsort(jnp.where(straddle, pre.delay_s, jnp.inf))[:n]
    if n > idx.shape[0]:
        idx = _pad(idx, n, 0)
    take = lambda x: x[idx]  # noqa: E731
    valid = take(straddle) & (jnp.arange(n) < lo.shape[0])
    return (take(pre.launch_angle_rad), valid, (take(lo), take(hi)), jnp.where(take(good_lo), take(lo), take(hi)),
            (take(a.n_surface), take(a.n_bottom)))


def carry_eigenrays(env, source_depth_m, fan_rad, prev: ReceiverRays, range_m, depth_m, ds_m, n_keep: int, settings: ShootSettings,
                    search):
    """The eigenrays at a receiver (range from the source, depth): ``prev``'s moved there
    (:func:`predicted_guesses`, usually one trace), or a fresh search (:func:`fan_guesses`) when
    ``search`` is true or when a carried path was lost (its shot missed, took another signature, or
    merged with another path). One :func:`newton_shoot` of ``2 n_keep`` slots serves both (a
    ``while_loop`` of at most two attempts, the fan in a ``lax.cond``), so the tracer's step is
    compiled twice, not once per branch.

    Returns:
        (:class:`ReceiverRays` [n_keep], the n_keep earliest distinct eigenrays sorted by delay;
        fresh [] bool: a fan search was made).
    """
    n = 2 * n_keep
    n_prev = jnp.sum(prev.valid)
    search = jnp.asarray(search, bool)

    def attempt(c):
        k, use_fan, _ = c
        guess = jax.lax.cond(use_fan, lambda: fan_guesses(env, source_depth_m, fan_rad, range_m, depth_m, ds_m, n, settings),
                             lambda: predicted_guesses(prev, range_m, depth_m, settings.bracket_rad, n))
        th, valid, (lo, hi), anchor, sig = guess
        rr = sort_slots(dedupe_slots(newton_shoot(env, source_depth_m, th, valid, range_m, depth_m, ds_m, settings, lo=lo, hi=hi,
                                                  anchor=anchor, signature=sig)), n_keep)
        again = ~use_fan & (jnp.sum(rr.valid) < n_prev)
        return k + 1, use_fan | again, rr

    rr0 = receiver_rays(env, source_depth_m, jnp.zeros(n_keep), initial_state(env, source_depth_m, jnp.zeros(n_keep)), range_m, depth_m,
                        jnp.zeros(n_keep, bool), 0)
    _, fresh, rr = jax.lax.while_loop(lambda c: (c[0] == 0) | ((c[0] == 1) & c[1] & ~search), attempt,
                                      (jnp.asarray(0), search, rr0))
    return rr, fresh


def empty_rays(env, source_depth_m, n_keep: int) -> ReceiverRays:
    """:class:`ReceiverRays` [n_keep] with no valid path (a start that makes the next step search)."""
    z = jnp.zeros(n_keep)
    return receiver_rays(env, source_depth_m, z, initial_state(env, source_depth_m, z), 0.0, 0.0, jnp.zeros(n_keep, bool), 0)


def step_budget(max_range_m: float, water_depth_m: float, ds_m: float, max_bounces: int, c_ratio: float = 1.0,
                n_ssp_nodes: int = 0, margin: float = 1.1) -> int:
    """A static step budget for eigenrays with at most ``max_bounces`` reflections out to
    ``max_range_m``: such a path is no longer than ``sqrt(R^2 + ((B + 1) D)^2)`` in isovelocity water
    (unfolded by its images), times ``c_ratio`` (c_max / c_min) and ``margin`` for refraction; one step
    per reflection and two per crossing of each interior sound-speed node per leg. Early exit makes
    a trace cost its own path, so the budget is only a cap."""
    path = math.hypot(max_range_m, (max_bounces + 1) * water_depth_m) * c_ratio * margin
    return int(math.ceil(path / ds_m + (max_bounces + 1) * (1 + 2 * n_ssp_nodes) + 2))


__all__ = ["ReceiverRays", "ShootSettings", "carry_eigenrays", "dedupe_slots", "empty_rays", "fan_guesses", "newton_shoot",
           "predicted_guesses", "range_derivatives", "receiver_rays", "second_order_delays", "shoot_rays", "sort_slots", "step_budget"]

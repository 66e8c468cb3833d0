"""Eigenrays: rays that reach a receiver, found by bracketing and refined by a root solve.

Two ways, as the issue and the thesis (ch. 6, sec. 9.2) describe:

* **Bracketing and refinement** (:func:`eigenrays`, :func:`refine_eigenrays`, and the batched
  :func:`~acoustix.rays.arrivals.receiver_arrivals`): two adjacent rays of a fan with the same bounce
  signature (surface, bottom and caustic counts) whose depths at the receiver's range straddle the
  receiver depth bracket one eigenray. Its launch angle is the root of ``z(theta) - z_rx`` at that
  range: first on the cubic Hermite interpolant in launch angle between the two rays (whose slopes
  ``dz/dtheta = sigma q / cos(theta_rx)`` come from the dynamic-ray ``q``; ``sigma = (-1)^reflections``),
  then, in :func:`refine_eigenrays`, by Newton's method on re-traced rays. Gradients of the refined
  eigenray (delay, angles, amplitude) with respect to the receiver position, source depth and
  environment use the implicit-function theorem (a ``custom_jvp``) -- never differentiation through
  the bracketing search.
* **Completeness where signatures change.** Adjacent rays with different signatures bracket nothing,
  so two things close those gaps. (1) A ray that grazes the surface or the bottom separates rays that
  reflect there from rays that turn first, at every range; its launch angle follows from Snell's law
  (:func:`critical_launch_angles`), and the fan gets rays clustered geometrically on both sides of it
  (:func:`seeded_fan`), leaving a gap of ~1e-9 rad; so does a ray grazing a local maximum of a
  sound-speed table (a mixed-layer base), where the fan's depth at a range jumps between two ray
  families. (2) A reflection just before the receiver range
  separates a ray still heading into the boundary from one that has left it; the eigenrays of each
  signature lie between the one ray and the other mirrored back through the boundary
  (:func:`mirror_pairs`). Copies of one eigenray found twice are dropped (:func:`dedupe`).
* **Receive radius** (:func:`receive_radius_eigenrays`, thesis ch. 6): a ray that passes within
  ``radius_m`` of the receiver is an eigenray (the thesis's simulator; duplicates are possible).

Results are fixed-size, padded :class:`Eigenrays` with a ``valid`` mask, sorted by delay (valid first).
"""

from __future__ import annotations

import math

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp

from acoustix.environment import bathymetry as _bathy
from acoustix.environment import ssp as _ssp
from acoustix.environment.environment import Environment
from acoustix.rays.trace import RayState, straight_rays, trace_final


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Eigenrays:
    """Eigenrays of one or many receivers; every field has shape ``[..., n_max]`` (padded).

    delay_s: travel time. amplitude: |A| of the pressure relative to 1 m from the source (spreading,
    boundary and absorption losses; a direct free-field path gives 1/R). phase_rad: arg A
    (reflection phases plus ``pi/2`` per caustic), for ``p = sum |A| exp(i phase) exp(-i omega delay)``.
    launch_angle_rad, arrival_angle_rad: from the horizontal, positive down (arrival: direction of
    travel at the receiver). n_surface, n_bottom, n_caustic: counts. path_length_m: arc length.
    valid: real entries (the rest is padding, with delay +inf).
    """

    delay_s: jnp.ndarray
    amplitude: jnp.ndarray
    phase_rad: jnp.ndarray
    launch_angle_rad: jnp.ndarray
    arrival_angle_rad: jnp.ndarray
    n_surface: jnp.ndarray
    n_bottom: jnp.ndarray
    n_caustic: jnp.ndarray
    path_length_m: jnp.ndarray
    valid: jnp.ndarray

    @property
    def complex_amplitude(self):
        """``amplitude * exp(i phase)`` (0 for padding)."""
        return jnp.where(self.valid, self.amplitude * jnp.exp(1j * self.phase_rad), 0.0)


def amplitude_of(env: Environment, source_depth_m, launch_angle_rad, st: RayState):
    """|A| of rays in state ``st`` (point source, cylindrical geometry; Jensen et al. 2011 eq. 3.64):

    ``|A| = prod|R| sqrt(c_rx cos(theta_0) / (c_src r |q|)) 10^(-alpha L / 20000)``.
    """
    c_s = _ssp.sound_speed(env.ssp, source_depth_m)
    c_r = _ssp.sound_speed(env.ssp, st.depth_m)
    spread = jnp.sqrt(jnp.abs(c_r * jnp.cos(launch_angle_rad) / (c_s * st.range_m * st.q)))
    # prod|R| and the absorption in one exp (a power of ten is an exp and a log of its own)
    return jnp.exp(st.log_amp - (env.absorption_db_per_km * (math.log(10.0) / 20000.0)) * st.length_m) * spread


def phase_of(st: RayState):
    """Reflection phases plus pi/2 per caustic (Bellhop's convention)."""
    return st.phase_rad + 0.5 * jnp.pi * st.n_caustic


def depth_slope(env: Environment, st: RayState):
    """dz/dtheta_0 at constant range: ``sigma q / cos(theta)``, sigma = (-1)^(reflections)."""
    c = _ssp.sound_speed(env.ssp, st.depth_m)
    sigma = 1.0 - 2.0 * ((st.n_surface + st.n_bottom) % 2)
    return sigma * st.q / (c * st.xi)


def _hermite_root(z0, z1, m0, m1, target, iters=6):
    """u in [0, 1] with H(u) = target for the cubic Hermite H(0)=z0, H(1)=z1, H'(0)=m0, H'(1)=m1.

    Newton's iterations are a compiled loop, not unrolled: unrolled, XLA fuses the whole chain into
    every consumer of the root (each eigenray field), computing it once per field."""
    denom = z1 - z0
    u = jnp.clip(jnp.where(denom != 0, (target - z0) / jnp.where(denom != 0, denom, 1.0), 0.5), 0.0, 1.0)

    def newton(_, u):
        u2, u3 = u * u, u * u * u
        h = (2 * u3 - 3 * u2 + 1) * z0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * z1 + (u3 - u2) * m1
        dh = (6 * u2 - 6 * u) * z0 + (3 * u2 - 4 * u + 1) * m0 + (-6 * u2 + 6 * u) * z1 + (3 * u2 - 2 * u) * m1
        return jnp.clip(u - jnp.where(dh != 0, (h - target) / jnp.where(dh != 0, dh, 1.0), 0.0), 0.0, 1.0)

    return jax.lax.fori_loop(0, iters, newton, u)


def _hermite_eval(u, y0, y1, m0, m1):
    u2, u3 = u * u, u * u * u
    return (2 * u3 - 3 * u2 + 1) * y0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * y1 + (u3 - u2) * m1


def pair_signature(st: RayState):
    """[n_rays-1, ...]: adjacent rays share surface, bottom and caustic counts and both reached the range."""
    return (
        (st.n_surface[:-1] == st.n_surface[1:]) & (st.n_bottom[:-1] == st.n_bottom[1:])
        & (st.n_caustic[:-1] == st.n_caustic[1:]) & st.active[:-1] & st.active[1:]
    )


# Interior sound-speed nodes whose grazing rays are seeded (the nearest to the source): see critical_launch_angles.
NODE_GRAZING_SLOTS = 2


def critical_launch_angles(env: Environment, source_depth_m):
    """Launch angles [4 + 2 NODE_GRAZING_SLOTS] (rad, from horizontal, + down) where the fan's ray
    families split, by Snell's ``cos(theta) = c_source / c``:

    * the rays that graze the surface and the bottom (at the source's range): a ray launched a hair
      steeper reflects and one a hair shallower turns first, so the bounce signature changes there at
      every range;
    * the rays that graze an interior node of a sound-speed table at a local maximum of c(z) (reached
      from the side where c rises towards it; e.g. the base of a surface mixed layer): a hair shallower
      the ray turns back before the node, a hair steeper it crosses into water where c falls and
      refracts away, so the receiver depth of a fan ray jumps there at every range beyond -- adjacent
      fan rays either side bracket nothing real, and the eigenrays close to the grazing ray on both
      sides are lost without rays clustered there. The ``NODE_GRAZING_SLOTS`` such nodes nearest the
      source depth.

    Both signs of each. 0 where there is no such ray (the boundary or node is not faster than the
    source, or no such node). No derivative."""
    sg = jax.lax.stop_gradient
    zs = sg(jnp.asarray(source_depth_m))
    d0, _ = _bathy.depth_at(env.bathymetry, jnp.zeros((), zs.dtype))
    cs = sg(_ssp.sound_speed(env.ssp, zs))
    cb = sg(_ssp.sound_speed(env.ssp, jnp.stack([jnp.zeros_like(zs), sg(d0)])))
    if env.ssp.kind != "munk" and env.ssp.depth_m.shape[0] >= 3:
        z = sg(env.ssp.depth_m)
        c = sg(_ssp.sound_speed(env.ssp, z))
        up, mid, dn = c[:-2], c[1:-1], c[2:]
        peak = ((mid > up) & (dn <= mid)) | ((mid > dn) & (up <= mid))
        peak = peak & (mid > cs) & (z[1:-1] > 0) & (z[1:-1] < sg(d0))
        k = min(NODE_GRAZING_SLOTS, int(mid.shape[0]))
        _, pick = jax.lax.top_k(jnp.where(peak, -jnp.abs(z[1:-1] - zs), -jnp.inf), k)
        c_node = jnp.where(peak[pick], mid[pick], 0.0)
        if k < NODE_GRAZING_SLOTS:
            c_node = jnp.concatenate([c_node, jnp.zeros(NODE_GRAZING_SLOTS - k, c_node.dtype)])
        cb = jnp.concatenate([cb, c_node])
    else:
        cb = jnp.concatenate([cb, jnp.zeros(NODE_GRAZING_SLOTS, cb.dtype)])
    ratio = cs / jnp.where(cb > 0, cb, jnp.inf)
    ok = (ratio < 1.0) & (cb > 0)
    a = jnp.where(ok, jnp.arccos(jnp.where(ok, ratio, 0.5)), 0.0)
    return jnp.concatenate([a, -a])


def isovelocity_flat(env: Environment) -> bool:
    """Constant sound speed over a flat bottom (concrete values; False when traced): no ray grazes a
    boundary and the rays are straight, so neither grazing seeds nor re-solving add anything there."""
    return straight_rays(env) is True


def seeded_fan(env: Environment, source_depth_m, launch_angles_rad, n_per_side: int = 8, width_rad: float = 1e-3,
               ratio: float = 8.0):
    """The fan ``launch_angles_rad [n]`` plus rays clustered geometrically on both sides of each grazing
    angle (:func:`critical_launch_angles`): ``theta_c +- width ratio^-k``, k < ``n_per_side``, kept inside
    the fan's span; sorted, ``[n + 4 (2 + NODE_GRAZING_SLOTS) n_per_side]`` (a static shape).

    Adjacent fan rays either side of a grazing ray differ in signature, so nothing between them is
    bracketed; the cluster leaves only a sliver (below ``width ratio^(1-n_per_side)`` rad, about 2e-9 rad
    by default) around the tracer's own grazing angle unbracketed, whatever its small integration error.
    """
    th = jnp.asarray(launch_angles_rad)
    crit = critical_launch_angles(env, source_depth_m).astype(th.dtype)
    off = width_rad * ratio ** -jnp.arange(n_per_side, dtype=th.dtype)
    seeds = (crit[:, None, None] + jnp.asarray([-1.0, 1.0], th.dtype)[None, :, None] * off[None, None, :]).ravel()
    seeds = jnp.clip(seeds, jnp.min(th), jnp.max(th))
    return jnp.sort(jnp.concatenate([th, jax.lax.stop_gradient(seeds)]))


def _mirror_state(st: RayState, partner: RayState, top, bottom_depth_m):
    """The virtual continuation of ray ``st`` mirrored in the surface (``top``) or the local bottom
    (flat there, at ``bottom_depth_m``): depth and vertical slowness mirrored, bounce counts, boundary
    loss and phase taken from ``partner`` (the adjacent ray with the signature the virtual ray stands in for)."""
    return RayState(
        range_m=st.range_m, depth_m=jnp.where(top, -st.depth_m, 2.0 * bottom_depth_m - st.depth_m), xi=st.xi, zeta=-st.zeta,
        time_s=st.time_s, q=st.q, p=st.p, length_m=st.length_m, n_surface=partner.n_surface, n_bottom=partner.n_bottom,
        n_caustic=st.n_caustic, log_amp=partner.log_amp, phase_rad=partner.phase_rad, active=st.active & partner.active)


def mirror_test(st0: RayState, st1: RayState, c_top, c_bottom):
    """(ok, top) of :func:`mirror_pairs`, given the sound speed at the surface and at the bottom there."""
    d_s = st1.n_surface - st0.n_surface
    d_b = st1.n_bottom - st0.n_bottom
    one = (jnp.abs(d_s) + jnp.abs(d_b) == 1) & (st0.n_caustic == st1.n_caustic) & st0.active & st1.active
    top = d_s != 0
    more = jnp.where(top, d_s, d_b) > 0  # ray 1 has the extra reflection (ray 1 is X)
    toward = lambda zeta: jnp.where(top, -zeta, zeta)  # noqa: E731  heading into the boundary (> 0)
    z_y, z_x = jnp.where(more, st0.zeta, st1.zeta), jnp.where(more, st1.zeta, st0.zeta)
    xi_y = jnp.where(more, st0.xi, st1.xi)
    c_b = jnp.where(top, c_top, c_bottom)
    # Y heads into the boundary and can reach it (Snell: xi c_boundary < 1; a ray that turns first, beside a
    # grazing one, is no such pair), X has left it; a ray turning at the range (|zeta| ~ 0) is neither
    tiny = 1e-6 / c_b
    ok = one & (toward(z_y) > tiny) & (toward(z_x) < -tiny) & (xi_y * c_b < 1.0)
    return ok, top


def mirror_pairs(env: Environment, st0: RayState, st1: RayState):
    """Adjacent rays whose signatures differ by one reflection that happened just before the range.

    One ray (Y) still heads toward a boundary, the other (X) has just left it: the eigenrays between them
    of Y's signature lie between Y and the virtual continuation of X mirrored back through the boundary,
    those of X's signature between the mirror of Y and X. Returns (ok [...], m0, m1): m0 is ray 0
    mirrored with ray 1's signature, m1 ray 1 mirrored with ray 0's; the virtual pairs are (st0, m1) and
    (m0, st1), valid where ``ok``.
    """
    d, _ = _bathy.depth_at(env.bathymetry, st0.range_m)
    c_top = _ssp.sound_speed(env.ssp, jnp.zeros((), d.dtype))
    ok, top = mirror_test(st0, st1, c_top, _ssp.sound_speed(env.ssp, d))
    return ok, _mirror_state(st0, st1, top, d), _mirror_state(st1, st0, top, d)


def interpolate_brackets(env: Environment, source_depth_m, launch_rad, st0: RayState, st1: RayState, receiver_depth_m, valid,
                         newton_iters: int = 6):
    """Eigenrays from bracketing pairs by the root of the Hermite interpolant in launch angle.

    st0, st1: states of rays i and i+1 at the receiver range (any shape ``[...]``); launch_rad: (theta_i,
    theta_i+1); ``newton_iters`` (static): Newton steps from the chord's root (the error squares each step).
    Returns :class:`Eigenrays` of shape ``[...]`` (unsorted).
    """
    th0, th1 = launch_rad
    dth = th1 - th0
    m0 = depth_slope(env, st0) * dth
    m1 = depth_slope(env, st1) * dth
    u = _hermite_root(st0.depth_m, st1.depth_m, m0, m1, receiver_depth_m, iters=newton_iters)
    # dt/dtheta = zeta dz/dtheta along a constant range (the travel-time gradient is the slowness)
    t = _hermite_eval(u, st0.time_s, st1.time_s, st0.zeta * m0, st1.zeta * m1)
    lin = lambda a, b: a + u * (b - a)  # noqa: E731
    theta = lin(th0, th1)
    st = RayState(
        range_m=st0.range_m, depth_m=jnp.broadcast_to(receiver_depth_m, u.shape), xi=lin(st0.xi, st1.xi), zeta=lin(st0.zeta, st1.zeta),
        time_s=t, q=lin(st0.q, st1.q), p=lin(st0.p, st1.p), length_m=lin(st0.length_m, st1.length_m),
        n_surface=st0.n_surface, n_bottom=st0.n_bottom, n_caustic=st0.n_caustic,
        log_amp=lin(st0.log_amp, st1.log_amp), phase_rad=lin(st0.phase_rad, st1.phase_rad), active=valid,
    )
    return _to_eigenrays(env, source_depth_m, theta, st, valid)


def _to_eigenrays(env, source_depth_m, theta, st: RayState, valid) -> Eigenrays:
    inf = jnp.asarray(jnp.inf, st.time_s.dtype)
    return Eigenrays(
        delay_s=jnp.where(valid, st.time_s, inf),
        amplitude=jnp.where(valid, amplitude_of(env, source_depth_m, theta, st), 0.0),
        phase_rad=jnp.where(valid, phase_of(st), 0.0),
        launch_angle_rad=theta,
        arrival_angle_rad=jnp.arctan2(st.zeta, st.xi),
        n_surface=st.n_surface,
        n_bottom=st.n_bottom,
        n_caustic=st.n_caustic,
        path_length_m=st.length_m,
        valid=valid,
    )


def sort_by_delay(e: Eigenrays) -> Eigenrays:
    """Sort the last axis by delay (padding, delay +inf, last)."""
    order = jnp.argsort(jnp.where(e.valid, e.delay_s, jnp.inf), axis=-1)
    return jax.tree_util.tree_map(lambda a: jnp.take_along_axis(a, order, axis=-1), e)


def _shoot(env, source_depth_m, receiver_range_m, theta, ds_m, n_steps: int, order: int, early_exit: bool = False) -> RayState:
    """Rays at launch angles ``theta`` [n] traced to exactly ``receiver_range_m`` (a checkpointed scan, so
    reverse mode works; ``early_exit``: a loop that ends when every ray is there, for undifferentiated
    iterations)."""
    return trace_final(env, source_depth_m, theta, ds_m, n_steps, stop_range_m=receiver_range_m, order=order,
                       early_exit=early_exit).final


def _float_leaf(a) -> bool:
    return jnp.issubdtype(jnp.asarray(a).dtype, jnp.inexact)


@partial(jax.custom_jvp, nondiff_argnums=(6, 7))
def _eigenray_at(env, source_depth_m, receiver_range_m, receiver_depth_m, theta, ds_m, n_steps, order):
    """(theta, RayState at the receiver range) for launch angles ``theta`` that are roots of
    ``z(theta) = receiver_depth_m``; the root's sensitivity is the implicit-function theorem's."""
    # the primal alone is never differentiated (the rule below is), so it may stop once every ray is there
    return theta, _shoot(env, source_depth_m, receiver_range_m, theta, ds_m, n_steps, order, early_exit=True)


@_eigenray_at.defjvp
def _eigenray_at_jvp(n_steps, order, primals, tangents):
    """Implicit-function theorem: with ``z(theta, p) = z_rx`` held, ``dtheta = (dz_rx - dz/dp dp) / (dz/dtheta)``
    and every field moves by ``dF/dp dp + dF/dtheta dtheta``. Two forward derivatives of one traced ray
    (w.r.t. the parameters at the fixed root, and w.r.t. the launch angle); for the delay this is
    Fermat's ``dT = dT/dp dp - zeta (dz/dp dp - dz_rx)`` (the travel-time gradient is the slowness)."""
    env, zs, rr, zr, theta, ds = primals
    denv, dzs, drr, dzr, _, _ = tangents
    theta = jax.lax.stop_gradient(theta)
    shoot_p = lambda e, s, r: _shoot(e, s, r, theta, ds, n_steps, order)  # noqa: E731
    st, dst_p = jax.jvp(shoot_p, (env, zs, rr), (denv, dzs, drr))
    _, dst_th = jax.jvp(lambda th: _shoot(env, zs, rr, th, ds, n_steps, order), (theta,), (jnp.ones_like(theta),))
    slope = dst_th.depth_m
    dtheta = (dzr - dst_p.depth_m) / jnp.where(slope != 0, slope, 1.0)
    comb = lambda a, da, dt: da + dt * dtheta if _float_leaf(a) else da  # noqa: E731
    dst = jax.tree_util.tree_map(comb, st, dst_p, dst_th)
    return (theta, st), (dtheta, dst)


def dedupe(e: Eigenrays, delay_tol_s: float = 1e-9, angle_tol_rad: float = 1e-7) -> Eigenrays:
    """Drop copies of one eigenray (found from two brackets): entries of a delay-sorted
    :class:`Eigenrays` with the previous one's signature, delay (``delay_tol_s``) and launch angle
    (``angle_tol_rad``) become padding; the result is sorted again."""
    same = lambda a: a[..., 1:] == a[..., :-1]  # noqa: E731
    close = lambda a, tol: jnp.abs(a[..., 1:] - a[..., :-1]) < tol  # noqa: E731
    dup = (e.valid[..., 1:] & e.valid[..., :-1] & same(e.n_surface) & same(e.n_bottom) & same(e.n_caustic)
           & close(jnp.where(e.valid, e.delay_s, 0.0), delay_tol_s) & close(e.launch_angle_rad, angle_tol_rad))
    dup = jnp.concatenate([jnp.zeros(dup.shape[:-1] + (1,), bool), dup], axis=-1)
    valid = e.valid & ~dup
    inf = jnp.asarray(jnp.inf, e.delay_s.dtype)
    e = Eigenrays(**{**{k: getattr(e, k) for k in Eigenrays.__dataclass_fields__}, "valid": valid,
                     "delay_s": jnp.where(valid, e.delay_s, inf), "amplitude": jnp.where(valid, e.amplitude, 0.0)})
    return sort_by_delay(e)


def refine_eigenrays(env: Environment, source_depth_m, receiver_range_m, receiver_depth_m, launch_guess_rad, valid,
                     *, ds_m: float, n_steps: int, newton_iters: int = 4, order: int = 4, depth_tol_m: float = 1e-3,
                     bracket_rad=None, signature=None, lo_deeper=None, good_lo=None, sort: bool = True) -> Eigenrays:
    """Newton-refine eigenray launch angles by re-tracing; gradients by the implicit-function theorem.

    Args:
        env, source_depth_m: the environment and source depth (scalar).
        receiver_range_m, receiver_depth_m: one receiver (scalars), or one per entry ([n_max]).
        launch_guess_rad [n_max]: starting launch angles (e.g. from bracketing); valid [n_max] bool.
        ds_m, n_steps: tracer step and static step budget (enough to reach the receiver range).
        newton_iters: static number of Newton iterations (one compiled loop; quadratic convergence
            from a bracket guess).
        depth_tol_m: an entry is valid only if the refined ray ends within this of the receiver depth
            with the signature it targets.
        bracket_rad: optional (lo [n_max], hi [n_max]) launch angles known to bracket each root (the
            fan pair); a Newton step that leaves the bracket is replaced by bisection. Default: the
            guess +- 0.05 rad.
        signature: optional (n_surface [n_max], n_bottom [n_max]) each entry targets (default: the
            guess ray's own). lo_deeper [n_max]: the bracket's low end lies below the receiver depth
            (default: judged from the guess ray's slope). good_lo [n_max]: the target signature lies
            at the bracket's low end (True) or high end, for brackets across a signature change (a
            mirrored pair): an iterate with another signature then moves that end of the bracket.
        sort: static; False keeps the entries in their given order (no sort, no :func:`dedupe`).

    Returns:
        :class:`Eigenrays` [n_max], sorted by delay, copies of one eigenray dropped (:func:`dedupe`).
        ``delay_s`` etc. are differentiable (forward and reverse mode) w.r.t. receiver range/depth,
        source depth and env leaves; the root's sensitivity comes from the implicit-function theorem
        (a ``custom_jvp``), so the Newton iterations are never differentiated.
    """
    sg = jax.lax.stop_gradient
    theta0 = sg(jnp.asarray(launch_guess_rad))
    env_s, zs_s, rr_s, zr_s, ds_s = sg(env), sg(source_depth_m), sg(receiver_range_m), sg(receiver_depth_m), sg(ds_m)
    if bracket_rad is None:
        lo0, hi0 = theta0 - 0.05, theta0 + 0.05
    else:
        lo0, hi0 = (sg(jnp.asarray(b, theta0.dtype)) for b in bracket_rad)
        lo0, hi0 = jnp.minimum(lo0, hi0), jnp.maximum(lo0, hi0)
    given_sig = signature is not None
    ival = (sg(jnp.asarray(signature[0])) * 4096 + sg(jnp.asarray(signature[1]))).astype(jnp.int32) if given_sig \
        else jnp.full(theta0.shape, -1, jnp.int32)
    ival = jnp.broadcast_to(ival, theta0.shape)
    given_side = lo_deeper is not None
    pos0 = jnp.broadcast_to(sg(jnp.asarray(lo_deeper, bool)), theta0.shape) if given_side else jnp.zeros(theta0.shape, bool)
    glo = None if good_lo is None else jnp.broadcast_to(sg(jnp.asarray(good_lo, bool)), theta0.shape)

    def body(i, c):
        th, lo, hi, sig, pos_lo = c
        st = _shoot(env_s, zs_s, rr_s, th, ds_s, n_steps, order, early_exit=True)  # nothing here is differentiated
        f = st.depth_m - zr_s
        slope = depth_slope(env_s, st)
        s_now = st.n_surface * 4096 + st.n_bottom
        first = i == 0
        if not given_sig:
            sig = jnp.where(first, s_now, sig)
        if not given_side:
            # the side of the root the bracket's low end lies on (from the first slope: z rises with theta if > 0)
            pos_lo = jnp.where(first, slope < 0, pos_lo)
        same = s_now == sig
        lo_side = (f > 0) == pos_lo
        lo = jnp.where(same & lo_side, jnp.maximum(lo, th), lo)
        hi = jnp.where(same & ~lo_side, jnp.minimum(hi, th), hi)
        if glo is not None:
            # another signature: the change lies between the end holding the target signature and th
            hi = jnp.where(~same & glo, jnp.minimum(hi, th), hi)
            lo = jnp.where(~same & ~glo, jnp.maximum(lo, th), lo)
        newton = th - f / jnp.where(slope != 0, slope, 1.0)
        inside = same & (slope != 0) & (newton >= lo) & (newton <= hi)
        th = jnp.where(same & (f == 0), th, jnp.where(inside, newton, 0.5 * (lo + hi)))
        return th, lo, hi, sig, pos_lo

    th, _, _, sig, _ = jax.lax.fori_loop(0, max(int(newton_iters), 1), body, (theta0, lo0, hi0, ival, pos0))
    theta, st = _eigenray_at(env, source_depth_m, receiver_range_m, receiver_depth_m, sg(th), ds_m, n_steps, order)
    same = (st.n_surface * 4096 + st.n_bottom) == sig
    reached = jnp.abs(sg(st.range_m) - rr_s) <= 1e-9 * (1.0 + jnp.abs(rr_s))
    ok = valid & same & reached & (jnp.abs(sg(st.depth_m) - zr_s) < depth_tol_m) & jnp.isfinite(st.time_s)
    e = _to_eigenrays(env, source_depth_m, theta, st, ok)
    return dedupe(sort_by_delay(e)) if sort else e


def candidate_brackets(env: Environment, st: RayState, launch_rad):
    """Every candidate bracket of a fan's states ``st [n_rays]`` at one range, ``3 (n_rays-1)`` of them:
    adjacent pairs with one signature, then the two mirrored pairs of each pair that differs by a
    reflection just before the range (:func:`mirror_pairs`). Returns (ends (A, B) as
    :class:`RayState` [3 (n_rays-1)], launch angles (lo, hi), valid, good_lo: the end whose real ray
    has the bracket's signature is the low one)."""
    cat = lambda *xs: jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *xs)  # noqa: E731
    st0 = jax.tree_util.tree_map(lambda f: f[:-1], st)
    st1 = jax.tree_util.tree_map(lambda f: f[1:], st)
    ok_m, m0, m1 = mirror_pairs(env, st0, st1)
    a, b = cat(st0, st0, m0), cat(st1, m1, st1)
    th = jnp.asarray(launch_rad)
    n = th.shape[0] - 1
    lo, hi = jnp.tile(th[:-1], 3), jnp.tile(th[1:], 3)
    valid = jnp.concatenate([pair_signature(st), ok_m, ok_m])
    good_lo = jnp.arange(3 * n) < 2 * n
    return (a, b), (lo, hi), valid, good_lo


def eigenrays(env: Environment, source_depth_m, receiver_range_m, receiver_depth_m, *, launch_angles_rad, ds_m: float,
              n_steps: int, n_max: int = 16, refine: bool = True, newton_iters: int = 3, order: int = 4,
              min_boundary_amplitude: float = 0.0, seed_grazing: bool = True) -> Eigenrays:
    """Eigenrays from a source at range 0 to ONE receiver: fan, bracketing, root refinement.

    Args:
        env: environment; source_depth_m: scalar.
        receiver_range_m, receiver_depth_m: scalars (``vmap`` this function for many candidates).
        launch_angles_rad [n_rays]: the search fan (static shape), from horizontal, positive down.
        ds_m, n_steps: tracer step and static step budget (see :func:`~acoustix.rays.trace.steps_needed`).
        n_max: static size of the padded result: the ``n_max`` earliest eigenrays (by delay) are kept.
        refine: re-trace with Newton + IFT (:func:`refine_eigenrays`); False gives the Hermite-bracket
            root only (cheaper; still differentiable through the fan's interpolants).
        seed_grazing: add rays clustered around the grazing launch angles (:func:`seeded_fan`), so
            eigenrays beside a surface- or bottom-grazing ray are bracketed (skipped where
            :func:`isovelocity_flat` holds for a concrete ``env``: no ray grazes there). Eigenrays just past a
            reflection are bracketed by mirrored pairs (:func:`mirror_pairs`) whatever this setting.

    Returns:
        :class:`Eigenrays` with fields ``[n_max]`` sorted by delay; ``valid`` marks real eigenrays.
        Each eigenray appears once. Differentiable w.r.t. receiver range and depth (IFT), source depth and
        environment array leaves.
    """
    sg = jax.lax.stop_gradient
    th = jnp.asarray(launch_angles_rad)
    # refined, the eigenrays' derivatives come from the refinement alone (the IFT rule): the fan search is
    # traced on stopped inputs, so no derivative of it is ever formed (a differentiated program then holds
    # one tracer fewer)
    s_env, s_zs, s_rr = (sg(env), sg(source_depth_m), sg(receiver_range_m)) if refine else (env, source_depth_m, receiver_range_m)
    if seed_grazing and not isovelocity_flat(env):
        th = seeded_fan(s_env, s_zs, th)
    fan = trace_final(s_env, s_zs, th, ds_m, n_steps, stop_range_m=s_rr, order=order, min_boundary_amplitude=min_boundary_amplitude)
    st = fan.final
    reached = st.active | (jnp.abs(st.range_m - receiver_range_m) < 1e-9 * (1.0 + receiver_range_m))
    st = RayState(**{**{k: getattr(st, k) for k in RayState.__dataclass_fields__}, "active": reached})
    env_b = sg(env) if refine else env
    (a, b), (th_lo, th_hi), ok, good_lo = candidate_brackets(env_b, st, th)
    take = lambda x, i: jax.tree_util.tree_map(lambda f: f[i], x)  # noqa: E731
    # every bracket, then the n_max earliest by their interpolated delay (not the first in launch-angle
    # order: a cut must drop the latest arrivals, never the direct path)
    n_br = th_lo.shape[0]
    sg_rx = sg(receiver_depth_m)
    all_valid = ((a.depth_m >= sg_rx) != (b.depth_m >= sg_rx)) & ok
    pre = interpolate_brackets(sg(env), sg(source_depth_m), (th_lo, th_hi), jax.tree_util.tree_map(sg, a), jax.tree_util.tree_map(sg, b),
                               sg_rx, all_valid)
    idx = jnp.argsort(jnp.where(all_valid, sg(pre.delay_s), jnp.inf))[:n_max]
    if n_max > n_br:
        idx = jnp.concatenate([idx, jnp.full((n_max - n_br,), 0, idx.dtype)])
    valid = all_valid[idx] & (jnp.arange(n_max) < n_br)
    a_i, b_i = take(a, idx), take(b, idx)
    guess = interpolate_brackets(env_b, source_depth_m, (th_lo[idx], th_hi[idx]), a_i, b_i, receiver_depth_m, valid)
    if not refine:
        return dedupe(sort_by_delay(guess))
    return refine_eigenrays(env, source_depth_m, receiver_range_m, receiver_depth_m, guess.launch_angle_rad, valid,
                            ds_m=ds_m, n_steps=n_steps, newton_iters=newton_iters, order=order, bracket_rad=(th_lo[idx], th_hi[idx]),
                            signature=(a_i.n_surface, a_i.n_bottom), lo_deeper=a_i.depth_m > sg_rx, good_lo=good_lo[idx])


def receive_radius_eigenrays(fan_trajectories: RayState, launch_angles_rad, receiver_range_m, receiver_depth_m, radius_m: float,
                             n_max: int = 16):
    """Thesis ch. 6: rays whose trajectory passes within ``radius_m`` of the receiver are eigenrays.

    Args: trajectories [n_rays, n_steps+1] (:func:`~acoustix.rays.trace.trace_trajectories`), launch angles
    [n_rays], one receiver. For each ray the closest stored point inside the radius is taken (the
    thesis stops the ray there). Returns dict of [n_max] arrays: delay_s, launch_angle_rad,
    n_surface, n_bottom, distance_m, valid (in launch-angle order; duplicates possible, as in the thesis).
    """
    tr = fan_trajectories
    d = jnp.hypot(tr.range_m - receiver_range_m, tr.depth_m - receiver_depth_m)
    k = jnp.argmin(d, axis=1)
    dmin = jnp.take_along_axis(d, k[:, None], axis=1)[:, 0]
    hit = dmin <= radius_m
    (idx,) = jnp.nonzero(hit, size=n_max, fill_value=0)
    valid = jnp.arange(n_max) < jnp.sum(hit)
    pick = lambda a: jnp.take_along_axis(a, k[:, None], axis=1)[:, 0][idx]  # noqa: E731
    return dict(delay_s=jnp.where(valid, pick(tr.time_s), jnp.inf), launch_angle_rad=jnp.asarray(launch_angles_rad)[idx],
                n_surface=pick(tr.n_surface), n_bottom=pick(tr.n_bottom), distance_m=dmin[idx], valid=valid)

"""Batched ray tracing: a fan of rays stepped together in arc length by one ``jax.lax.scan`` or ``while_loop``.

The ray equations are thesis eqs. (2.11)-(2.12) for a depth-only sound speed c(z) (so the horizontal
slowness ``xi = cos(theta)/c`` is constant between boundaries), plus the dynamic-ray equations for the
spreading (Cerveny 2001, eqs. 4.1.61; Jensen et al. 2011, eq. 3.59)::

    dr/ds = c xi     dz/ds = c zeta     dzeta/ds = -c_z / c^2     dt/ds = 1 / c
    dq/ds = c p      dp/ds = -c_nn q / c^2,  c_nn = c_zz (c xi)^2

integrated with the explicit midpoint rule (order 2) or classic Runge-Kutta (order 4) on a step ``ds``.

**Events are located exactly.** A step that would cross the surface, the bottom, a sound-speed table
node, a bathymetry vertex or the stop range is cut at the crossing: the crossing fraction ``h`` of the
step is the root of the cubic Hermite interpolant of the step (values and derivatives at both ends,
4th-order accurate, exact for straight rays), found by Newton's method (safeguarded by bisection where
plain Newton fails), and the state there is the Hermite dense output. The ray is then reflected exactly
on the boundary (or stopped exactly at the range), so delays carry no step-size artefact of the kind
Bellhop shows (a ray reflected a millimetre short of the surface). Each event uses one step of the
``n_steps`` budget. Sample ranges are not events: every ray is sampled there by dense output between
the steps it took (:func:`_sample_knots`), so they cost no steps.

Angles are from the horizontal, positive pointing down (depth grows downward). The source sits at
range 0. A ray ends (``active`` False) when it reaches ``stop_range_m``, when its boundary losses drop
its amplitude below ``min_boundary_amplitude`` (as Bellhop does), or when a sloping bottom turns it
back toward the source (``xi <= 0``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from acoustix import parallel as _parallel
from acoustix.cache import persistent_jit
from acoustix.environment import bathymetry as _bathy
from acoustix.environment import boundaries as _bnd
from acoustix.environment import ssp as _ssp
from acoustix.environment.environment import Environment

MODES = ("trajectories", "carry")


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class RayState:
    """State of rays (any leading shape, e.g. ``[n_rays]`` or ``[n_rays, n_steps+1]``).

    range_m, depth_m: position. xi, zeta: horizontal and vertical slowness (s/m), ``c (xi, zeta)`` is the
    unit tangent. time_s: travel time. q, p: dynamic-ray spreading variables for a unit launch-angle
    perturbation (``q`` in m/rad: the ray-normal width of the tube per radian; ``q(0) = 0``,
    ``p(0) = 1/c_source``). length_m: arc length. n_surface, n_bottom: reflections so far.
    n_caustic: sign changes of ``q`` (caustics). log_amp: sum of ``ln|R|`` over reflections.
    phase_rad: sum of ``arg R`` over reflections (caustic phases not included). active: still traced
    (for samples: the sample was reached).
    """

    range_m: jnp.ndarray
    depth_m: jnp.ndarray
    xi: jnp.ndarray
    zeta: jnp.ndarray
    time_s: jnp.ndarray
    q: jnp.ndarray
    p: jnp.ndarray
    length_m: jnp.ndarray
    n_surface: jnp.ndarray
    n_bottom: jnp.ndarray
    n_caustic: jnp.ndarray
    log_amp: jnp.ndarray
    phase_rad: jnp.ndarray
    active: jnp.ndarray


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class RayFan:
    """Result of :func:`trace_fan`.

    launch_angle_rad [n_rays]; final: :class:`RayState` [n_rays] after the last step;
    trajectories: :class:`RayState` [n_rays, n_steps+1] (mode 'trajectories', else None);
    samples: :class:`RayState` [n_rays, n_ranges] at exactly ``sample_ranges_m`` (``active`` marks
    the samples a ray reached), or None. steps_taken [n_rays]: steps each ray took (every event counts
    one), with ``sample_ranges_m`` or ``early_exit``; else None.
    """

    launch_angle_rad: jnp.ndarray
    final: RayState
    trajectories: RayState | None
    samples: RayState | None
    steps_taken: jnp.ndarray | None = None


# The integrated variables (xi is constant between boundaries).
_VARS = ("range_m", "depth_m", "zeta", "time_s", "q", "p", "length_m")


def _deriv(ssp, xi, y, seg=None):
    r, z, zeta, t, q, p, s = y
    c, cz, czz = _ssp.evaluate(ssp, z, seg)
    return (c * xi, c * zeta, -cz / c**2, 1.0 / c, c * p, -czz * xi**2 * q, jnp.ones_like(c))


def _rk_step(ssp, xi, y, f0, ds, order, seg=None):
    add = lambda y, k, a: tuple(yi + a * ki for yi, ki in zip(y, k))  # noqa: E731
    if order == 2:
        k2 = _deriv(ssp, xi, add(y, f0, 0.5 * ds), seg)
        return add(y, k2, ds)
    k2 = _deriv(ssp, xi, add(y, f0, 0.5 * ds), seg)
    k3 = _deriv(ssp, xi, add(y, k2, 0.5 * ds), seg)
    k4 = _deriv(ssp, xi, add(y, k3, ds), seg)
    return tuple(yi + ds / 6.0 * (a + 2.0 * b + 2.0 * c + d) for yi, a, b, c, d in zip(y, f0, k2, k3, k4))


def _cubic(y0, d0, y1, d1, length):
    """Coefficients (c0, c1, c2, c3) in the step fraction h of the cubic Hermite through both ends."""
    m0, m1 = length * d0, length * d1
    return (y0, m0, 3.0 * (y1 - y0) - 2.0 * m0 - m1, 2.0 * (y0 - y1) + m0 + m1)


def _cubic_eval(c, h):
    return c[0] + h * (c[1] + h * (c[2] + h * c[3]))


def _linear_guess(g0, g1):
    """Where the chord from g0 = c(0) to g1 = c(1) crosses zero, in [0, 1]."""
    denom = g0 - g1
    return jnp.clip(jnp.where(denom != 0, g0 / jnp.where(denom != 0, denom, 1.0), 1.0), 0.0, 1.0)


def _safeguarded_root(c, g0, lo, hi, h, iters=6):
    """Root of the cubic c in [lo, hi], where it changes sign (g0: its sign side at lo), from guess h.

    Newton kept inside the shrinking bracket: a Newton step that leaves it is replaced by bisection, so
    a ray turning near an event depth (the cubic then has a second root just outside the step, where
    plain Newton from the linear guess would land) still gets the crossing inside. No derivative is
    carried (see :func:`_ift_root`).
    """
    pos0 = g0 > 0

    def it(_, carry):
        h, lo, hi = carry
        g = _cubic_eval(c, h)
        dg = c[1] + h * (2.0 * c[2] + 3.0 * h * c[3])
        same = (g > 0) == pos0
        lo, hi = jnp.where(same, h, lo), jnp.where(same, hi, h)
        hn = h - g / jnp.where(dg != 0, dg, 1.0)
        return jnp.where((dg != 0) & (hn >= lo) & (hn <= hi), hn, 0.5 * (lo + hi)), lo, hi

    # a compiled loop, not unrolled: the iterations stay one small program (see the module docstring)
    h, lo, hi = jax.lax.fori_loop(0, iters + 2, it, (h, lo, hi))
    return h


def _ift_root(c, h_root):
    """The root ``h_root`` of the cubic c (found without derivatives) with its derivative by the
    implicit-function theorem: one Newton step from the stopped root, ``dh = -dc(h) / c'(h)``, so the
    iterations that found it are never differentiated (a small program, and exact derivatives)."""
    h = jax.lax.stop_gradient(h_root)
    g = _cubic_eval(c, h)
    dg = c[1] + h * (2.0 * c[2] + 3.0 * h * c[3])
    dg_s = jax.lax.stop_gradient(dg)
    ok = dg_s != 0
    return h - jnp.where(ok, g / jnp.where(ok, dg_s, 1.0), 0.0)


def _cubic_root(c, g0, g1, iters=6):
    """Root h in [0, 1] of the cubic c, given its sign change from g0 = c(0) to g1 = c(1), safeguarded
    Newton from the linear guess (:func:`_safeguarded_root`); differentiable by the IFT."""
    cs = tuple(jax.lax.stop_gradient(a) for a in c)
    g0s, g1s = jax.lax.stop_gradient(g0), jax.lax.stop_gradient(g1)
    h = _safeguarded_root(cs, g0s, jnp.zeros_like(g0s), jnp.ones_like(g0s), _linear_guess(g0s, g1s), iters)
    return _ift_root(c, h)


def _first_positive_root(a, b, c):
    """Smallest root s > 0 of a s^2 + b s + c = 0 (inf if none); stable for a -> 0."""
    disc = b * b - 4.0 * a * c
    # double where: sqrt's derivative is infinite at 0, and reverse mode would multiply it by the zero
    # cotangent of the untaken branch (0 * inf = NaN)
    pos = disc > 0
    sq = jnp.where(pos, jnp.sqrt(jnp.where(pos, disc, 1.0)), 0.0)
    qq = -0.5 * (b + jnp.where(b >= 0, sq, -sq))
    r1 = jnp.where(qq != 0, c / jnp.where(qq != 0, qq, 1.0), jnp.inf)
    r2 = jnp.where(a != 0, qq / jnp.where(a != 0, a, 1.0), jnp.inf)
    r1 = jnp.where(r1 > 0, r1, jnp.inf)
    r2 = jnp.where(r2 > 0, r2, jnp.inf)
    return jnp.where(disc >= 0, jnp.minimum(r1, r2), jnp.inf)


def _first_event(events):
    """The earliest event of a step: (h [rays], hit flags per event), ``h = 1`` if none.

    ``events``: (crossing [rays], cubic coefficients, g(0), g(1)) per event kind (surface, bottom,
    range, node, vertex). One code path, no branch: the event whose linear guess comes first is solved
    by safeguarded Newton; if another crossing event has changed sign before that root (it came first
    after all), that one is solved inside [0, root] instead. Root iterations carry no derivative; the
    chosen root's derivative is the implicit-function theorem's (:func:`_ift_root`). The events are
    stacked ([n_events, rays]) and picked by index, so the program stays small (no select chain over
    the events, which XLA would copy into every consumer of the root).
    """
    n = len(events)
    sg = jax.lax.stop_gradient
    coef = jnp.stack([jnp.stack(jnp.broadcast_arrays(*ev[1])) for ev in events])  # [n, 4, rays]
    cs = sg(coef)
    g0s = sg(jnp.stack([jnp.broadcast_to(ev[2], coef.shape[2:]) for ev in events]))  # [n, rays]
    g1s = sg(jnp.stack([jnp.broadcast_to(ev[3], coef.shape[2:]) for ev in events]))
    cross = jnp.stack([jnp.broadcast_to(ev[0], coef.shape[2:]) for ev in events])
    den = g0s - g1s
    guess = jnp.where(cross, jnp.where(den != 0, g0s / jnp.where(den != 0, den, 1.0), 0.0), 2.0)
    pick = jnp.argmin(guess, axis=0).astype(jnp.int32)
    best = jnp.min(guess, axis=0)
    any_cross = best <= 1.0
    # (argmin indices: in bounds, so no out-of-bounds fill and its selects)
    at = lambda a, k: jnp.take_along_axis(a, k.reshape((1,) * (a.ndim - k.ndim) + k.shape), axis=0, mode="promise_in_bounds")[0]  # noqa: E731
    at_c = lambda c, k: jnp.take_along_axis(c, k[None, None, :], axis=0, mode="promise_in_bounds")[0]  # noqa: E731
    c_sel = tuple(at_c(cs, pick))
    g0_sel = at(g0s, pick)
    zero, one = jnp.zeros_like(best), jnp.ones_like(best)
    h1 = _safeguarded_root(c_sel, g0_sel, zero, one, jnp.clip(best, 0.0, 1.0))
    # another crossing event that changed sign on [0, h1] comes first: solve it inside [0, h1]
    g = cs[:, 0] + h1 * (cs[:, 1] + h1 * (cs[:, 2] + h1 * cs[:, 3]))  # [n, rays]
    ev_ids = jnp.arange(n, dtype=jnp.int32)[:, None]
    first = any_cross & cross & (ev_ids != pick) & (g != 0) & ((g > 0) != (g0s > 0))
    den2 = g0s - g
    guess2 = jnp.where(first, h1 * jnp.where(den2 != 0, g0s / jnp.where(den2 != 0, den2, 1.0), 0.5), 2.0)
    pick2 = jnp.argmin(guess2, axis=0).astype(jnp.int32)
    best2 = jnp.min(guess2, axis=0)
    redo = best2 <= 1.0
    h2 = _safeguarded_root(tuple(at_c(cs, pick2)), at(g0s, pick2), zero, h1, jnp.clip(best2, 0.0, h1))
    pick = jnp.where(redo, pick2, pick)
    h_root = jnp.where(redo, h2, h1)
    h = jnp.where(any_cross, _ift_root(tuple(at_c(coef, pick)), h_root), 1.0)
    return h, tuple(any_cross & (pick == i) for i in range(n))


def _reflect(env: Environment, st: dict, at_top, at_bot, slope):
    """Reflect a ray that sits exactly on a boundary: direction, counts, losses, dynamic-ray p jump."""
    c, cz, _ = _ssp.evaluate(env.ssp, st["depth_m"])
    xi, zeta = st["xi"], st["zeta"]
    tr, tz = c * xi, c * zeta  # unit tangent
    norm = jnp.sqrt(1.0 + slope**2)
    # boundary tangent and outward normal (out of the water)
    tbr, tbz = jnp.where(at_top, 1.0, 1.0 / norm), jnp.where(at_top, 0.0, slope / norm)
    nbr, nbz = jnp.where(at_top, 0.0, -slope / norm), jnp.where(at_top, -1.0, 1.0 / norm)
    th = tr * nbr + tz * nbz  # > 0: heading out of the water
    tg = tr * tbr + tz * tbz
    tr2, tz2 = tr - 2.0 * th * nbr, tz - 2.0 * th * nbz
    grazing = jnp.arcsin(jnp.clip(jnp.abs(th), 0.0, 1.0))
    # Curvature jump of the reflected wavefront from the sound-speed gradient (Mueller 1984, Geophys.
    # J. R. Astr. Soc. 79; as used by Bellhop's Reflect2D), for a straight boundary.
    n1z = tr  # z of the incident ray normal (-tz, tr)
    n2z = -tr2  # z of the reflected normal (tz2, -tr2), sense reversed by the mirror
    cn_jump = -(cz * (n2z - n1z))
    cs_jump = -(cz * (tz2 - tz))
    cn_jump = jnp.where(at_top, -cn_jump, cn_jump)
    rm = tg / jnp.where(th != 0, th, 1.0)
    rn = rm * (2.0 * cn_jump - rm * cs_jump) / c**2
    la_top, ph_top = _bnd.reflection_log_amp_phase(env.surface, grazing, c, env.frequency_hz, env.water_density_g_cm3)
    la_bot, ph_bot = _bnd.reflection_log_amp_phase(env.bottom, grazing, c, env.frequency_hz, env.water_density_g_cm3)
    hit = at_top | at_bot
    out = dict(st)
    out["xi"] = jnp.where(hit, tr2 / c, xi)
    out["zeta"] = jnp.where(hit, tz2 / c, zeta)
    out["p"] = jnp.where(hit, st["p"] + st["q"] * rn, st["p"])
    out["n_surface"] = st["n_surface"] + at_top.astype(st["n_surface"].dtype)
    out["n_bottom"] = st["n_bottom"] + at_bot.astype(st["n_bottom"].dtype)
    out["log_amp"] = st["log_amp"] + jnp.where(at_top, la_top, jnp.where(at_bot, la_bot, 0.0))
    out["phase_rad"] = st["phase_rad"] + jnp.where(at_top, ph_top, jnp.where(at_bot, ph_bot, 0.0))
    return out


def step_rays(env: Environment, ds, order, min_amp, target, state: RayState, straight: bool = False, losses=None):
    """Advance one ray by one step, or up to its next event (boundary hit, or reaching ``target``
    range, where it waits). Rays that are not ``active`` or already at the target do not move.
    Elementwise over a batch of rays (any shape), so batch-level branches (``lax.cond``) work inside.
    The tracing modes loop over it; so does a caller with its own loop (e.g. the navigation's
    shooting, :mod:`acoustix.navigation.shoot`, which stops when its rays reach their ranges).

    ``straight`` (static): the caller knows the water is isovelocity over a flat bottom
    (:func:`~acoustix.rays.eigenrays.isovelocity_flat`, concrete values only): every ray is a straight
    line between boundary hits and the step is closed-form (:func:`_straight_advance`); ``losses``: its
    rays' reflection losses (:func:`straight_losses`; default: computed here).

    Returns ``(new_state, zeta_end, p_end)``: the state after the step, and ``zeta`` and ``p`` at the
    step's end *before* the reflection and node kick there (the end of the smooth segment the step
    traced, for dense output; every other integrated variable is continuous at an event).
    """
    st = {k: getattr(state, k) for k in RayState.__dataclass_fields__}
    if straight:
        new, hit, slope_hit = _straight_advance(env, ds, target, st)
        losses = straight_losses(env, _straight_grazing(env, state.zeta)) if losses is None else losses
        return _finish_step(env, min_amp, target, st, new, hit, None, slope_hit, None, straight=True, losses=losses)
    if _arcs(env, st["depth_m"]):
        new, hit, z_node, slope_hit, z1, seg = _arc_advance(env, ds, target, st)
        return _finish_step(env, min_amp, target, st, new, hit, z_node, slope_hit, z1, seg)
    xi = st["xi"]
    y0 = tuple(st[k] for k in _VARS)
    seg = None if env.ssp.kind == "munk" else _ssp.segment_index(env.ssp, y0[1])
    f0 = _deriv(env.ssp, xi, y0, seg)
    if env.ssp.kind != "munk":
        # Shorten the step to end just past the next interior node of the sound-speed table, predicted
        # from z'' = -c c_z xi^2 (a quadratic in s), so no RK step straddles a kink of c(z) by more than
        # a hair (the crossing itself is then located exactly below).
        n_nodes = env.ssp.depth_m.shape[0]
        k0 = seg
        c0 = 1.0 / f0[3]
        zp, zpp = f0[1], f0[2] * c0**3 * xi**2
        s_dn = _first_positive_root(0.5 * zpp, zp, y0[1] - env.ssp.depth_m[jnp.minimum(k0 + 1, n_nodes - 1)])
        s_up = _first_positive_root(0.5 * zpp, zp, y0[1] - env.ssp.depth_m[k0])
        s_dn = jnp.where(k0 + 1 <= n_nodes - 2, s_dn, jnp.inf)
        s_up = jnp.where(k0 >= 1, s_up, jnp.inf)
        ds = jnp.minimum(ds, jnp.minimum(s_dn, s_up) * (1.0 + 1e-3) + 1e-6)
    y1 = _rk_step(env.ssp, xi, y0, f0, ds, order, seg)
    f1 = _deriv(env.ssp, xi, y1, seg)
    cubics = [_cubic(a, b, c, d, ds) for a, b, c, d in zip(y0, f0, y1, f1)]
    cr, cz = cubics[0], cubics[1]

    r1, z1 = y1[0], y1[1]
    # The bottom within the step is the bathymetry segment the step starts on (extended): a step never
    # straddles a bathymetry vertex where the slope changes (the vertex range is an event, below).
    bathy = env.bathymetry
    d0, slope0 = _bathy.depth_at(bathy, y0[0])
    d1 = d0 + slope0 * (r1 - y0[0])
    cross_top = z1 < 0.0
    cross_bot = (z1 > d1) & (y0[1] <= d0 + 1e-9)
    cross_rng = r1 >= target
    # z(h) - D(r(h)) with the bottom linear is again a cubic
    c_bot = (cz[0] - d0 - slope0 * (cr[0] - y0[0]), cz[1] - slope0 * cr[1], cz[2] - slope0 * cr[2], cz[3] - slope0 * cr[3])
    c_rng = (cr[0] - target, cr[1], cr[2], cr[3])
    events = {"top": (cross_top, cz, y0[1], z1), "bot": (cross_bot, c_bot, y0[1] - d0, z1 - d1),
              "rng": (cross_rng, c_rng, y0[0] - target, r1 - target)}
    if env.ssp.kind != "munk":
        # Sound-speed table nodes are events too (as in Bellhop): a step never straddles a kink of
        # c(z), so RK keeps its order and the C-linear p kick lands exactly on the node.
        k0 = seg
        k1 = _ssp.segment_index(env.ssp, z1)
        z_node = jnp.where(k1 > k0, env.ssp.depth_m[jnp.minimum(k0 + 1, env.ssp.depth_m.shape[0] - 1)], env.ssp.depth_m[k0])
        events["node"] = (k1 != k0, (cz[0] - z_node, cz[1], cz[2], cz[3]), y0[1] - z_node, z1 - z_node)
    r_vtx, vtx_ahead = _next_vertex(bathy, y0[0])
    cross_vtx = vtx_ahead & (r1 >= r_vtx)
    events["vtx"] = (cross_vtx, (cr[0] - r_vtx, cr[1], cr[2], cr[3]), y0[0] - r_vtx, r1 - r_vtx)
    names = list(events)
    h, hits = _first_event([events[k] for k in names])
    hit = dict(zip(names, hits))
    ev_top, ev_bot, ev_rng, ev_vtx = hit["top"], hit["bot"], hit["rng"], hit["vtx"]
    ev_node = hit.get("node", jnp.zeros_like(cross_top))

    new = dict(st)
    cut = h < 1.0
    for i, name in enumerate(_VARS):
        new[name] = jnp.where(cut, _cubic_eval(cubics[i], h), y1[i])
    # Snap exactly onto the event: the boundary depth, the target range or the bathymetry vertex.
    new["range_m"] = jnp.where(ev_rng, target, jnp.where(ev_vtx, r_vtx, new["range_m"]))
    new["depth_m"] = jnp.where(ev_top, 0.0, jnp.where(ev_bot, d0 + slope0 * (new["range_m"] - y0[0]), new["depth_m"]))
    hit = dict(top=ev_top, bot=ev_bot, node=ev_node)
    return _finish_step(env, min_amp, target, st, new, hit, z_node if env.ssp.kind != "munk" else None, slope0, z1, seg)


def _arcs(env: Environment, like) -> bool:
    """Whether rays in ``env`` step along exact arcs (:func:`_arc_advance`): C-linear tables, in float64.
    In float32 the node crossings are below the resolution of the depth (a few ulp at 1000 m is
    0.1 mm), so such rays take the Runge-Kutta step, whose stall ``receiver_arrivals`` reports as
    float32's fault, instead of a silently wrong arc."""
    return env.ssp.kind == "c-linear" and jnp.asarray(like).dtype == jnp.float64


def _ratio(f, x, series, dummy=1.0):
    """f(x) / x, by ``series`` (its Taylor polynomial) near 0, with a double where so no NaN derivative
    (``dummy``: the argument f sees where the series is used, inside f's domain)."""
    small = jnp.abs(x) < 1e-4
    xs = jnp.where(small, dummy, x)
    return jnp.where(small, series(x), f(xs) / xs)


def _atanh(x):
    """atanh(x) for |x| < 1 as ``log1p(2x / (1 - x)) / 2``: one log1p (XLA's atanh takes two), the same to
    rounding."""
    return 0.5 * jnp.log1p(2.0 * x / (1.0 - x))


def _arc_advance(env: Environment, ds, target, st: dict):
    """One step of rays in a C-linear table, exactly: inside a layer c = c0 + g (z - z0) a ray is a
    circle (curvature kappa = xi g; its angle theta falls linearly, theta = theta0 - kappa s), so its
    range, depth, travel time, q (p is constant: c_zz = 0 in a layer) and every event -- the surface,
    the bottom (sloping or flat), the layer's nodes, the target range, a bathymetry vertex -- have
    closed forms. With u = tan(kappa s / 2) and w = u / kappa (increasing in s, finite as g -> 0):

        dz = 2 w (sin0 - cos0 kappa w) / (1 + (kappa w)^2),  dr = 2 w (sin0 kappa w + cos0) / (1 + (kappa w)^2),

    so reaching a depth offset dz, a range offset dr, or the bottom line (offset D at the start, slope
    m) is a quadratic in w whose smallest positive root is the event (``_first_positive_root``):
    ``kappa (-2 cos0 - 2 m sin0 - kappa D) w^2 + (2 sin0 - 2 m cos0) w - D = 0`` (m = 0, D = dz: a depth;
    ``kappa (2 sin0 - kappa dr) w^2 + 2 cos0 w - dr = 0``: a range). The arc length is
    ``s = 2 atan(kappa w) / kappa`` and the travel time ``atanh(x) / g``, ``x = kappa dr / (1 - sin0
    sin(theta))``, each written as a ratio that stays exact as g -> 0 (straight rays). No Runge-Kutta and
    no root iteration: exact to rounding whatever the step. Returns (state at the step's end, on its
    event; event flags top / bot / node; the node's depth; the bottom slope; a depth on the far side of
    the end in the ray's direction) for :func:`_finish_step`."""
    ssp = env.ssp
    xi = st["xi"]
    r0, z0 = st["range_m"], st["depth_m"]
    n_nodes = ssp.depth_m.shape[0]
    seg, z_a, z_b, cos0, sin0, kap = _arc_layer(ssp, xi, st["zeta"], z0)
    inf = jnp.asarray(jnp.inf, z0.dtype)
    # the step: at most ds, and at most a radian of turning (the events below are the first crossings)
    bend = kap != 0
    s_max = jnp.minimum(ds, jnp.where(bend, 1.0 / jnp.where(bend, jnp.abs(kap), 1.0), inf))
    w_ds = 0.5 * s_max * _ratio(jnp.tan, 0.5 * kap * s_max, lambda x: 1.0 + x * x / 3.0)

    def depth_event(dz, slope=0.0):
        return _first_positive_root(kap * (-2.0 * cos0 - 2.0 * slope * sin0 - kap * dz), 2.0 * sin0 - 2.0 * slope * cos0, -dz)

    def range_event(dr):
        return _arc_range_w(cos0, sin0, kap, dr)

    bathy = env.bathymetry
    d0, slope0 = _bathy.depth_at(bathy, r0)
    r_vtx, vtx_ok = _next_vertex(bathy, r0)
    zero = jnp.zeros_like(z0)
    # (a ray already on the surface or the bottom and heading out of the water reflects now: w = 0)
    ws = jnp.stack([
        jnp.where(seg == 0, jnp.where((z0 <= 0) & (sin0 < 0), zero, depth_event(-z0)), inf),  # the surface
        jnp.where((z0 >= d0) & (sin0 - slope0 * cos0 > 0), zero, depth_event(d0 - z0, slope0)),  # the bottom's line
        range_event(target - r0),
        jnp.where(seg >= 1, depth_event(z_a - z0), inf),  # the layer's interior top node
        jnp.where(seg + 1 <= n_nodes - 2, depth_event(z_b - z0), inf),  # its interior bottom node
        jnp.where(vtx_ok, range_event(r_vtx - r0), inf),
        w_ds,  # last: an event that ends exactly where the full step would is still the event
    ])
    pick = jnp.argmin(ws, axis=0)
    # the chosen event's w by a gather, not jnp.min: min's derivative weighs every tied entry, and an
    # event never reached (w = inf) must not lend its tangent
    w = jnp.take_along_axis(ws, pick[None], axis=0, mode="promise_in_bounds")[0]
    new, sin1 = _arc_move(st, cos0, sin0, kap, w)
    ev_top, ev_bot, ev_rng, ev_na, ev_nb, ev_vtx = (pick == k for k in range(6))
    new["range_m"] = jnp.where(ev_rng, target, jnp.where(ev_vtx, r_vtx, new["range_m"]))
    new["depth_m"] = jnp.where(ev_top, 0.0, jnp.where(ev_bot, d0 + slope0 * (new["range_m"] - r0),
                                                     jnp.where(ev_na, z_a, jnp.where(ev_nb, z_b, new["depth_m"]))))
    hit = dict(top=ev_top, bot=ev_bot, node=ev_na | ev_nb)
    return new, hit, jnp.where(ev_na, z_a, z_b), slope0, z0 + jnp.sign(sin1), seg


def _straight_advance(env: Environment, ds, target, st: dict):
    """One step of rays in isovelocity water over a flat bottom (the caller's static ``straight``): a
    straight line of direction ``c (xi, zeta)``, ``c`` the table's one sound speed, to the first of the
    surface, the bottom, the target range or the full step ``ds`` -- each an arc length in closed form
    (``s = -z / sin``, ``(D - z) / sin``, ``(target - r) / cos``). Travel time ``s / c``, ``q`` grows by
    ``c p s`` (``p`` is constant), ``zeta`` is unchanged. Exact to rounding whatever the step; the
    same results as the C-linear arcs (:func:`_arc_advance`) with zero curvature, without their
    tangents and logarithms. Returns (state at the step's end, on its event; event flags top / bot /
    node; the bottom slope: zero) for :func:`_finish_step`."""
    c = env.ssp.coef[0, 0]
    xi, zeta = st["xi"], st["zeta"]
    r0, z0 = st["range_m"], st["depth_m"]
    cos0, sin0 = xi * c, zeta * c
    d0 = env.bathymetry.depth_m[0]
    inf = jnp.asarray(jnp.inf, z0.dtype)
    zero = jnp.zeros_like(z0)

    def along(offset, rate):  # the arc length at which offset + rate s reaches 0 going forward (inf if never)
        ok = rate != 0
        s = -offset / jnp.where(ok, rate, 1.0)
        return jnp.where(ok & (s > 0), s, inf)

    # (a ray already on the surface or the bottom and heading out of the water reflects now: s = 0)
    ss = jnp.stack([
        jnp.where((z0 <= 0) & (sin0 < 0), zero, jnp.where(sin0 < 0, along(z0, sin0), inf)),  # the surface
        jnp.where((z0 >= d0) & (sin0 > 0), zero, jnp.where(sin0 > 0, along(z0 - d0, sin0), inf)),  # the bottom
        along(r0 - target, cos0),
        jnp.broadcast_to(jnp.asarray(ds, z0.dtype), z0.shape),  # last: an event that ends where the full step would is still the event
    ])
    pick = jnp.argmin(ss, axis=0)
    # the chosen event's s by a gather, not jnp.min (see _arc_advance)
    s = jnp.take_along_axis(ss, pick[None], axis=0, mode="promise_in_bounds")[0]
    ev_top, ev_bot, ev_rng = (pick == k for k in range(3))
    dr = s * cos0
    new = dict(st)
    new["range_m"] = jnp.where(ev_rng, target, r0 + dr)
    new["depth_m"] = jnp.where(ev_top, 0.0, jnp.where(ev_bot, d0, z0 + s * sin0))
    new["time_s"] = st["time_s"] + s / c
    new["q"] = st["q"] + st["p"] * (c * s)
    new["length_m"] = st["length_m"] + s
    hit = dict(top=ev_top, bot=ev_bot, node=jnp.zeros_like(ev_top))
    return new, hit, zero


def straight_losses(env: Environment, grazing_rad):
    """(ln|R|, arg R) at the surface and at the bottom, ``[4, ...]``, at grazing angles ``grazing_rad`` in
    isovelocity water over a flat bottom (``straight``, :func:`_straight_advance`): there a ray meets both
    boundaries at its one grazing angle (:func:`_straight_grazing`) every time, so its losses are computed
    once (the tracer's own :func:`~acoustix.environment.boundaries.reflection_log_amp_phase`), not at every
    step; the step budget of such a fan reads the same losses
    (:func:`acoustix.rays.arrivals.straight_ray_step`)."""
    c = env.ssp.coef[0, 0]
    grazing = jnp.asarray(grazing_rad)
    la_top, ph_top = _bnd.reflection_log_amp_phase(env.surface, grazing, c, env.frequency_hz, env.water_density_g_cm3)
    la_bot, ph_bot = _bnd.reflection_log_amp_phase(env.bottom, grazing, c, env.frequency_hz, env.water_density_g_cm3)
    return jnp.stack(jnp.broadcast_arrays(la_top, ph_top, la_bot, ph_bot))


def _straight_grazing(env: Environment, zeta):
    """The grazing angle ``asin(c |zeta|)`` of straight rays (the table's one sound speed ``c``)."""
    return jnp.arcsin(jnp.clip(env.ssp.coef[0, 0] * jnp.abs(zeta), 0.0, 1.0))


def _next_vertex(bathy, range_m):
    """(range of the first bathymetry point beyond ``range_m``, whether the slope changes there -- an
    event of the step -- and it exists)."""
    n_vtx = bathy.range_m.shape[0]
    kink = _bathy.kinks(bathy)
    if n_vtx == 2:  # one segment (static): a select between its two ends, no search or gather
        before0, before1 = range_m < bathy.range_m[0], range_m < bathy.range_m[1]
        return (jnp.where(before0, bathy.range_m[0], bathy.range_m[1]),
                jnp.where(before0, kink[0], before1 & kink[1]))
    j = jnp.searchsorted(bathy.range_m, range_m, side="right", method="compare_all")
    k = jnp.minimum(j, n_vtx - 1)
    return bathy.range_m[k], (j < n_vtx) & kink[k]


def _arc_range_w(cos0, sin0, kap, dr):
    """w (see :func:`_arc_advance`) where a ray's arc has advanced ``dr`` in range: the smallest positive
    root of ``kappa (2 sin0 - kappa dr) w^2 + 2 cos0 w - dr = 0`` (inf if none)."""
    return _first_positive_root(kap * (2.0 * sin0 - kap * dr), 2.0 * cos0, -dr)


def _arc_layer(ssp, xi, zeta, z0):
    """The C-linear layer a ray at depth ``z0`` travels in (a ray exactly on a node heading up -- a source
    there -- is in the layer above): (segment, its top and bottom node depths, cos and sin of the ray's
    angle, the curvature kappa = xi g)."""
    n_nodes = ssp.depth_m.shape[0]
    if _ssp.one_segment(ssp):  # (static) the one layer's values directly, no lookup or gather
        seg = jnp.zeros(jnp.shape(z0), jnp.int32)
        g, z_a, z_b, c_a = ssp.coef[0, 1], ssp.depth_m[0], ssp.depth_m[1], ssp.coef[0, 0]
    else:
        seg = _ssp.segment_index(ssp, z0)
        seg = jnp.where((seg >= 1) & (zeta < 0) & (z0 <= ssp.depth_m[seg]), seg - 1, seg)
        g = ssp.coef[seg, 1]
        z_a, z_b = ssp.depth_m[seg], ssp.depth_m[jnp.minimum(seg + 1, n_nodes - 1)]
        c_a = ssp.coef[seg, 0]
    c0 = c_a + g * (z0 - z_a)
    return seg, z_a, z_b, xi * c0, zeta * c0, xi * g


def _arc_move(st: dict, cos0, sin0, kap, w):
    """The state ``st`` (a dict of RayState fields) moved ``w = tan(kappa s / 2) / kappa`` along its arc
    (see :func:`_arc_advance`): range, depth, zeta, time, q, length; and sin of the new angle."""
    xi = st["xi"]
    kw = kap * w
    den = 1.0 + kw * kw
    dz = 2.0 * w * (sin0 - cos0 * kw) / den
    dr = 2.0 * w * (sin0 * kw + cos0) / den
    cos1, sin1 = cos0 + kap * dz, sin0 - kap * dr
    one_m = 1.0 - sin0 * sin1
    dt = xi * dr / one_m * _ratio(_atanh, kap * dr / one_m, lambda x: 1.0 + x * x / 3.0, dummy=0.5)
    new = dict(st)
    new["range_m"] = st["range_m"] + dr
    new["depth_m"] = st["depth_m"] + dz
    new["zeta"] = xi * sin1 / cos1
    new["time_s"] = st["time_s"] + dt
    new["q"] = st["q"] + st["p"] * dr / xi
    new["length_m"] = st["length_m"] + 2.0 * w * _ratio(jnp.arctan, kw, lambda x: 1.0 - x * x / 3.0)
    return new, sin1


def _arc_to_range(st: dict, cos0, sin0, kap, dr, length: bool = True):
    """The state ``st`` moved along its arc (see :func:`_arc_advance`) by a range offset ``dr`` it reaches
    within the arc (dense output): as :func:`_arc_move`, without the root for w. On a circle the sine of
    the angle falls linearly in range, ``sin1 = sin0 - kappa dr``, and ``cos1 = sqrt(1 - sin1^2) > 0``
    (xi > 0: a ray never turns back in range), so ``dz = dr (sin0 + sin1) / (cos0 + cos1)`` (the chord's
    slope, exact as kappa -> 0) and the time is :func:`_arc_move`'s. ``length`` (static): also the arc
    length, ``2 atan(kappa w) / kappa`` with ``w = (sin0 dz + cos0 dr) / (1 + cos(theta0 - theta1))``."""
    xi = st["xi"]
    sin1 = sin0 - kap * dr
    cos1 = jnp.sqrt(jnp.maximum((1.0 - sin1) * (1.0 + sin1), 0.0))
    dz = dr * (sin0 + sin1) / (cos0 + cos1)
    one_m = 1.0 - sin0 * sin1
    new = dict(st)
    new["range_m"] = st["range_m"] + dr
    new["depth_m"] = st["depth_m"] + dz
    new["zeta"] = xi * sin1 / cos1
    new["time_s"] = st["time_s"] + xi * dr / one_m * _ratio(_atanh, kap * dr / one_m, lambda x: 1.0 + x * x / 3.0, dummy=0.5)
    new["q"] = st["q"] + st["p"] * dr / xi
    if length:
        w = (sin0 * dz + cos0 * dr) / (1.0 + cos0 * cos1 + sin0 * sin1)
        new["length_m"] = st["length_m"] + 2.0 * w * _ratio(jnp.arctan, kap * w, lambda x: 1.0 - x * x / 3.0)
    return new


def _finish_step(env: Environment, min_amp, target, st: dict, new: dict, hit: dict, z_node, slope_hit, z1, seg=None,
                 straight: bool = False, losses=None):
    """The end of a step shared by both integrators: the nudge past a sound-speed node, the C-linear p
    kick there, caustics, the reflection at a boundary and the rays that stop. ``new``: the state at
    the step's end (on the event), ``hit``: its top / bot / node flags, ``z1``: where the unshortened
    step would have ended (its side of a node tells the direction), ``seg``: the table segment the step
    travelled in (default: the one holding its start depth); ``straight`` (static, :func:`_straight_advance`):
    no nodes to cross, and a reflection is a mirror of zeta with the ray's ``losses`` (:func:`straight_losses`;
    flat boundaries in isovelocity water: no curvature jump, p unchanged)."""
    ev_top, ev_bot, ev_node = hit["top"], hit["bot"], hit["node"]
    xi = st["xi"]
    y0 = (st["range_m"], st["depth_m"])
    if env.ssp.kind != "munk" and not straight:
        # just past the node (a few ulp), so the next step sees the segment it is entering; a larger nudge
        # moves the ray without moving its clock (1e-9 z once cost -25 ns over 20 km of Munk water)
        # (float64 only: in float32 a few ulp at depth is too coarse a step in the root finding, and the
        # old nudge, below its resolution, stalls the rays -- which receiver_arrivals reports as float32's fault)
        rel = 8.0 * float(jnp.finfo(jnp.float64).eps) if z_node.dtype == jnp.float64 else 1e-9
        nudge = rel * jnp.maximum(1.0, jnp.abs(z_node))
        past = z_node + jnp.sign(z1 - y0[1]) * nudge
        new["depth_m"] = jnp.where(ev_node, past, new["depth_m"])
    zeta_end, p_end = new["zeta"], new["p"]
    # Crossing C-linear nodes: c_zz holds delta functions there, which kick p by
    # -jump (c xi)^2 q / c^2 / |dz/ds| = -jump xi^2 q / (c |zeta|) (integral of dp/ds across the node).
    if env.ssp.kind == "c-linear" and not straight:
        # between the layer the step travelled in (``seg``: a ray that starts exactly on a node heading up
        # travels in the layer above it, not the one segment_index gives its depth) and the one it ends in
        jump = _ssp.gradient_jump(env.ssp, y0[1], new["depth_m"], segment_a=seg)
        c_new = _ssp.sound_speed(env.ssp, new["depth_m"])
        az = jnp.maximum(jnp.abs(new["zeta"]), 1e-9 / c_new)
        new["p"] = new["p"] - jnp.where(jump != 0, jump * xi**2 * new["q"] / (c_new * az), 0.0)
    new["n_caustic"] = st["n_caustic"] + (st["q"] * new["q"] < 0).astype(st["n_caustic"].dtype)
    # (skipped, by a batch-level branch, in steps where no ray of the batch meets a boundary: most steps
    # end at a sound-speed node in deep water; under vmap both branches run, with the same result)
    refl = ("xi", "zeta", "p", "n_surface", "n_bottom", "log_amp", "phase_rad")
    def reflected(d):
        out = _reflect(env, d, ev_top, ev_bot, slope_hit)  # (once: not once per field)
        return {k: out[k] for k in refl}

    if straight:
        la_top, ph_top, la_bot, ph_bot = losses
        hit_any = ev_top | ev_bot
        new["zeta"] = jnp.where(hit_any, -new["zeta"], new["zeta"])
        new["n_surface"] = new["n_surface"] + ev_top.astype(new["n_surface"].dtype)
        new["n_bottom"] = new["n_bottom"] + ev_bot.astype(new["n_bottom"].dtype)
        new["log_amp"] = new["log_amp"] + jnp.where(ev_top, la_top, jnp.where(ev_bot, la_bot, 0.0))
        new["phase_rad"] = new["phase_rad"] + jnp.where(ev_top, ph_top, jnp.where(ev_bot, ph_bot, 0.0))
    else:
        new.update(jax.lax.cond(jnp.any(ev_top | ev_bot), reflected, lambda d: {k: d[k] for k in refl}, new))

    moving = st["active"] & (st["range_m"] < target)
    keep = new["xi"] > 0
    if min_amp > 0:
        keep = keep & (new["log_amp"] >= math.log(min_amp))
    new["active"] = keep
    out = RayState(**{k: jnp.where(moving, new[k], st[k]) for k in RayState.__dataclass_fields__})
    return out, jnp.where(moving, zeta_end, st["zeta"]), jnp.where(moving, p_end, st["p"])


def initial_state(env: Environment, source_depth_m, launch_angles_rad) -> RayState:
    """Rays leaving a point source at range 0: [n_rays] state (angles from horizontal, + down)."""
    th = jnp.asarray(launch_angles_rad)
    zs = jnp.broadcast_to(jnp.asarray(source_depth_m, dtype=th.dtype), th.shape)
    cs = _ssp.sound_speed(env.ssp, zs)
    zero = jnp.zeros_like(th)
    izero = jnp.zeros(th.shape, jnp.int32)
    return RayState(zero, zs, jnp.cos(th) / cs, jnp.sin(th) / cs, zero, zero, 1.0 / cs, zero, izero, izero, izero, zero, zero,
                    jnp.ones(th.shape, bool))


def count_sorted(table, values, *, strict: bool = False, sorted_axis: int = -1, rows=None):
    """``jnp.searchsorted`` row by row, by binary lifting.

    ``table`` [B, M] (or [M, B] with ``sorted_axis=0``) ascending along its sorted axis; ``values``
    [B, P], or any shape with ``rows`` (int, broadcastable to ``values``: the table row of each value).
    Returns int32 of ``values``' shape: how many entries of the row are ``<= value`` (``side='right'``;
    ``strict``: ``< value``, ``side='left'``). ``log2(M) + 1`` gathers from the flat table, one a
    level of a compiled loop: several times faster on CPU than a ``vmap`` of ``jnp.searchsorted``,
    whose loop gathers from a batched table; and, unlike the levels unrolled, a result XLA computes
    once (an unrolled chain of compares and selects is fused into every consumer of the index, once
    per gather that uses it). NaN values count 0. No derivative (an integer result).
    """
    table = jax.lax.stop_gradient(table)
    values = jax.lax.stop_gradient(values)
    if sorted_axis not in (0, -1, 1):
        raise ValueError(f"sorted_axis must be 0 or -1, got {sorted_axis}")
    flat = table.reshape(-1)
    if sorted_axis == 0:
        m, b = table.shape
    else:
        b, m = table.shape
    row = jnp.arange(b, dtype=jnp.int32)[:, None] if rows is None else jnp.asarray(rows, jnp.int32)
    index = (lambda k: (k - 1) * b + row) if sorted_axis == 0 else (lambda k: row * m + (k - 1))  # noqa: E731
    levels = max(int(m), 1).bit_length()  # steps 2^(levels-1), ..., 2, 1

    def level(i, pos):
        step = jnp.left_shift(jnp.int32(1), levels - 1 - i)
        cand = pos + step
        v = flat[index(jnp.minimum(cand, m))]
        below = (v < values) if strict else (v <= values)
        return jnp.where((cand <= m) & below, cand, pos)

    return jax.lax.fori_loop(0, levels, level, jnp.zeros(jnp.broadcast_shapes(values.shape, row.shape), jnp.int32))


# The knot layout of a sampled fan (:func:`trace_sampled`): every RayState field, then zeta and p at the
# step's end before the reflection or node kick there, as one float row per ray (integer counts and the
# active flag as exact floats). One [F, n_rays] carry and one [n_rows, F, n_rays] table: a step writes
# one row slice (one update, not one per field); a sample gathers each field it reads from that field's
# [n_rows, n_rays] plane (:func:`_gather_knots`).
_FIELDS = tuple(RayState.__dataclass_fields__)
_INT_FIELDS = frozenset({"n_surface", "n_bottom", "n_caustic"})
_KNOT_EXTRA = 2  # zeta_end, p_end (read by the Hermite dense output only: arcs and straight rays keep none)


def _knot_extra(env: Environment, like, straight: bool) -> int:
    """How many extra rows the knots of a fan in ``env`` keep (static): none where a sample is its knot
    moved along an exact arc or line (:func:`_sample_knots`), else zeta and p at each step's end."""
    return 0 if straight or _arcs(env, like) else _KNOT_EXTRA


def pack_rays(st: RayState, *extra, axis: int = 0):
    """The fields of ``st`` (then the arrays ``extra``, each of its shape) stacked along ``axis`` in the
    float dtype of its ranges (counts and the active flag as exact floats), so that one gather or one
    slice update moves every field of a ray (:func:`unpack_rays` is the inverse). XLA:CPU does not fuse
    the stack with the fields' producers (each field is one small kernel, then one copy), so a pack pays
    where it replaces one update or gather per field in a loop, not elsewhere."""
    dt = st.range_m.dtype
    return jnp.stack([getattr(st, f).astype(dt) for f in _FIELDS] + [e.astype(dt) for e in extra], axis=axis)


def unpack_rays(rows, axis: int = 0, n_extra: int = 0):
    """(RayState, *extra) of rows packed by :func:`pack_rays` along ``axis`` with ``n_extra`` extra arrays
    (slices: XLA fuses each into its consumers, no copy)."""
    # (static slices: jnp.take would check each index against the bounds and fill, in every loop step)
    return _unpacked(lambda k: jax.lax.index_in_dim(rows, k, axis, keepdims=False), n_extra)


def _unpacked(col, n_extra: int):
    """(RayState, *extra) from ``col(k)``, the k-th packed column (:func:`pack_rays`): counts back to
    int32, the active flag to bool."""
    fields = {}
    for k, f in enumerate(_FIELDS):
        v = col(k)
        fields[f] = v.astype(jnp.int32) if f in _INT_FIELDS else (v > 0.5 if f == "active" else v)
    n = len(_FIELDS)
    return (RayState(**fields), *(col(n + k) for k in range(n_extra)))


def _gather_knots(knots, k, ray, n_extra: int = 0):
    """(RayState, *extra) of knot rows ``k`` of rays ``ray`` (broadcast together) from the packed table
    ``knots`` [n_rows, F, n_rays]: one scalar gather per field from its [n_rows, n_rays] plane, so the
    fields a caller never reads are never gathered (a gather of whole F-rows, strided across the rays,
    cost twice as much)."""
    return _unpacked(lambda j: knots[:, j][k, ray], n_extra)


def _sample_knots(env: Environment, knots, n_rows, sample_ranges_m, path_length: bool = True, straight: bool = False) -> RayState:
    """Dense output of traced rays at exact ranges.

    ``knots`` [n_rows_max, F, n_rays]: the state after every step (:func:`pack_rays`, with zeta and p at
    each step's end before the reflection or node kick there where the Hermite path reads them,
    :func:`_knot_extra`; row 0 the launch state, rows at and past
    ``n_rows`` unused, their range +inf). Between two knots a ray is one smooth segment (every event --
    boundary, sound-speed node, stop range -- ends a step). In a C-linear table (float64) that segment is
    one arc of one layer, and the sample is the knot before the range moved along its arc; otherwise the
    state at range ``r`` is the cubic Hermite interpolant in arc length through both knots' values and
    ray-equation derivatives (4th-order accurate, exact for straight rays), at the fraction where the
    range cubic equals ``r`` (Newton). ``path_length`` (static) False: the caller reads no ``length_m``; on
    arcs it is then not computed (zeros: an arctan a sample saved; the Hermite path needs it anyway).
    ``straight`` (static; :func:`_straight_advance`'s rays): the knot before the range moved along its
    straight line. Returns [n_rays, n_ranges]; ``active`` marks samples the ray reached.
    """
    sr = sample_ranges_m
    n_max, _, n_rays = knots.shape
    knot_r = knots[:, _FIELDS.index("range_m")]  # [rows, rays]
    # k1: the first knot at or beyond each range (knot ranges are non-decreasing along a ray, xi > 0), by a
    # binary search per ray and range (log2(rows) gathers; a [rows, rays, ranges] comparison would cost the whole
    # budget; placing each knot among the ranges and counting cumulatively cost the same for Munk's 441 x 501)
    # (rows at and past n_rows hold range +inf, so counting over every row is counting over the written ones)
    k1 = count_sorted(knot_r, jnp.broadcast_to(sr, (n_rays,) + sr.shape), strict=True, sorted_axis=0)
    ok = (k1 >= 1) & (k1 < n_rows)
    k1 = jnp.clip(k1, 1, n_max - 1)
    k0 = k1 - 1
    ray = jnp.arange(n_rays)[:, None]
    n_extra = _knot_extra(env, knot_r, straight)
    a = _gather_knots(knots, k0, ray, n_extra=n_extra)[0]  # [n_rays, n_ranges]
    if straight:
        # a straight line from the knot before the range: depth by the slope zeta / xi, time s / c
        reached = ok & a.active & (knot_r[k1, ray] >= sr)
        c = env.ssp.coef[0, 0]
        dr = sr - a.range_m
        dr = jnp.where(reached & (dr > 0), dr, 0.0)
        s = dr / (c * a.xi)  # arc length (xi > 0)
        out = {f: getattr(a, f) for f in _FIELDS}
        out["range_m"] = jnp.broadcast_to(sr, dr.shape)
        out["depth_m"] = a.depth_m + dr * (a.zeta / a.xi)
        out["time_s"] = a.time_s + s / c
        out["q"] = a.q + a.p * (c * s)
        out["length_m"] = a.length_m + s if path_length else jnp.zeros_like(dr)
        out["n_caustic"] = a.n_caustic + (a.q * out["q"] < 0).astype(a.n_caustic.dtype)
        out["active"] = reached
        return RayState(**out)
    if _arcs(env, a.depth_m):
        # exact: between two knots a ray is one arc of one layer (every node and boundary ends a step), so
        # the sample is the knot before it moved along its arc to the range (no Hermite, no root iteration)
        next_r = knot_r[k1, ray]
        reached = ok & a.active & (next_r >= sr)
        st0 = {f: getattr(a, f) for f in _FIELDS}
        _, _, _, cos0, sin0, kap = _arc_layer(env.ssp, a.xi, a.zeta, a.depth_m)
        dr = sr - a.range_m
        dr = jnp.where(reached & (dr > 0), dr, 0.0)
        out = _arc_to_range(st0, cos0, sin0, kap, dr, length=path_length)
        out["range_m"] = jnp.broadcast_to(sr, dr.shape)
        out["n_caustic"] = a.n_caustic + (a.q * out["q"] < 0).astype(a.n_caustic.dtype)
        out["active"] = reached
        if not path_length:
            out["length_m"] = jnp.zeros_like(dr)
        return RayState(**out)
    b, b_zeta, b_p = _gather_knots(knots, k1, ray, n_extra=_KNOT_EXTRA)
    b_vals = {f: getattr(b, f) for f in _VARS}
    b_vals["zeta"], b_vals["p"] = b_zeta, b_p
    xi = a.xi
    ya = tuple(getattr(a, f) for f in _VARS)
    yb = tuple(b_vals[f] for f in _VARS)
    seg = None if env.ssp.kind == "munk" else _ssp.segment_index(env.ssp, ya[1])
    fa, fb = _deriv(env.ssp, xi, ya, seg), _deriv(env.ssp, xi, yb, seg)
    length = yb[6] - ya[6]
    cubics = [_cubic(y0, d0, y1, d1, length) for y0, d0, y1, d1 in zip(ya, fa, yb, fb)]
    c_rng = (cubics[0][0] - sr, cubics[0][1], cubics[0][2], cubics[0][3])
    h = _cubic_root(c_rng, ya[0] - sr, yb[0] - sr)
    vals = {f: _cubic_eval(c, h) for f, c in zip(_VARS, cubics)}
    vals["range_m"] = jnp.broadcast_to(sr, h.shape)
    reached = ok & a.active & (yb[0] >= sr)
    out = {f: getattr(a, f) for f in _FIELDS}
    out.update(vals)
    # a caustic (q through zero) inside the segment counts from there on
    out["n_caustic"] = a.n_caustic + (a.q * vals["q"] < 0).astype(a.n_caustic.dtype)
    out["active"] = reached
    return RayState(**out)


def _start(env: Environment, source_depth_m, launch_angles_rad, ds_m, stop_range_m, min_boundary_amplitude, order, straight=False):
    """What every tracing mode starts from: the launch state [n_rays], the stop range of each ray [n_rays]
    and the step (``(state, target) -> (state, zeta_end, p_end)``, elementwise over rays, so it runs on
    the whole batch with batch-level ``lax.cond`` inside)."""
    if order not in (2, 4):
        raise ValueError(f"order must be 2 or 4, got {order}")
    state = initial_state(env, source_depth_m, launch_angles_rad)
    dt = state.range_m.dtype
    n_rays = state.range_m.shape[0]
    ds = jnp.asarray(ds_m, dtype=dt)
    stop = jnp.broadcast_to(jnp.asarray(jnp.inf if stop_range_m is None else stop_range_m, dtype=dt), (n_rays,))

    def step3(st, tg, losses=None):
        return step_rays(env, ds, order, min_boundary_amplitude, tg, st, straight, losses)

    return state, stop, step3


def _moving(st: RayState, target):
    return jnp.any(st.active & (st.range_m < target))


def _finish(launch_angles_rad, final: RayState, stop, traj=None, samples=None, steps_taken=None) -> RayFan:
    # rays that reached the stop range are finished
    final = dataclasses.replace(final, active=final.active & (final.range_m < stop))
    return RayFan(jnp.asarray(launch_angles_rad), final, traj, samples, steps_taken)


@partial(jax.jit, static_argnames=("n_steps", "order", "min_boundary_amplitude"))
def trace_trajectories(env: Environment, source_depth_m, launch_angles_rad, ds_m, n_steps: int, *, stop_range_m=None,
                       min_boundary_amplitude: float = 0.0, order: int = 4) -> RayFan:
    """A fan of rays with the state after every step: ``RayFan.trajectories`` [n_rays, n_steps + 1]
    (column 0 the launch state), for plotting rays (``.ray`` files) and the thesis's exhaustive search.

    A checkpointed ``lax.scan`` of ``n_steps`` steps: reverse-mode differentiable, memory
    ``n_rays x n_steps``. Arguments as :func:`trace_fan`.
    """
    state, stop, step3 = _start(env, source_depth_m, launch_angles_rad, ds_m, stop_range_m, min_boundary_amplitude, order)

    def body(st, _):
        st = step3(st, stop)[0]
        return st, st

    # checkpointed: reverse mode keeps only the carry of each step and recomputes the step
    final, traj = jax.lax.scan(jax.checkpoint(body, prevent_cse=False), state, None, length=n_steps)
    traj = jax.tree_util.tree_map(lambda a0, a: jnp.concatenate([a0[:, None], jnp.swapaxes(a, 0, 1)], axis=1), state, traj)
    return _finish(launch_angles_rad, final, stop, traj=traj)


@partial(jax.jit, static_argnames=("n_steps", "order", "min_boundary_amplitude", "early_exit"))
def trace_final(env: Environment, source_depth_m, launch_angles_rad, ds_m, n_steps: int, *, stop_range_m=None,
                min_boundary_amplitude: float = 0.0, order: int = 4, early_exit: bool = False) -> RayFan:
    """A fan of rays, final state only (``RayFan.final`` [n_rays]): each ray at its stop range, or where it
    ended. Memory independent of ``n_steps``.

    ``early_exit`` (static): a ``while_loop`` that stops once every ray has ended (its cost is the
    longest ray's steps, ``RayFan.steps_taken`` counts each ray's; forward-mode differentiable only).
    Otherwise a checkpointed ``scan`` of ``n_steps`` steps (reverse-mode differentiable). Other
    arguments as :func:`trace_fan`.
    """
    state, stop, step3 = _start(env, source_depth_m, launch_angles_rad, ds_m, stop_range_m, min_boundary_amplitude, order)
    if early_exit:
        def cond(c):
            return (c[0] < n_steps) & _moving(c[1], stop)

        def wbody(c):
            return c[0] + 1, step3(c[1], stop)[0], c[2] + (c[1].active & (c[1].range_m < stop))

        n_rays = state.range_m.shape[0]
        _, final, steps_taken = jax.lax.while_loop(cond, wbody, (jnp.asarray(0), state, jnp.zeros((n_rays,), jnp.int32)))
        return _finish(launch_angles_rad, final, stop, steps_taken=steps_taken)

    def body(st, _):
        return step3(st, stop)[0], None

    final, _ = jax.lax.scan(jax.checkpoint(body, prevent_cse=False), state, None, length=n_steps)
    return _finish(launch_angles_rad, final, stop)


def straight_rays(env: Environment) -> bool | None:
    """Whether every ray in ``env`` is a straight line between boundary hits (one sound speed, a flat
    bottom; not Munk's formula), from its concrete values; None when they are traced (not known)."""
    try:
        coef = np.asarray(env.ssp.coef)
        depth = np.asarray(env.bathymetry.depth_m)
    except (TypeError, jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        return None
    return env.ssp.kind != "munk" and bool(np.all(coef[:, 1:] == 0) and np.ptp(coef[:, 0]) == 0 and np.ptp(depth) == 0)


def trace_sampled(env: Environment, source_depth_m, launch_angles_rad, ds_m, n_steps: int, sample_ranges_m, *, stop_range_m=None,
                  min_boundary_amplitude: float = 0.0, order: int = 4, ray_chunk: int | None = None,
                  devices: int | None = None, path_length: bool = True, straight: bool = False) -> RayFan:
    """A fan of rays recorded exactly at ``sample_ranges_m`` (increasing [n_ranges]): ``RayFan.samples``
    [n_rays, n_ranges] (``active`` marks the samples a ray reached), with the final state and each
    ray's step count. Sample ranges cost no steps: dense output between the steps
    (:func:`_sample_knots`).

    Each chunk of rays is a ``while_loop`` that ends once its rays are done (forward-mode
    differentiable only).

    Args:
        ray_chunk: static; trace the fan in chunks of this many adjacent rays one after another, each
            with its own loop (short-lived steep rays then cost little) and knot memory
            ``(n_steps + 1) x ray_chunk``. None: one chunk.
        devices: static; several chunks are split over this many local devices
            (:mod:`acoustix.parallel`; default all, 1 = single-device).
        path_length: static; False: the samples' ``length_m`` (arc length) may be left uncomputed
            (zeros), for a caller that never reads it (transmission loss without volume absorption).
            The final state's ``length_m`` is always exact.
        straight: static; True only where the water is isovelocity over a flat bottom
            (:func:`straight_rays` of the concrete ``env``; a concrete ``env`` that is not is a
            ValueError): straight rays, closed-form steps and samples (:func:`_straight_advance`), a
            smaller and faster program. Under differentiation w.r.t. the environment leave it False (the
            tracer's derivative w.r.t. the sound-speed gradient needs the curved rays).
        others: as :func:`trace_fan`.
    """
    if straight and straight_rays(env) is False:
        raise ValueError("trace_sampled(straight=True): the rays are straight lines only in water of one sound speed over a flat "
                         "bottom; this environment's sound speed varies or its bottom slopes (leave straight=False)")
    return _trace_sampled(env, source_depth_m, launch_angles_rad, ds_m, n_steps, sample_ranges_m, stop_range_m=stop_range_m,
                          min_boundary_amplitude=min_boundary_amplitude, order=order, ray_chunk=ray_chunk, devices=devices,
                          path_length=path_length, straight=straight)


@partial(jax.jit, static_argnames=("n_steps", "order", "min_boundary_amplitude", "ray_chunk", "devices", "path_length", "straight"))
def _trace_sampled(env: Environment, source_depth_m, launch_angles_rad, ds_m, n_steps: int, sample_ranges_m, *, stop_range_m=None,
                   min_boundary_amplitude: float = 0.0, order: int = 4, ray_chunk: int | None = None,
                   devices: int | None = None, path_length: bool = True, straight: bool = False) -> RayFan:
    """The traced body of :func:`trace_sampled` (its arguments)."""
    state, stop, step3 = _start(env, source_depth_m, launch_angles_rad, ds_m, stop_range_m, min_boundary_amplitude, order, straight)
    n_rays = state.range_m.shape[0]
    sr = jnp.asarray(sample_ranges_m, dtype=state.range_m.dtype)
    rows = n_steps + 1

    def run_chunk(args):
        st0, tg = args
        # the carry and the knots are packed rows (:func:`pack_rays`): one row update a step. Row 0 holds the
        # start, the rest zeros (ranges +inf); built with where over an iota, not full(...).at[0].set(...),
        # which XLA folds into a [rows, rays, F] constant baked into the executable (slow to store and load)
        n_extra = _knot_extra(env, st0.depth_m, straight)
        ends = lambda st, z, p: (st, z, p)[1:1 + n_extra]  # noqa: E731  (the extra rows kept: zeta, p at the step's end)
        row0 = pack_rays(st0, *ends(st0, st0.zeta, st0.p))  # [F, rays]
        losses = straight_losses(env, _straight_grazing(env, st0.zeta)) if straight else None  # (each ray's, once)
        fill = jnp.where(jnp.arange(row0.shape[0]) == _FIELDS.index("range_m"), jnp.asarray(jnp.inf, row0.dtype), 0.0)[:, None]
        first = (jnp.arange(rows) == 0)[:, None, None]
        knots = jnp.where(first, row0[None], fill)  # [rows, F, rays]

        def cond(c):
            return (c[0] < n_steps) & _moving(unpack_rays(c[1], n_extra=n_extra)[0], tg)

        def body(c):
            i, row, kn, taken = c
            st = unpack_rays(row, n_extra=n_extra)[0]
            taken = taken + (st.active & (st.range_m < tg))
            st, z1, p1 = step3(st, tg, losses)
            row = pack_rays(st, *ends(st, z1, p1))
            return i + 1, row, jax.lax.dynamic_update_slice_in_dim(kn, row[None], i + 1, axis=0), taken

        taken0 = jnp.zeros(st0.range_m.shape, jnp.int32)
        i, row, kn, taken = jax.lax.while_loop(cond, body, (jnp.asarray(0), row0, knots, taken0))
        return unpack_rays(row, n_extra=n_extra)[0], _sample_knots(env, kn, i + 1, sr, path_length, straight), taken

    chunk = n_rays if ray_chunk is None else max(1, min(int(ray_chunk), n_rays))
    n_chunks = -(-n_rays // chunk)
    n_dev = _parallel.devices_for(n_chunks, devices)
    n_chunks = n_dev * -(-n_chunks // n_dev)
    pad = n_chunks * chunk - n_rays
    if n_chunks == 1:
        final, samples, steps_taken = run_chunk((state, stop))
    else:
        split = lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)]).reshape((n_chunks, chunk) + a.shape[1:])  # noqa: E731
        fin_c, smp_c, tk_c = _parallel.map_over_devices(run_chunk, jax.tree_util.tree_map(split, (state, stop)), n_dev)
        join = lambda a: a.reshape((n_chunks * chunk,) + a.shape[2:])[:n_rays]  # noqa: E731
        # (whole on every device: the callers' work along the ray axis is not split, see parallel.replicated)
        final, samples, steps_taken = _parallel.replicated(jax.tree_util.tree_map(join, (fin_c, smp_c, tk_c)), n_dev)
    return _finish(launch_angles_rad, final, stop, samples=samples, steps_taken=steps_taken)


def trace_fan(env: Environment, source_depth_m, launch_angles_rad, ds_m, n_steps: int, *, mode: str = "trajectories",
              stop_range_m=None, sample_ranges_m=None, min_boundary_amplitude: float = 0.0, order: int = 4,
              early_exit: bool = False, ray_chunk: int | None = None, devices: int | None = None) -> RayFan:
    """Trace a fan of rays from a point source at range 0 and depth ``source_depth_m``: one call for
    the three tracing modes, each its own function -- :func:`trace_trajectories` (every step),
    :func:`trace_final` (final state only) and :func:`trace_sampled` (the state at given ranges).
    An option of another mode is refused, never ignored.

    Args:
        env: the :class:`~acoustix.environment.Environment`.
        source_depth_m: scalar source depth (m, below the surface).
        launch_angles_rad: [n_rays] launch angles, radians from horizontal, positive down.
        ds_m: arc-length step (m), as in the thesis (eqs. 6.2-6.4).
        n_steps: static step budget (each boundary hit, sound-speed node, bathymetry vertex and the stop range uses
            one step); with ``sample_ranges_m`` or ``early_exit`` it caps each ``while_loop``.
        mode: 'trajectories' (:func:`trace_trajectories`) or 'carry' (:func:`trace_final`, or
            :func:`trace_sampled` with ``sample_ranges_m``).
        stop_range_m: scalar or [n_rays]; each ray stops exactly at this range (default: never).
        sample_ranges_m: optional increasing [n_ranges], with mode 'carry': see :func:`trace_sampled`.
        min_boundary_amplitude: static; a ray ends when its product of |R| drops below this (0: never).
        order: static, 4 (RK4, default) or 2 (midpoint).
        early_exit: static; mode 'carry' without samples: see :func:`trace_final`.
        ray_chunk, devices: static; with ``sample_ranges_m``: see :func:`trace_sampled`.

    Returns:
        :class:`RayFan`. Differentiable w.r.t. ``env`` array leaves, source depth, launch angles and
        stop/sample ranges. Pure; a plain function that calls one of the three jitted ones (they
        recompile only per shape and static setting), so it may itself be called inside ``jit``.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    sampled = sample_ranges_m is not None
    if sampled and mode == "trajectories":
        raise ValueError("sample_ranges_m records samples, not trajectories: use mode='carry' with it")
    if early_exit and (mode == "trajectories" or sampled):
        raise ValueError("early_exit applies to mode='carry' without sample_ranges_m (a sampled fan always stops when its rays are done)")
    if not sampled and (ray_chunk is not None or devices is not None):
        raise ValueError("ray_chunk and devices split a sampled fan: they need sample_ranges_m")
    common = dict(stop_range_m=stop_range_m, min_boundary_amplitude=min_boundary_amplitude, order=order)
    if sampled:
        return trace_sampled(env, source_depth_m, launch_angles_rad, ds_m, n_steps, sample_ranges_m, ray_chunk=ray_chunk,
                             devices=devices, **common)
    if mode == "carry":
        return trace_final(env, source_depth_m, launch_angles_rad, ds_m, n_steps, early_exit=early_exit, **common)
    return trace_trajectories(env, source_depth_m, launch_angles_rad, ds_m, n_steps, **common)


def steps_needed(max_range_m: float, ds_m: float, max_angle_rad: float, water_depth_m: float, c_ratio: float = 1.0,
                 n_samples: int = 0, ssp_depths_m=None) -> int:
    """A safe static step count for rays up to ``max_angle_rad`` to reach ``max_range_m``.

    Horizontal progress per unit arc is ``c xi >= cos(theta_max) c_min / c_source``; each boundary hit
    uses one extra step, and so does each crossing of an interior node of a sound-speed table
    (``ssp_depths_m``, the table's depths): those are estimated from the vertical distance a ray at
    ``max_angle_rad`` travels, twice over (refracted rays turn, and a turning ray crosses the nodes
    near its turning depth twice). Sample ranges cost no steps (dense output); ``n_samples`` only adds
    slack. ``c_ratio`` = c_source / c_min (>= 1).
    """
    cos_min = max(math.cos(max_angle_rad), 1e-6)
    path = max_range_m * c_ratio / cos_min
    vertical = path * math.sin(min(max_angle_rad, math.pi / 2))
    bounces = vertical / max(water_depth_m, 1e-9) + 2
    nodes = 0.0
    if ssp_depths_m is not None:
        z = [float(v) for v in ssp_depths_m]
        interior = [v for v in z[1:-1] if 0.0 < v < water_depth_m]
        if interior:
            nodes = 2.0 * len(interior) * (vertical / max(water_depth_m, 1e-9) + 1.0)
    return int(math.ceil(path / ds_m + bounces + nodes + n_samples + 2))


@persistent_jit
def _speed_contrast(ssp, max_depth_m, source_depth_m):
    """(the least sound speed over 256 depths from the surface to ``max_depth_m``, c at the source): one
    stored program, so a host-side step budget costs no tracing in a new process."""
    z = jnp.linspace(0.0, 1.0, 256) * max_depth_m
    return jnp.min(_ssp.sound_speed(ssp, z)), _ssp.sound_speed(ssp, source_depth_m)


def steps_for(env: Environment, source_depth_m: float, max_range_m: float, ds_m: float, max_angle_rad: float) -> int:
    """:func:`steps_needed` for an environment: its shallowest water depth, its sound-speed contrast
    (``c_source / c_min`` over the water column), the nodes of its sound-speed table and its
    bathymetry vertices (each an event). Host-side."""
    import numpy as np

    depth = np.asarray(env.bathymetry.depth_m, dtype=float)
    c_min, c_src = (float(v) for v in _speed_contrast(env.ssp, np.asarray(depth.max()), np.asarray(float(source_depth_m))))
    ratio = max(1.0, c_src / c_min)
    nodes = None if env.ssp.kind == "munk" else np.asarray(env.ssp.depth_m, dtype=float)
    vertices = int(np.sum(np.asarray(env.bathymetry.range_m) < float(max_range_m)))  # each is one event per ray
    return steps_needed(float(max_range_m), float(ds_m), float(max_angle_rad), float(depth.min()), ratio, n_samples=vertices,
                        ssp_depths_m=nodes)

"""Eigenray delays in closed form: C-linear water (sound speed piecewise linear in depth) over a flat
bottom, range independent.

In a layer where ``c(z) = c_a + g (z - a)`` a ray of horizontal slowness (ray parameter) ``p`` is an
arc of a circle, and its range and travel time across any part of the layer are closed forms
(e.g. Jensen, Kuperman, Porter & Schmidt, *Computational Ocean Acoustics*, 2nd ed., sec. 3.3;
Cerveny 2001, sec. 3.7). With ``s(c) = sqrt(1 - p^2 c^2)`` (the cosine of the ray's angle from the
vertical) the ray between the depths where the speed is ``c_1`` and ``c_2`` advances

    range  = (s_1 - s_2) / (p g) = p (z_2 - z_1) (c_1 + c_2) / (s_1 + s_2)
    time   = (artanh s_1 - artanh s_2) / g = artanh(g y) / g,  y = p^2 (z_2 - z_1) (c_1 + c_2) / ((s_1 + s_2)(1 - s_1 s_2))

(the right-hand forms hold for any ``g``, zero included, with no cancellation). A ray turns where
``p c(z) = 1``; clamping ``c`` to ``1 / p`` makes the same formulas integrate a layer up to a turning
depth and nothing beyond it, so :func:`_cumulative` (the range and time from the surface down to a
depth, over the part of the water column the ray can reach) holds for every ``p``.

A ray launched from the source at depth ``z_s`` oscillates between the depths ``z_top(p)`` (the
surface, a reflection, or a turning depth) and ``z_bot(p)`` (the bottom or a turning depth) around
``z_s`` (:func:`_region`). A path is its start direction (down or up) and its number of turns
``k``; its range and travel time to a receiver depth are sums of :func:`_cumulative` differences
(:func:`family`). The eigenrays to ``(r, z)`` are the roots ``R(theta) = r`` of every family on a
fan of launch angles (brackets of sign changes, then bisection to the last bit), so the delays are
exact to rounding (about 1e-12 s), not to a step size; the travel-time gradient of an eigenray is its
slowness ``(p, +-sqrt(c(z)^-2 - p^2))`` (Fermat). No ray is traced and no loop runs over steps, so
the compiled programs are small and fast to build.

Scope: a ``c-linear`` table (Bellhop's ``C``) over a flat bottom, in float64 (the closed forms
difference cumulative ranges of kilometres and ``1 - p c`` near turning depths). Paths with more than
``max_turns`` turns (reflections and refraction turns together) are not listed: every path with at
most ``max_bounces`` reflections is, unless it also turns by refraction more than
``max_turns - max_bounces`` times (a duct around the source that no boundary closes). A launch angle
within ``ANGLE_FLOOR_RAD`` of the horizontal is not resolved.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.navigation.shoot import second_order_delays, second_order_slowness

__all__ = ["ANGLE_FLOOR_RAD", "LayeredDelayModel", "family", "layered_applies", "layered_delay_model", "layered_eigenrays",
           "layered_profile"]

# the smallest launch angle of the fan (from the horizontal, either way)
ANGLE_FLOOR_RAD = 1e-7
# safeguarded Newton passes per eigenray (from the fan bracket's linear estimate; bisection where a
# Newton step would leave the bracket)
_ITERATIONS = 16


def layered_applies(env) -> bool:
    """Whether ``env`` is C-linear water over a flat bottom (host-side): a ``c-linear`` table with no
    curvature terms and one bottom depth."""
    ssp = env.ssp
    if ssp.kind != "c-linear":
        return False
    coef = np.asarray(ssp.coef, dtype=float)
    depths = np.asarray(env.bathymetry.depth_m, dtype=float)
    return bool(np.all(coef[:, 2:] == 0.0) and np.ptp(depths) == 0.0)


def layered_profile(env) -> tuple[np.ndarray, np.ndarray]:
    """The layers of a C-linear ``env`` between the surface (0) and its flat bottom: node depths
    [L + 1] (0 first, the bottom last, the table's nodes between) and the sound speed at each
    (the table's own segments, extrapolated past its ends as the tracer does)."""
    if not layered_applies(env):
        raise ValueError("layered_profile: expected a c-linear sound-speed table over a flat bottom")
    nodes = np.asarray(env.ssp.depth_m, dtype=float)
    coef = np.asarray(env.ssp.coef, dtype=float)
    bottom = float(np.asarray(env.bathymetry.depth_m, dtype=float).ravel()[0])
    z = np.unique(np.concatenate([[0.0, bottom], nodes[(nodes > 0.0) & (nodes < bottom)]]))
    k = np.clip(np.searchsorted(nodes, z, side="right") - 1, 0, len(nodes) - 2)
    c = coef[k, 0] + coef[k, 1] * (z - nodes[k])
    if np.any(~np.isfinite(c)) or np.any(c <= 0):
        raise ValueError(f"layered_profile: sound speeds must be finite and > 0, got {c}")
    return z, c


def _select(c, x, y):
    """``jnp.where(c, x, y)`` as one ``lax.select`` (no nested jit: ~100 of them made the localiser's
    program slower to trace and compile)."""
    x, y = jnp.asarray(x), jnp.asarray(y)
    dt = jnp.result_type(x, y)
    shape = jnp.broadcast_shapes(jnp.shape(c), x.shape, y.shape)
    b = lambda a, d: jnp.broadcast_to(a if a.dtype == d else jax.lax.convert_element_type(a, d), shape)  # noqa: E731
    return jax.lax.select(b(jnp.asarray(c), jnp.bool_), b(x, dt), b(y, dt))


def _where_of(xp):
    return np.where if xp is np else _select


def _speed(xp, zn, cn, z):
    """(c, dc/dz) at depths ``z`` (any shape) on the layers (nodes ``zn``, speeds ``cn``); ``xp`` is
    numpy (host-side) or jax.numpy."""
    z = xp.asarray(z)
    k = xp.clip(xp.sum(z[..., None] >= zn[1:-1], axis=-1), 0, zn.shape[0] - 2)
    g = (cn[k + 1] - cn[k]) / (zn[k + 1] - zn[k])
    return cn[k] + g * (z - zn[k]), g


def _cumulative(xp, zn, cn, p, z):
    """(range, time) of a ray of ray parameter ``p [...]`` from the surface down to each depth
    ``z [..., n]`` over the depths it can reach (see the module docstring): two [..., n] arrays."""
    where = _where_of(xp)
    a, b, ca, cb = zn[:-1], zn[1:], cn[:-1], cn[1:]
    g = (cb - ca) / (b - a)
    p = p[..., None, None]
    zz = xp.clip(z[..., None], a, b)  # [..., n, L]
    cz = ca + g * (zz - a)
    # p c clamped to 1 (not c to 1 / p: p (1 / p) is not 1 in floating point, and s = sqrt(1 - p c)
    # would be ~1e-8 at a turning depth instead of 0, 1e-4 m of range)
    u1, u2 = xp.minimum(p * ca, 1.0), xp.minimum(p * cz, 1.0)
    c1, c2 = u1 / p, u2 / p
    s1 = xp.sqrt((1.0 - u1) * (1.0 + u1))
    s2 = xp.sqrt((1.0 - u2) * (1.0 + u2))
    flat = g == 0
    # the reachable thickness between the layer's top and zz
    dz = where(flat, where(u1 < 1.0, zz - a, 0.0), (c2 - c1) / where(flat, 1.0, g))
    den = s1 + s2
    ok = den > 0
    den = where(ok, den, 1.0)
    q = dz * (c1 + c2) / den
    # 1 - s1 s2 without cancellation (both near 1 for steep rays)
    one_m = 0.5 * (p * p * (c1 * c1 + c2 * c2) + (s1 - s2) ** 2)
    y = where(ok, p * p * q / where(ok, one_m, 1.0), 0.0)
    x = g * y
    small = xp.abs(x) < 1e-4
    xs = where(small, 0.5, x)
    ratio = where(small, 1.0 + x * x / 3.0, xp.arctanh(xs) / xs)
    return xp.sum(where(ok, p * q, 0.0), axis=-1), xp.sum(y * ratio, axis=-1)


def _region(xp, zn, cn, p, zs):
    """The depths a ray of parameter ``p`` from ``zs`` oscillates between, evaluated a hair inside
    the blocked depths where they are turning depths (there ``p c`` is clamped to exactly 1, see
    :func:`_cumulative`): (z_top, z_bot, top is the surface (a reflection), bottom is the seabed (a
    reflection)). The blocked depths (``p c >= 1``) of each layer are one interval, in closed form."""
    where = _where_of(xp)
    a, b, ca, cb = zn[:-1], zn[1:], cn[:-1], cn[1:]
    g = (cb - ca) / (b - a)
    p = p[..., None]
    ba, bb = p * ca >= 1.0, p * cb >= 1.0
    zc = a + (1.0 / p - ca) / where(g == 0, 1.0, g)
    lo = where(ba, a, where(bb, zc, xp.inf))
    hi = where(bb, b, where(ba, zc, -xp.inf))
    top = xp.max(where(lo <= zs, xp.minimum(hi, zs), -xp.inf), axis=-1)
    bot = xp.min(where(hi >= zs, xp.maximum(lo, zs), xp.inf), axis=-1)
    top_r, bot_r = ~xp.isfinite(top), ~xp.isfinite(bot)
    hair = 1e-9 * (1.0 + zn[-1])
    return where(top_r, zn[0], top - hair), where(bot_r, zn[-1], bot + hair), top_r, bot_r


def _tables(max_turns: int):
    """Per family (start direction up = 0/1, turns k = 0..max_turns): the integer weights ``w`` of
    ``(G(z_s), G(z_top), G(z_bot), G(z_r))`` whose sum is the path's range (and time) [2, K+1, 4]
    (the last is +1 where the path arrives going down, -1 going up), its turns at the top and at
    the bottom [2, K+1] (the far side first, alternating). Host-side constants."""
    w = np.zeros((2, max_turns + 1, 4), np.int64)
    n_top = np.zeros((2, max_turns + 1), np.int64)
    n_bot = np.zeros((2, max_turns + 1), np.int64)
    for up in (0, 1):
        for k in range(max_turns + 1):
            first, later = (k + 1) // 2, k // 2
            n_top[up, k], n_bot[up, k] = (first, later) if up else (later, first)
            if k == 0:
                w[up, k] = (1, 0, 0, -1) if up else (-1, 0, 0, 1)
                continue
            odd = k % 2
            # up: zs -> top, (k - 1) half cycles, then down to zr (k odd) or up from the bottom (k even)
            if up:
                w[up, k] = (1, -1 - (k - 1) - odd, (k - 1) + (1 - odd), odd - (1 - odd))
            else:
                w[up, k] = (-1, -(k - 1) - (1 - odd), 1 + (k - 1) + odd, (1 - odd) - odd)
    return w, n_top, n_bot


def _fan_table(zn, cn, zs, theta):
    """Host-side (numpy) per launch angle ``theta [N]``: p, the region (:func:`_region`) and the
    cumulative range and time at (z_s, z_top, z_bot) [N, 3], none of which depends on the receiver."""
    with np.errstate(all="ignore"):
        p = np.cos(theta) / _speed(np, zn, cn, zs)[0]
        top, bot, top_r, bot_r = _region(np, zn, cn, p, zs)
        g_r, g_t = _cumulative(np, zn, cn, p, np.stack([np.full_like(p, zs), top, bot], axis=-1))
    return dict(p=p, top=top, bot=bot, top_r=top_r, bot_r=bot_r, g_r=g_r, g_t=g_t)


def _rows(model, zr, up=None, k=None):
    """The families' constants at receiver depth ``zr``: weights [..., 4], turns at the top and at
    the bottom [...], and whether a turn-free family reaches ``zr`` (down-going below the source,
    up-going above it). Every family [2, K+1] when ``up``, ``k`` are None, else those of ``up``, ``k``."""
    w, n_top, n_bot = (jnp.asarray(a) for a in _tables(model.max_turns))
    zs = model.source_depth_m
    if up is None:
        up, k = jnp.arange(2)[:, None], jnp.arange(model.max_turns + 1)[None, :]
    else:
        w, n_top, n_bot = w[up, k], n_top[up, k], n_bot[up, k]
    reach = _select(k == 0, _select(up == 1, zr <= zs, zr >= zs), True)
    return w.astype(zr.dtype), n_top, n_bot, jnp.broadcast_to(reach, n_top.shape)


def _combine(t, g_r, g_t, zr, rows):
    """A family's range, time, validity and reflections from the per-angle table ``t``, the
    cumulative at the receiver ``g_r``, ``g_t``, ``zr`` and the families' :func:`_rows` (broadcast)."""
    w, n_top, n_bot, reach = rows
    rng = jnp.sum(w[..., :3] * t["g_r"], axis=-1) + w[..., 3] * g_r
    tim = jnp.sum(w[..., :3] * t["g_t"], axis=-1) + w[..., 3] * g_t
    valid = (zr >= t["top"]) & (zr <= t["bot"]) & reach
    return dict(range_m=rng, time_s=tim, valid=valid, n_surface=_select(t["top_r"], n_top, 0),
                n_bottom=_select(t["bot_r"], n_bot, 0), sign=jnp.broadcast_to(w[..., 3], rng.shape), p=t["p"])


def _fan(model, zr, stride: int = 1):
    """Every family on the model's fan (every ``stride``-th angle) at depth ``zr`` []: fields
    [2, K + 1, N] (up, turns, angle); only the cumulative at the receiver is computed here (the rest
    is the model's fan table)."""
    t = dict(p=model.fan_p, top=model.fan_top, bot=model.fan_bot, top_r=model.fan_top_r, bot_r=model.fan_bot_r,
             g_r=model.fan_g_r, g_t=model.fan_g_t)
    t = {n: v[::stride] for n, v in t.items()}
    g_r, g_t = _cumulative(jnp, model.node_depth_m, model.node_speed_m_s, t["p"], jnp.broadcast_to(zr, t["p"].shape)[:, None])
    w, n_top, n_bot, reach = _rows(model, zr)
    return _combine(t, g_r[:, 0], g_t[:, 0], zr, (w[:, :, None, :], n_top[..., None], n_bot[..., None], reach[..., None]))


def family(model, theta, zr, rows, cs=None):
    """Range, time and reflections of the paths of families ``rows`` (:func:`_rows`) launched at
    ``|theta|`` from the horizontal to receiver depth ``zr`` [] (``cs``: the sound speed at the
    source, when known).

    Returns:
        dict of range_m, time_s, valid (the receiver depth is on the path), n_surface, n_bottom,
        sign (+1: the path arrives going down, -1: up), p (ray parameter, s/m).
    """
    zn, cn, zs = model.node_depth_m, model.node_speed_m_s, model.source_depth_m
    cs = _speed(jnp, zn, cn, zs)[0] if cs is None else cs
    p = jnp.cos(theta) / cs
    top, bot, top_r, bot_r = _region(jnp, zn, cn, p, zs)
    z4 = jnp.stack([jnp.broadcast_to(zs, p.shape), top, bot, jnp.broadcast_to(zr, p.shape)], axis=-1)
    g_r, g_t = _cumulative(jnp, zn, cn, p, z4)
    t = dict(p=p, top=top, bot=bot, top_r=top_r, bot_r=bot_r, g_r=g_r[..., :3], g_t=g_t[..., :3])
    return _combine(t, g_r[..., 3], g_t[..., 3], zr, rows)


def _keep(model, f):
    return f["n_surface"] + f["n_bottom"] <= model.max_bounces


# the fan's rays beside each node's critical angle are this far from it (rad)
_NODE_OFFSET_RAD = 1e-9

# the launch-angle offset of the central difference that gives d range / d theta at an eigenray
_DTHETA = 1e-7


def layered_eigenrays(model, range_m, depth_m):
    """The eigenrays of ``model`` to one point (range from the source, depth): every family's
    brackets on the fan, the ``2 n_max`` earliest (by the bracket's linear estimate) bisected to the
    root, the ``n_max`` earliest kept, with their local travel-time field.

    Returns:
        dict of fields [n_max]: delay_s (0 where not valid), valid, xi, zeta (the slowness: d tau /
        d range, d tau / d depth), t_rr, t_rz, t_zz (second derivatives), launch_rad (signed:
        positive down), n_surface, n_bottom.
    """
    r = jnp.asarray(range_m, dtype=model.launch_rad.dtype)
    zr = jnp.asarray(depth_m, dtype=model.launch_rad.dtype)
    f = _fan(model, zr)
    d = f["range_m"] - r
    neg = d < 0
    keep = _keep(model, f)
    ok = f["valid"][..., :-1] & f["valid"][..., 1:] & (neg[..., :-1] != neg[..., 1:]) & (keep[..., :-1] | keep[..., 1:])
    d0, d1 = d[..., :-1], d[..., 1:]
    w = _select(ok, d0 / _select(ok, d0 - d1, 1.0), 0.0)
    est = f["time_s"][..., :-1] + w * (f["time_s"][..., 1:] - f["time_s"][..., :-1])
    # The fold: the ray that turns exactly at the receiver depth (p = 1 / c(z_r)), where the families
    # k and k + 1 of one start direction meet and end (the shallower rays do not reach z_r). A root
    # between it and the first fan ray past it is bracketed by the fold ray itself.
    zn, cn = model.node_depth_m, model.node_speed_m_s
    cs = _speed(jnp, zn, cn, model.source_depth_m)[0]
    c, cz = _speed(jnp, zn, cn, zr)
    ratio = cs / c
    th_f = jnp.arccos(jnp.minimum(ratio, 1.0))
    n = model.launch_rad.shape[0]
    jf = jnp.clip(jnp.searchsorted(model.launch_rad, th_f, side="right"), 1, n - 1)
    ff = family(model, jnp.broadcast_to(th_f, (2, model.max_turns + 1)), zr, _rows(model, zr), cs)
    df = ff["range_m"] - r
    at = lambda a: a[..., jf]  # noqa: E731
    ok_f = ((ratio < 1.0) & (th_f > model.launch_rad[0]) & ff["valid"] & at(f["valid"]) & ~f["valid"][..., jf - 1]
            & ((df < 0) != at(neg)) & (_keep(model, ff) | at(keep)))
    w_f = _select(ok_f, df / _select(ok_f, df - at(d), 1.0), 0.0)
    est_f = ff["time_s"] + w_f * (at(f["time_s"]) - ff["time_s"])
    n_c = 2 * model.n_max
    n_fan = ok.size
    all_ok = jnp.concatenate([ok.ravel(), ok_f.ravel()])
    all_w = jnp.concatenate([w.ravel(), w_f.ravel()])
    _, idx = jax.lax.top_k(-_select(all_ok, jnp.concatenate([est.ravel(), est_f.ravel()]), jnp.inf), n_c)
    found = all_ok[idx]
    fold = idx >= n_fan
    iu, ik, ij = jnp.unravel_index(_select(fold, 0, idx), ok.shape)
    fu, fk = jnp.unravel_index(_select(fold, idx - n_fan, 0), ok_f.shape)
    iu, ik = _select(fold, fu, iu), _select(fold, fk, ik)
    lo_neg = _select(fold, df[fu, fk] < 0, neg[iu, ik, ij])
    lo0 = _select(fold, th_f, model.launch_rad[ij])
    hi0 = _select(fold, model.launch_rad[jf], model.launch_rad[ij + 1])
    # Safeguarded Newton on the launch angle: each pass evaluates the iterate and its two neighbours at
    # +-_DTHETA (the central difference of range in launch angle: Newton's slope, and at the root the
    # local field's), shrinks the bracket to the side of the root, and steps by Newton where that
    # stays inside the bracket, else bisects. The last pass's evaluation is the answer: one copy of
    # the path's closed form.
    rows = _rows(model, zr, iu, ik)  # each candidate's family, fixed through the passes
    rows3 = (rows[0][None], rows[1][None], rows[2][None], rows[3][None])
    offset = jnp.asarray([0.0, -_DTHETA, _DTHETA])[:, None]

    def newton(_, c):
        lo, hi, x, _, _ = c
        e = family(model, x[None, :] + offset, zr, rows3, cs)
        fx = e["range_m"][0] - r
        same = (fx < 0) == lo_neg
        lo, hi = _select(same, x, lo), _select(same, hi, x)
        slope = (e["range_m"][2] - e["range_m"][1]) / (2.0 * _DTHETA)
        step = x - fx / _select(slope != 0, slope, 1.0)
        inside = (slope != 0) & (step > lo) & (step < hi)
        return lo, hi, _select(fx == 0, x, _select(inside, step, 0.5 * (lo + hi))), e, x

    x0 = lo0 + all_w[idx] * (hi0 - lo0)  # the bracket's linear estimate
    zf, zi, zb = jnp.zeros((3, n_c), r.dtype), jnp.zeros((3, n_c), rows[1].dtype), jnp.zeros((3, n_c), bool)
    e0 = dict(range_m=zf, time_s=zf, valid=zb, n_surface=zi, n_bottom=zi, sign=zf, p=zf)
    # e3: the last pass's evaluation, at x_eval
    _, _, _, e3, x_eval = jax.lax.fori_loop(0, _ITERATIONS, newton, (lo0, hi0, x0, e0, x0))
    e = {n: v[0] for n, v in e3.items()}
    good = found & e["valid"] & _keep(model, e) & (jnp.abs(e["range_m"] - r) <= 1e-6 * (1.0 + jnp.abs(r)))
    order = jnp.argsort(_select(good, e["time_s"], jnp.inf))[: model.n_max]
    good = good[order]
    pick = lambda a: a[..., order]  # noqa: E731
    p, sign = pick(e["p"]), pick(e["sign"]).astype(r.dtype)
    zeta_abs = jnp.sqrt(jnp.maximum(1.0 / (c * c) - p * p, 0.0))
    zeta = sign * zeta_abs
    # the local field: R(p, z) = r along the eigenray, dp/dr = 1 / R_p, dp/dz = -R_z / R_p with
    # R_z = sign p / |zeta| (the range density at the receiver); d zeta / dz by the eikonal
    theta = pick(x_eval)
    r_p = pick(e3["range_m"][2] - e3["range_m"][1]) / (2.0 * _DTHETA) / (-jnp.sin(theta) / cs)
    ok_f = good & (zeta_abs > 0) & (r_p != 0)
    r_p = _select(ok_f, r_p, 1.0)
    t_rr = 1.0 / r_p
    t_rz = -(sign * p / _select(ok_f, zeta_abs, 1.0)) / r_p
    t_zz = (-cz / c**3 - p * t_rz) / _select(ok_f, zeta, 1.0)
    z0 = lambda a: _select(ok_f, a, 0.0)  # noqa: E731
    return dict(delay_s=_select(good, pick(e["time_s"]), 0.0), valid=good, xi=_select(good, p, 0.0), zeta=_select(good, zeta, 0.0),
                t_rr=z0(t_rr), t_rz=z0(t_rz), t_zz=z0(t_zz), launch_rad=_select(pick(iu) == 1, -1.0, 1.0) * theta,
                n_surface=pick(e["n_surface"]), n_bottom=pick(e["n_bottom"]))


# the coarse grid uses every second ray of the fan: it only ranks the starts (half the work)
_GRID_STRIDE = 2


@jax.jit
def _grid(model, ranges_m, depths_m):
    """:meth:`LayeredDelayModel.grid_delays`' work, one compiled program: depth by depth, the first
    and the last fan bracket of every family at every range (a family has one root at a point, or
    three about a caustic), the delay by the cubic Hermite in range (its slope is the ray parameter:
    ``d tau / d r = p`` along a depth), the ``n_max`` earliest kept."""
    r = ranges_m - model.source_range_m

    def column(zr):
        f = _fan(model, zr, _GRID_STRIDE)
        keep = _keep(model, f)
        R, T = f["range_m"], f["time_s"]
        p = jnp.broadcast_to(f["p"], R.shape)
        n = R.shape[-1]
        ok = f["valid"][..., :-1] & f["valid"][..., 1:] & (keep[..., :-1] | keep[..., 1:])
        below = R[..., None] < r  # [2, K+1, N, n_r]
        cross = ok[..., None] & (below[..., :-1, :] != below[..., 1:, :])
        has = jnp.any(cross, axis=2)  # [2, K+1, n_r]
        first = jnp.argmax(cross, axis=2)
        last = n - 2 - jnp.argmax(cross[:, :, ::-1, :], axis=2)
        iu, ik = jnp.arange(2)[:, None, None], jnp.arange(R.shape[1])[None, :, None]
        ts = []
        for j in (first, last):
            g = lambda a, o: a[iu, ik, j + o]  # noqa: E731
            R0, R1, T0, T1, p0, p1 = g(R, 0), g(R, 1), g(T, 0), g(T, 1), g(p, 0), g(p, 1)
            h = _select(has, R1 - R0, 1.0)
            u = _select(has, (r - R0) / h, 0.0)
            t = ((2 * u**3 - 3 * u**2 + 1) * T0 + (u**3 - 2 * u**2 + u) * p0 * h + (-2 * u**3 + 3 * u**2) * T1 + (u**3 - u**2) * p1 * h)
            ts.append(_select(has, t, jnp.inf))
        # one root: first == last, listed once
        ts[1] = _select(last > first, ts[1], jnp.inf)
        t = jnp.stack(ts, axis=2).reshape(-1, r.shape[0]).T  # [n_r, candidates]
        t = jnp.sort(t, axis=-1)[:, : model.n_max]
        return _select(jnp.isfinite(t), t, 0.0), jnp.isfinite(t)

    d, v = jax.lax.map(column, depths_m)  # [n_z, n_r, n_max]
    return d.reshape(-1, model.n_max), v.reshape(-1, model.n_max)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class LayeredField:
    """The local travel-time field of one point's eigenrays (:func:`layered_eigenrays`): the delays
    about ``(range_m, depth_m)`` to second order, the Jacobian its gradient (the interface of
    :class:`acoustix.navigation.shoot.ReceiverRays` that :class:`~acoustix.localisation.models.LocalFieldModel` uses)."""

    range_m: jnp.ndarray
    depth_m: jnp.ndarray
    delay_s: jnp.ndarray
    xi: jnp.ndarray
    zeta: jnp.ndarray
    t_rr: jnp.ndarray
    t_rz: jnp.ndarray
    t_zz: jnp.ndarray
    valid: jnp.ndarray

    @property
    def n_paths(self) -> int:
        return self.delay_s.shape[-1]

    def delays(self, range_m, depth_m):
        return _select(self.valid, second_order_delays(self, range_m, depth_m), 0.0), self.valid

    def slowness(self, range_m, depth_m):
        return _select(self.valid[..., None], second_order_slowness(self, range_m, depth_m), 0.0)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class LayeredDelayModel:
    """Exact eigenray delays in C-linear water over a flat bottom (see the module docstring), as a
    delay model for the gradient localiser.

    Attributes:
        node_depth_m [L + 1], node_speed_m_s [L + 1]: the layers (:func:`layered_profile`).
        source_depth_m []: the source (at range ``source_range_m``).
        launch_rad [N]: the fan's launch angles from the horizontal, increasing, in ``(0, span]``;
            each is shot both up and down.
        fan_p, fan_top, fan_bot, fan_top_r, fan_bot_r [N], fan_g_r, fan_g_t [N, 3]: the fan's table
            (host-side, :func:`layered_delay_model`): ray parameter, the depths each ray turns or
            reflects at, whether those are the surface / the seabed, the cumulative range and time at
            the source and at both turns.
        max_bounces: static; paths with at most this many reflections. n_max: static slots.
        max_turns: static; families with up to this many turns (reflections and refraction turns).
        source_range_m: static offset; candidate ranges are absolute.
    """

    node_depth_m: jnp.ndarray
    node_speed_m_s: jnp.ndarray
    source_depth_m: jnp.ndarray
    launch_rad: jnp.ndarray
    fan_p: jnp.ndarray
    fan_top: jnp.ndarray
    fan_bot: jnp.ndarray
    fan_top_r: jnp.ndarray
    fan_bot_r: jnp.ndarray
    fan_g_r: jnp.ndarray
    fan_g_t: jnp.ndarray
    max_bounces: int = dataclasses.field(default=2, metadata=dict(static=True))
    n_max: int = dataclasses.field(default=16, metadata=dict(static=True))
    max_turns: int = dataclasses.field(default=8, metadata=dict(static=True))
    source_range_m: float = dataclasses.field(default=0.0, metadata=dict(static=True))

    @property
    def n_paths(self) -> int:
        return self.n_max

    def eigenrays(self, range_m, depth_m) -> dict:
        """:func:`layered_eigenrays` at an absolute position (no derivative)."""
        m = jax.tree_util.tree_map(jax.lax.stop_gradient, self)
        r = jax.lax.stop_gradient(jnp.asarray(range_m, dtype=self.launch_rad.dtype))
        return layered_eigenrays(m, r - self.source_range_m, jax.lax.stop_gradient(jnp.asarray(depth_m, dtype=r.dtype)))

    def local_field(self, range_m, depth_m):
        """The eigenrays' second-order travel-time field about an absolute position, as a
        :class:`~acoustix.localisation.models.LocalFieldModel` (the gradient localiser iterates on it
        and solves again at its result: :func:`acoustix.localisation.gradient._refine_start`)."""
        from acoustix.localisation.models import LocalFieldModel

        e = self.eigenrays(range_m, depth_m)
        r = jax.lax.stop_gradient(jnp.asarray(range_m, dtype=self.launch_rad.dtype))
        z = jax.lax.stop_gradient(jnp.asarray(depth_m, dtype=r.dtype))
        return LocalFieldModel(LayeredField(range_m=r, depth_m=z, **{n: e[n] for n in ("delay_s", "xi", "zeta", "t_rr", "t_rz", "t_zz", "valid")}))

    def __call__(self, range_m, depth_m):
        d, valid, _ = self.delays_and_jacobian(range_m, depth_m)
        return d, valid

    def delays_and_jacobian(self, range_m, depth_m):
        """``(delay_s, valid [n_max], jacobian [n_max, 2])``: the eigenrays' delays and slowness
        (exact: the travel-time gradient of an eigenray); differentiable in the position through the
        slowness."""
        r, z = jnp.asarray(range_m, dtype=self.launch_rad.dtype), jnp.asarray(depth_m, dtype=self.launch_rad.dtype)
        e = self.eigenrays(r, z)
        jac = jnp.stack([e["xi"], e["zeta"]], axis=-1)
        d = e["delay_s"] + e["xi"] * (r - jax.lax.stop_gradient(r)) + e["zeta"] * (z - jax.lax.stop_gradient(z))
        return _select(e["valid"], d, 0.0), e["valid"], jac

    def grid_delays(self, ranges_m, depths_m):
        """The model on the grid ``depths_m [n_z] x ranges_m [n_r]`` (concrete), depth-major like
        :meth:`SearchBox.grid <acoustix.localisation.gradient.SearchBox.grid>`, by each fan bracket's
        cubic Hermite in range (no root solve: the grid only ranks starts). Returns delay_s, valid
        [n_z * n_r, n_max]."""
        from acoustix.cache import persistent_jit

        global _grid_stored
        if _grid_stored is None:
            _grid_stored = persistent_jit(_grid.__wrapped__)
        dt = self.launch_rad.dtype
        return _grid_stored(self, jax.device_put(np.asarray(ranges_m, dt)), jax.device_put(np.asarray(depths_m, dt)))


_grid_stored = None


def layered_delay_model(env, source_depth_m: float, *, span_rad: float, n_rays: int = 256, max_bounces: int = 2,
                        n_max: int = 16, max_turns: int | None = None, source_range_m: float = 0.0) -> LayeredDelayModel:
    """:class:`LayeredDelayModel` of a C-linear ``env`` over a flat bottom (host-side; no compiled
    program): a fan of ``n_rays`` launch angles per direction from :data:`ANGLE_FLOOR_RAD` to
    ``span_rad``, families up to ``max_turns`` turns (default ``2 max_bounces + 4``)."""
    if not jax.config.jax_enable_x64:
        raise ValueError("layered_delay_model: the closed forms need float64 (jax_enable_x64; "
                         "acoustix.precision.set_precision('float64'))")
    zn, cn = layered_profile(env)
    bottom = float(zn[-1])
    if not 0.0 <= source_depth_m <= bottom:
        raise ValueError(f"layered_delay_model: source depth {source_depth_m} m outside the water column [0, {bottom}] m")
    # The uniform fan, plus the rays on both sides of each node's critical angle (the ray that turns
    # exactly at a node, p = 1 / c(z_n)): where c has a local maximum there, the rays on one side pass it
    # and those on the other turn at it, so a family's range jumps; the two rays bound the brackets on
    # both sides of the jump (as the fold ray does for the receiver depth, in layered_eigenrays).
    cs = float(_speed(np, zn, cn, float(source_depth_m))[0])
    crit = np.arccos(np.minimum(cs / cn, 1.0))
    th = np.concatenate([np.linspace(0.0, float(span_rad), int(n_rays)), crit - _NODE_OFFSET_RAD, crit + _NODE_OFFSET_RAD])
    th = np.sort(np.clip(th, ANGLE_FLOOR_RAD, float(span_rad)))
    put = lambda a: jax.device_put(np.asarray(a, dtype=a.dtype if a.dtype == bool else np.float64))  # noqa: E731
    t = _fan_table(zn, cn, float(source_depth_m), th)
    return LayeredDelayModel(node_depth_m=put(zn), node_speed_m_s=put(cn), source_depth_m=put(np.asarray(source_depth_m)), launch_rad=put(th),
                             **{"fan_" + n: put(np.asarray(v)) for n, v in t.items()},
                             max_bounces=int(max_bounces), n_max=int(n_max),
                             max_turns=int(2 * max_bounces + 4 if max_turns is None else max_turns), source_range_m=float(source_range_m))

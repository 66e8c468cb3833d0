"""An exact ray reference for piecewise-linear c(z), independent of the tracer (NumPy and SciPy only).

In a layer where ``c = c_a + g (z - z_a)`` a ray is an arc of a circle: with Snell's invariant
``xi = cos(theta) / c`` (theta from the horizontal, positive down), ``sin(theta)`` is linear in range,
``sin(theta(r)) = sin(theta_1) - xi g (r - r_1)``, and the travel time from ``theta_1`` to ``theta_2`` is
``(atanh(sin theta_1) - atanh(sin theta_2)) / g = (1/g) ln[c_2 (1 + sin theta_1) / (c_1 (1 + sin theta_2))]``
(Jensen et al. 2011, sec. 3.2; Officer 1958). A turning point inside a layer needs no special case
(``sin(theta)`` passes through 0 on the same circle). The surface (z = 0) and a flat bottom (z = D)
reflect specularly. Rays are shot in closed form layer by layer; eigenrays are the roots of
``z(theta, R) - z_rx`` per (surface, bottom) signature, bracketed on a dense fan refined by bisection
around every signature change, and solved by ``scipy.optimize.brentq`` to 1e-15 rad.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq


class Layered:
    """Piecewise-linear sound speed: nodes ``z [n]`` (0 .. D, increasing), ``c [n]``; flat bottom at ``z[-1]``."""

    def __init__(self, z, c):
        self.z = np.asarray(z, float)
        self.c = np.asarray(c, float)
        self.g = np.diff(self.c) / np.diff(self.z)
        self.depth = float(self.z[-1])

    def speed(self, z):
        return np.interp(z, self.z, self.c)

    def layer(self, z, down):
        """Index of the layer a ray at depth z moving down (True) or up is in."""
        k = np.searchsorted(self.z, z, side="right" if down else "left") - 1
        return np.clip(k, 0, len(self.g) - 1)


def _leg(g, xi, s1, s2):
    """(range, time) along one arc from sin(theta) = s1 to s2 in a layer of gradient g != 0."""
    return (s1 - s2) / (xi * g), (np.arctanh(s1) - np.arctanh(s2)) / g


def shoot(prof: Layered, source_depth_m, theta_rad, range_m, max_legs=100000):
    """Exact ray at launch angle ``theta_rad`` (from the source at range 0) stopped at ``range_m``.

    Returns (depth_m, time_s, n_surface, n_bottom) at that range.
    """
    z = float(source_depth_m)
    c = float(prof.speed(z))
    xi = np.cos(theta_rad) / c
    s = np.sin(theta_rad)
    r = t = 0.0
    ns = nb = 0
    for _ in range(max_legs):
        down = s > 0 or (s == 0 and prof.g[prof.layer(z, True)] < 0)
        k = int(prof.layer(z, down))
        g = float(prof.g[k])
        za, zb = prof.z[k], prof.z[k + 1]
        ca, cb = prof.c[k], prof.c[k + 1]
        if g == 0.0:
            # straight segment to the layer's top or bottom
            cos_th = xi * c
            if s == 0.0:
                return z, t + (range_m - r) / c, ns, nb
            zt = zb if s > 0 else za
            dz = zt - z
            dr = abs(dz) * cos_th / abs(s)
            if r + dr >= range_m:
                return z + (range_m - r) / dr * dz, t + (range_m - r) / (cos_th * c), ns, nb
            r += dr
            t += dr / (cos_th * c)
            z = float(zt)
        else:
            # exit: where the arc meets a layer boundary; sin(theta) at depth zz is +-sqrt(1 - xi^2 c(zz)^2)
            def w(cz):
                v = 1.0 - (xi * cz) ** 2
                return np.sqrt(v) if v >= 0 else None

            # sin(theta) decreases along range if g > 0 (the ray bends up), increases if g < 0
            if g > 0:
                if s > 0 and w(cb) is not None:
                    s2, zt, cexit = w(cb), zb, cb
                else:
                    s2, zt, cexit = -w(ca), za, ca
            else:
                if s < 0 and w(ca) is not None:
                    s2, zt, cexit = -w(ca), za, ca
                else:
                    s2, zt, cexit = w(cb), zb, cb
            dr, dt = _leg(g, xi, s, s2)
            if r + dr >= range_m:
                sR = s - xi * g * (range_m - r)
                cR = np.sqrt(1.0 - sR * sR) / xi
                zR = za + (cR - ca) / g
                _, dtR = _leg(g, xi, s, sR)
                return float(np.clip(zR, za, zb)), t + dtR, ns, nb
            r += dr
            t += dt
            z, c, s = float(zt), float(cexit), float(s2)
        if z <= 0.0 and s < 0:
            s, ns = -s, ns + 1
        elif z >= prof.depth and s > 0:
            s, nb = -s, nb + 1
    raise RuntimeError("too many legs")


def _critical(prof, source_depth_m):
    """Launch angles that graze the surface, the bottom, or an interior node at a local maximum of c
    (Snell: cos(theta) = c_source / c there): where the fan's signature or depth jumps."""
    cs = float(prof.speed(source_depth_m))
    c = [float(v) for v in prof.c]
    peaks = [c[k] for k in range(1, len(c) - 1) if (c[k] > c[k - 1] and c[k + 1] <= c[k]) or (c[k] > c[k + 1] and c[k - 1] <= c[k])]
    out = []
    for cb in (c[0], c[-1], *peaks):
        if cb > cs:
            a = float(np.arccos(cs / cb))
            out += [a, -a]
    return out


def eigenrays(prof: Layered, source_depth_m, range_m, depth_m, theta_min, theta_max, n_fan=4001, max_reflections=3):
    """Every eigenray with at most ``max_reflections`` boundary reflections and launch angle in
    [theta_min, theta_max]: list of dicts (theta, delay_s, n_surface, n_bottom), sorted by delay."""
    return eigenrays_at_range(prof, source_depth_m, range_m, [depth_m], theta_min, theta_max, n_fan, max_reflections)[0]


def eigenrays_at_range(prof: Layered, source_depth_m, range_m, depths_m, theta_min, theta_max, n_fan=4001, max_reflections=3):
    """:func:`eigenrays` of several receivers at one range (a list per depth): the fan and its signature
    changes, which do not depend on the receiver depth, are shot once for all of them."""
    fan = np.unique(np.concatenate([np.linspace(theta_min, theta_max, n_fan),
                                    [a for a in _critical(prof, source_depth_m) if theta_min < a < theta_max]]))
    shot = [shoot(prof, source_depth_m, th, range_m) for th in fan]
    # split every pair with different signatures at the change (bisection to 1e-15 rad)
    pts = [(fan[0], shot[0])]
    for i in range(len(fan) - 1):
        a, b = fan[i], fan[i + 1]
        sa, sb = shot[i], shot[i + 1]
        if sa[2:] != sb[2:]:
            lo, hi, slo, shi = a, b, sa, sb
            while hi - lo > 1e-15 * max(1.0, abs(lo)):
                mid = 0.5 * (lo + hi)
                if mid in (lo, hi):
                    break
                sm = shoot(prof, source_depth_m, mid, range_m)
                if sm[2:] == slo[2:]:
                    lo, slo = mid, sm
                else:
                    hi, shi = mid, sm
            pts += [(lo, slo), (hi, shi)]
        pts.append((b, sb))
    found = []
    for depth_m in depths_m:
        out = []
        for (a, sa), (b, sb) in zip(pts[:-1], pts[1:]):
            if sa[2:] != sb[2:] or sa[2] + sa[3] > max_reflections or b <= a:
                continue
            fa, fb = sa[0] - depth_m, sb[0] - depth_m
            if fa == 0.0:
                th = a
            elif fa * fb < 0:
                sig = sa[2:]

                def f(x, sig=sig, depth_m=depth_m):
                    st = shoot(prof, source_depth_m, x, range_m)
                    if st[2:] != sig:  # cannot happen inside a same-signature pair of a bracketed fan
                        raise RuntimeError("signature changed inside a bracket")
                    return st[0] - depth_m

                th = brentq(f, a, b, xtol=1e-15, rtol=1e-15, maxiter=200)
            else:
                continue
            st = shoot(prof, source_depth_m, th, range_m)
            if abs(st[0] - depth_m) > 1e-6:
                # the bracket held a jump of the depth, not a root: the two ray families either side of a
                # ray grazing a sound-speed maximum (a shadow between them; no eigenray)
                continue
            out.append(dict(theta=th, delay_s=st[1], n_surface=st[2], n_bottom=st[3]))
        found.append(sorted(out, key=lambda e: e["delay_s"]))
    return found

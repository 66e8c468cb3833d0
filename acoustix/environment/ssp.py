"""Sound speed in sea water: empirical formulas and depth profiles for the ray tracer.

Formulas (all pure ``jax.numpy``, broadcast over their arguments):

* :func:`mackenzie1981` -- Mackenzie (1981), J. Acoust. Soc. Am. 70, 807, nine-term equation.
* :func:`medwin1975` -- Medwin (1975), the simplified formula quoted as thesis eq. (2.1), with the
  salinity coefficient written correctly as ``(1.34 - 0.01 T)`` (the thesis prints ``(1 - 34 - 0.01T)``).
* :func:`unesco_chen_millero` -- Chen & Millero (1977), the UNESCO standard (Fofonoff & Millard 1983),
  with the ITS-90 coefficients of Wong & Zhu (1995), J. Acoust. Soc. Am. 97, 1732.

Profiles (:class:`SoundSpeedProfile`, a pytree): a table ``c(z_k)`` interpolated C-linear, PCHIP
(Fritsch & Carlson 1980) or as a natural cubic spline (the three Bellhop options C, P, S), or the
analytic Munk (1974) profile. :func:`evaluate` returns ``c``, ``dc/dz`` and ``d2c/dz2`` at any depth.
Every table kind is stored as one cubic polynomial per segment, ``c = a0 + a1 u + a2 u^2 + a3 u^3`` with
``u = z - z_k``, found through a uniform lookup grid (indexing a uniform table is several times faster
in JAX than ``searchsorted``/``interp``). Depths above the first node or below the last extrapolate the
end segments.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.cache import persistent_jit
from acoustix.errors import AcoustixError
from acoustix.validation import MAX_SSP_LOOKUP_CELLS as _MAX_LOOKUP_CELLS

SSP_KINDS = ("c-linear", "pchip", "spline", "munk")


# --------------------------------------------------------------------------------------------------
# Empirical formulas


def mackenzie1981(temperature_c, salinity_ppt, depth_m):
    """Sound speed (m/s), Mackenzie (1981) eq. (1). Valid 2-30 degC, 25-40 ppt, 0-8000 m.

    Check value (Mackenzie 1981): 1550.744 m/s at T = 25 degC, S = 35 ppt, D = 1000 m.
    """
    t, s, d = jnp.asarray(temperature_c), jnp.asarray(salinity_ppt), jnp.asarray(depth_m)
    return (
        1448.96 + 4.591 * t - 5.304e-2 * t**2 + 2.374e-4 * t**3 + 1.340 * (s - 35.0)
        + 1.630e-2 * d + 1.675e-7 * d**2 - 1.025e-2 * t * (s - 35.0) - 7.139e-13 * t * d**3
    )


def medwin1975(temperature_c, salinity_ppt, depth_m):
    """Sound speed (m/s), Medwin (1975) simplified formula (thesis eq. 2.1, corrected).

    ``c = 1449.2 + 4.6T - 0.055T^2 + 0.00029T^3 + (1.34 - 0.01T)(S - 35) + 0.016z``; valid
    0-35 degC, 0-45 ppt, 0-1000 m.
    """
    t, s, z = jnp.asarray(temperature_c), jnp.asarray(salinity_ppt), jnp.asarray(depth_m)
    return 1449.2 + 4.6 * t - 0.055 * t**2 + 0.00029 * t**3 + (1.34 - 0.01 * t) * (s - 35.0) + 0.016 * z


# Wong & Zhu (1995) Table III: Chen-Millero coefficients refitted for ITS-90 temperatures.
_CW = (
    (1402.388, 5.03830, -5.81090e-2, 3.3432e-4, -1.47797e-6, 3.1419e-9),
    (0.153563, 6.8999e-4, -8.1829e-6, 1.3632e-7, -6.1260e-10),
    (3.1260e-5, -1.7111e-6, 2.5986e-8, -2.5353e-10, 1.0415e-12),
    (-9.7729e-9, 3.8513e-10, -2.3654e-12),
)
_A = (
    (1.389, -1.262e-2, 7.166e-5, 2.008e-6, -3.21e-8),
    (9.4742e-5, -1.2583e-5, -6.4928e-8, 1.0515e-8, -2.0142e-10),
    (-3.9064e-7, 9.1061e-9, -1.6009e-10, 7.994e-12),
    (1.100e-10, 6.651e-12, -3.391e-13),
)
_B = ((-1.922e-2, -4.42e-5), (7.3637e-5, 1.7950e-7))
_D = (1.727e-3, -7.9836e-6)


def _poly2(coefs, t, p):
    """sum_i p^i sum_j c_ij t^j."""
    out = 0.0
    for i, row in enumerate(coefs):
        out = out + p**i * sum(c * t**j for j, c in enumerate(row))
    return out


def unesco_chen_millero(temperature_c, salinity_ppt, pressure_bar):
    """Sound speed (m/s), UNESCO / Chen & Millero (1977) with Wong & Zhu (1995) ITS-90 coefficients.

    Args: temperature in degC (ITS-90), salinity (PSS-78), pressure in bar (gauge, 0 at the surface;
    1 bar = 10 dbar). Valid 0-40 degC, 0-40 psu, 0-1000 bar.

    Check value (Fofonoff & Millard 1983, UNESCO tech. paper 44): 1731.995 m/s at S = 40,
    T68 = 40 degC, P = 1000 bar; Wong & Zhu's refit reproduces it at T90 = T68 / 1.00024.
    """
    t, s, p = jnp.asarray(temperature_c), jnp.asarray(salinity_ppt), jnp.asarray(pressure_bar)
    cw = _poly2(_CW, t, p)
    a = _poly2(_A, t, p)
    b = _poly2(_B, t, p)
    d = _D[0] + _D[1] * p
    return cw + a * s + b * s**1.5 + d * s**2


def depth_to_pressure_bar(depth_m, latitude_deg=45.0):
    """Gauge pressure (bar) at a depth, Leroy & Parthiot (1998), J. Acoust. Soc. Am. 103, 1346:

    ``P[MPa] = h45(z) k(z, phi)``, ``h45 = 1.00818e-2 z + 2.465e-8 z^2 - 1.25e-13 z^3 + 2.8e-19 z^4``,
    ``k = (g(phi) - 2e-5 z) / (9.80612 - 2e-5 z)``, ``g = 9.7803 (1 + 5.3e-3 sin^2 phi)``. 1 MPa = 10 bar.
    """
    z = jnp.asarray(depth_m)
    g = 9.7803 * (1.0 + 5.3e-3 * jnp.sin(jnp.radians(latitude_deg)) ** 2)
    h45 = 1.00818e-2 * z + 2.465e-8 * z**2 - 1.25e-13 * z**3 + 2.8e-19 * z**4
    return 10.0 * h45 * (g - 2e-5 * z) / (9.80612 - 2e-5 * z)


def munk_sound_speed(depth_m, axis_depth_m=1300.0, scale_depth_m=1300.0, c_axis_m_s=1500.0, epsilon=0.00737):
    """The canonical Munk (1974) profile, ``c = c1 (1 + eps (eta + exp(-eta) - 1))``,
    ``eta = 2 (z - z1) / B`` (Jensen et al. 2011, eq. 5.108). Returns c [m/s]."""
    eta = 2.0 * (jnp.asarray(depth_m) - axis_depth_m) / scale_depth_m
    return c_axis_m_s * (1.0 + epsilon * (eta + jnp.exp(-eta) - 1.0))


# --------------------------------------------------------------------------------------------------
# Profiles


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class SoundSpeedProfile:
    """A depth-only sound-speed profile c(z).

    Array fields (differentiable): ``depth_m [n]`` table nodes, ``coef [n-1, 4]`` the cubic of each
    segment in ``u = z - depth_m[k]``, ``lookup [n_cells]`` first segment of each lookup cell (padded
    to a power of two with the last segment, so tables of one node count share compiled programs),
    ``grid [2]`` the lookup grid's first depth and cell size (m; arrays, not static values, for the
    same reason), ``munk [4]`` (axis depth, scale depth, axis speed, epsilon) for the Munk kind.
    Static: ``kind`` (one of ``SSP_KINDS``).
    Build with :func:`tabulated` or :func:`munk`; evaluate with :func:`evaluate`.
    """

    depth_m: jnp.ndarray
    coef: jnp.ndarray
    lookup: jnp.ndarray
    munk: jnp.ndarray
    grid: jnp.ndarray
    kind: str = field(metadata=dict(static=True), default="c-linear")


def _pchip_slopes(h, delta):
    """Fritsch & Carlson (1980) monotone slopes, with the one-sided end rule of Moler (2004)."""
    n = delta.shape[0] + 1
    if n == 2:
        return jnp.stack([delta[0], delta[0]])
    w1 = 2.0 * h[1:] + h[:-1]
    w2 = h[1:] + 2.0 * h[:-1]
    same = (delta[:-1] * delta[1:]) > 0
    safe0 = jnp.where(same, delta[:-1], 1.0)
    safe1 = jnp.where(same, delta[1:], 1.0)
    inner = jnp.where(same, (w1 + w2) / (w1 / safe0 + w2 / safe1), 0.0)

    def end(h0, h1, d0, d1):
        m = ((2.0 * h0 + h1) * d0 - h0 * d1) / (h0 + h1)
        m = jnp.where(jnp.sign(m) != jnp.sign(d0), 0.0, m)
        return jnp.where((jnp.sign(d0) != jnp.sign(d1)) & (jnp.abs(m) > jnp.abs(3.0 * d0)), 3.0 * d0, m)

    m0 = end(h[0], h[1], delta[0], delta[1])
    mn = end(h[-1], h[-2], delta[-1], delta[-2])
    return jnp.concatenate([m0[None], inner, mn[None]])


def _spline_slopes(h, delta):
    """Natural cubic spline (zero curvature at both ends): node slopes from the tridiagonal system."""
    n = delta.shape[0] + 1
    if n == 2:
        return jnp.stack([delta[0], delta[0]])
    a = jnp.zeros((n, n), dtype=h.dtype)
    rhs = jnp.zeros(n, dtype=h.dtype)
    a = a.at[0, 0].set(2.0 * h[0]).at[0, 1].set(h[0])
    rhs = rhs.at[0].set(3.0 * delta[0] * h[0])
    a = a.at[-1, -1].set(2.0 * h[-1]).at[-1, -2].set(h[-1])
    rhs = rhs.at[-1].set(3.0 * delta[-1] * h[-1])
    i = np.arange(1, n - 1)
    a = a.at[i, i - 1].set(h[1:]).at[i, i].set(2.0 * (h[:-1] + h[1:])).at[i, i + 1].set(h[:-1])
    rhs = rhs.at[i].set(3.0 * (h[1:] * delta[:-1] + h[:-1] * delta[1:]))
    return jnp.linalg.solve(a, rhs)


@partial(persistent_jit, static_argnames="kind")
def _table_coefficients(depth_m, sound_speed_m_s, kind: str):
    """(node depths [n], cubic coefficients [n-1, 4]) of a table, in the precision of JAX's floats.
    One compiled program per table size and kind: run eagerly, each operation would compile (and, in
    a new process, load from the cache) on its own."""
    c = jnp.asarray(sound_speed_m_s, dtype=jnp.result_type(float))
    z = jnp.asarray(depth_m, dtype=c.dtype)
    h = z[1:] - z[:-1]
    delta = (c[1:] - c[:-1]) / h
    if kind == "c-linear":
        return z, jnp.stack([c[:-1], delta, jnp.zeros_like(delta), jnp.zeros_like(delta)], axis=-1)
    m = _pchip_slopes(h, delta) if kind == "pchip" else _spline_slopes(h, delta)
    a2 = (3.0 * delta - 2.0 * m[:-1] - m[1:]) / h
    a3 = (m[:-1] + m[1:] - 2.0 * delta) / h**2
    return z, jnp.stack([c[:-1], m[:-1], a2, a3], axis=-1)


def tabulated(depth_m, sound_speed_m_s, kind: str = "c-linear") -> SoundSpeedProfile:
    """A tabulated profile (Bellhop SSP options C, P, S: ``"c-linear"``, ``"pchip"``, ``"spline"``).

    Args:
        depth_m: node depths [n], strictly increasing (concrete values: the lookup grid is built here).
        sound_speed_m_s: c at the nodes [n] (may be traced: gradients flow to it).
        kind: interpolation.
    """
    if kind not in ("c-linear", "pchip", "spline"):
        raise AcoustixError(f"sound-speed interpolation: expected one of 'c-linear', 'pchip', 'spline', got {kind!r}")
    z_np = np.asarray(depth_m, dtype=float)
    if z_np.ndim != 1 or z_np.size < 2:
        raise AcoustixError(f"sound-speed table: expected at least 2 depths, got {z_np.size}")
    if np.any(np.diff(z_np) <= 0):
        raise AcoustixError(f"sound-speed table: depths must increase strictly, got {z_np.tolist()}")
    if np.shape(sound_speed_m_s) != z_np.shape:
        raise AcoustixError(f"sound-speed table: {z_np.size} depths but {np.shape(sound_speed_m_s)} speeds")
    z, coef = _table_coefficients(z_np, sound_speed_m_s, kind)
    # Lookup cells of half the shortest segment hold at most one node, so one comparison fixes the index.
    cell = float(np.min(np.diff(z_np))) / 2.0
    cells = (z_np[-1] - z_np[0]) / cell
    if not np.isfinite(cells) or cells > _MAX_LOOKUP_CELLS:
        raise AcoustixError(f"sound-speed table: nodes {2 * cell:.3g} m apart over {z_np[-1] - z_np[0]:g} m would need a "
                            f"{cells:.3g}-cell lookup grid (at most {_MAX_LOOKUP_CELLS:,}); merge nodes closer than "
                            f"{2 * (z_np[-1] - z_np[0]) / _MAX_LOOKUP_CELLS:.3g} m")
    n_cells = int(np.ceil(cells)) + 2
    n_cells = 1 << (n_cells - 1).bit_length()  # a power of two: few lookup shapes (cells past the table's end hold its last segment)
    starts = z_np[0] + cell * np.arange(n_cells)
    lookup = np.clip(np.searchsorted(z_np, starts, side="right") - 1, 0, z_np.size - 2)
    # (host arrays by device_put: no compiled conversion program each)
    return SoundSpeedProfile(z, coef, jax.device_put(lookup.astype(np.int32)), jax.device_put(np.zeros(4, z.dtype)),
                             jax.device_put(np.array([z_np[0], cell], z.dtype)), kind)


def munk(axis_depth_m=1300.0, scale_depth_m=1300.0, c_axis_m_s=1500.0, epsilon=0.00737) -> SoundSpeedProfile:
    """The analytic Munk profile (see :func:`munk_sound_speed`); its parameters are differentiable."""
    dt = jnp.result_type(float)
    params = jnp.stack([jnp.asarray(v, dtype=dt) for v in (axis_depth_m, scale_depth_m, c_axis_m_s, epsilon)])
    return SoundSpeedProfile(jnp.zeros(2, dt), jnp.zeros((1, 4), dt), jnp.zeros(1, jnp.int32), params, jax.device_put(np.array([0.0, 1.0], dt)), "munk")


def from_temperature_salinity(depth_m, temperature_c, salinity_ppt, formula: str = "mackenzie", kind: str = "c-linear",
                              latitude_deg: float = 45.0) -> SoundSpeedProfile:
    """A tabulated profile from T/S at depths, by ``formula`` in {'mackenzie', 'medwin', 'unesco'}."""
    z = np.asarray(depth_m, dtype=float)
    if formula == "mackenzie":
        c = mackenzie1981(temperature_c, salinity_ppt, z)
    elif formula == "medwin":
        c = medwin1975(temperature_c, salinity_ppt, z)
    elif formula == "unesco":
        c = unesco_chen_millero(temperature_c, salinity_ppt, depth_to_pressure_bar(z, latitude_deg))
    else:
        raise AcoustixError(f"sound-speed formula: expected 'mackenzie', 'medwin' or 'unesco', got {formula!r}")
    return tabulated(z, jnp.broadcast_to(c, z.shape), kind)


def isovelocity(sound_speed_m_s, depth_m: float = 1.0e4) -> SoundSpeedProfile:
    """Constant c (a two-node C-linear table from 0 to ``depth_m``)."""
    c = jnp.asarray(sound_speed_m_s, dtype=jnp.result_type(float))
    return tabulated([0.0, float(depth_m)], jnp.stack([c, c]), "c-linear")


def segment_index(ssp: SoundSpeedProfile, depth_m):
    """Index of the table segment holding ``depth_m`` (0 for the analytic kinds)."""
    z = jnp.asarray(depth_m)
    if ssp.kind == "munk" or one_segment(ssp):
        return jnp.zeros(z.shape, jnp.int32)
    n_seg = ssp.coef.shape[0]
    cell = jnp.clip(((z - ssp.grid[0]) / ssp.grid[1]).astype(jnp.int32), 0, ssp.lookup.shape[0] - 1)
    k = ssp.lookup[cell]
    return jnp.where((k < n_seg - 1) & (z >= ssp.depth_m[jnp.minimum(k + 1, n_seg)]), k + 1, k)


def one_segment(ssp: SoundSpeedProfile) -> bool:
    """Whether a table has a single segment (two nodes: isovelocity water, one linear gradient): static
    (a shape), so the tracer's programs index its one cubic directly, with no lookup or gather."""
    return ssp.kind != "munk" and ssp.coef.shape[0] == 1


def gradient_jump(ssp: SoundSpeedProfile, depth_a_m, depth_b_m, segment_a=None):
    """Total jump of dc/dz (below minus above) at the C-linear nodes between two depths [1/s].
    ``segment_a``: the segment the path from ``depth_a_m`` leaves in (default: the one holding that depth;
    a path leaving a node upward leaves in the segment above).

    A C-linear profile has ``c_zz = sum_k jump_k delta(z - z_k)``; the dynamic-ray equation for ``p``
    integrates these delta functions into kicks (see :mod:`acoustix.rays.trace`). Zero for the smooth
    kinds (PCHIP, spline and Munk have continuous dc/dz).
    """
    if ssp.kind != "c-linear" or one_segment(ssp):
        return jnp.zeros(jnp.broadcast_shapes(jnp.shape(depth_a_m), jnp.shape(depth_b_m)), ssp.coef.dtype)
    ka = segment_index(ssp, depth_a_m) if segment_a is None else segment_a
    kb = segment_index(ssp, depth_b_m)
    lo, hi = jnp.minimum(ka, kb), jnp.maximum(ka, kb)
    return ssp.coef[hi, 1] - ssp.coef[lo, 1]


def evaluate(ssp: SoundSpeedProfile, depth_m, segment=None):
    """(c [m/s], dc/dz [1/s], d2c/dz2 [1/(m s)]) at ``depth_m`` (any shape).

    ``segment``: evaluate the given table segment's cubic (extrapolated) instead of the one holding
    the depth -- the tracer keeps one segment for all stages of a step, so that a step ending on a
    node never samples the far side of the kink.
    """
    z = jnp.asarray(depth_m)
    if ssp.kind == "munk":
        z1, b, c1, eps = ssp.munk[0], ssp.munk[1], ssp.munk[2], ssp.munk[3]
        eta = 2.0 * (z - z1) / b
        e = jnp.exp(-eta)
        c = c1 * (1.0 + eps * (eta + e - 1.0))
        cz = c1 * eps * (1.0 - e) * 2.0 / b
        czz = c1 * eps * e * 4.0 / b**2
        return c, cz, czz
    if one_segment(ssp):  # (every segment index is 0)
        u = z - ssp.depth_m[0]
        a0, a1, a2, a3 = ssp.coef[0, 0], ssp.coef[0, 1], ssp.coef[0, 2], ssp.coef[0, 3]
    else:
        k = segment_index(ssp, z) if segment is None else segment
        u = z - ssp.depth_m[k]
        a = ssp.coef[k]
        a0, a1, a2, a3 = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    c = a0 + u * (a1 + u * (a2 + u * a3))
    cz = a1 + u * (2.0 * a2 + 3.0 * u * a3)
    czz = 2.0 * a2 + 6.0 * u * a3
    return c, cz, czz


@jax.jit
def sound_speed(ssp: SoundSpeedProfile, depth_m):
    """c [m/s] at ``depth_m`` (any shape).

    Jit-compiled, so a host-side call (step budgets, thresholds) is one program per shape rather than
    one per operation; inside a traced function it is inlined like the rest."""
    return evaluate(ssp, depth_m)[0]

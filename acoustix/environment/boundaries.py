"""Boundary reflection: pressure-release / rigid surfaces and bottoms, the fluid half-space
(Rayleigh plane-wave coefficient), and Beckmann-Spizzichino wind roughness loss at the surface.

Sign convention of the phases: the field is ``p = sum |A| exp(i phase) exp(-i omega delay)`` (Bellhop's
arrivals convention, i.e. time dependence ``exp(+i omega t)``); a pressure-release reflection adds ``pi``,
and a lossy bottom's phase has the sign Bellhop reports (checked against its arrivals files).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
from acoustix.errors import AcoustixError
from acoustix.precision import as_float_array

BOUNDARY_KINDS = ("vacuum", "rigid", "fluid")

# 20 log10(e): converts dB/wavelength to the loss tangent delta (Jensen et al. 2011, eq. 1.49).
_DB_PER_NEPER = 20.0 / math.log(10.0)  # a Python float: a jnp constant made at import would be float32 unless x64 was on


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Boundary:
    """One boundary (surface or bottom).

    Static ``kind``: 'vacuum' (pressure release, R = -1), 'rigid' (R = +1) or 'fluid' (half-space).
    Array fields (used by 'fluid'): ``sound_speed_m_s``, ``density_g_cm3``,
    ``attenuation_db_per_wavelength``; ``wind_speed_m_s`` (surface roughness loss, 0 = smooth).
    """

    sound_speed_m_s: jnp.ndarray
    density_g_cm3: jnp.ndarray
    attenuation_db_per_wavelength: jnp.ndarray
    wind_speed_m_s: jnp.ndarray
    kind: str = field(metadata=dict(static=True), default="vacuum")


def boundary(kind: str, sound_speed_m_s=1600.0, density_g_cm3=1.8, attenuation_db_per_wavelength=0.0, wind_speed_m_s=0.0) -> Boundary:
    if kind not in BOUNDARY_KINDS:

        raise AcoustixError(f"boundary kind: expected one of {', '.join(BOUNDARY_KINDS)}, got {kind!r}")
    f = as_float_array
    return Boundary(f(sound_speed_m_s), f(density_g_cm3), f(attenuation_db_per_wavelength), f(wind_speed_m_s), kind)


def rayleigh_reflection(grazing_rad, water_sound_speed_m_s, water_density_g_cm3, bottom_sound_speed_m_s,
                        bottom_density_g_cm3, attenuation_db_per_wavelength=0.0):
    """Plane-wave reflection coefficient of a fluid half-space (Rayleigh; Jensen et al. 2011, eq. 1.56).

    ``R = (rho2 k1z - rho1 k2z) / (rho2 k1z + rho1 k2z)``, ``k1z = sin(theta1) / c1``,
    ``k2z = sqrt(1/c2^2 - cos^2(theta1)/c1^2)`` with the complex bottom speed
    ``c2 = cp / (1 + i delta)``, ``delta = alpha_lambda / (40 pi log10 e)``, and the branch
    ``Im k2z >= 0`` (decaying into the bottom for ``exp(-i omega t)``), then conjugated to the
    ``exp(+i omega t)`` convention of the arrivals (see module docstring). Below the critical angle
    ``|R| ~ 1`` with a non-zero phase. Returns complex R (same shape as the broadcast inputs).
    """
    th = jnp.asarray(grazing_rad)
    c1 = jnp.asarray(water_sound_speed_m_s)
    delta = jnp.asarray(attenuation_db_per_wavelength) / (2.0 * jnp.pi * _DB_PER_NEPER)
    cplx = jnp.result_type(th, c1, 1j)
    c2 = jnp.asarray(bottom_sound_speed_m_s).astype(cplx) / (1.0 + 1j * delta)
    k1z = jnp.sin(th) / c1
    k2z = jnp.sqrt((1.0 / c2**2 - (jnp.cos(th) / c1) ** 2).astype(cplx))
    k2z = jnp.where(jnp.imag(k2z) < 0, -k2z, k2z)
    rho1 = jnp.asarray(water_density_g_cm3)
    rho2 = jnp.asarray(bottom_density_g_cm3)
    return jnp.conj((rho2 * k1z - rho1 * k2z) / (rho2 * k1z + rho1 * k2z))


def rayleigh_log_amp_phase(grazing_rad, water_sound_speed_m_s, water_density_g_cm3, bottom_sound_speed_m_s,
                           bottom_density_g_cm3, attenuation_db_per_wavelength=0.0):
    """(ln|R|, arg R) of :func:`rayleigh_reflection` in real arithmetic (several times cheaper in the
    tracer's inner loop than complex ops). ``k2z^2 = A + iB`` with ``A = (1 - delta^2)/cp^2 -
    cos^2/c1^2``, ``B = 2 delta / cp^2 >= 0``; its root with ``Im >= 0`` is taken in closed form."""
    th = jnp.asarray(grazing_rad)
    c1 = jnp.asarray(water_sound_speed_m_s)
    cp = jnp.asarray(bottom_sound_speed_m_s)
    delta = jnp.asarray(attenuation_db_per_wavelength) / (2.0 * jnp.pi * _DB_PER_NEPER)
    a = (1.0 - delta**2) / cp**2 - (jnp.cos(th) / c1) ** 2
    b = 2.0 * delta / cp**2
    w = jnp.sqrt(a**2 + b**2)
    # the principal root of a + ib in the cancellation-free form (the larger part from
    # sqrt((w + |a|) / 2), the other as b / (2 * larger)): a lossless bottom (b = 0) below the
    # critical angle then has re = 0 exactly, with a finite derivative, where sqrt((w + a) / 2) is
    # the square root of a rounding error with an unbounded derivative (NaN or garbage gradients)
    big = jnp.sqrt(0.5 * (w + jnp.abs(a)))
    small = jnp.where(big > 0, 0.5 * b / jnp.where(big > 0, big, 1.0), 0.0)
    re = jnp.where(a >= 0, big, small)
    im = jnp.where(a >= 0, small, big)
    rho1 = jnp.asarray(water_density_g_cm3)
    rho2 = jnp.asarray(bottom_density_g_cm3)
    k1 = rho2 * jnp.sin(th) / c1
    nr, ni = k1 - rho1 * re, -rho1 * im
    dr, di = k1 + rho1 * re, rho1 * im
    log_amp = 0.5 * (jnp.log(nr**2 + ni**2 + 1e-300) - jnp.log(dr**2 + di**2 + 1e-300))
    phase = -(jnp.arctan2(ni, nr) - jnp.arctan2(di, dr))
    phase = jnp.where(phase > jnp.pi, phase - 2.0 * jnp.pi, jnp.where(phase <= -jnp.pi, phase + 2.0 * jnp.pi, phase))
    return log_amp, phase


def reflection_log_amp_phase(bnd: Boundary, grazing_rad, water_sound_speed_m_s, frequency_hz, water_density_g_cm3=1.0):
    """(ln|R|, arg R in (-pi, pi]) of ``bnd`` at a grazing angle, in real arithmetic (for the tracer)."""
    th = jnp.asarray(grazing_rad)
    if bnd.kind == "vacuum":
        la, ph = jnp.zeros_like(th), jnp.full_like(th, jnp.pi)
    elif bnd.kind == "rigid":
        la, ph = jnp.zeros_like(th), jnp.zeros_like(th)
    else:
        la, ph = rayleigh_log_amp_phase(th, water_sound_speed_m_s, water_density_g_cm3, bnd.sound_speed_m_s,
                                        bnd.density_g_cm3, bnd.attenuation_db_per_wavelength)
    loss_db = beckmann_spizzichino_loss_db(th, frequency_hz, bnd.wind_speed_m_s)
    return la - loss_db * (jnp.log(10.0) / 20.0), ph


def beckmann_spizzichino_loss_db(grazing_rad, frequency_hz, wind_speed_m_s):
    """Surface roughness reflection loss (dB >= 0), Beckmann-Spizzichino model in the empirical form of
    Coates (1988), IEEE J. Ocean. Eng. 13, 161:

    ``alpha = 10 log10[(1 + (f/f1)^2) / (1 + (f/f2)^2)] - (1 + (90 - w)/60) (theta/30)^2`` (dB, <= 0),
    with f in kHz, wind w in knots, grazing theta in degrees, ``f2 = 378 / w^2``, ``f1 = sqrt(10) f2``.
    Returned as the positive loss ``-alpha``; zero wind means a smooth surface (0 dB).
    """
    w = jnp.asarray(wind_speed_m_s) * 1.943844  # m/s -> knots
    f = jnp.asarray(frequency_hz) / 1000.0
    theta = jnp.degrees(jnp.asarray(grazing_rad))
    safe_w = jnp.where(w > 0, w, 1.0)
    f2 = 378.0 / safe_w**2
    f1 = jnp.sqrt(10.0) * f2
    alpha = 10.0 * jnp.log10((1.0 + (f / f1) ** 2) / (1.0 + (f / f2) ** 2)) - (1.0 + (90.0 - w) / 60.0) * (theta / 30.0) ** 2
    return jnp.where(w > 0, jnp.maximum(-alpha, 0.0), 0.0)


def reflection_coefficient(bnd: Boundary, grazing_rad, water_sound_speed_m_s, frequency_hz, water_density_g_cm3=1.0):
    """Complex reflection coefficient of ``bnd`` at a grazing angle (any shape)."""
    th = jnp.asarray(grazing_rad)
    cplx = jnp.result_type(th, 1j)
    if bnd.kind == "vacuum":
        r = -jnp.ones_like(th).astype(cplx)
    elif bnd.kind == "rigid":
        r = jnp.ones_like(th).astype(cplx)
    else:
        r = rayleigh_reflection(th, water_sound_speed_m_s, water_density_g_cm3, bnd.sound_speed_m_s,
                                bnd.density_g_cm3, bnd.attenuation_db_per_wavelength).astype(cplx)
    loss_db = beckmann_spizzichino_loss_db(th, frequency_hz, bnd.wind_speed_m_s)
    return r * 10.0 ** (-loss_db / 20.0)

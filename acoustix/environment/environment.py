"""The ocean environment pytree that the ray tracer consumes."""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.environment import bathymetry as _bathy
from acoustix.environment import boundaries as _bnd
from acoustix.environment import ssp as _ssp
from acoustix.precision import as_float_array


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Environment:
    """A 2-D (range, depth) waveguide; depth positive down, surface at depth 0.

    Fields: ``ssp`` (:class:`~acoustix.environment.ssp.SoundSpeedProfile`, c(z)),
    ``bathymetry`` (:class:`~acoustix.environment.bathymetry.Bathymetry`), ``surface`` and ``bottom``
    (:class:`~acoustix.environment.boundaries.Boundary`), ``frequency_hz`` (scalar),
    ``absorption_db_per_km`` (volume absorption, scalar), ``water_density_g_cm3`` (scalar).
    Every array leaf is differentiable; choices (interpolation, boundary kinds) are static.
    """

    ssp: _ssp.SoundSpeedProfile
    bathymetry: _bathy.Bathymetry
    surface: _bnd.Boundary
    bottom: _bnd.Boundary
    frequency_hz: jnp.ndarray
    absorption_db_per_km: jnp.ndarray
    water_density_g_cm3: jnp.ndarray


def make_environment(ssp, bathymetry, surface=None, bottom=None, frequency_hz=25000.0, absorption_db_per_km=0.0,
                     water_density_g_cm3=1.0) -> Environment:
    """Assemble an :class:`Environment`; ``bathymetry`` may be a number (flat bottom depth in m)."""
    if not isinstance(bathymetry, _bathy.Bathymetry):
        bathymetry = _bathy.flat(bathymetry)
    surface = surface if surface is not None else _bnd.boundary("vacuum")
    bottom = bottom if bottom is not None else _bnd.boundary("rigid")
    f = as_float_array  # (host numbers by device_put: no conversion program each)
    return Environment(ssp, bathymetry, surface, bottom, f(frequency_hz), f(absorption_db_per_km), f(water_density_g_cm3))


def isovelocity_waveguide(depth_m=100.0, sound_speed_m_s=1500.0, bottom=None, surface=None, frequency_hz=25000.0) -> Environment:
    """Constant sound speed between a flat surface and a flat bottom (the thesis geometry)."""
    return make_environment(_ssp.isovelocity(sound_speed_m_s), depth_m, surface, bottom, frequency_hz)


def sound_speed_extremes(env: Environment, n_depths: int = 256) -> tuple[float, float]:
    """``(c_min, c_max)`` in m/s of the environment's c(z) at ``n_depths`` even depths from the surface
    to its deepest bottom. Host-side (concrete numbers, one compiled call), for sizing step budgets
    and thresholds; not traceable."""

    depth_max = float(np.max(np.asarray(env.bathymetry.depth_m)))
    c = np.asarray(_ssp.sound_speed(env.ssp, np.linspace(0.0, depth_max, n_depths)))  # jitted: one program per shape
    return float(c.min()), float(c.max())


"""Ocean environment: sound-speed profiles, bathymetry, boundaries, absorption (pure pytrees).

One module per idea: :mod:`~acoustix.environment.ssp` (sound-speed formulas and profiles),
:mod:`~acoustix.environment.bathymetry`, :mod:`~acoustix.environment.boundaries` (reflection),
:mod:`~acoustix.environment.absorption`; :class:`Environment` bundles them for the ray tracer. An
experiment config becomes an Environment in the assembly layer
(:func:`acoustix.experiments.build.environment`), never here.
"""

from acoustix.environment import absorption, bathymetry, boundaries, ssp
from acoustix.environment.bathymetry import Bathymetry
from acoustix.environment.boundaries import Boundary, boundary
from acoustix.environment.environment import Environment, isovelocity_waveguide, make_environment, sound_speed_extremes
from acoustix.environment.ssp import SoundSpeedProfile, from_temperature_salinity, isovelocity, munk, sound_speed, tabulated

__all__ = [
    "Bathymetry", "Boundary", "Environment", "SoundSpeedProfile", "absorption", "bathymetry", "boundaries", "boundary",
    "from_temperature_salinity", "isovelocity", "isovelocity_waveguide", "make_environment", "munk", "sound_speed",
    "sound_speed_extremes", "ssp", "tabulated",
]

"""Build the ray tracer's :class:`~acoustix.environment.Environment` (and fan) from an experiments Config."""

from __future__ import annotations

import numpy as np

from acoustix.environment import absorption, bathymetry, boundaries, ssp
from acoustix.environment.environment import make_environment
from acoustix.errors import ConfigError


def _profile(e):
    s = e.ssp
    if s.kind == "isovelocity":
        return ssp.isovelocity(e.sound_speed_m_s, max(e.water_depth_m, max(e.bathymetry.depths_m, default=0.0)))
    if s.kind == "munk":
        return ssp.munk()
    z = np.asarray(s.depths_m, float)
    if len(z) < 2:
        raise ConfigError(f"expected at least two depths for kind {s.kind!r}, got {len(z)}", key="environment.ssp.depths_m")
    if s.kind == "table":
        if len(s.speeds_m_s) != len(z):
            raise ConfigError(f"expected {len(z)} speeds (one per depth), got {len(s.speeds_m_s)}", key="environment.ssp.speeds_m_s")
        return ssp.tabulated(z, np.asarray(s.speeds_m_s, float), s.interpolation)
    if len(s.temperatures_c) != len(z):
        raise ConfigError(f"expected {len(z)} temperatures, got {len(s.temperatures_c)}", key="environment.ssp.temperatures_c")
    sal = np.asarray(s.salinities_ppt or (35.0,), float)
    if len(sal) not in (1, len(z)):
        raise ConfigError(f"expected 1 or {len(z)} salinities, got {len(sal)}", key="environment.ssp.salinities_ppt")
    formula = {"mackenzie": "mackenzie", "medwin": "medwin", "unesco": "unesco"}[s.kind]
    return ssp.from_temperature_salinity(z, np.asarray(s.temperatures_c, float), np.broadcast_to(sal, z.shape), formula, s.interpolation)


def environment_from_config(cfg):
    """The :class:`~acoustix.environment.Environment` of ``cfg.environment``."""
    e = cfg.environment
    prof = _profile(e)
    b = e.bathymetry
    from acoustix.validation import check_profile_column

    check_profile_column(prof, max(e.water_depth_m, max(b.depths_m, default=0.0)), "the sound-speed profile",
                         key="environment.ssp", config=True)
    if b.ranges_m:
        if len(b.depths_m) != len(b.ranges_m):
            raise ConfigError(f"expected {len(b.ranges_m)} depths, got {len(b.depths_m)}", key="environment.bathymetry.depths_m")
        bathy = bathymetry.piecewise_linear(np.asarray(b.ranges_m) - cfg.source.range_m, np.asarray(b.depths_m))
    else:
        bathy = e.water_depth_m
    surface = boundaries.boundary(e.surface.kind, wind_speed_m_s=e.surface.wind_speed_m_s)
    bk = e.bottom.kind
    bottom = boundaries.boundary(bk, e.bottom.sound_speed_m_s, e.bottom.density_g_cm3, e.bottom.attenuation_db_per_wavelength)
    if e.absorption == "thorp":
        alpha = float(absorption.thorp_db_per_km(e.frequency_hz))
    elif e.absorption == "francois-garrison":
        alpha = float(absorption.francois_garrison_db_per_km(e.frequency_hz, 10.0, 35.0, e.water_depth_m / 2.0, 8.0))
    else:
        alpha = 0.0
    return make_environment(prof, bathy, surface, bottom, e.frequency_hz, alpha)


def fan_from_config(cfg):
    """Launch angles [ray_amount] (radians, from horizontal, positive down) of ``cfg.rays``."""
    r = cfg.rays
    if not r.angle_min_deg < r.angle_max_deg:
        raise ConfigError(f"expected angle_min_deg < angle_max_deg, got {r.angle_min_deg} and {r.angle_max_deg}", key="rays.angle_min_deg")
    return np.radians(np.linspace(r.angle_min_deg, r.angle_max_deg, r.ray_amount))

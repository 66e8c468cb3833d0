"""Navigation: track a moving vehicle from one beacon's multipath delays fused with dead reckoning.

The mission simulator (:mod:`~acoustix.navigation.mission`) moves a vehicle along 3-D waypoints,
dead-reckons it from a DVL with scale, heading, bias and noise errors, and observes the beacon's pings
through any ``DelayModel`` (image method or ray tracer) with a drifting receiver clock, lost pings and
spurious peaks. The extended Kalman filter (:mod:`~acoustix.navigation.ekf`) fuses the raw delay
vectors with the dead reckoning; a particle filter (:mod:`~acoustix.navigation.particle`) starts
from an unknown bearing. Everything is pure JAX: a mission is one ``lax.scan`` over pings, Monte-Carlo
runs are a ``vmap``. Through the ray tracer, :mod:`~acoustix.navigation.rayreuse` carries each
ping's eigenrays to the next (thesis 7.4): :mod:`~acoustix.navigation.shoot` predicts each launch
angle paraxially and shoots it with an early-exit trace, and the filter uses the eigenrays' local
travel-time field.
"""

from acoustix.navigation.ekf import (
    FilterSettings,
    FilterTrack,
    ekf_step,
    filter_settings,
    initial_state,
    run_ekf,
)
from acoustix.navigation.metrics import nees, nees_bounds, rms_after
from acoustix.navigation.mission import (
    Measurements,
    Mission,
    PingModel,
    SensorModel,
    Truth,
    make_mission,
    path_length_m,
    ping_times_s,
    position_at,
    simulate,
)
from acoustix.navigation.rayreuse import LocalRayModel, ReuseSettings, reuse_settings, run_ekf_reuse
from acoustix.navigation.shoot import ReceiverRays, ShootSettings, carry_eigenrays, shoot_rays

__all__ = [
    "LocalRayModel", "ReceiverRays", "ReuseSettings", "ShootSettings", "carry_eigenrays", "reuse_settings", "run_ekf_reuse", "shoot_rays",
    "FilterSettings", "FilterTrack", "Measurements", "Mission", "PingModel", "SensorModel", "Truth",
    "ekf_step", "filter_settings", "initial_state", "make_mission", "nees", "nees_bounds", "path_length_m",
    "ping_times_s", "position_at", "rms_after", "run_ekf", "simulate",
]

"""The assembly layer: the one place where a :class:`~acoustix.experiments.config.Config` (or a parsed
Bellhop ``.env``) becomes core objects.

Below this line nothing takes a ``Config``: the core packages (``environment``, ``rays``, ``signals``,
``localisation``) see an :class:`~acoustix.environment.Environment`, launch angles, a step budget, a
delay model, localiser settings and a search box, all plain pytrees or numbers. Jobs and CLI commands
call the builders here and hand what they return to the core (the way diffrax's user code builds a
solver, a ``SaveAt`` and a step-size controller and passes them to ``diffeqsolve``).

Builders:

* :func:`environment`, :func:`launch_angles_rad`, :func:`tracer_settings` (``[environment]``,
  ``[rays]``); :func:`step_budget` is the one step-budget rule every config-driven trace uses.
* :func:`image_model_applies`, :func:`arrivals_method` (``arrivals.method`` with ``"auto"`` resolved),
  :func:`image_delay_model`, :func:`eigenray_delay_model`,
  :func:`delay_model` (``[localise]``'s gradient-localiser model), :func:`search_box`,
  :func:`gradient_settings`.
* :func:`exhaustive_fan` and :func:`exhaustive_settings` (the thesis localiser's traced fan and
  thresholds).
* :func:`bellhop_search_box`, :func:`bellhop_delay_model`, :func:`bellhop_tracer_settings` for a
  Bellhop case.

Precision is not set here: entry points (CLI commands, the runner, a Dask worker) call
:func:`acoustix.precision.set_precision` once with ``run.precision`` before building anything, since
the builders create arrays at the precision in force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.environment import Environment, absorption, bathymetry, boundaries, make_environment, sound_speed_extremes, ssp
from acoustix.errors import ConfigError
from acoustix.rays.trace import steps_for

# The config layer (``image_model_applies``, defined there without JAX so that config validation can use
# it) and the localisation package are imported where a builder needs them: a Bellhop .env's
# ``acoustix arrivals`` imports neither (~0.1 s of a warm run).

__all__ = [
    "EIGENRAY_MODEL_RAYS", "EIGENRAY_MODEL_SPAN_DEG", "EIGENRAY_MODEL_SLOTS", "TracerSettings", "bellhop_delay_model", "boundary_pair",
    "bellhop_search_box", "bellhop_tracer_settings", "delay_model", "eigenray_delay_model", "environment", "exhaustive_fan",
    "exhaustive_settings", "gradient_settings", "arrivals_method", "image_delay_model", "image_model_applies", "launch_angles_rad", "search_box",
    "step_budget", "tracer_settings",
]

# The ray-traced delay model's eigenray search: a fan this wide and this dense brackets every
# eigenray of up to a few bounces within a few hundred metres, and the slots hold them (padding is
# masked); the step is the config's rays.ds_m (or a Bellhop case's STEP).
EIGENRAY_MODEL_RAYS = 181
EIGENRAY_MODEL_SPAN_DEG = 80.0
EIGENRAY_MODEL_SLOTS = 16
# The exhaustive fan is traced this much longer than the latest delay it must explain (s).
_EXHAUSTIVE_DELAY_MARGIN_S = 2e-3


# ---------------------------------------------------------------------------------------------
# environment and tracer


def _profile(e) -> ssp.SoundSpeedProfile:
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
    return ssp.from_temperature_salinity(z, np.asarray(s.temperatures_c, float), np.broadcast_to(sal, z.shape), s.kind, s.interpolation)


def environment(cfg) -> Environment:
    """The ray tracer's :class:`~acoustix.environment.Environment` of ``cfg.environment`` (ranges
    relative to the transmitter at ``source.range_m``)."""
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
    surface, bottom = boundary_pair(cfg)
    if e.absorption == "thorp":
        alpha = float(absorption.thorp_db_per_km(e.frequency_hz))
    elif e.absorption == "francois-garrison":
        alpha = float(absorption.francois_garrison_db_per_km(e.frequency_hz, 10.0, 35.0, e.water_depth_m / 2.0, 8.0))
    else:
        alpha = 0.0
    return make_environment(prof, bathy, surface, bottom, e.frequency_hz, alpha)


def boundary_pair(cfg) -> tuple[boundaries.Boundary, boundaries.Boundary]:
    """(surface, bottom) :class:`~acoustix.environment.boundaries.Boundary` of ``cfg.environment``."""
    e = cfg.environment
    surface = boundaries.boundary(e.surface.kind, wind_speed_m_s=e.surface.wind_speed_m_s)
    bottom = boundaries.boundary(e.bottom.kind, e.bottom.sound_speed_m_s, e.bottom.density_g_cm3, e.bottom.attenuation_db_per_wavelength)
    return surface, bottom


def launch_angles_rad(cfg) -> np.ndarray:
    """Launch angles [rays.ray_amount] (radians, from horizontal, positive down) of ``cfg.rays``."""
    r = cfg.rays
    if not r.angle_min_deg < r.angle_max_deg:
        raise ConfigError(f"expected angle_min_deg < angle_max_deg, got {r.angle_min_deg} and {r.angle_max_deg}", key="rays.angle_min_deg")
    return np.radians(np.linspace(r.angle_min_deg, r.angle_max_deg, r.ray_amount))


def step_budget(env: Environment, source_depth_m: float, ds_m: float, max_angle_rad: float, *, max_range_m: float | None = None,
                max_delay_s: float | None = None) -> int:
    """The static step budget of a fan of rays up to ``max_angle_rad`` from the horizontal, stepped at
    ``ds_m``: enough to reach ``max_range_m`` (:func:`acoustix.rays.trace.steps_for`: the slowest
    horizontal progress, every boundary hit, sound-speed node and bathymetry vertex), or, with
    ``max_delay_s``, enough arc length for ``max_delay_s`` of travel at the fastest sound speed of
    the water column plus one step per boundary hit (:func:`acoustix.localisation.exhaustive.fan_steps`).
    Exactly one of the two is given. Host-side (concrete numbers)."""
    if (max_range_m is None) == (max_delay_s is None):
        raise ValueError("step_budget: give exactly one of max_range_m and max_delay_s")
    if max_range_m is not None:
        return steps_for(env, source_depth_m, max_range_m, ds_m, max_angle_rad)
    _, c_max = sound_speed_extremes(env)
    from acoustix.localisation import exhaustive as _ex
    return _ex.fan_steps(max_delay_s, ds_m, c_max, float(np.min(np.asarray(env.bathymetry.depth_m))), max_angle_rad)


@dataclass(frozen=True)
class TracerSettings:
    """How a fan is traced for arrivals (``[rays]`` or a Bellhop case's beams): the arguments of
    :func:`acoustix.rays.arrivals.grid_arrivals` / :func:`~acoustix.rays.arrivals.receiver_arrivals`
    besides the environment and the geometry.

    Attributes:
        launch_angles_rad [n_rays]: from horizontal, positive down.
        ds_m: arc-length step (m). n_steps: static step budget (:func:`step_budget`).
        n_max: eigenray slots per receiver. order: Runge-Kutta order (2 or 4).
        min_boundary_amplitude: a ray stops when its product of |R| falls below this.
    """

    launch_angles_rad: np.ndarray
    ds_m: float
    n_steps: int
    n_max: int
    order: int = 4
    min_boundary_amplitude: float = 0.005

    def arrivals_kwargs(self) -> dict:
        """Keyword arguments of the ``rays.arrivals`` functions."""
        fan = self.launch_angles_rad
        fan = jax.device_put(fan) if isinstance(fan, np.ndarray) else jnp.asarray(fan)  # a host array: no conversion program
        return dict(launch_angles_rad=fan, ds_m=self.ds_m, n_steps=self.n_steps, n_max=self.n_max,
                    order=self.order, min_boundary_amplitude=self.min_boundary_amplitude)


def tracer_settings(cfg, env: Environment, max_range_m: float) -> TracerSettings:
    """``cfg.rays`` as :class:`TracerSettings` for receivers out to ``max_range_m`` from the
    transmitter (``rays.max_steps``, when set, is the budget)."""
    rc = cfg.rays
    fan = launch_angles_rad(cfg)
    n_steps = rc.max_steps or step_budget(env, cfg.source.depth_m, rc.ds_m, float(np.max(np.abs(fan))), max_range_m=max_range_m)
    return TracerSettings(fan, rc.ds_m, n_steps, rc.max_arrivals, rc.order, rc.min_boundary_amplitude)


def bellhop_tracer_settings(case, max_range_m: float | None = None, n_max: int = 64) -> TracerSettings:
    """A Bellhop case's beams (NBEAMS over its angle limits), STEP and Bellhop's 0.005 amplitude stop,
    with a budget to ``max_range_m`` (default: the farthest receiver)."""
    fan = np.radians(np.linspace(case.angle_min_deg, case.angle_max_deg, case.n_beams))
    reach = float(np.max(case.receiver_ranges_m)) if max_range_m is None else float(max_range_m)
    n_steps = step_budget(case.environment, float(case.source_depths_m[0]), case.step_m, float(np.max(np.abs(fan))), max_range_m=reach)
    return TracerSettings(fan, float(case.step_m), n_steps, n_max, 4, 0.005)


# ---------------------------------------------------------------------------------------------
# the gradient localiser: delay model, search box, settings


def arrivals_method(cfg) -> str:
    """``cfg.arrivals.method`` resolved: ``"image"`` or ``"rays"``; ``"auto"`` is the image method
    exactly where :func:`image_model_applies`, the ray tracer otherwise."""
    method = cfg.arrivals.method
    if method == "auto":
        from acoustix.experiments.config import image_model_applies
        return "image" if image_model_applies(cfg) else "rays"
    return method


def image_delay_model(cfg, max_bounces: int | None = None) -> ImageDelayModel:
    """The image-method delay model of ``cfg`` (paths up to ``max_bounces``, default
    ``arrivals.max_bounces``); candidate ranges absolute, like receiver ranges in configs."""
    env = cfg.environment
    from acoustix.localisation.models import ImageDelayModel
    return ImageDelayModel(
        source_depth_m=jnp.asarray(cfg.source.depth_m, dtype=float),
        water_depth_m=jnp.asarray(env.water_depth_m, dtype=float),
        sound_speed_m_s=jnp.asarray(env.sound_speed_m_s, dtype=float),
        max_bounces=cfg.arrivals.max_bounces if max_bounces is None else max_bounces,
        source_range_m=float(cfg.source.range_m),
    )


def eigenray_delay_model(env: Environment, source_depth_m: float, max_range_m: float, ds_m: float, *, max_bounces: int,
                         span_deg: float = EIGENRAY_MODEL_SPAN_DEG, source_range_m: float = 0.0) -> EigenrayDelayModel:
    """The ray-traced delay model (:class:`~acoustix.localisation.models.EigenrayDelayModel`) every
    caller uses: :data:`EIGENRAY_MODEL_RAYS` rays over +-``span_deg``, step ``ds_m``, a budget to
    ``max_range_m`` from the transmitter, :data:`EIGENRAY_MODEL_SLOTS` slots; bracket-interpolated
    eigenrays with the slowness Jacobian (one trace per evaluation and no derivative of the tracer
    to compile; the coarse grid is one batched fan, ``grid_delays``)."""
    span = math.radians(span_deg)
    from acoustix.localisation.models import EigenrayDelayModel
    return EigenrayDelayModel(
        env=env, source_depth_m=jnp.asarray(source_depth_m, dtype=float), launch_angles_rad=jnp.linspace(-span, span, EIGENRAY_MODEL_RAYS),
        ds_m=jnp.asarray(ds_m, dtype=float), n_steps=step_budget(env, source_depth_m, ds_m, span, max_range_m=max_range_m),
        n_max=EIGENRAY_MODEL_SLOTS, max_bounces=max_bounces, source_range_m=float(source_range_m), refine=False, jacobian="slowness",
    )


def delay_model(cfg):
    """The gradient localiser's delay model of ``cfg.localise.delay_model``: the image method, or the
    ray tracer in ``cfg``'s environment with step ``rays.ds_m`` out to the search box's far edge.
    Paths up to ``localise.model_max_bounces`` (default ``arrivals.max_bounces``)."""
    loc = cfg.localise
    bounces = cfg.arrivals.max_bounces if loc.model_max_bounces is None else loc.model_max_bounces
    if loc.delay_model == "eigenrays":
        reach = loc.search_ranges_m[1] - cfg.source.range_m
        return eigenray_delay_model(environment(cfg), cfg.source.depth_m, reach, cfg.rays.ds_m, max_bounces=bounces,
                                    source_range_m=cfg.source.range_m)
    return image_delay_model(cfg, bounces)


def search_box(cfg) -> SearchBox:
    """``localise.search_ranges_m`` x ``localise.search_depths_m`` (default: the whole water column)
    with a coarse grid of ``localise.grid_step_m``."""
    loc = cfg.localise
    depths = loc.search_depths_m or (0.0, max(cfg.environment.water_depth_m, max(cfg.environment.bathymetry.depths_m, default=0.0)))
    from acoustix.localisation.gradient import search_box as _search_box
    return _search_box(loc.search_ranges_m, depths, loc.grid_step_m)


def gradient_settings(cfg, sigma_s: float | None = None) -> GradientSettings:
    """The gradient localiser's settings of ``cfg.localise`` (delay noise ``sigma_s``, default
    ``localise.sigma_s``)."""
    loc = cfg.localise
    from acoustix.localisation.gradient import GradientSettings
    return GradientSettings(
        sigma_s=loc.sigma_s if sigma_s is None else sigma_s, gate_sigmas=loc.gate_sigmas, n_starts=loc.n_starts,
        n_iterations=loc.n_iterations, max_outliers=loc.max_outliers, unsynchronised=loc.unsynchronised,
    )


# ---------------------------------------------------------------------------------------------
# the exhaustive localiser (thesis 7.1)


def exhaustive_settings(cfg, slowest_m_s: float) -> _ex.ExhaustiveSettings:
    """``x_t`` and ``d_t`` of ``cfg.localise`` (``d_t`` by default half a step's travel time at the
    slowest sound speed, ``exhaustive_ds_m / (2 c_min)``)."""
    loc = cfg.localise
    d_t = loc.delay_threshold_s if loc.delay_threshold_s is not None else loc.exhaustive_ds_m / (2.0 * slowest_m_s)
    from acoustix.localisation import exhaustive as _ex
    return _ex.ExhaustiveSettings(intersection_threshold_m=jnp.asarray(loc.intersection_threshold_m), delay_threshold_s=jnp.asarray(d_t),
                                  mirror_separation_m=jnp.asarray(10.0))


def exhaustive_fan(cfg, max_delay_s: float, env: Environment | None = None, source_depth_m: float | None = None):
    """The exhaustive localiser's traced fan and settings: ``localise.exhaustive_ray_amount`` rays over
    ``localise.angle_span_deg`` (padded to ``pad_rays_to`` so a sweep compiles once), traced at
    ``exhaustive_ds_m`` for ``max_delay_s`` of travel, in ``env`` (default: ``cfg``'s environment)
    from ``source_depth_m`` (default ``source.depth_m``).

    Returns:
        (:class:`~acoustix.localisation.exhaustive.FanTable`, :class:`~acoustix.localisation.exhaustive.ExhaustiveSettings`).
    """
    import jax

    from acoustix.environment import isovelocity_waveguide

    loc = cfg.localise
    span = tuple(math.radians(a) for a in loc.angle_span_deg)
    from acoustix.experiments.config import image_model_applies
    from acoustix.localisation import exhaustive as _ex
    ang, valid = _ex.launch_fan(loc.exhaustive_ray_amount, span, pad_to=max(loc.exhaustive_ray_amount, loc.pad_rays_to))
    if env is None and image_model_applies(cfg):
        e = cfg.environment
        env = jax.jit(isovelocity_waveguide)(e.water_depth_m, e.sound_speed_m_s)  # one compiled call, not ~20 eager ones
        c_min = e.sound_speed_m_s
    else:
        env = environment(cfg) if env is None else env
        c_min, _ = sound_speed_extremes(env)
    zs = cfg.source.depth_m if source_depth_m is None else source_depth_m
    # Steps for the finer of ds and 1 m, so ds = 10 m and ds = 1 m fans share one compiled shape.
    n_steps = step_budget(env, zs, min(loc.exhaustive_ds_m, 1.0), max(abs(a) for a in span), max_delay_s=max_delay_s + _EXHAUSTIVE_DELAY_MARGIN_S)
    fan = _ex.fan_table(env, jnp.asarray(zs, dtype=float), jnp.asarray(ang), jnp.asarray(loc.exhaustive_ds_m, dtype=float), n_steps,
                        jnp.asarray(valid))
    return fan, exhaustive_settings(cfg, c_min)


# ---------------------------------------------------------------------------------------------
# a Bellhop case


def bellhop_search_box(case, grid_step_m: float, ranges_m: tuple[float, float] | None = None,
                       depths_m: tuple[float, float] | None = None) -> SearchBox:
    """The search box of a Bellhop case: the whole water column (surface to the deepest bottom) from
    1 m out to the case's RBOX (the range its rays are traced to), unless ``ranges_m``/``depths_m``
    say otherwise."""
    env = case.environment
    r = ranges_m if ranges_m is not None else (1.0, float(case.rbox_m))
    z = depths_m if depths_m is not None else (0.0, float(np.max(np.asarray(env.bathymetry.depth_m))))
    from acoustix.localisation.gradient import search_box as _search_box
    return _search_box(r, z, grid_step_m)


def bellhop_delay_model(case, box: SearchBox, max_bounces: int):
    """The delay model of a Bellhop case (its environment and first source, at range 0), by the rule
    configs follow (:func:`image_model_applies`): the image method where it is exact (isovelocity
    water over a flat bottom: reflection coefficients change amplitudes, not delays); C-linear water
    over a flat bottom in float64: the closed-form layered model
    (:func:`~acoustix.localisation.layered.layered_delay_model`: exact delays, no ray tracer); else,
    over a flat bottom, eigenrays by shooting
    (:class:`~acoustix.localisation.models.ShootingDelayModel`: one fan for the coarse grid, a few
    Newton-shot traces per start, the step by :func:`~acoustix.localisation.models.shooting_step_m`,
    not the .env's STEP, which is an accuracy setting of Bellhop's integrator); else the ray-traced
    eigenray model (:func:`eigenray_delay_model`, at the .env's STEP). Beam span up to 80 deg, paths
    up to ``max_bounces`` reflections, out to the search box's far edge."""
    import jax

    from acoustix.localisation.layered import layered_applies, layered_delay_model
    from acoustix.rays.eigenrays import isovelocity_flat

    env = case.environment
    zs = float(case.source_depths_m[0])
    if isovelocity_flat(env):
        depth_m, c_m_s = float(np.asarray(env.bathymetry.depth_m)[0]), float(np.asarray(env.ssp.coef)[0, 0])
        from acoustix.localisation.models import ImageDelayModel
        from acoustix.precision import as_float_array
        return ImageDelayModel(source_depth_m=as_float_array(zs), water_depth_m=as_float_array(depth_m),
                               sound_speed_m_s=as_float_array(c_m_s), max_bounces=max_bounces)
    span_deg = min(EIGENRAY_MODEL_SPAN_DEG, max(abs(case.angle_min_deg), abs(case.angle_max_deg)))
    span = math.radians(span_deg)
    if layered_applies(env) and jax.config.jax_enable_x64:  # (the closed forms need float64)
        return layered_delay_model(env, zs, span_rad=span, max_bounces=max_bounces, n_max=EIGENRAY_MODEL_SLOTS)
    depths = np.asarray(env.bathymetry.depth_m, dtype=float)
    if np.ptp(depths) > 0:
        return eigenray_delay_model(env, zs, float(box.range_max_m), float(case.step_m), max_bounces=max_bounces, span_deg=span_deg)
    from acoustix.localisation.models import ShootingDelayModel, shooting_step_m
    from acoustix.navigation import shoot

    ds = shooting_step_m(env)
    reach = float(box.range_max_m)
    c_min, c_max = sound_speed_extremes(env)
    n_nodes = 0 if env.ssp.kind == "munk" else max(0, int(np.asarray(env.ssp.depth_m).shape[0]) - 2)
    return ShootingDelayModel(
        env=env, source_depth_m=jnp.asarray(zs, dtype=float), launch_angles_rad=jnp.asarray(np.linspace(-span, span, EIGENRAY_MODEL_RAYS)),
        ds_m=jnp.asarray(ds, dtype=float), n_steps=step_budget(env, zs, ds, span, max_range_m=reach),
        max_steps=shoot.step_budget(reach, float(depths[0]), ds, max_bounces, c_ratio=c_max / c_min, n_ssp_nodes=n_nodes),
        n_max=EIGENRAY_MODEL_SLOTS, max_bounces=max_bounces,
    )


def __getattr__(name: str):
    # ``build.image_model_applies`` (in __all__), imported on first use
    if name == "image_model_applies":
        from acoustix.experiments.config import image_model_applies

        return image_model_applies
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

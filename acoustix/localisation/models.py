"""Delay models: a candidate receiver position -> the predicted eigenray delays.

A localiser only needs a pure, differentiable map

    model(range_m, depth_m) -> (delay_s [n_paths], valid [n_paths])

(delays since emission at the transmitter; ``valid`` marks the paths that exist at that position,
so models with a variable eigenray count can pad to a fixed size). Any frozen dataclass pytree with
that ``__call__`` plugs in; a model may also offer ``grid_delays(ranges_m, depths_m)``, a batched
evaluation on a whole grid that the gradient localiser's coarse search then uses
(:func:`acoustix.localisation.gradient.coarse_grid_predictions`). :class:`ImageDelayModel` is exact
and fast for isovelocity water between flat boundaries (the thesis's chapter-7 scenario);
:class:`EigenrayDelayModel` wraps :func:`acoustix.rays.eigenrays` for other environments;
:class:`ShootingDelayModel` shoots eigenrays (:mod:`acoustix.navigation.shoot`) in a range-independent
one and offers ``local_field``, each point's second-order travel-time field
(:class:`LocalFieldModel`), on which the gradient localiser iterates without re-tracing.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Protocol

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.environment.ssp import sound_speed
from acoustix.localisation.uncertainty import autodiff_delay_jacobian
from acoustix.rays.arrivals import grid_arrivals
from acoustix.rays.eigenrays import eigenrays
from acoustix.rays.image import image_arrivals

__all__ = ["DelayModel", "EigenrayDelayModel", "ImageDelayModel", "LocalFieldModel", "ShootingDelayModel", "shooting_step_m"]


class DelayModel(Protocol):
    """``(range_m [], depth_m []) -> (delay_s [n_paths], valid [n_paths] bool)``; pure and differentiable."""

    n_paths: int

    def __call__(self, range_m, depth_m) -> tuple[jnp.ndarray, jnp.ndarray]: ...


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ImageDelayModel:
    """Exact eigenray delays by the image method (:func:`acoustix.rays.image.image_arrivals`).

    Attributes:
        source_depth_m, water_depth_m, sound_speed_m_s: scalars (array fields, differentiable).
        max_bounces: static; paths with at most this many surface + bottom reflections
            (``2 * max_bounces + 1`` paths, in :func:`~acoustix.rays.image.image_path_signatures` order).
        source_range_m: static offset; candidate ranges are absolute, like receiver ranges in configs.
    """

    source_depth_m: jnp.ndarray
    water_depth_m: jnp.ndarray
    sound_speed_m_s: jnp.ndarray
    max_bounces: int = dataclasses.field(default=2, metadata=dict(static=True))
    source_range_m: float = dataclasses.field(default=0.0, metadata=dict(static=True))

    @property
    def n_paths(self) -> int:
        return 2 * self.max_bounces + 1

    def __call__(self, range_m, depth_m):
        arr = image_arrivals(
            self.source_depth_m, jnp.asarray(range_m) - self.source_range_m, depth_m,
            self.water_depth_m, self.sound_speed_m_s, max_bounces=self.max_bounces,
        )
        # Every image path exists for a receiver strictly inside the water column.
        return arr.delay_s, jnp.ones(arr.delay_s.shape, dtype=bool)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class EigenrayDelayModel:
    """Eigenray delays by the ray tracer (:func:`acoustix.rays.eigenrays`: fan, bracketing, root
    refinement), for environments the image method cannot describe (sound-speed profiles, sloping
    bottoms). Slower than :class:`ImageDelayModel` (one fan per evaluation); for isovelocity water with
    flat boundaries prefer that one.

    Attributes:
        env: :class:`acoustix.environment.Environment`; source_depth_m: scalar.
        launch_angles_rad [n_rays]: the search fan; ds_m: tracer step.
        n_steps, n_max (padded eigenray slots), max_bounces (paths kept), source_range_m: static.
        refine: static; Newton-refine each eigenray by re-tracing (True), or take the root of the
            fan's cubic Hermite interpolant between the two bracketing rays (False: one trace per
            evaluation, several times cheaper to compile and run).
        jacobian: static; how the model differentiates with respect to the receiver position.
            ``"autodiff"``: through the tracer (implicit-function theorem on the refined root), so
            environment and source parameters are differentiable too. ``"slowness"``: the ray
            slowness at the receiver, ``d tau / d(r, z) = (cos theta, sin theta) / c(z)`` with
            ``theta`` the arrival angle (Fermat's principle: the travel-time gradient of an
            eigenray is its slowness vector, e.g. Cerveny 2001, eq. 3.1.3); exact for the eigenray,
            no derivative of the tracer is compiled, and only (range, depth) carry gradients.
    """

    env: object
    source_depth_m: jnp.ndarray
    launch_angles_rad: jnp.ndarray
    ds_m: jnp.ndarray
    n_steps: int = dataclasses.field(default=400, metadata=dict(static=True))
    n_max: int = dataclasses.field(default=16, metadata=dict(static=True))
    max_bounces: int = dataclasses.field(default=2, metadata=dict(static=True))
    source_range_m: float = dataclasses.field(default=0.0, metadata=dict(static=True))
    refine: bool = dataclasses.field(default=True, metadata=dict(static=True))
    jacobian: str = dataclasses.field(default="autodiff", metadata=dict(static=True))

    def __post_init__(self):
        if self.jacobian not in ("autodiff", "slowness"):
            raise ValueError(f"EigenrayDelayModel.jacobian: expected 'autodiff' or 'slowness', got {self.jacobian!r}")

    @property
    def n_paths(self) -> int:
        return self.n_max

    def _keep(self, e):
        valid = e.valid & (e.n_surface + e.n_bottom <= self.max_bounces)
        return jnp.where(valid, e.delay_s, 0.0), valid

    def _eigenrays(self, model, r, z):

        return eigenrays(model.env, model.source_depth_m, r - self.source_range_m, z, launch_angles_rad=model.launch_angles_rad,
                         ds_m=model.ds_m, n_steps=self.n_steps, n_max=self.n_max, refine=self.refine)

    def eigenrays(self, range_m, depth_m):
        """The full eigenray search at one absolute position (:func:`acoustix.rays.eigenrays`, with
        this model's fan, step, budget, slots and ``refine``), every path kept.

        Returns:
            :class:`~acoustix.rays.eigenrays.Eigenrays` with ``[n_max]`` fields.
        """
        return self._eigenrays(self, jnp.asarray(range_m), jnp.asarray(depth_m))

    def __call__(self, range_m, depth_m):
        r, z = jnp.asarray(range_m), jnp.asarray(depth_m)
        if self.jacobian == "autodiff":
            return self._keep(self._eigenrays(self, r, z))
        delay, valid, jac = self._slowness(r, z)
        r0, z0 = jax.lax.stop_gradient(r), jax.lax.stop_gradient(z)
        # the value is the traced delay; the derivative is the slowness (see class docstring)
        delay = delay + jac[:, 0] * (r - r0) + jac[:, 1] * (z - z0)
        return jnp.where(valid, delay, 0.0), valid

    def _slowness(self, r, z):

        m = jax.tree_util.tree_map(jax.lax.stop_gradient, self)
        r0, z0 = jax.lax.stop_gradient(r), jax.lax.stop_gradient(z)
        e = self._eigenrays(m, r0, z0)
        delay, valid = self._keep(e)
        th = jnp.where(valid, e.arrival_angle_rad, 0.0)
        jac = jnp.stack([jnp.cos(th), jnp.sin(th)], axis=-1) / sound_speed(m.env.ssp, z0)
        return delay, valid, jnp.where(valid[:, None], jac, 0.0)

    def delays_and_jacobian(self, range_m, depth_m):
        """``(delay_s, valid [n_paths], jacobian_s_per_m [n_paths, 2])`` at a position; with
        ``jacobian="slowness"`` without differentiating (or tracing a derivative of) the tracer."""

        if self.jacobian == "autodiff":
            return autodiff_delay_jacobian(self, range_m, depth_m)
        return self._slowness(jnp.asarray(range_m, dtype=float), jnp.asarray(depth_m, dtype=float))

    def grid_delays(self, ranges_m, depths_m):
        """The model on the grid ``depths_m [n_z] x ranges_m [n_r]`` (concrete numbers), depth-major
        like :meth:`SearchBox.grid <acoustix.localisation.gradient.SearchBox.grid>`, from ONE fan
        sampled exactly at every range (:func:`acoustix.rays.arrivals.grid_arrivals`) instead of an
        eigenray search per point. The delays are the bracket interpolants' (``refine=False``).

        Returns:
            delay_s, valid [n_z * n_r, n_max].
        """


        ranges = np.asarray(ranges_m, dtype=float) - self.source_range_m
        e, _ = grid_arrivals(self.env, self.source_depth_m, ranges, np.asarray(depths_m, dtype=float),
                             launch_angles_rad=self.launch_angles_rad, ds_m=self.ds_m, n_steps=self.n_steps + len(ranges),
                             n_max=self.n_max)
        return self._keep(e)


def shooting_step_m(env, *, curvature_step: float = 0.02) -> float:
    """The tracer step of :class:`ShootingDelayModel` in ``env`` (host-side, concrete numbers).

    The accuracy rule: RK4 between exact events (boundaries, sound-speed nodes) follows a ray of
    curvature ``kappa <= max|c'(z)| / c_min`` with a local error of order ``ds (kappa ds)^4``, so
    ``kappa ds <= curvature_step`` (0.02: about 1e-8 m a step, micrometres over a few hundred steps,
    while 1 cm of position is ~6.7 us of delay) bounds it; the same for the profile's own curvature,
    ``ds^2 max|c''(z)| / c_min <= curvature_step``. At most a tenth of the shallowest water depth
    (Bellhop's own default step), so a ray takes several steps between the surface and the bottom.
    A Bellhop ``.env``'s STEP is an accuracy setting of Bellhop's integrator and is not used.
    (C-linear water over a flat bottom in float64 needs no step: the .env localiser uses the
    closed-form :class:`~acoustix.localisation.layered.LayeredDelayModel` there; and the tracer steps
    C-linear tables in float64 along exact arcs, for which any step is exact.)
    """
    depth = float(np.min(np.asarray(env.bathymetry.depth_m)))
    ds = depth / 10.0
    ssp = env.ssp
    if ssp.kind == "munk":
        from acoustix.environment.ssp import evaluate

        c, cz, czz = (np.asarray(a) for a in evaluate(ssp, np.linspace(0.0, depth, 513)))
    else:
        nodes, coef = np.asarray(ssp.depth_m, float), np.asarray(ssp.coef, float)
        u = np.linspace(0.0, 1.0, 33)[None, :] * np.diff(nodes)[:, None]  # [segment, sample]
        a0, a1, a2, a3 = (coef[:, k, None] for k in range(4))
        c, cz, czz = a0 + a1 * u + a2 * u**2 + a3 * u**3, a1 + 2 * a2 * u + 3 * a3 * u**2, 2 * a2 + 6 * a3 * u
    c_min = float(np.min(c))
    kappa, bend = float(np.max(np.abs(cz))) / c_min, float(np.max(np.abs(czz))) / c_min
    if kappa > 0:
        ds = min(ds, curvature_step / kappa)
    if bend > 0:
        ds = min(ds, math.sqrt(curvature_step / bend))
    return ds


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class LocalFieldModel:
    """The second-order travel-time field of one receiver's eigenrays
    (:class:`acoustix.navigation.shoot.ReceiverRays`) as a delay model: delays by the expansion about
    the receiver, the Jacobian its gradient. Exact at the expansion point, third-order error nearby."""

    rays: object

    @property
    def n_paths(self) -> int:
        return self.rays.n_paths

    def __call__(self, range_m, depth_m):
        return self.rays.delays(range_m, depth_m)

    def delays_and_jacobian(self, range_m, depth_m):
        d, valid = self.rays.delays(range_m, depth_m)
        return d, valid, self.rays.slowness(range_m, depth_m)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ShootingDelayModel:
    """Eigenray delays by shooting (:mod:`acoustix.navigation.shoot`) in a range-independent
    environment (depth-only sound speed, flat bottom), for a localiser that does not re-trace a fan
    at every iteration.

    * ``grid_delays``: the coarse grid from ONE fan sampled at every grid range
      (:func:`acoustix.rays.arrivals.grid_arrivals`, bracket interpolants, no refinement).
    * ``local_field(r, z)``: the eigenrays at one point by a fresh search (the fan shot to that range
      with early exit, :func:`~acoustix.navigation.shoot.fan_guesses`, then Newton on the launch angle
      to ``depth_tol_m``, :func:`~acoustix.navigation.shoot.newton_shoot`) and their local second-order
      travel-time field, as a :class:`LocalFieldModel`. The gradient localiser
      (:func:`acoustix.localisation.gradient.localise_one`) runs Levenberg-Marquardt on that field and
      shoots again at the result: a few traces per start instead of one fan per iteration.
    * ``__call__`` / ``delays_and_jacobian``: the same at one point (exact delays, slowness Jacobian).

    Attributes:
        env, source_depth_m: the environment and the source depth (at range 0).
        launch_angles_rad [n_rays]: the fan of the coarse grid and of each fresh search.
        ds_m: the tracer step (:func:`shooting_step_m`).
        n_steps: static step budget of the grid's fan; max_steps: of one shot (early exit: a cap).
        n_max: static eigenray slots; max_bounces: paths with at most this many reflections.
        source_range_m: static offset; candidate ranges are absolute.
    """

    env: object
    source_depth_m: jnp.ndarray
    launch_angles_rad: jnp.ndarray
    ds_m: jnp.ndarray
    n_steps: int = dataclasses.field(default=400, metadata=dict(static=True))
    max_steps: int = dataclasses.field(default=400, metadata=dict(static=True))
    n_max: int = dataclasses.field(default=16, metadata=dict(static=True))
    max_bounces: int = dataclasses.field(default=2, metadata=dict(static=True))
    source_range_m: float = dataclasses.field(default=0.0, metadata=dict(static=True))

    @property
    def n_paths(self) -> int:
        return self.n_max

    def _settings(self):
        from acoustix.navigation.shoot import ShootSettings

        return ShootSettings(max_steps=self.max_steps, max_bounces=self.max_bounces)

    def rays(self, range_m, depth_m):
        """:class:`~acoustix.navigation.shoot.ReceiverRays` [n_max] at an absolute position (no derivative)."""
        from acoustix.navigation import shoot

        m = jax.tree_util.tree_map(jax.lax.stop_gradient, self)
        r = jax.lax.stop_gradient(jnp.asarray(range_m, dtype=float)) - self.source_range_m
        z = jax.lax.stop_gradient(jnp.asarray(depth_m, dtype=float))
        s = self._settings()
        # at least a metre from the source: the fan's range must be ahead of it
        r = jnp.maximum(r, 1.0)
        th, valid, (lo, hi), anchor, sig = shoot.fan_guesses(m.env, m.source_depth_m, m.launch_angles_rad, r, z, m.ds_m, 2 * self.n_max, s)
        rr = shoot.newton_shoot(m.env, m.source_depth_m, th, valid, r, z, m.ds_m, s, lo=lo, hi=hi, anchor=anchor, signature=sig)
        rr = dataclasses.replace(rr, valid=rr.valid & (rr.n_surface + rr.n_bottom <= self.max_bounces))
        rr = shoot.sort_slots(shoot.dedupe_slots(rr), self.n_max)
        # the expansion in absolute range
        return dataclasses.replace(rr, range_m=rr.range_m + self.source_range_m)

    def local_field(self, range_m, depth_m) -> LocalFieldModel:
        return LocalFieldModel(self.rays(range_m, depth_m))

    def __call__(self, range_m, depth_m):
        return self.local_field(range_m, depth_m)(range_m, depth_m)

    def delays_and_jacobian(self, range_m, depth_m):
        return self.local_field(range_m, depth_m).delays_and_jacobian(range_m, depth_m)

    def grid_delays(self, ranges_m, depths_m):
        """The coarse grid ``depths_m [n_z] x ranges_m [n_r]`` (concrete), depth-major, from one fan
        (bracket interpolants). A ray stops once its product of reflection coefficients falls below
        0.005 (Bellhop's own rule): steep rays bouncing many times are no kept path, and without them a
        column's mirrored pairs fit the slots the fan's program is first compiled for (else it is traced
        a second time; on the shallow-downward reference case, 181 rays). The grid only ranks starts:
        each start's eigenrays come from a fresh search. Returns delay_s, valid [n_z * n_r, n_max]."""
        ranges = np.maximum(np.asarray(ranges_m, dtype=float) - self.source_range_m, 1.0)
        e, _ = grid_arrivals(self.env, self.source_depth_m, ranges, np.asarray(depths_m, dtype=float),
                             launch_angles_rad=self.launch_angles_rad, ds_m=self.ds_m, n_steps=self.n_steps + len(ranges),
                             n_max=self.n_max, refine=False, min_boundary_amplitude=0.005)
        valid = e.valid & (e.n_surface + e.n_bottom <= self.max_bounces)
        return jnp.where(valid, e.delay_s, 0.0), valid

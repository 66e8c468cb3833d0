"""Ray reuse between pings (thesis 7.4): the previous ping's eigenray launch angles start the next.

A vehicle moves a few metres between pings, so each eigenray's launch angle changes by a fraction of
a degree. Instead of a new fan (181 rays over +-80 deg, then bracketing) per evaluation, the
eigenrays of the last ping are Newton-refined at the new position from their own launch angles
(:func:`acoustix.rays.eigenrays.refine_eigenrays`: one ray per path per iteration, safeguarded by
bisection inside +-0.05 rad, an entry valid only if it ends within 1 mm of the receiver with the
signature it started with). The result is the same eigenray as a fresh search followed by Newton
refinement, to the Newton tolerance (checked in ``tests/navigation/test_rayreuse.py``).

A warm start cannot see a path that *appears* (a new bounce path entering as the geometry changes),
and loses one that disappears or changes its signature; :func:`reuse_step` therefore does a fresh
search whenever a path was lost, and every ``refresh_every`` pings in any case.

:class:`WarmEigenrayModel` is a ``DelayModel`` (``model(range_m, depth_m) -> (delay_s, valid)``, and
``delays_and_jacobian`` with the slowness Jacobian, Fermat's principle as in
:class:`~acoustix.localisation.models.EigenrayDelayModel`), so the EKF uses it unchanged.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp

_static = dict(static=True)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class WarmEigenrayModel:
    """Eigenray delays by Newton from given launch angles (the previous ping's).

    Attributes:
        base: the :class:`~acoustix.localisation.models.EigenrayDelayModel` whose environment, source,
            step, step budget and ``max_bounces`` are used (its fan only for fresh searches).
        launch_rad [n_keep]: starting launch angles (from the horizontal, positive down).
        valid [n_keep] bool: which entries are paths.
        newton_iters: static; Newton iterations per evaluation.
        n_steps: static; the tracer's step budget for these rays (0: ``base.n_steps``). The kept
            paths have few reflections, so they need far fewer steps than the fan's steepest rays
            (:func:`reuse_step_budget`); a ray that does not reach the receiver within it is invalid,
            which :func:`reuse_step` answers with a fresh search.
    """

    base: object
    launch_rad: jnp.ndarray
    valid: jnp.ndarray
    newton_iters: int = dataclasses.field(default=2, metadata=_static)
    n_steps: int = dataclasses.field(default=0, metadata=_static)

    @property
    def n_paths(self) -> int:
        return self.launch_rad.shape[0]

    def eigenrays(self, range_m, depth_m):
        """The refined eigenrays at one position: :class:`~acoustix.rays.eigenrays.Eigenrays` [n_keep],
        sorted by delay, paths with more than ``base.max_bounces`` reflections marked invalid."""
        from acoustix.rays.eigenrays import refine_eigenrays

        b = jax.tree_util.tree_map(jax.lax.stop_gradient, self.base)
        e = refine_eigenrays(b.env, b.source_depth_m, range_m - b.source_range_m, depth_m, jax.lax.stop_gradient(self.launch_rad),
                             self.valid, ds_m=b.ds_m, n_steps=self.n_steps or b.n_steps, newton_iters=self.newton_iters)
        keep = e.valid & (e.n_surface + e.n_bottom <= b.max_bounces)
        return dataclasses.replace(e, valid=keep)

    def delays_and_jacobian(self, range_m, depth_m):
        """``(delay_s [n_keep], valid [n_keep], jacobian_s_per_m [n_keep, 2])``: the slowness vector
        ``(cos theta, sin theta) / c(z)`` of each eigenray at the receiver (theta its arrival angle)."""
        from acoustix.environment.ssp import sound_speed

        r, z = (jax.lax.stop_gradient(jnp.asarray(a, dtype=float)) for a in (range_m, depth_m))
        e = self.eigenrays(r, z)
        th = jnp.where(e.valid, e.arrival_angle_rad, 0.0)
        jac = jnp.stack([jnp.cos(th), jnp.sin(th)], axis=-1) / sound_speed(self.base.env.ssp, z)
        return jnp.where(e.valid, e.delay_s, 0.0), e.valid, jnp.where(e.valid[:, None], jac, 0.0)

    def __call__(self, range_m, depth_m):
        r, z = jnp.asarray(range_m, dtype=float), jnp.asarray(depth_m, dtype=float)
        delay, valid, jac = self.delays_and_jacobian(r, z)
        # the value is the traced delay; its derivative is the slowness (see the class docstring)
        delay = delay + jac[:, 0] * (r - jax.lax.stop_gradient(r)) + jac[:, 1] * (z - jax.lax.stop_gradient(z))
        return jnp.where(valid, delay, 0.0), valid


def fresh_launch_angles(base, range_m, depth_m, n_keep: int):
    """A fresh eigenray search (``base``'s fan and bracketing) at one position: the launch angles of
    the ``n_keep`` earliest paths with at most ``base.max_bounces`` reflections.

    Returns:
        launch_rad [n_keep], valid [n_keep] bool.
    """
    e = base.eigenrays(jax.lax.stop_gradient(range_m), jax.lax.stop_gradient(depth_m))
    keep = e.valid & (e.n_surface + e.n_bottom <= base.max_bounces)
    order = jnp.argsort(jnp.where(keep, e.delay_s, jnp.inf))[:n_keep]
    return e.launch_angle_rad[order], keep[order]


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ReuseSettings:
    """How eigenrays are carried from ping to ping (all static).

    Attributes:
        n_keep: eigenray slots carried (the earliest paths with at most ``max_bounces`` reflections).
        refresh_every: a fresh fan search every this many pings (paths that appear), besides the
            searches forced by a lost path.
        newton_iters: Newton iterations from the previous ping's angles (the carried set; 2 leave
            errors up to ~80 ns on a 3 m move, 3 agree with a fresh search to 1e-12 s).
        eval_newton_iters: Newton iterations per filter evaluation (from the carried set at the
            predicted position; the filter's iterates are centimetres to metres away from it).
        n_steps: tracer step budget of the carried rays (:func:`reuse_step_budget`; 0: the fan's).
    """

    n_keep: int = dataclasses.field(default=8, metadata=_static)
    refresh_every: int = dataclasses.field(default=15, metadata=_static)
    newton_iters: int = dataclasses.field(default=3, metadata=_static)
    eval_newton_iters: int = dataclasses.field(default=1, metadata=_static)
    n_steps: int = dataclasses.field(default=0, metadata=_static)


def reuse_step_budget(max_range_m: float, water_depth_m: float, ds_m: float, max_bounces: int, c_ratio: float = 1.0,
                      n_ssp_nodes: int = 0, margin: float = 1.1) -> int:
    """A static step budget for eigenrays with at most ``max_bounces`` reflections out to
    ``max_range_m``: such a path is no longer than ``sqrt(R^2 + ((B + 1) D)^2)`` in isovelocity water
    (unfolded by its images), times ``c_ratio`` (c_max / c_min) and ``margin`` for refraction; one step
    per reflection and two per crossing of each interior sound-speed node per leg."""
    path = math.hypot(max_range_m, (max_bounces + 1) * water_depth_m) * c_ratio * margin
    return int(math.ceil(path / ds_m + (max_bounces + 1) * (1 + 2 * n_ssp_nodes) + 2))


def reuse_step(base, launch_rad, valid, range_m, depth_m, count, rs: ReuseSettings):
    """The eigenrays at a new position: Newton from ``launch_rad`` (the previous ping's), or a fresh
    search (then Newton from it) if a path was lost or ``count % rs.refresh_every == 0``. Unbatched,
    the fresh search runs only when needed (``lax.cond``); under ``vmap`` both branches run.

    Returns:
        :class:`~acoustix.rays.eigenrays.Eigenrays` [n_keep] (sorted by delay), fresh [] bool.
    """
    warm = WarmEigenrayModel(base, launch_rad, valid, rs.newton_iters, rs.n_steps).eigenrays(range_m, depth_m)
    lost = jnp.sum(warm.valid) < jnp.sum(valid)
    fresh = lost | (count % rs.refresh_every == 0)

    def search():
        th, ok = fresh_launch_angles(base, range_m, depth_m, rs.n_keep)
        return WarmEigenrayModel(base, th, ok, rs.newton_iters, rs.n_steps).eigenrays(range_m, depth_m)

    return jax.lax.cond(fresh, search, lambda: warm), fresh


def slowness_delays(base, e, velocity_m_s, p):
    """Received delays [n_keep] of eigenrays ``e`` at ``p [3]`` with the first-order motion correction
    ``tau / (1 - grad tau . v)`` (grad from the slowness), and their validity."""
    from acoustix.environment.ssp import sound_speed
    from acoustix.navigation.mission import horizontal_range_m

    r = horizontal_range_m(p)
    th = jnp.where(e.valid, e.arrival_angle_rad, 0.0)
    c = sound_speed(base.env.ssp, p[2])
    g = jnp.stack([jnp.cos(th) * p[0] / r, jnp.cos(th) * p[1] / r, jnp.sin(th)], axis=-1) / c
    d = jnp.where(e.valid, e.delay_s, 0.0)
    return jnp.where(e.valid, d / (1.0 - g @ velocity_m_s), 0.0), e.valid


def received_delays_reuse(base, m, rs: ReuseSettings):
    """The true delays of every ping (first-order motion during flight, as
    :func:`~acoustix.navigation.mission.received_delays` with ``n_iter = 0``) along the true track,
    each ping's eigenrays Newton-started from the last ping's (one ``lax.scan``).

    Returns:
        delay_s [n_pings, n_keep], valid [n_pings, n_keep], fresh [n_pings] bool.
    """
    from acoustix.navigation.mission import horizontal_range_m, ping_times_s, position_at, velocity_at

    t = ping_times_s(m)
    p0 = position_at(m, t[0])
    th0, ok0 = fresh_launch_angles(base, horizontal_range_m(p0), p0[2], rs.n_keep)

    def step(carry, inp):
        th, ok = carry
        k, tk = inp
        p = position_at(m, tk)
        e, fresh = reuse_step(base, th, ok, horizontal_range_m(p), p[2], k, rs)
        d, v = slowness_delays(base, e, velocity_at(m, tk), p)
        return (e.launch_angle_rad, e.valid), (d, v, fresh)

    _, (d, v, fresh) = jax.lax.scan(step, (th0, ok0), (jnp.arange(m.n_pings) + 1, t))
    return d, v, fresh


def run_ekf_reuse(base, st, meas, x0, P0, rs: ReuseSettings):
    """:func:`~acoustix.navigation.ekf.run_ekf` through the ray tracer with ray reuse: at each ping the
    carried eigenrays are moved to the predicted position (:func:`reuse_step`), and every evaluation of
    the update is Newton from them (:class:`WarmEigenrayModel`). Run it unbatched (a loop over
    Monte-Carlo runs), so the fresh searches happen only when needed.

    Returns:
        (:class:`~acoustix.navigation.ekf.FilterTrack`, fresh [n_pings] bool).
    """
    from acoustix.navigation.ekf import POS, FilterTrack, ekf_step, predict
    from acoustix.navigation.mission import horizontal_range_m

    th0, ok0 = fresh_launch_angles(base, horizontal_range_m(x0[POS]), x0[2], rs.n_keep)

    def step(carry, inp):
        x, P, th, ok, k = carry
        inc, vel, obs, mask, surf = inp
        x_pred, _ = predict(x, P, inc, st)
        e, fresh = reuse_step(base, th, ok, horizontal_range_m(x_pred[POS]), x_pred[2], k, rs)
        th, ok = e.launch_angle_rad, e.valid
        model = WarmEigenrayModel(base, th, ok, rs.eval_newton_iters, rs.n_steps)
        x, P, n_used, nis = ekf_step(model, st, x, P, inc, vel, obs, mask, surf)
        return (x, P, th, ok, k + 1), (x, P, n_used, nis, fresh)

    inputs = (meas.dr_increment_m, meas.dvl_after_m_s, meas.delay_s, meas.mask, meas.surfaced)
    _, (xs, Ps, n_used, nis, fresh) = jax.lax.scan(step, (x0, P0, th0, ok0, jnp.asarray(1)), inputs)
    return FilterTrack(state=xs, covariance=Ps, n_used=n_used, nis=nis), fresh


__all__ = ["ReuseSettings", "WarmEigenrayModel", "fresh_launch_angles", "received_delays_reuse", "reuse_step", "reuse_step_budget", "run_ekf_reuse", "slowness_delays"]

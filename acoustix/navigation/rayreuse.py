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
    """

    base: object
    launch_rad: jnp.ndarray
    valid: jnp.ndarray
    newton_iters: int = dataclasses.field(default=2, metadata=_static)

    @property
    def n_paths(self) -> int:
        return self.launch_rad.shape[0]

    def eigenrays(self, range_m, depth_m):
        """The refined eigenrays at one position: :class:`~acoustix.rays.eigenrays.Eigenrays` [n_keep],
        sorted by delay, paths with more than ``base.max_bounces`` reflections marked invalid."""
        from acoustix.rays.eigenrays import refine_eigenrays

        b = jax.tree_util.tree_map(jax.lax.stop_gradient, self.base)
        e = refine_eigenrays(b.env, b.source_depth_m, range_m - b.source_range_m, depth_m, jax.lax.stop_gradient(self.launch_rad),
                             self.valid, ds_m=b.ds_m, n_steps=b.n_steps, newton_iters=self.newton_iters)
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


def reuse_step(base, launch_rad, valid, range_m, depth_m, count, *, refresh_every: int, newton_iters: int = 3):
    """The launch angles at a new position: Newton from ``launch_rad`` (the previous ping's), or a fresh
    search if a path was lost or ``count % refresh_every == 0``. Unbatched, the fresh search runs only
    when needed (``lax.cond``); under ``vmap`` both branches run.

    Returns:
        launch_rad [n_keep], valid [n_keep], fresh [] bool (a fresh search was made).
    """
    warm = WarmEigenrayModel(base, launch_rad, valid, newton_iters).eigenrays(range_m, depth_m)
    lost = jnp.sum(warm.valid) < jnp.sum(valid)
    fresh = lost | (count % refresh_every == 0)
    n_keep = launch_rad.shape[0]
    th, ok = jax.lax.cond(fresh, lambda: fresh_launch_angles(base, range_m, depth_m, n_keep),
                          lambda: (warm.launch_angle_rad, warm.valid))
    return th, ok, fresh


__all__ = ["WarmEigenrayModel", "fresh_launch_angles", "reuse_step"]

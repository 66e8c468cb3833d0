"""Ray reuse between pings (thesis 7.4): each ping's eigenrays start from the last ping's.

The eigenrays of the last ping are moved to the new receiver by :func:`acoustix.navigation.shoot.carry_eigenrays`
(a paraxial launch-angle prediction, then early-exit Newton shooting: usually one trace of the few
kept paths per ping, instead of a fan of 181 rays over the whole step budget). They equal a fresh
search followed by Newton refinement to ~1e-13 s (``tests/navigation/test_rayreuse.py``).

A warm start cannot see a path that *appears* (a new bounce path entering as the geometry changes),
and loses one that disappears or changes its signature; :func:`carry_step` therefore searches afresh
(a fan, :func:`acoustix.navigation.shoot.fan_guesses`) whenever a path was lost, and every
``refresh_every`` pings in any case (the first ping included).

Truth and filter each carry their own eigenrays: the truth along the true track
(:func:`received_delays_reuse`), the filter at its own predicted position (:func:`run_ekf_reuse`);
neither sees the other's rays. The filter's delay model at a ping is :class:`LocalRayModel`, the
eigenrays' second-order travel-time field about the predicted position (exact to ~1e-9 s within a
metre of it; the update is redone about the posterior, with eigenrays traced there, when it moved
further than ``recentre_m``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from acoustix.navigation.shoot import ReceiverRays, ShootSettings, carry_eigenrays, empty_rays, step_budget

_static = dict(static=True)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ReuseSettings:
    """How eigenrays are carried from ping to ping (all static).

    Attributes:
        n_keep: eigenray slots carried (the earliest paths with at most ``shoot.max_bounces`` reflections).
        refresh_every: a fresh fan search every this many pings (paths that appear), besides the
            searches forced by a lost path.
        shoot: :class:`~acoustix.navigation.shoot.ShootSettings` (step budget, Newton tolerance).
        recentre_m: the filter's update is redone about its posterior, with eigenrays traced there,
            when the posterior is further than this from the prediction (the local travel-time field
            is exact to ~1e-9 s within a metre, ~1e-7 s at 3 m).
    """

    n_keep: int = dataclasses.field(default=8, metadata=_static)
    refresh_every: int = dataclasses.field(default=15, metadata=_static)
    shoot: ShootSettings = dataclasses.field(default_factory=ShootSettings, metadata=_static)
    recentre_m: float = dataclasses.field(default=1.0, metadata=_static)


def reuse_settings(max_range_m: float, water_depth_m: float, ds_m: float, max_bounces: int, c_ratio: float = 1.0,
                   n_ssp_nodes: int = 0, **kw) -> ReuseSettings:
    """:class:`ReuseSettings` for paths of up to ``max_bounces`` reflections out to ``max_range_m``:
    the traces' step cap covers two more reflections (:func:`acoustix.navigation.shoot.step_budget`),
    which the traces stop at; ``kw`` sets the other fields."""
    budget = step_budget(max_range_m, water_depth_m, ds_m, max_bounces + 2, c_ratio, n_ssp_nodes)
    return ReuseSettings(shoot=ShootSettings(max_steps=budget, max_bounces=max_bounces), **kw)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class LocalRayModel:
    """A ``DelayModel`` from carried eigenrays: their travel-time field about the receiver they were
    traced to (:meth:`acoustix.navigation.shoot.ReceiverRays.delays`), ``model(range_m, depth_m) ->
    (delay_s [n], valid [n])``; ``delays_and_jacobian`` gives the field's gradient in closed form.

    Attributes:
        rays: :class:`~acoustix.navigation.shoot.ReceiverRays` (ranges from the source).
        source_range_m: static; the source's range (absolute ranges are measured from 0).
    """

    rays: ReceiverRays
    source_range_m: float = dataclasses.field(default=0.0, metadata=_static)

    @property
    def n_paths(self) -> int:
        return self.rays.n_paths

    def __call__(self, range_m, depth_m):
        return self.rays.delays(jnp.asarray(range_m, dtype=float) - self.source_range_m, jnp.asarray(depth_m, dtype=float))

    def delays_and_jacobian(self, range_m, depth_m):
        r, z = jnp.asarray(range_m, dtype=float) - self.source_range_m, jnp.asarray(depth_m, dtype=float)
        d, v = self.rays.delays(r, z)
        return d, v, self.rays.slowness(r, z)


def carry_step(base, prev: ReceiverRays, range_m, depth_m, count, rs: ReuseSettings):
    """The eigenrays at a new absolute position with ``base``'s environment, source, fan and step (an
    :class:`~acoustix.localisation.models.EigenrayDelayModel`): ``prev``'s moved there, or a fresh
    search if a path was lost or ``count % rs.refresh_every == 0``
    (:func:`~acoustix.navigation.shoot.carry_eigenrays`: unbatched, the fan is traced only then; under
    ``vmap`` it is traced every time).

    Returns:
        (:class:`~acoustix.navigation.shoot.ReceiverRays` [n_keep], fresh [] bool).
    """
    sg = jax.lax.stop_gradient
    b = jax.tree_util.tree_map(sg, base)
    return carry_eigenrays(b.env, b.source_depth_m, b.launch_angles_rad, prev, sg(range_m) - b.source_range_m, sg(depth_m), b.ds_m,
                           rs.n_keep, rs.shoot, count % rs.refresh_every == 0)


def fresh_rays(base, range_m, depth_m, rs: ReuseSettings) -> ReceiverRays:
    """A fresh search (:func:`carry_step` forced to search) at one absolute position."""
    none = empty_rays(base.env, base.source_depth_m, rs.n_keep)
    return carry_step(base, none, range_m, depth_m, 0, rs)[0]


def slowness_3d(rays: ReceiverRays, p):
    """The eigenrays' slowness vectors [n, 3] at ``p [3]`` (the delays' 3-D gradient, s/m)."""
    from acoustix.navigation.mission import horizontal_range_m

    r = horizontal_range_m(p)
    return jnp.stack([rays.xi * p[0] / r, rays.xi * p[1] / r, rays.zeta], axis=-1)


def slowness_delays(rays: ReceiverRays, velocity_m_s, p):
    """Received delays [n] of eigenrays traced to ``p [3]`` with the first-order motion correction
    ``tau / (1 - grad tau . v)`` (grad: the slowness), and their validity."""
    g = slowness_3d(rays, p)
    return jnp.where(rays.valid, rays.delay_s / (1.0 - g @ velocity_m_s), 0.0), rays.valid


def received_delays_reuse(base, m, rs: ReuseSettings):
    """The true delays of every ping (first-order motion during flight, as
    :func:`~acoustix.navigation.mission.received_delays` with ``n_iter = 0``) along the true track,
    each ping's eigenrays carried from the last ping's (:func:`carry_step`; one ``lax.scan``).

    Returns:
        delay_s [n_pings, n_keep], valid [n_pings, n_keep], amplitude [n_pings, n_keep] complex,
        slowness_s_per_m [n_pings, n_keep, 3], fresh [n_pings] bool, traces [n_pings] int.
    """
    from acoustix.navigation.mission import horizontal_range_m, ping_times_s, position_at, velocity_at

    t = ping_times_s(m)

    def step(rays, inp):
        k, tk = inp
        p = position_at(m, tk)
        rays, fresh = carry_step(base, rays, horizontal_range_m(p), p[2], k, rs)
        d, v = slowness_delays(rays, velocity_at(m, tk), p)
        amp = jnp.where(v, rays.amplitude * jnp.exp(1j * rays.phase_rad), 0.0)
        return rays, (d, v, amp, slowness_3d(rays, p), fresh, rays.n_traces)

    # ping 0 searches (count 0)
    _, out = jax.lax.scan(step, empty_rays(base.env, base.source_depth_m, rs.n_keep), (jnp.arange(m.n_pings), t))
    return out


def run_ekf_reuse(base, st, meas, x0, P0, rs: ReuseSettings):
    """:func:`~acoustix.navigation.ekf.run_ekf` through the ray tracer with ray reuse: at each ping the
    carried eigenrays are moved to the predicted position (:func:`carry_step`) and the update uses
    their travel-time field (:class:`LocalRayModel`); a posterior further than ``rs.recentre_m`` from
    the prediction gets eigenrays traced there and the update redone about them. Run it unbatched (a
    loop over Monte-Carlo runs), so the fresh searches and re-centrings happen only when needed.

    Returns:
        (:class:`~acoustix.navigation.ekf.FilterTrack`, fresh [n_pings] bool, recentred [n_pings] bool).
    """
    from acoustix.navigation.ekf import POS, FilterTrack, dvl_velocity, predict, resynchronise, update
    from acoustix.navigation.mission import horizontal_range_m

    src = base.source_range_m

    def step(carry, inp):
        x, P, rays, k = carry
        inc, vel, obs, mask, surf = inp
        x_pred, P_pred = predict(x, P, inc, st)
        velocity = dvl_velocity(x_pred, vel)
        x_pred, P_pred = resynchronise(x_pred, P_pred, surf, st)

        def one_pass(c):
            # eigenrays at the centre (the prediction, then the posterior if it moved far), the update about them
            i, centre, rays, _, fresh, _ = c
            rays, f = carry_step(base, rays, horizontal_range_m(centre), centre[2], jnp.where(i == 0, k, 1), rs)
            out = update(LocalRayModel(rays, src), x_pred, P_pred, velocity, obs, mask, st)
            return i + 1, out[0][POS], rays, out, fresh | f, jnp.linalg.norm(out[0][POS] - centre) > rs.recentre_m

        out0 = (x_pred, P_pred, jnp.zeros((), jnp.sum(mask).dtype), jnp.zeros((), x_pred.dtype))
        c0 = (jnp.asarray(0), x_pred[POS], rays, out0, jnp.asarray(False), jnp.asarray(False))
        n, _, rays, out, fresh, _ = jax.lax.while_loop(lambda c: (c[0] == 0) | ((c[0] == 1) & c[5]), one_pass, c0)
        x, P, n_used, nis = out
        return (x, P, rays, k + 1), (x, P, n_used, nis, fresh, n > 1)

    inputs = (meas.dr_increment_m, meas.dvl_after_m_s, meas.delay_s, meas.mask, meas.surfaced)
    rays0 = empty_rays(base.env, base.source_depth_m, rs.n_keep)  # ping 0 searches (count 0)
    _, (xs, Ps, n_used, nis, fresh, far) = jax.lax.scan(step, (x0, P0, rays0, jnp.asarray(0)), inputs)
    return FilterTrack(state=xs, covariance=Ps, n_used=n_used, nis=nis), fresh, far


__all__ = ["LocalRayModel", "ReuseSettings", "carry_step", "fresh_rays", "received_delays_reuse", "reuse_settings", "run_ekf_reuse",
           "slowness_3d", "slowness_delays"]

"""Mission simulator: a vehicle along 3-D waypoints, its DVL/IMU dead reckoning, a drifting receiver
clock and the multipath delays of one beacon's pings.

Geometry. The beacon sits at horizontal (0, 0) and depth ``source_depth`` (the delay model's source);
the vehicle moves in (x, y, depth) along straight legs between waypoints at a constant speed along the
path, so a waypoint at depth 0 is a surfacing. The delay model sees the *horizontal* range
``sqrt(x^2 + y^2)`` and the depth (a range-independent environment).

Time. Ping ``k`` leaves the beacon at ``t_k = (k + 1) * ping_interval_s`` (true time; the first at one
interval after the start). The receiver knows the schedule; it measures each arrival with its own
clock, whose offset is ``b(t) = b_sync + d * (t - t_sync)``: an unknown offset and a drift ``d``
(dimensionless, ppm * 1e-6) since the last synchronisation. While the vehicle is at the surface
(depth < ``surface_depth_m``) it hears no pings, and it re-synchronises to GPS time (thesis 9.2): the
offset becomes a small residual ``resync_sigma_s``. A measured delay is therefore
``tau_i + b(t_k + tau_i) + noise``.

Motion during flight. The vehicle moves while a ping travels (1.5 m/s x 0.1 s = 15 cm, 100 us), and
each path arrives at a different time. The true arrival solves ``tau_i = tau_i(p(t_k + tau_i))`` (a
fixed-point iteration on the true trajectory).

Dead reckoning (a DVL with a compass/IMU heading). Each DVL sample (``n_sub`` per ping interval) measures
the vehicle's mean velocity over its sample interval as

    v_meas = (1 + s) R(beta) v_true + b_v(t) + n,      n ~ N(0, dvl_noise^2 I)

with a constant scale-factor error ``s``, a constant heading bias ``beta`` (rotation about the
vertical), a velocity bias ``b_v`` that is a random walk (``random_walk`` in m/s per sqrt(s)) and
white noise. Dead reckoning sums ``v_meas * dt`` from a start that is itself wrong; the increments over
each ping interval are what the navigation filter consumes.

Per Monte-Carlo run the constant errors are drawn from zero-mean normals with the configured standard
deviations (so a filter that assumes those statistics can be checked for consistency), the clock drift
is ``+-clock_drift`` (random sign) and the initial clock offset ``N(0, clock_offset_sigma_s^2)``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

_static = dict(static=True)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Mission:
    """A planned trajectory and its ping schedule.

    Attributes:
        waypoints_m [n_wp, 3]: (x, y, depth) of the legs' ends, the first is the start.
        speed_m_s []: speed along the path.
        ping_interval_s []: time between pings.
        surface_depth_m []: shallower than this the vehicle is at the surface (no pings, GPS time).
        n_pings: static; pings in the mission.
        n_sub: static; DVL samples per ping interval.
    """

    waypoints_m: jnp.ndarray
    speed_m_s: jnp.ndarray
    ping_interval_s: jnp.ndarray
    surface_depth_m: jnp.ndarray
    n_pings: int = dataclasses.field(metadata=_static)
    n_sub: int = dataclasses.field(metadata=_static)


def path_length_m(waypoints_m) -> float:
    w = np.asarray(waypoints_m, dtype=float)
    return float(np.sum(np.linalg.norm(np.diff(w, axis=0), axis=1)))


def make_mission(waypoints_m, speed_m_s: float, ping_interval_s: float, dvl_rate_hz: float = 5.0,
                 surface_depth_m: float = 0.5, duration_s: float | None = None) -> Mission:
    """A :class:`Mission` over the whole path (or its first ``duration_s``); concrete numbers in.

    ``n_pings = floor(duration / ping_interval)``; ``n_sub = max(1, round(ping_interval * dvl_rate))``.
    """
    w = np.asarray(waypoints_m, dtype=float)
    if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] < 2:
        raise ValueError(f"waypoints_m: expected [[x, y, depth], ...] with at least 2 rows, got shape {w.shape}")
    total = path_length_m(w) / speed_m_s if duration_s is None else duration_s
    n_pings = int(np.floor(total / ping_interval_s + 1e-9))
    if n_pings < 1:
        raise ValueError(f"mission of {total:g} s is shorter than one ping interval ({ping_interval_s:g} s)")
    n_sub = max(1, int(round(ping_interval_s * dvl_rate_hz)))
    f = lambda v: jnp.asarray(v, dtype=float)  # noqa: E731
    return Mission(f(w), f(speed_m_s), f(ping_interval_s), f(surface_depth_m), n_pings=n_pings, n_sub=n_sub)


def ping_times_s(m: Mission):
    """Emission times ``t_k`` [n_pings]."""
    return (jnp.arange(m.n_pings) + 1.0) * m.ping_interval_s


def position_at(m: Mission, t_s):
    """True position (x, y, depth) at time(s) ``t_s`` [...] -> [..., 3]; it stays at the last waypoint."""
    w = m.waypoints_m
    seg = w[1:] - w[:-1]
    length = jnp.sqrt(jnp.sum(seg**2, axis=1))
    cum = jnp.concatenate([jnp.zeros(1, length.dtype), jnp.cumsum(length)])
    s = jnp.clip(m.speed_m_s * jnp.asarray(t_s), 0.0, cum[-1])
    i = jnp.clip(jnp.searchsorted(cum, s, side="right") - 1, 0, seg.shape[0] - 1)
    frac = (s - cum[i]) / jnp.maximum(length[i], 1e-12)
    return w[i] + frac[..., None] * seg[i]


def velocity_at(m: Mission, t_s, dt_s: float = 1e-3):
    """True velocity [..., 3] (central difference of :func:`position_at`, exact on a leg)."""
    return (position_at(m, t_s + dt_s) - position_at(m, t_s - dt_s)) / (2 * dt_s)


def horizontal_range_m(p, eps_m: float = 1e-3):
    """``sqrt(x^2 + y^2 + eps^2)``: the delay model's range, smooth (differentiable) above the beacon."""
    return jnp.sqrt(p[..., 0] ** 2 + p[..., 1] ** 2 + eps_m**2)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class SensorModel:
    """Dead-reckoning and clock error statistics (all 1-sigma, SI units).

    Attributes:
        dvl_noise_m_s: white noise of each DVL velocity sample, per axis.
        heading_bias_rad: standard deviation of the constant heading bias.
        scale_factor: standard deviation of the constant DVL scale-factor error (0.01 = 1 %).
        random_walk_m_s_per_sqrt_s: velocity-bias random walk intensity.
        initial_position_sigma_m: the dead-reckoning start is wrong by N(0, sigma^2) per axis.
        clock_offset_sigma_s: initial receiver clock offset (unsynchronised only).
        clock_drift: receiver clock drift magnitude (dimensionless; 1e-6 = 1 ppm; unsynchronised only).
        resync_sigma_s: residual clock offset after a GPS re-synchronisation at the surface.
        synchronised: static; True: receiver and beacon clocks agree exactly (no offset, no drift).
    """

    dvl_noise_m_s: jnp.ndarray = 0.02
    heading_bias_rad: jnp.ndarray = 0.0175
    scale_factor: jnp.ndarray = 0.01
    random_walk_m_s_per_sqrt_s: jnp.ndarray = 3e-4
    initial_position_sigma_m: jnp.ndarray = 5.0
    clock_offset_sigma_s: jnp.ndarray = 1e-3
    clock_drift: jnp.ndarray = 1e-6
    resync_sigma_s: jnp.ndarray = 1e-6
    synchronised: bool = dataclasses.field(default=True, metadata=_static)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class PingModel:
    """How the pings are observed.

    Attributes:
        delay_sigma_s: Gaussian noise of every measured delay.
        ping_loss: probability that a whole ping is lost.
        spurious_window_s: spurious peaks are uniform over the true arrivals' span widened by this.
        n_spurious: static; spurious peaks added to every received ping.
        fixed_point_iterations: static; iterations of the arrival-time fixed point (motion during
            flight); 0 uses the first-order correction ``tau / (1 - grad tau . v)`` instead.
    """

    delay_sigma_s: jnp.ndarray = 10e-6
    ping_loss: jnp.ndarray = 0.0
    spurious_window_s: jnp.ndarray = 2e-3
    n_spurious: int = dataclasses.field(default=0, metadata=_static)
    fixed_point_iterations: int = dataclasses.field(default=2, metadata=_static)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Truth:
    """What really happened in one run.

    Attributes:
        position_m [n_pings, 3]: at each emission time.
        heading_bias_rad [], scale_factor []: the DVL's constant errors.
        dvl_bias_m_s [n_pings, 3]: the velocity bias at each emission time.
        clock_offset_s [n_pings]: receiver clock offset at each emission time.
        clock_drift []: receiver clock drift (dimensionless).
        delay_s [n_pings, n_paths], valid [n_pings, n_paths]: true arrival delays (no clock, no noise).
        initial_position_m [3]: the true start.
    """

    position_m: jnp.ndarray
    heading_bias_rad: jnp.ndarray
    scale_factor: jnp.ndarray
    dvl_bias_m_s: jnp.ndarray
    clock_offset_s: jnp.ndarray
    clock_drift: jnp.ndarray
    delay_s: jnp.ndarray
    valid: jnp.ndarray
    initial_position_m: jnp.ndarray


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Measurements:
    """What the vehicle sees.

    Attributes:
        dr_start_m [3]: the (wrong) initial position dead reckoning starts from.
        dr_increment_m [n_pings, 3]: sum of ``v_meas * dt`` over the interval ending at ping k.
        dvl_after_m_s [n_pings, 3]: the DVL sample that starts at ping k's emission (the velocity
            while its paths travel; the receiver has it once the ping is heard), for the filter's
            motion-during-flight correction.
        delay_s [n_pings, n_obs]: measured delays (receiver clock minus scheduled emission), sorted,
            ``n_obs = n_paths + n_spurious``; entries where ``mask`` is False are padding.
        mask [n_pings, n_obs] bool.
        surfaced [n_pings] bool: at the surface at ping k (no acoustics, GPS time available).
    """

    dr_start_m: jnp.ndarray
    dr_increment_m: jnp.ndarray
    dvl_after_m_s: jnp.ndarray
    delay_s: jnp.ndarray
    mask: jnp.ndarray
    surfaced: jnp.ndarray

    def dead_reckoning_m(self):
        """The dead-reckoned track at the ping times [n_pings, 3]."""
        return self.dr_start_m + jnp.cumsum(self.dr_increment_m, axis=0)


def rotate_heading(v, angle_rad):
    """Rotate the horizontal part of ``v [..., 3]`` by ``angle_rad`` (counter-clockwise, x towards y)."""
    c, s = jnp.cos(angle_rad), jnp.sin(angle_rad)
    return jnp.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1], v[..., 2]], axis=-1)


def model_delays_3d(model, p):
    """A delay model at a 3-D position ``p [3]``: ``(delay_s [n_paths], valid [n_paths])``."""
    return model(horizontal_range_m(p), p[2])


def model_delays_and_gradient(model, p):
    """Delays and their gradient with respect to the 3-D position (chain rule through the horizontal
    range; :func:`acoustix.localisation.uncertainty.delay_jacobian` gives ``d tau / d(range, depth)``).

    Returns:
        delay_s [n_paths], valid [n_paths], gradient_s_per_m [n_paths, 3].
    """
    from acoustix.localisation.uncertainty import delay_jacobian

    r = horizontal_range_m(p)
    d, v, j = delay_jacobian(model, r, p[2])
    dr = jnp.stack([p[0] / r, p[1] / r, jnp.zeros_like(r)])
    g = j[:, :1] * dr[None, :] + j[:, 1:2] * jnp.array([0.0, 0.0, 1.0])[None, :]
    return d, v, g


def received_delays(model, m: Mission, t_emit_s, n_iter: int):
    """True delays of the paths of a ping emitted at ``t_emit_s`` to the moving vehicle.

    ``n_iter > 0``: fixed point ``tau_i <- tau_i(p(t + tau_i))`` (each iteration evaluates the model at
    one position per path). ``n_iter == 0``: first order, ``tau_i(p) / (1 - grad tau_i . v)``.
    Returns delay_s [n_paths], valid [n_paths].
    """
    p0 = position_at(m, t_emit_s)
    if n_iter == 0:
        d, v, g = model_delays_and_gradient(model, p0)
        vel = velocity_at(m, t_emit_s)
        return d / (1.0 - g @ vel), v
    d, v = model_delays_3d(model, p0)
    n = d.shape[0]
    for _ in range(n_iter):
        pts = position_at(m, t_emit_s + d)  # [n_paths, 3]
        dd, vv = jax.vmap(lambda q: model_delays_3d(model, q))(pts)
        d, v = dd[jnp.arange(n), jnp.arange(n)], vv[jnp.arange(n), jnp.arange(n)]
    return d, v


def simulate(model, m: Mission, sensors: SensorModel, pings: PingModel, key, true_delays=None, waveform=None,
             paths=None) -> tuple[Truth, Measurements]:
    """One run of the mission: the truth and what the vehicle measures. Pure; jit/vmap over ``key``.

    Args:
        model: the delay model that is the truth (``DelayModel``; may differ from the filter's).
        true_delays: optional ``(delay_s, valid) [n_pings, n_paths]``, the true arrivals computed
            elsewhere (the ray-reuse scan, :func:`acoustix.navigation.rayreuse.received_delays_reuse`);
            ``model`` is then unused.
        waveform: optional :class:`~acoustix.navigation.waveform.WaveformSettings`: each heard ping is
            measured through the signal chain (:mod:`acoustix.navigation.waveform`: channel with each
            path's Doppler, matched filter, peaks) instead of as noisy delays (``delay_sigma_s`` is
            then unused; ``n_obs = max_peaks + n_spurious``).
        paths: with ``waveform``: ``(amplitude [n_pings, n_paths] complex, slowness_s_per_m
            [n_pings, n_paths, 3])`` of the true paths (each path's Doppler is ``-slowness . v``).
    """
    k_bias, k_scale, k_dvl, k_rw, k_start, k_clk0, k_sign, k_resync, k_noise, k_loss, k_spur = jax.random.split(key, 11)
    dt = m.ping_interval_s / m.n_sub
    t_ping = ping_times_s(m)
    # DVL samples j = 0..n_pings * n_sub (one past the last ping: the sample during its flight); sample
    # j is the mean velocity over [j dt, (j + 1) dt].
    n_total = m.n_pings * m.n_sub + 1
    t_s = dt * jnp.arange(n_total)
    v_true = (position_at(m, t_s + dt) - position_at(m, t_s)) / dt  # [n_total, 3]
    beta = sensors.heading_bias_rad * jax.random.normal(k_bias)
    scale = sensors.scale_factor * jax.random.normal(k_scale)
    steps = sensors.random_walk_m_s_per_sqrt_s * jnp.sqrt(dt) * jax.random.normal(k_rw, (n_total, 3))
    bias = jnp.cumsum(steps, axis=0) - steps  # b_v(0) = 0
    noise = sensors.dvl_noise_m_s * jax.random.normal(k_dvl, (n_total, 3))
    v_meas = (1.0 + scale) * rotate_heading(v_true, beta) + bias + noise
    dr_inc = jnp.sum(v_meas[:-1].reshape(m.n_pings, m.n_sub, 3), axis=1) * dt
    after = (jnp.arange(m.n_pings) + 1) * m.n_sub  # the sample that starts at emission t_k
    dvl_after = v_meas[after]
    bias_at_ping = bias[after]  # b_v at t_k

    p_start = m.waypoints_m[0]
    dr_start = p_start + sensors.initial_position_sigma_m * jax.random.normal(k_start, (3,))

    pos = position_at(m, t_ping)
    surfaced = pos[:, 2] < m.surface_depth_m
    if sensors.synchronised:
        offset = jnp.zeros(m.n_pings)
        drift = jnp.zeros(())
    else:
        drift = sensors.clock_drift * jnp.where(jax.random.bernoulli(k_sign), 1.0, -1.0)
        resync = sensors.resync_sigma_s * jax.random.normal(k_resync, (m.n_pings,))
        b_init = sensors.clock_offset_sigma_s * jax.random.normal(k_clk0)

        def clock(b, inp):
            surf, r = inp
            b = jnp.where(surf, r, b + drift * m.ping_interval_s)
            return b, b

        _, offset = jax.lax.scan(clock, b_init, (surfaced, resync))

    if true_delays is None:
        delay, valid = jax.vmap(lambda t: received_delays(model, m, t, pings.fixed_point_iterations))(t_ping)
    else:
        delay, valid = true_delays
    heard = ~surfaced & ~jax.random.bernoulli(k_loss, pings.ping_loss, (m.n_pings,))
    if waveform is None:
        obs = delay + offset[:, None] + drift * delay + pings.delay_sigma_s * jax.random.normal(k_noise, delay.shape)
        obs_mask = valid & heard[:, None]
    else:
        from acoustix.navigation.waveform import doppler_estimate, measure, path_doppler, received_signal

        amp, slow = paths
        dr_pos = dr_start + jnp.cumsum(dr_inc, axis=0)  # the receiver's own position estimate (dead reckoning)

        def ping(inp):
            d, v, a, g, vel, kk, p_dr, v_dr = inp
            y = received_signal(waveform, d, a, path_doppler(g, vel), v, kk)
            return measure(waveform, y, doppler_estimate(waveform, p_dr, v_dr))

        arrive = delay + offset[:, None] + drift * delay
        v_true_ping = velocity_at(m, t_ping)
        obs, obs_mask = jax.lax.map(ping, (arrive, valid, amp, slow, v_true_ping, jax.random.split(k_noise, m.n_pings), dr_pos, dvl_after))
        obs_mask = obs_mask & heard[:, None]
    if pings.n_spurious:
        lo = jnp.min(jnp.where(valid, delay, jnp.inf), axis=1) - pings.spurious_window_s
        hi = jnp.max(jnp.where(valid, delay, -jnp.inf), axis=1) + pings.spurious_window_s
        u = jax.random.uniform(k_spur, (m.n_pings, pings.n_spurious))
        spur = lo[:, None] + u * (hi - lo)[:, None] + offset[:, None]
        obs = jnp.concatenate([obs, spur], axis=1)
        obs_mask = jnp.concatenate([obs_mask, jnp.broadcast_to(heard[:, None], spur.shape)], axis=1)
    key_sort = jnp.where(obs_mask, obs, jnp.inf)
    order = jnp.argsort(key_sort, axis=1)
    obs = jnp.take_along_axis(jnp.where(obs_mask, obs, 0.0), order, axis=1)
    obs_mask = jnp.take_along_axis(obs_mask, order, axis=1)

    truth = Truth(position_m=pos, heading_bias_rad=beta, scale_factor=scale, dvl_bias_m_s=bias_at_ping,
                  clock_offset_s=offset, clock_drift=drift, delay_s=delay, valid=valid, initial_position_m=p_start)
    meas = Measurements(dr_start_m=dr_start, dr_increment_m=dr_inc, dvl_after_m_s=dvl_after, delay_s=obs, mask=obs_mask, surfaced=surfaced)
    return truth, meas

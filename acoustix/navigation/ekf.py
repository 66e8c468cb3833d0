"""Extended Kalman filter on raw multipath delays, fused with DVL dead reckoning.

State (10, internal units chosen so the covariance is well scaled)::

    0:3  position (x, y, depth) [m]
    3    heading bias beta [rad]            4    DVL scale-factor error s [-]
    5:8  DVL velocity bias b_v [m/s]        8    receiver clock offset b [us]
    9    receiver clock drift d [ppm]

Prediction (per ping interval, from the dead-reckoning increment ``delta`` of the DVL over it):
``p' = p + R(-beta) (delta - b_v T) / (1 + s)``, ``b' = b + d T``; the Jacobian is ``jax.jacfwd`` of
that map. The process noise per axis is the DVL's white noise ``sigma_v^2 dt T`` plus the bias random
walk ``q`` integrated over the interval (``q T^3 / 3`` on position, ``-q T^2 / 2`` between position and
bias, ``q T`` on the bias; e.g. Bar-Shalom, Li & Kirubarajan 2001, sec. 6.2 for the integrated random
walk).

Measurement: the delay vector of every path the ``DelayModel`` predicts, plus the clock offset, with the
first-order correction for the vehicle's motion while the ping travels,
``tau_i = tau_i(p) / (1 - grad tau_i . v)``, where ``v`` is the DVL sample taken during the flight
(corrected by the state's bias, heading and scale: :func:`dvl_velocity`). The velocity of the interval
*before* the ping is wrong at every turn that falls near an emission (by up to 2 m/s x 0.1 s = 20 cm,
~130 us); the sample's own white noise enters the measurement covariance as
``sigma_v^2 (d tau / d v)(d tau / d v)^T`` (about 1 us per path, correlated between paths). The
gradient comes from :func:`acoustix.localisation.uncertainty.delay_jacobian` (forward-mode JAX, or a
model's own closed form), so any delay model plugs in.

Association and gating (per ping, redone at every iteration of an iterated EKF update, Bell & Cathey
1993): a common shift of all predicted delays is chosen first (the clock offset and a range error move
every path alike; the candidates are observation-minus-prediction pairs within the clock's gate, scored
by how many observations they explain), then each observation is matched to its nearest predicted
path (:func:`acoustix.localisation.association.associate`), gated at ``gate_sigmas`` innovation sigmas
and kept at most once per path (:func:`~acoustix.localisation.association.unique_inliers`). Unmatched
peaks (spurious, or a path the model lacks) do not update the state.

The mission is one ``lax.scan`` over pings (:func:`run_ekf`); vmap it over Monte-Carlo runs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from acoustix.localisation.association import unique_inliers
from acoustix.navigation.mission import Measurements, SensorModel, model_delays_and_gradient, rotate_heading

_static = dict(static=True)

N_STATE = 10
POS, BETA, SCALE, BIAS, CLOCK, DRIFT = slice(0, 3), 3, 4, slice(5, 8), 8, 9
US = 1e6  # delays and the clock offset are filtered in microseconds, the drift in ppm


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class FilterSettings:
    """What the filter assumes (array fields may be swept without recompiling).

    Attributes:
        delay_sigma_s: measured-delay noise.
        gate_sigmas: an observation within this many innovation sigmas of its path is used.
        ping_interval_s, dvl_dt_s: the ping interval and the DVL sample interval.
        dvl_noise_m_s, random_walk_m_s_per_sqrt_s: DVL white noise and bias random walk.
        clock_walk_s_per_sqrt_s: receiver clock offset random walk (keeps the clock states alive).
        resync_sigma_s: clock offset residual after GPS re-synchronisation at the surface.
        n_iterations: static; iterations of the iterated update (association redone in each).
        n_starts: static; starting points of the iterated update (see :func:`update_starts`).
        synchronised: static; no clock states are estimated (their variance stays ~0).
    """

    delay_sigma_s: jnp.ndarray
    ping_interval_s: jnp.ndarray
    dvl_dt_s: jnp.ndarray
    dvl_noise_m_s: jnp.ndarray
    random_walk_m_s_per_sqrt_s: jnp.ndarray
    gate_sigmas: jnp.ndarray = 4.0
    clock_walk_s_per_sqrt_s: jnp.ndarray = 1e-9
    resync_sigma_s: jnp.ndarray = 1e-6
    n_iterations: int = dataclasses.field(default=3, metadata=_static)
    n_starts: int = dataclasses.field(default=15, metadata=_static)
    synchronised: bool = dataclasses.field(default=True, metadata=_static)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class FilterTrack:
    """The filter's output at every ping (after its update).

    Attributes:
        state [n_pings, 10], covariance [n_pings, 10, 10]: posterior mean and covariance (internal units).
        n_used [n_pings] int: observations used in the update.
        nis [n_pings]: normalised innovation squared of the used observations.
    """

    state: jnp.ndarray
    covariance: jnp.ndarray
    n_used: jnp.ndarray
    nis: jnp.ndarray

    @property
    def position_m(self):
        return self.state[..., POS]

    @property
    def position_covariance_m2(self):
        return self.covariance[..., POS, POS]


def filter_settings(sensors: SensorModel, delay_sigma_s, ping_interval_s, n_sub: int, **kw) -> FilterSettings:
    """Settings that assume the simulator's statistics (the consistent filter)."""
    return FilterSettings(
        delay_sigma_s=jnp.asarray(delay_sigma_s, float), ping_interval_s=jnp.asarray(ping_interval_s, float),
        dvl_dt_s=jnp.asarray(ping_interval_s, float) / n_sub, dvl_noise_m_s=jnp.asarray(sensors.dvl_noise_m_s, float),
        random_walk_m_s_per_sqrt_s=jnp.asarray(sensors.random_walk_m_s_per_sqrt_s, float),
        resync_sigma_s=jnp.asarray(sensors.resync_sigma_s, float), synchronised=sensors.synchronised, **kw)


def initial_state(start_m, sensors: SensorModel, bias_sigma_m_s: float = 1e-4):
    """Prior mean and covariance around the (wrong) dead-reckoning start ``start_m [3]``.

    Returns:
        x0 [10], P0 [10, 10].
    """
    x0 = jnp.zeros(N_STATE).at[POS].set(jnp.asarray(start_m, float))
    sync = sensors.synchronised
    var = jnp.concatenate([
        jnp.full(3, sensors.initial_position_sigma_m**2),
        jnp.stack([jnp.asarray(sensors.heading_bias_rad, float) ** 2 + 1e-10, jnp.asarray(sensors.scale_factor, float) ** 2 + 1e-10]),
        jnp.full(3, bias_sigma_m_s**2),
        jnp.stack([jnp.asarray(1e-6 if sync else sensors.clock_offset_sigma_s * US, float) ** 2,
                   jnp.asarray(1e-8 if sync else sensors.clock_drift * US, float) ** 2 + 1e-12]),
    ])
    return x0, jnp.diag(var)


def propagate_mean(x, increment_m, interval_s):
    """The prediction map ``f(x, delta, T)`` (see the module docstring)."""
    u = increment_m - x[BIAS] * interval_s
    p = x[POS] + rotate_heading(u, -x[BETA]) / (1.0 + x[SCALE])
    return x.at[POS].set(p).at[CLOCK].add(x[DRIFT] * interval_s)


def process_noise(st: FilterSettings):
    """Process noise ``Q [10, 10]`` of one ping interval."""
    T, q = st.ping_interval_s, st.random_walk_m_s_per_sqrt_s**2
    pp = st.dvl_noise_m_s**2 * st.dvl_dt_s * T + q * T**3 / 3.0
    Q = jnp.zeros((N_STATE, N_STATE))
    i3 = jnp.eye(3)
    Q = Q.at[POS, POS].set(pp * i3).at[POS, BIAS].set(-q * T**2 / 2.0 * i3).at[BIAS, POS].set(-q * T**2 / 2.0 * i3)
    Q = Q.at[BIAS, BIAS].set(q * T * i3)
    Q = Q.at[BETA, BETA].set(1e-14 * T).at[SCALE, SCALE].set(1e-14 * T)
    if not st.synchronised:
        Q = Q.at[CLOCK, CLOCK].set((st.clock_walk_s_per_sqrt_s * US) ** 2 * T)
    return Q


def predict(x, P, increment_m, st: FilterSettings):
    """One EKF prediction over a ping interval. Returns x [10], P [10, 10]."""
    F = jax.jacfwd(propagate_mean)(x, increment_m, st.ping_interval_s)
    x = propagate_mean(x, increment_m, st.ping_interval_s)
    return x, F @ P @ F.T + process_noise(st)


def resynchronise(x, P, surfaced, st: FilterSettings):
    """GPS time at the surface: the clock offset becomes ``N(0, resync_sigma^2)``, uncorrelated."""
    if st.synchronised:
        return x, P
    e = jnp.zeros(N_STATE).at[CLOCK].set(1.0)
    keep = 1.0 - e
    P_new = P * keep[:, None] * keep[None, :] + jnp.outer(e, e) * (st.resync_sigma_s * US) ** 2
    return jnp.where(surfaced, x.at[CLOCK].set(0.0), x), jnp.where(surfaced, P_new, P)


def dvl_velocity(x, dvl_m_s):
    """The vehicle's velocity [3] from one DVL sample, corrected by the state's bias, heading bias and
    scale factor (the inverse of the sensor model, as in :func:`propagate_mean`)."""
    return rotate_heading(dvl_m_s - x[BIAS], -x[BETA]) / (1.0 + x[SCALE])


def predicted_delays_us(model, x, velocity_m_s):
    """Predicted measured delays [n_paths] (us, clock included), their validity, Jacobian
    [n_paths, 10], position Hessian [n_paths, 3, 3] (us/m^2) and the delays' sensitivity to the
    velocity [n_paths, 3] (us per m/s)."""
    d, valid, g = model_delays_and_gradient(model, x[POS])
    hess = jax.jacfwd(lambda p: model_delays_and_gradient(model, p)[2])(x[POS])
    factor = 1.0 / (1.0 - g @ velocity_m_s)
    pred = d * factor * US + x[CLOCK]
    H = jnp.zeros((d.shape[0], N_STATE)).at[:, POS].set(g * factor[:, None] * US).at[:, CLOCK].set(1.0)
    hess = jnp.where(valid[:, None, None], hess * US, 0.0)
    dv = jnp.where(valid[:, None], (d * factor**2)[:, None] * g * US, 0.0)
    return jnp.where(valid, pred, 0.0), valid, jnp.where(valid[:, None], H, 0.0), hess, dv


def second_order_terms(hess_us, P_pos):
    """Gaussian second-order filter terms (Athans, Wishner & Bertolini 1968; Bar-Shalom et al. 2001,
    sec. 10.3.2): the mean of the quadratic term ``b_i = tr(A_i P) / 2`` and its covariance
    ``C_ij = tr(A_i P A_j P) / 2``. A range-only fix curves: with metres of bearing uncertainty at
    100 m range these are tens of microseconds, far above the delay noise, and a first-order filter
    would become overconfident.

    Args:
        hess_us [n_paths, 3, 3], P_pos [3, 3].
    Returns:
        bias_us [n_paths], covariance_us2 [n_paths, n_paths].
    """
    AP = jnp.einsum("pij,jk->pik", hess_us, P_pos)
    return 0.5 * jnp.trace(AP, axis1=1, axis2=2), 0.5 * jnp.einsum("pij,qji->pq", AP, AP)


def associate_ping(obs_us, mask, lin_us, valid, H, P, extra_us2, st: FilterSettings):
    """Per-ping association: the best common shift, nearest paths, gates, at most one per path.

    Args:
        obs_us [n_obs], mask [n_obs]; lin_us [n_paths] (prediction at the current iterate), valid [n_paths];
        H [n_paths, 10], P [10, 10], extra_us2 [n_paths]: second-order variance.
    Returns:
        path [n_obs] int, used [n_obs] bool.
    """
    sig2 = (st.delay_sigma_s * US) ** 2
    s_path = jnp.einsum("pi,ij,pj->p", H, P, H) + sig2 + extra_us2
    s_pos = jnp.maximum(s_path - P[CLOCK, CLOCK], sig2)  # what is left once a common shift is removed
    shift_gate = st.gate_sigmas * jnp.sqrt(P[CLOCK, CLOCK] + sig2)
    far = 1e12
    pair = obs_us[:, None] - lin_us[None, :]
    ok_pair = mask[:, None] & valid[None, :] & (jnp.abs(pair) <= shift_gate)
    cands = jnp.concatenate([jnp.zeros(1), jnp.where(ok_pair, pair, far).ravel()])

    def explain(c):
        res = obs_us[:, None] - lin_us[None, :] - c
        res = jnp.where(valid[None, :], res, far)
        path = jnp.argmin(jnp.abs(res), axis=1)
        r = jnp.take_along_axis(res, path[:, None], axis=1)[:, 0]
        z = r / jnp.sqrt(s_pos[path])
        used = unique_inliers(path, z, mask, st.gate_sigmas)
        return path, used

    _, used_all = jax.vmap(explain)(cands)
    score = jnp.sum(used_all, axis=1) - 0.5 * jnp.minimum(jnp.abs(cands) / shift_gate, 1.0)
    score = jnp.where(cands >= far, -jnp.inf, score)
    return explain(cands[jnp.argmax(score)])


def _iterated_update(model, x_pred, P_pred, velocity_m_s, obs_us, mask, x_start, st: FilterSettings):
    """Iterated EKF update (Gauss-Newton on the MAP) from ``x_start``, association redone each time.
    Returns x, K, Ho, R, used, cost (``r^T S^-1 r`` plus ``gate^2`` per unexplained peak)."""
    sig2 = (st.delay_sigma_s * US) ** 2
    n_obs = obs_us.shape[0]
    xi = x_start
    for _ in range(st.n_iterations):
        pred, valid, H, hess, dv = predicted_delays_us(model, xi, velocity_m_s)
        bias, C = second_order_terms(hess, P_pred[POS, POS])
        C = C + st.dvl_noise_m_s**2 * dv @ dv.T  # the flight-time DVL sample's white noise
        lin = pred + H @ (x_pred - xi)
        path, used = associate_ping(obs_us, mask, pred, valid, H, P_pred, jnp.diag(C), st)
        Ho = H[path] * used[:, None]
        r = jnp.where(used, obs_us - lin[path], 0.0)
        R = sig2 * jnp.eye(n_obs) + C[path][:, path] * (used[:, None] & used[None, :])
        S = Ho @ P_pred @ Ho.T + R
        K = jnp.linalg.solve(S, Ho @ P_pred).T
        xi = x_pred + K @ r
    cost = r @ jnp.linalg.solve(S, r) + st.gate_sigmas**2 * jnp.sum(mask & ~used)
    return xi, K, Ho, R, used, cost


def update_starts(x_pred, P_pred, n_starts: int):
    """Starting points of the iterated update [n_starts, 10]: the prediction and offsets of up to
    +-2.5 sigma in depth and +-2 sigma in horizontal range, so a broad prior cannot lock the update
    onto a wrong path association (the surface- and bottom-reflected paths swap for a few metres of
    depth error)."""
    if n_starts == 1:
        return x_pred[None, :]
    p = x_pred[POS]
    u = jnp.stack([p[0], p[1], 0.0]) / jnp.sqrt(p[0] ** 2 + p[1] ** 2 + 1e-6)
    sr = jnp.sqrt(u @ P_pred[POS, POS] @ u)
    sz = jnp.sqrt(P_pred[2, 2])
    n_z = max(1, n_starts // 3)
    dz = jnp.linspace(-2.5, 2.5, n_z) if n_z > 1 else jnp.zeros(1)
    dr = jnp.asarray([0.0, -2.0, 2.0])[: max(1, n_starts // n_z)]
    dr, dz = [a.ravel() for a in jnp.meshgrid(dr, dz)]
    off = dr[:, None] * sr * u[None, :] + dz[:, None] * sz * jnp.asarray([0.0, 0.0, 1.0])[None, :]
    order = jnp.argsort(jnp.abs(dr) + jnp.abs(dz))  # the prediction itself first
    return jnp.broadcast_to(x_pred, (off.shape[0], N_STATE)).at[:, POS].add(off[order])


def update(model, x_pred, P_pred, velocity_m_s, obs_s, mask, st: FilterSettings):
    """Robust iterated EKF update with one ping's observed delays (the best of ``st.n_starts``
    iterated updates by their cost).

    Args:
        obs_s [n_obs] (measured delays, s), mask [n_obs] bool.
    Returns:
        x [10], P [10, 10], n_used [] int, nis [].
    """
    obs_us = obs_s * US
    starts = update_starts(x_pred, P_pred, st.n_starts)
    xs, Ks, Hs, Rs, useds, costs = jax.vmap(
        lambda x0: _iterated_update(model, x_pred, P_pred, velocity_m_s, obs_us, mask, x0, st))(starts)
    b = jnp.argmin(costs)
    xi, K, Ho, R, used = xs[b], Ks[b], Hs[b], Rs[b], useds[b]
    ikh = jnp.eye(N_STATE) - K @ Ho
    P = ikh @ P_pred @ ikh.T + K @ R @ K.T
    nis = costs[b] - st.gate_sigmas**2 * jnp.sum(mask & ~used)
    return xi, 0.5 * (P + P.T), jnp.sum(used), nis


def ekf_step(model, st: FilterSettings, x, P, increment_m, dvl_after_m_s, obs_s, mask, surfaced):
    """Prediction over one ping interval, re-synchronisation if surfaced, update with the ping.

    Args:
        increment_m [3]: the DR increment over the interval; dvl_after_m_s [3]: the DVL sample during
        the ping's flight; obs_s [n_obs], mask [n_obs]; surfaced [] bool.
    Returns x [10], P [10, 10], n_used, nis."""
    x_pred, P_pred = predict(x, P, increment_m, st)
    velocity = dvl_velocity(x_pred, dvl_after_m_s)
    x_pred, P_pred = resynchronise(x_pred, P_pred, surfaced, st)
    return update(model, x_pred, P_pred, velocity, obs_s, mask, st)


def run_ekf(model, st: FilterSettings, meas: Measurements, x0, P0, start: int = 0) -> FilterTrack:
    """The whole mission (pings ``start:``) as one ``lax.scan``; jit and vmap freely."""

    def step(carry, inp):
        x, P = carry
        inc, vel, obs, mask, surf = inp
        x, P, n_used, nis = ekf_step(model, st, x, P, inc, vel, obs, mask, surf)
        return (x, P), (x, P, n_used, nis)

    inputs = (meas.dr_increment_m[start:], meas.dvl_after_m_s[start:], meas.delay_s[start:], meas.mask[start:], meas.surfaced[start:])
    _, (xs, Ps, n_used, nis) = jax.lax.scan(step, (x0, P0), inputs)
    return FilterTrack(state=xs, covariance=Ps, n_used=n_used, nis=nis)

"""Waveform measurements of a ping: the channel with the vehicle's own Doppler, the matched filter and
peak picking (:mod:`acoustix.signals`), instead of noisy delays.

Per ping, every path ``i`` of the truth arrives with its delay ``tau_i`` (the moving receiver's,
clock offset and drift included), its complex amplitude ``a_i`` (spreading and boundary losses) and
its own Doppler time-scale ``eta_i = -grad tau_i . v`` (``grad tau_i`` the path's slowness at the
receiver, ``v`` the vehicle's velocity: a path the vehicle closes on is compressed). The recording is
``y(t) = Re sum_i a_i x_a((1 + eta_i)(t - tau_i))`` (:func:`acoustix.signals.channel.synthesize`,
``"sinc"``: band-limited, any delay and Doppler, once per mission: the template's analytic signal
``upsample`` times oversampled, :func:`template_table`) plus white noise at ``snr_db`` per sample for
the ping's strongest arrival. Each path is read off that table by linear interpolation (at 16x
oversampling of a 25 kHz carrier sampled at 101.6 kHz the error is ~1e-3 of full scale, -60 dB) over
its own ``n_x`` samples (a window that follows its delay) and added into the recording, so a ping
costs ``n_paths x n_x`` table reads, not ``n_paths x n_out`` sinc kernels.

The receiver correlates the recording with the template (:mod:`acoustix.signals.correlation`), time-
scaled by its own estimate of the Doppler when ``compensate``: ``eta = -(v_dr . u) / c``, its dead-
reckoned velocity along the horizontal direction to the beacon (which it knows from its own position
estimate), the same for every path. The peaks (:func:`acoustix.signals.peaks.pick_peaks`: noise-floor
threshold, minimum separation, parabolic refinement) that are within ``relative_threshold_db`` of the
strongest are the ping's measured delays (lags since the scheduled emission, in the receiver's clock).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp

_static = dict(static=True)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class WaveformSettings:
    """The signal chain of waveform measurements.

    Attributes:
        template [n_x]: the transmitted signal (= the matched filter's template) at ``sample_rate_hz``.
        table [(n_x + 2 pad + 1) upsample]: its analytic signal oversampled ``upsample`` times (:func:`template_table`).
        snr_db []: per-sample SNR of each ping's strongest arrival.
        sound_speed_m_s []: the receiver's sound speed for its Doppler estimate.
        env: the :class:`~acoustix.environment.Environment` whose boundaries give the image method's
            paths their reflection losses (:func:`model_paths`).
        sample_rate_hz: static; the recording's rate.
        n_out: static; samples recorded per ping (from the scheduled emission on).
        detector: static; "correlation" (peaks of |r|) or "envelope".
        threshold_db, min_separation, max_peaks: static; :func:`~acoustix.signals.peaks.pick_peaks`
            (min_separation in samples).
        relative_threshold_db: static; peaks more than this below the ping's strongest are dropped
            (the code's correlation sidelobes).
        compensate: static; the receiver scales its template by its own Doppler estimate.
        upsample, pad: static; the table's oversampling factor and its samples before and after the template.
    """

    template: jnp.ndarray
    table: jnp.ndarray
    snr_db: jnp.ndarray
    sound_speed_m_s: jnp.ndarray
    env: object
    sample_rate_hz: float = dataclasses.field(default=101_562.0, metadata=_static)
    n_out: int = dataclasses.field(default=32768, metadata=_static)
    detector: str = dataclasses.field(default="correlation", metadata=_static)
    threshold_db: float = dataclasses.field(default=12.0, metadata=_static)
    min_separation: int = dataclasses.field(default=10, metadata=_static)
    max_peaks: int = dataclasses.field(default=16, metadata=_static)
    relative_threshold_db: float = dataclasses.field(default=15.0, metadata=_static)
    compensate: bool = dataclasses.field(default=True, metadata=_static)
    upsample: int = dataclasses.field(default=16, metadata=_static)
    pad: int = dataclasses.field(default=32, metadata=_static)


def template_table(template, sample_rate_hz: float, upsample: int = 16, pad: int = 32):
    """The analytic signal [(n_x + 2 pad + 1) upsample] of ``template`` band-limited-interpolated to
    ``upsample x sample_rate_hz`` (:func:`acoustix.signals.channel.synthesize`, ``"sinc"``, whose
    kernel reaches 32 samples), from ``pad`` samples before its start to ``pad`` after its end."""
    from acoustix.signals import channel

    x = jnp.asarray(template)
    up = channel.synthesize(x, sample_rate_hz, jnp.full(1, pad / sample_rate_hz, x.dtype), jnp.ones(1),
                            n_out=(x.shape[0] + 2 * pad + 1) * upsample, out_rate_hz=upsample * sample_rate_hz, method="sinc")
    return channel.analytic_signal(up)


def _read(ws: WaveformSettings, pos):
    """The analytic template at fractional sample positions ``pos`` (0 outside), by linear interpolation of the table."""
    u = (pos + ws.pad) * ws.upsample
    i = jnp.floor(u).astype(jnp.int32)
    f = u - i
    n = ws.table.shape[0]
    ok = (i >= 0) & (i + 1 < n)
    a, b = ws.table[jnp.clip(i, 0, n - 1)], ws.table[jnp.clip(i + 1, 0, n - 1)]
    return jnp.where(ok, a + f * (b - a), 0.0)


def received_signal(ws: WaveformSettings, delay_s, amplitude, doppler, valid, key):
    """One ping's recording [n_out]: every valid path's copy of the template, each read off the
    table over its own window (``n_x + 2 pad + 2`` samples from ``floor(tau fs) - pad``), added up,
    plus white noise (``ws.snr_db`` for the strongest path).

    Args:
        delay_s [n_paths] (arrival of the emission's start, in the recording), amplitude [n_paths]
        complex, doppler [n_paths] (``eta``), valid [n_paths] bool; key: PRNG key of the noise.
    """
    from acoustix.signals import channel

    fs, n_out = ws.sample_rate_hz, ws.n_out
    x = ws.template
    n_win = x.shape[0] + 2 * ws.pad + 2
    start = jnp.floor(delay_s * fs).astype(jnp.int32) - ws.pad
    k = start[:, None] + jnp.arange(n_win)[None, :]  # [n_paths, n_win] recording samples
    amp = jnp.where(valid, amplitude, 0.0)
    # y(t) = Re a x_a((1 + eta)(t - tau)), in template samples
    win = jnp.real(amp[:, None] * _read(ws, (1.0 + doppler[:, None]) * (k - delay_s[:, None] * fs)))
    y = jnp.zeros(n_out, x.dtype).at[jnp.where(valid[:, None], k, n_out).ravel()].add(win.ravel(), mode="drop")
    return channel.add_noise(key, y, ws.snr_db, channel.reference_power(x, amp))


def measure(ws: WaveformSettings, y, doppler_estimate):
    """The receiver: matched filter (the template time-scaled by ``doppler_estimate`` when
    ``ws.compensate``), peaks, the strong ones kept.

    Returns:
        delay_s [max_peaks] (lag of each peak / fs), mask [max_peaks] bool.
    """
    from acoustix.signals.peaks import pick_peaks
    from acoustix.signals.receiver import detector_output

    x = ws.template
    if ws.compensate:
        x = jnp.real(_read(ws, (1.0 + doppler_estimate) * jnp.arange(x.shape[0])))
    out = detector_output(y / jnp.maximum(jnp.max(jnp.abs(y)), 1e-30), x, ws.detector)
    pk = pick_peaks(out, threshold_db=ws.threshold_db, max_peaks=ws.max_peaks, min_separation=ws.min_separation)
    strong = pk.valid & (pk.amplitude >= jnp.max(jnp.where(pk.valid, pk.amplitude, 0.0)) * 10.0 ** (-ws.relative_threshold_db / 20.0))
    return jnp.where(strong, pk.index / ws.sample_rate_hz, 0.0), strong


def doppler_estimate(ws: WaveformSettings, position_m, velocity_m_s):
    """The receiver's Doppler time-scale for a ping: ``-(v . u) / c`` with ``u`` the horizontal unit
    vector from the beacon to ``position_m [3]`` (its own estimate) and ``v`` its DVL velocity."""
    u = position_m[:2] / jnp.sqrt(jnp.sum(position_m[:2] ** 2) + 1e-6)
    return -(velocity_m_s[:2] @ u) / ws.sound_speed_m_s


def path_doppler(slowness_3d_s_per_m, velocity_m_s):
    """Each path's Doppler time-scale ``eta = -grad tau . v`` [n_paths] (slowness [n_paths, 3])."""
    return -(slowness_3d_s_per_m @ velocity_m_s)


def image_amplitudes(env, source_depth_m, range_m, depth_m, max_bounces: int):
    """Complex amplitudes [2 max_bounces + 1] of the image method's paths (in
    :class:`~acoustix.localisation.models.ImageDelayModel` order): ``1 / L`` times each reflection's
    coefficient at the path's grazing angle (:func:`acoustix.environment.boundaries.reflection_log_amp_phase`)."""
    from acoustix.environment import boundaries as _bnd
    from acoustix.environment import ssp as _ssp
    from acoustix.environment.bathymetry import depth_at
    from acoustix.rays.image import image_arrivals

    d, _ = depth_at(env.bathymetry, jnp.zeros(()))
    c = _ssp.sound_speed(env.ssp, jnp.asarray(depth_m, float))
    arr = image_arrivals(source_depth_m, range_m, depth_m, d, c, max_bounces=max_bounces)
    g = jnp.abs(arr.arrival_angle_rad)
    la_s, ph_s = _bnd.reflection_log_amp_phase(env.surface, g, c, env.frequency_hz, env.water_density_g_cm3)
    la_b, ph_b = _bnd.reflection_log_amp_phase(env.bottom, g, c, env.frequency_hz, env.water_density_g_cm3)
    log_a = arr.n_surface * la_s + arr.n_bottom * la_b - jnp.log(arr.path_length_m)
    return jnp.exp(log_a + 1j * (arr.n_surface * ph_s + arr.n_bottom * ph_b))


def model_paths(model, env, m):
    """Amplitudes and slowness of an image-method truth's paths at every emission (for
    :func:`~acoustix.navigation.mission.simulate`'s ``paths``).

    Returns:
        amplitude [n_pings, n_paths] complex, slowness_s_per_m [n_pings, n_paths, 3].
    """
    from acoustix.navigation.mission import horizontal_range_m, model_delays_and_gradient, ping_times_s, position_at

    if not hasattr(model, "water_depth_m"):
        raise ValueError("waveform measurements take the image method's paths (ImageDelayModel) or ray reuse's carried eigenrays")

    def one(p):
        _, _, g = model_delays_and_gradient(model, p)
        a = image_amplitudes(env, model.source_depth_m, horizontal_range_m(p) - model.source_range_m, p[2], model.max_bounces)
        return a, g

    return jax.vmap(one)(position_at(m, ping_times_s(m)))


__all__ = ["WaveformSettings", "template_table", "doppler_estimate", "image_amplitudes", "measure", "model_paths", "path_doppler", "received_signal"]

"""Waveform measurements of a ping: the table-read channel equals acoustix.signals' sinc synthesis;
the matched filter's peaks are the paths' given delays, and compensating the receiver's Doppler
removes the timing bias of a fast closing vehicle; a waveform config the job cannot serve is refused."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from acoustix.environment import make_environment
from acoustix.environment.ssp import isovelocity
from acoustix.navigation.waveform import WaveformSettings, measure, received_signal, template_table
from acoustix.signals import channel, codes, modulation

FS = 101_562.0


def _settings(compensate: bool, snr_db: float = 30.0) -> WaveformSettings:
    chips = codes.make_code("gold", taps=(7, 1), taps2=(7, 5, 3, 1), n_chips=127)
    x = jnp.asarray(modulation.modulate(chips, "bpsk", FS, symbol_s=100e-6, freq_one_hz=25_000.0), dtype=float)
    return WaveformSettings(template=x, table=template_table(x, FS), snr_db=jnp.asarray(snr_db), sound_speed_m_s=jnp.asarray(1500.0),
                            env=make_environment(isovelocity(1500.0, 100.0), 100.0), sample_rate_hz=FS, n_out=8192, min_separation=10,
                            compensate=compensate)


# three paths 1.2 and 2.9 ms apart, a surface reflection (amplitude -0.6), all closing at 4.5 m/s
DELAYS = np.array([0.0213457, 0.0225611, 0.0242004])
AMPS = np.array([1.0, -0.6, 0.45], dtype=complex)
ETA = 4.5 / 1500.0


def test_table_channel_equals_sinc_synthesis():
    ws = _settings(True, snr_db=300.0)  # no noise to speak of
    d, eta = jnp.asarray(DELAYS), jnp.full(3, ETA)
    y = received_signal(ws, d, jnp.asarray(AMPS), eta, jnp.ones(3, bool), jax.random.PRNGKey(0))
    ref = channel.synthesize(ws.template, FS, d * (1.0 + eta), jnp.asarray(AMPS), n_out=ws.n_out, doppler=eta, method="sinc")
    assert float(jnp.max(jnp.abs(y - ref))) < 2e-3 * float(jnp.max(jnp.abs(ref)))


@jax.jit
def _peaks(ws, key):
    y = received_signal(ws, jnp.asarray(DELAYS), jnp.asarray(AMPS), jnp.full(3, ETA), jnp.ones(3, bool), key)
    return measure(ws, y, ETA)


def test_peaks_are_the_delays_and_doppler_compensation_removes_the_bias():
    errors = {}
    for compensate in (True, False):
        ws = _settings(compensate)
        got = []
        for k in range(3):
            d, m = _peaks(ws, jax.random.PRNGKey(k))
            d = np.asarray(d)[np.asarray(m)]
            assert len(d) >= 3
            # each path's nearest peak
            got.append([d[np.argmin(np.abs(d - t))] - t for t in DELAYS])
        errors[compensate] = np.asarray(got)
    # a third of a sample: the parabolic refinement of |r| at 4 samples per carrier cycle leaves a
    # bias of up to ~0.2 sample that depends on where the delay falls between samples
    assert np.max(np.abs(errors[True])) < 3e-6
    # uncompensated, the 4.5 m/s compression (38 us over the 12.7 ms code) moves the peaks of |r| by
    # whole carrier cycles (40 us)
    assert np.mean(np.abs(errors[False])) > 20e-6


def test_navigate_refuses_waveform_without_paths():
    from acoustix.errors import ConfigError
    from acoustix.experiments.config import config_from_mapping
    from acoustix.experiments.jobs import get_job

    cfg = config_from_mapping({"job": "navigate", "environment": {"ssp": {"kind": "table", "depths_m": [0, 100], "speeds_m_s": [1510, 1495]}},
                               "navigation": {"measurement": "waveform", "delay_model": "eigenrays", "ray_reuse": False}})
    with pytest.raises(ConfigError, match=r"navigation.measurement"):
        get_job("navigate").n_items(cfg)

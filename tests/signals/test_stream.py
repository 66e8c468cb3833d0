"""Streaming receiver: block-by-block detection equals the whole-signal chain, the CFAR threshold meets
its false-alarm probability on noise, and a code at -10 dB per-sample SNR is still found."""

from __future__ import annotations

import math

import numpy as np
import pytest

from acoustix.signals import codes, correlation, modulation, stream


def test_noise_medians_and_rice_threshold():
    # medians of half-normal |r| and Rayleigh envelope in sigma units, on samples
    rng = np.random.default_rng(0)
    g = rng.standard_normal(1_000_000)
    assert abs(np.median(np.abs(g)) - stream.median_over_sigma("correlation")) < 3e-3
    env = np.abs(g + 1j * rng.standard_normal(g.size))
    assert abs(np.median(env) - stream.median_over_sigma("envelope")) < 3e-3
    # z solves n sqrt(2 pi) f_rms z exp(-z^2/2) = p_fa
    z = stream.threshold_sigma(10**8, 0.01, 1e-3)
    assert abs(10**8 * math.sqrt(2 * math.pi) * 0.01 * z * math.exp(-z * z / 2) - 1e-3) < 1e-9
    # union bound over samples: scipy's normal quantile (two-sided |r|) and the Rayleigh closed form
    from scipy.stats import norm

    n = 731_246_400  # 2 h at 101 562 Hz
    assert abs(stream.union_threshold_sigma(n, 1e-3, "correlation") - norm.isf(1e-3 / n / 2)) < 1e-9
    assert abs(stream.union_threshold_sigma(n, 1e-3, "envelope") - math.sqrt(2 * math.log(n / 1e-3))) < 1e-12
    # the CFAR level is the lower of the two bounds (both keep P(false alarm) <= p_fa)
    for det in ("correlation", "envelope"):
        for f_rms in (0.005, 0.05, 0.2):
            factor, _ = stream.cfar_factor(det, n, f_rms, 1e-3)
            z = min(stream.threshold_sigma(n, f_rms, 1e-3), stream.union_threshold_sigma(n, 1e-3, det))
            assert factor == pytest.approx(z / stream.median_over_sigma(det), rel=1e-12)
    # rms bandwidth of a Gaussian pulse's |X|^2 (closed form): |X(f)|^2 ~ exp(-(2 pi f s)^2), std 1/(2 sqrt 2 pi s)
    s = 12.0
    t = np.arange(400) - 200
    assert abs(stream.noise_rms_bandwidth(np.exp(-0.5 * (t / s) ** 2) * np.cos(2 * np.pi * 0.2 * t))
               - 1 / (2 * math.sqrt(2) * math.pi * s)) < 1e-4


def _whole_signal_arrivals(y, x, thresholds, block, min_sep):
    """Reference: |r| of the whole signal, local maxima above the threshold of their block, greedy NMS
    (brute force) and parabolic refinement."""
    out = np.abs(np.asarray(correlation.correlate(y, x)))
    i = np.arange(1, out.size - 1)
    thr = thresholds[np.minimum(i // block, len(thresholds) - 1)]
    cand = i[(out[i] > out[i - 1]) & (out[i] >= out[i + 1]) & (out[i] >= thr)]
    kept = []
    for c in cand[np.argsort(-out[cand])]:
        if all(abs(c - k) > min_sep for k in kept):
            kept.append(c)
    kept = np.sort(kept)
    yl, ym, yr = out[kept - 1], out[kept], out[kept + 1]
    den = yl - 2 * ym + yr
    d = np.clip(0.5 * (yl - yr) / den, -0.5, 0.5)
    return kept + d, ym - 0.25 * (yl - yr) * d


def test_streaming_equals_whole_signal_across_block_boundaries():
    rng = np.random.default_rng(1)
    x = rng.standard_normal(150)
    n, block = 40_000, 4096
    y = 0.3 * rng.standard_normal(n)
    for d, a in [(50, 1.0), (4095, 0.8), (4096 + 4095, -0.7), (3 * 4096, 0.9), (20_000, 0.5), (n - 60, 0.6)]:
        m = min(150, n - d)
        y[d:d + m] += a * x[:m]       # copies at, just before and on block edges, one cut by the end
    st = stream.StreamSettings(p_fa=1e-3, min_separation=20, group_gap=200, block_samples=block)
    res = stream.detect_stream(lambda a, b: y[a:b], n, x, st, dtype=np.float64)
    assert len(res.floors) == -(-n // block)
    idx, amp = _whole_signal_arrivals(y, x, res.thresholds, block, 20)
    got = np.array([a.index for a in res.arrivals])
    np.testing.assert_allclose(got, idx, atol=1e-9)
    np.testing.assert_allclose([a.amplitude for a in res.arrivals], amp, rtol=1e-9)
    assert {50, 4095, 8191, 12288, 20000, n - 60} <= set(np.rint(got).astype(int))
    assert len(res.repetitions) == 6


@pytest.mark.parametrize("detector", ["correlation", "envelope"])
def test_cfar_false_alarm_rate_on_noise(detector):
    # P(any detection in a record) <= p_fa (union bound over the independent cells); not far below
    rng = np.random.default_rng(2)
    x = np.asarray(modulation.modulate(codes.gold(n_chips=31), "bpsk", 200e3))   # 31 chips x 20 samples
    p_fa, n_rec, n = 0.2, 150, 16_384
    st = stream.StreamSettings(detector=detector, p_fa=p_fa, min_separation=20, block_samples=n)
    hits = 0
    for _ in range(n_rec):
        y = rng.standard_normal(n).astype(np.float32)
        hits += len(stream.detect_stream(lambda a, b: y[a:b], n, x, st).arrivals) > 0
    rate = hits / n_rec
    assert 0.2 * p_fa <= rate <= p_fa + 3 * math.sqrt(p_fa * (1 - p_fa) / n_rec), rate


def test_code_at_minus_10_db_found_and_noise_alone_reports_nothing():
    fs = 101_562.0
    x = np.asarray(modulation.modulate(codes.gold(n_chips=100), "bpsk", fs))   # 10 ms, 1016 samples
    rng = np.random.default_rng(3)
    n = 400_000
    noise = rng.standard_normal(n)
    amp = math.sqrt(10 ** (-10 / 10) / np.mean(x**2))     # per-sample SNR -10 dB
    starts = [30_000, 171_111, 333_333]
    y = noise.copy()
    for s in starts:
        y[s:s + x.size] += amp * x
    st = stream.StreamSettings(p_fa=1e-3, min_separation=10, group_gap=x.size, block_samples=1 << 17)
    res = stream.detect_stream(lambda a, b: y[a:b], n, x, st)
    assert len(res.repetitions) == 3
    for rep, s in zip(res.repetitions, starts):
        best = max(rep.arrivals, key=lambda a: a.amplitude)
        assert abs(best.index - s) <= 1.0
        assert all(abs(a.index - s) <= x.size for a in rep.arrivals)
    assert stream.detect_stream(lambda a, b: noise[a:b], n, x, st).arrivals == ()

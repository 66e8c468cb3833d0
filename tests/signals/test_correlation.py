"""Correlation against direct sums (numpy) and the envelope against scipy's Hilbert transform."""

from __future__ import annotations

import numpy as np
import scipy.signal

from acoustix.signals import correlation
from acoustix.signals.channel import next_fast_len


def test_next_fast_len():
    for n in [1, 7, 97, 1000, 19999, 35001]:
        m = next_fast_len(n)
        assert m >= n
        k = m
        for p in (2, 3, 5):
            while k % p == 0:
                k //= p
        assert k == 1
        assert all(not _smooth(j) for j in range(n, m))


def _smooth(j):
    for p in (2, 3, 5):
        while j % p == 0:
            j //= p
    return j == 1


def test_correlate_matches_direct_sum_batched():
    rng = np.random.default_rng(0)
    y = rng.standard_normal((3, 500))
    x = rng.standard_normal(120)
    r = np.asarray(correlation.correlate(y, x))
    full = np.asarray(correlation.correlate(y, x, lags="full"))
    e = np.sum(x * x)
    for b in range(3):
        ref_full = np.correlate(y[b], x, mode="full")[::-1][::-1]   # lags -(n_x-1) .. n_y-1
        # numpy's 'full' correlate(a, v)[k] = sum_n a[n + k - (n_x - 1)] v[n]
        np.testing.assert_allclose(full[b], ref_full / e, atol=1e-12)
        direct = np.array([np.sum(y[b, l:l + 120][: 500 - l] * x[: 500 - l]) for l in range(500)]) / e
        np.testing.assert_allclose(r[b], direct, atol=1e-12)


def test_analytic_correlation_real_part_and_envelope():
    rng = np.random.default_rng(1)
    y = rng.standard_normal(700)
    x = rng.standard_normal(200)
    ra = np.asarray(correlation.analytic_correlate(y, x, lags="full"))
    np.testing.assert_allclose(ra.real, np.asarray(correlation.correlate(y, x, lags="full")), atol=1e-12)
    # scipy.signal.hilbert on the circular correlation of the same FFT length
    n_fft = next_fast_len(700 + 200 - 1)
    circ = np.zeros(n_fft)
    full = np.correlate(y, x, mode="full") / np.sum(x * x)
    lags = np.arange(-(200 - 1), 700)
    circ[lags % n_fft] = full
    h = scipy.signal.hilbert(circ)
    np.testing.assert_allclose(ra, h[lags % n_fft], atol=1e-10)
    np.testing.assert_allclose(np.asarray(correlation.envelope(y, x, lags="full")), np.abs(h[lags % n_fft]), atol=1e-10)


def test_envelope_of_carrier_autocorrelation_is_smooth_envelope():
    fs = 1e6
    t = np.arange(2000) / fs
    g = np.exp(-0.5 * ((t - 1e-3) / 100e-6) ** 2)
    x = g * np.cos(2 * np.pi * 25e3 * t)
    env = np.asarray(correlation.envelope(x, x))
    # autocorrelation envelope of a Gaussian-windowed carrier: exp(-lag^2 / (4 sigma^2)) (unit at 0)
    lag = np.arange(2000) / fs
    np.testing.assert_allclose(env[:600], np.exp(-lag[:600] ** 2 / (4 * (100e-6) ** 2)), atol=1e-6)


def test_chunked_batches_equal_unchunked():
    rng = np.random.default_rng(5)
    y = rng.standard_normal((2, 5, 300))      # 10 signals, blocks of 4 (padding the last block)
    x = rng.standard_normal(50)
    a = np.asarray(correlation.correlate(y, x, block_bytes=20000))
    b = np.asarray(correlation.correlate(y, x, block_bytes=1 << 22))
    np.testing.assert_allclose(a, b, atol=1e-12)
    e1 = np.asarray(correlation.envelope(y, x, lags="full", block_bytes=15000))
    e2 = np.asarray(correlation.envelope(y, x, lags="full", block_bytes=1 << 22))
    np.testing.assert_allclose(e1, e2, atol=1e-12)
    assert a.shape == (2, 5, 300) and e1.shape == (2, 5, 349)


def _direct(y, x, lags):
    """Direct sums r[l] = sum_n y[n + l] x[n] / sum x^2 (numpy), y zero outside, for the given lags."""
    e = np.sum(x.astype(float) ** 2)
    full = np.correlate(y.astype(float), x.astype(float), mode="full") / e   # lags -(n_x-1) .. n_y-1
    n_x, n_y = len(x), len(y)
    if lags == "full":
        return full
    if lags == "causal":
        return full[n_x - 1:]
    return full[n_x - 1:n_x - 1 + n_y - n_x + 1]


def test_float32_complex64_path_matches_direct_sum():
    import jax.numpy as jnp

    rng = np.random.default_rng(7)
    y = rng.standard_normal((5, 900)).astype(np.float32)
    x = rng.standard_normal(300).astype(np.float32)
    r = correlation.correlate(jnp.asarray(y), jnp.asarray(x))
    assert r.dtype == jnp.float32
    ra = correlation.analytic_correlate(jnp.asarray(y), jnp.asarray(x))
    assert ra.dtype == jnp.complex64
    for b in range(5):
        ref = _direct(y[b], x, "causal")
        np.testing.assert_allclose(np.asarray(r[b]), ref, atol=1e-5 * np.max(np.abs(ref)))
        np.testing.assert_allclose(np.asarray(ra[b].real), ref, atol=1e-5 * np.max(np.abs(ref)))


def test_overlap_save_long_signal_all_lag_ranges():
    rng = np.random.default_rng(8)
    y = rng.standard_normal((3, 6000))
    x = rng.standard_normal(90)
    for lags in ("causal", "full", "valid"):
        p = correlation.plan(6000, 90, lags)
        assert p.n_frames > 1 and p.n_fft < 6000     # framed: overlap-save is cheaper than one big FFT
        r = np.asarray(correlation.correlate(y, x, lags=lags))
        ra = np.asarray(correlation.analytic_correlate(y, x, lags=lags))
        assert r.shape == (3, correlation.n_lags(6000, 90, lags))
        for b in range(3):
            np.testing.assert_allclose(r[b], _direct(y[b], x, lags), atol=1e-12)
            np.testing.assert_allclose(ra[b].real, r[b], atol=1e-12)
    # odd batch, one signal, single-frame plan
    r1 = np.asarray(correlation.correlate(y[0], x[:80], lags="valid"))
    np.testing.assert_allclose(r1, _direct(y[0], x[:80], "valid"), atol=1e-12)

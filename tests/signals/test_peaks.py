"""Peak picking on synthetic envelopes with known peaks, and the receiver chain end to end."""

from __future__ import annotations

import numpy as np
import pytest

from acoustix.signals import channel, codes, modulation, peaks, receiver


def bumps(n, centres, heights, width=6.0, floor=0.01):
    i = np.arange(n)[:, None]
    return floor + np.sum(heights * np.exp(-0.5 * ((i - centres) / width) ** 2), axis=1)


def test_parabolic_refine_exact_on_parabola():
    for v in [-0.4, -0.1, 0.0, 0.3, 0.49]:
        f = lambda k: 2.0 - 0.7 * (k - v) ** 2
        delta, peak = peaks.parabolic_refine(f(-1), f(0), f(1))
        assert float(delta) == pytest.approx(v, abs=1e-12)
        assert float(peak) == pytest.approx(2.0, abs=1e-12)


def test_pick_peaks_positions_threshold_separation():
    centres = np.array([100.3, 400.0, 430.0, 900.7])
    heights = np.array([1.0, 0.8, 0.5, 0.3])
    env = bumps(1200, centres, heights)
    p = peaks.pick_peaks(env, threshold_db=20.0, max_peaks=8, min_separation=50)
    idx = np.asarray(p.index)[np.asarray(p.valid)]
    # 430 is within 50 samples of the stronger 400: suppressed; Gaussian peaks refine within 0.02
    np.testing.assert_allclose(idx, [100.3, 400.0, 900.7], atol=0.02)
    assert float(p.floor) == pytest.approx(0.01, rel=1e-3)
    amps = np.asarray(p.amplitude)[np.asarray(p.valid)]
    np.testing.assert_allclose(amps, [1.01, 0.81, 0.31], atol=2e-3)
    assert np.all(np.isnan(np.asarray(p.index)[~np.asarray(p.valid)]))
    # threshold 35 dB above 0.01 = 0.56: only the two strongest
    p2 = peaks.pick_peaks(env, threshold_db=35.0, max_peaks=8, min_separation=10)
    np.testing.assert_allclose(np.asarray(p2.index)[np.asarray(p2.valid)], [100.3, 400.0], atol=0.02)
    # batched: same answer per row
    pb = peaks.pick_peaks(np.stack([env, env[::-1]]), threshold_db=20.0, max_peaks=8, min_separation=50)
    np.testing.assert_allclose(np.asarray(pb.index)[0][np.asarray(pb.valid)[0]], idx, atol=1e-12)
    np.testing.assert_allclose(np.sort(np.asarray(pb.index)[1][np.asarray(pb.valid)[1]]), np.sort(1199 - idx), atol=1e-9)


@pytest.mark.parametrize("form", ["ideal", "hardware"])
def test_gold_bpsk_four_copies_found_exactly(form):
    chips = codes.gold((7, 1), (7, 5, 3, 1), n_chips=100)
    x = modulation.modulate(chips, "bpsk", 1e6, form=form)
    delays = np.array([0.0, 2e-3, 3e-3, 15e-3])
    y = channel.synthesize(x, 1e6, delays, n_out=25000)
    p = receiver.detect(y, x, max_peaks=16, min_separation=100)
    a = np.asarray(p.amplitude)
    top4 = np.sort(np.asarray(p.index)[np.argsort(-a)[:4]])
    np.testing.assert_allclose(top4, delays * 1e6, atol=0.05)


def test_noise_floor_is_the_exact_median():
    # bisection median == numpy's median bit for bit: odd/even lengths, ties, float32 and float64
    import jax.numpy as jnp

    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 10, 1001, 1000):
        for dt in (np.float64, np.float32):
            v = np.abs(rng.standard_normal((3, n))).astype(dt)
            v[0, : n // 2] = 0.5
            got = np.asarray(peaks.noise_floor(jnp.asarray(v))).astype(dt)
            assert np.array_equal(got, np.median(v, axis=-1).astype(dt)), (n, dt)


def test_nms_matches_brute_force_greedy():
    # many candidates (white noise), several separations incl. 0 and rows straddling block edges
    rng = np.random.default_rng(4)
    env = np.abs(rng.standard_normal((3, 3001)))
    for sep in (0, 7, 50):
        p = peaks.pick_peaks(env, threshold_db=6.0, max_peaks=40, min_separation=sep)
        for b in range(3):
            e = env[b]
            thr = np.median(e) * 10 ** (6 / 20)
            i = np.arange(3001)
            left = np.concatenate([[-np.inf], e[:-1]])
            right = np.concatenate([e[1:], [-np.inf]])
            cand = list(i[(e > left) & (e >= right) & (e >= thr)])
            kept = []
            while cand and len(kept) < 40:
                k = max(cand, key=lambda c: (e[c], -c))
                kept.append(k)
                cand = [c for c in cand if abs(c - k) > sep]
            got = np.rint(np.asarray(p.index[b])[np.asarray(p.valid[b])]).astype(int)
            np.testing.assert_array_equal(np.sort(got), np.sort(kept))

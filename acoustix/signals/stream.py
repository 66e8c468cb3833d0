"""Streaming receiver: a recording of any length through the matched filter block by block, with a
CFAR threshold, peaks and their grouping into code repetitions (pings).

**Blocks (overlap-save).** Block ``k`` yields the detector output at lags ``s .. s + L - 1``
(``s = k L``) from the samples ``s - 1 .. s + L + n_x`` (one extra lag each side, so the local-maximum
test and the parabolic refinement see both neighbours; samples outside the recording are zero, as in
:func:`~acoustix.signals.correlation.correlate`'s causal lags). Every block has the same shape, so one
compiled program serves the whole recording and the memory in use is one block, whatever the
recording's length. The correlation inside a block is itself overlap-save
(:func:`~acoustix.signals.correlation.plan`).

**CFAR threshold.** For a stated false-alarm probability ``p_fa`` over the whole recording (the
chance that noise alone gives one detection or more), the per-cell probability is ``p_fa / n_cells``
(union bound), with ``n_cells = n_lags / w`` independent cells and ``w = sum_k rho[k]^2`` the
correlation length (in samples) of matched-filtered white noise (``rho``: the template's normalised
autocorrelation). The noise level comes from the median of the detector output over each block
(robust: a few arrivals do not move it), and the threshold from the noise distribution:

* ``detector="correlation"``: ``r`` of Gaussian noise is Gaussian, ``|r|`` half-normal with median
  ``0.6745 sigma``; ``P(|r| > T) = erfc(T / (sigma sqrt 2))``;
* ``detector="envelope"``: the envelope of complex Gaussian noise is Rayleigh with median
  ``sigma sqrt(2 ln 2)``; ``P(env > T) = exp(-T^2 / (2 sigma^2))`` (e.g. Richards, *Fundamentals of
  Radar Signal Processing*, 2005, sec. 6.2, 6.5).

So the threshold is ``median * factor(p_fa / n_cells)`` (:func:`cfar_factor`). Alternatively a fixed
``threshold_db`` above the median (the thesis's rule) can be asked for.

**Peaks and repetitions.** Local maxima above the threshold are candidates (at most
``max_candidates`` per block; an overflow is counted, never silent); greedy non-maximum suppression
over ``min_separation`` samples and parabolic refinement give the arrivals (:mod:`acoustix.signals.peaks`
rules). Arrivals closer than ``group_gap`` samples to the previous one form one code repetition
(a ping and its multipath); each repetition lists its arrivals with times in the recording, times
relative to its first arrival and amplitudes relative to its strongest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.signals import correlation
from acoustix.signals.peaks import parabolic_refine

__all__ = ["StreamSettings", "Arrival", "Repetition", "StreamResult", "cfar_factor", "noise_correlation_length",
           "detect_stream", "group_repetitions"]

DETECTORS = ("correlation", "envelope")
_HALF_NORMAL_MEDIAN = 0.6744897501960817   # sqrt(2) erfinv(1/2)


@dataclass(frozen=True)
class StreamSettings:
    """Receiver settings for :func:`detect_stream` (samples are at the template's rate).

    ``p_fa``: false-alarm probability over the whole recording (CFAR); ``threshold_db``: if given, a
    fixed threshold this far above the median instead. ``block_samples``: lags per block (memory per
    block ~ 20 bytes x this); ``floor_stride``: the median is taken over every ``floor_stride``-th lag.
    """

    detector: str = "correlation"
    p_fa: float = 1e-3
    threshold_db: float | None = None
    min_separation: int = 100
    group_gap: int = 10_000
    max_candidates: int = 512
    block_samples: int = 1 << 20
    floor_stride: int = 8

    def __post_init__(self):
        if self.detector not in DETECTORS:
            raise ValueError(f"detector: expected one of {DETECTORS}, got {self.detector!r}")
        if not 0.0 < self.p_fa < 1.0:
            raise ValueError(f"p_fa: expected a probability in (0, 1), got {self.p_fa}")


@dataclass(frozen=True)
class Arrival:
    """One detected arrival: ``index`` (fractional lag, samples from the recording's first sample) and
    the detector output there (refined)."""

    index: float
    amplitude: float


@dataclass(frozen=True)
class Repetition:
    """Arrivals of one detected code repetition, sorted by time."""

    arrivals: tuple[Arrival, ...]

    @property
    def first_index(self) -> float:
        return self.arrivals[0].index


@dataclass(frozen=True)
class StreamResult:
    """What :func:`detect_stream` found. ``floors``/``thresholds`` [n_blocks] per block; ``n_cells``
    the independent cells the CFAR threshold accounts for; ``overflow_blocks``: blocks with more
    candidates than ``max_candidates`` (the weakest of those are lost)."""

    repetitions: tuple[Repetition, ...]
    floors: np.ndarray
    thresholds: np.ndarray
    factor: float
    n_cells: float
    n_lags: int
    overflow_blocks: int = 0
    settings: StreamSettings = field(default_factory=StreamSettings)

    @property
    def arrivals(self) -> tuple[Arrival, ...]:
        return tuple(a for r in self.repetitions for a in r.arrivals)


def noise_correlation_length(template: np.ndarray, detector: str = "correlation") -> float:
    """``w = sum_k rho[k]^2`` (samples, >= 1): the correlation length of white noise after the matched
    filter, with ``rho`` the template's normalised autocorrelation (its analytic version, ``|rho_a|``,
    for the envelope)."""
    x = np.asarray(template, dtype=np.float64)
    n = len(x)
    m = 1 << (2 * n - 1).bit_length()
    X = np.fft.rfft(x, m)
    p = np.abs(X) ** 2
    if detector == "envelope":
        p[1:-1] *= 2.0  # analytic: negative frequencies folded onto the positive ones
        rho = np.abs(np.fft.ifft(np.concatenate([p, np.zeros(m - len(p))])))
    else:
        rho = np.abs(np.fft.irfft(p, m))
    rho = rho / rho[0]
    return max(1.0, float(np.sum(rho**2)))


def cfar_factor(detector: str, p_cell: float) -> float:
    """Threshold / median of the noise-only detector output for a per-cell false-alarm probability."""
    from scipy.special import erfcinv

    if detector == "envelope":
        return math.sqrt(math.log(1.0 / p_cell) / math.log(2.0))
    return math.sqrt(2.0) * float(erfcinv(p_cell)) / _HALF_NORMAL_MEDIAN


@partial(jax.jit, static_argnames=("detector", "max_candidates", "floor_stride"))
def _block(buf, template, n_valid, factor, fixed_floor, *, detector, max_candidates, floor_stride):
    """Detector output of one block's buffer (lags s - 1 .. s + L), its floor and candidates.

    Returns: (floor, threshold, n_candidates, idx [K] (1..L, lag = s - 1 + idx), is_candidate [K],
    left, mid, right [K]).
    """
    if detector == "envelope":
        out = correlation.envelope(buf, template, lags="valid")
    else:
        out = jnp.abs(correlation.correlate(buf, template, lags="valid"))
    n = out.shape[-1]                      # L + 2
    sub = out[1:-1:floor_stride]
    pos = jnp.arange(sub.shape[0]) * floor_stride
    ok = pos < n_valid
    floor = jnp.where(fixed_floor > 0, fixed_floor, _masked_median(sub, ok))
    thr = floor * factor
    inner = out[1:-1]
    lag = jnp.arange(n - 2)
    cand = (inner > out[:-2]) & (inner >= out[2:]) & (inner >= thr) & (lag < n_valid)
    count = jnp.sum(cand)
    # the strongest candidates (XLA's top_k is far cheaper than a sort or nonzero on CPU)
    score, idx = jax.lax.top_k(jnp.where(cand, inner, -jnp.inf), max_candidates)
    idx = idx + 1
    return floor, thr, count, idx, jnp.isfinite(score), out[idx - 1], out[idx], out[idx + 1]


def _masked_median(v, ok, n_iter: int = 40):
    """Median of ``v[ok]`` (v >= 0) by bisection on the value: ``n_iter`` counting passes, no sort
    (a sort of 10^5 values costs ~100x more on XLA's CPU backend). Exact to ``max(v) 2^-n_iter``."""
    half = jnp.sum(ok) / 2.0
    hi0 = jnp.max(jnp.where(ok, v, 0.0))

    def step(_, lohi):
        lo, hi = lohi
        mid = 0.5 * (lo + hi)
        below = jnp.sum(ok & (v <= mid))
        return jnp.where(below >= half, lo, mid), jnp.where(below >= half, mid, hi)

    lo, hi = jax.lax.fori_loop(0, n_iter, step, (jnp.zeros_like(hi0), hi0))
    return 0.5 * (lo + hi)


def detect_stream(read: Callable[[int, int], np.ndarray], n_samples: int, template: np.ndarray,
                  settings: StreamSettings = StreamSettings(), *, dtype=np.float32,
                  progress: Callable[[int, int, int], None] | None = None) -> StreamResult:
    """Detect the arrivals of ``template`` [n_x] in a recording of ``n_samples`` samples, block by block.

    Args:
        read: ``read(start, stop)`` -> samples ``start:stop`` of the recording (clipped to it; float [n]).
        n_samples: length of the recording (samples).
        template: the transmitted signal at the recording's rate.
        settings: :class:`StreamSettings`.
        dtype: precision of the matched filter (float32: complex64 FFTs).
        progress: called as ``progress(done_samples, n_samples, n_arrivals_so_far)`` after each block.

    Returns: :class:`StreamResult` (arrival indices are causal lags: samples since the recording's start).
    """
    st = settings
    x = np.asarray(template, dtype=np.float64)
    n_x = len(x)
    L = int(min(st.block_samples, max(n_samples, 1)))
    L = max(L, 2 * n_x)
    n_buf = L + n_x + 1
    w = noise_correlation_length(x, st.detector)
    n_cells = max(1.0, n_samples / w)
    if st.threshold_db is not None:
        factor = 10.0 ** (st.threshold_db / 20.0)
    else:
        factor = cfar_factor(st.detector, st.p_fa / n_cells)
    tj = jnp.asarray(x, dtype)
    n_blocks = -(-n_samples // L)
    floors, thrs = np.zeros(n_blocks), np.zeros(n_blocks)
    cand_idx, cand_amp, cand_delta = [], [], []
    overflow = 0
    prev_floor = 0.0
    for k in range(n_blocks):
        s = k * L
        lo, hi = s - 1, s - 1 + n_buf
        seg = np.asarray(read(max(lo, 0), min(hi, n_samples)), dtype=dtype)
        buf = np.zeros(n_buf, dtype)
        buf[max(0, -lo):max(0, -lo) + seg.size] = seg
        n_valid = min(L, n_samples - s)
        # a short last block estimates its floor badly: it keeps the previous block's
        fixed = prev_floor if (n_valid < L // 4 and k > 0) else 0.0
        floor, thr, count, idx, good, yl, ym, yr = _block(
            jnp.asarray(buf), tj, n_valid, jnp.asarray(factor, dtype), jnp.asarray(fixed, dtype),
            detector=st.detector, max_candidates=st.max_candidates, floor_stride=st.floor_stride)
        floors[k], thrs[k] = float(floor), float(thr)
        prev_floor = floors[k]
        count = int(count)
        if count > st.max_candidates:
            overflow += 1
        if count:
            good = np.asarray(good)  # top_k pads with non-candidates
            delta, amp = parabolic_refine(np.asarray(yl, np.float64)[good], np.asarray(ym, np.float64)[good],
                                          np.asarray(yr, np.float64)[good])
            cand_idx.append(s - 1 + np.asarray(idx)[good])
            cand_amp.append(np.asarray(amp))
            cand_delta.append(np.asarray(delta))
        if progress is not None:
            progress(min(s + L, n_samples), n_samples, sum(len(c) for c in cand_idx))
    if cand_idx:
        idx = np.concatenate(cand_idx)
        amp = np.concatenate(cand_amp)
        delta = np.concatenate(cand_delta)
    else:
        idx = np.zeros(0, np.int64)
        amp = delta = np.zeros(0)
    keep = _suppress(idx, amp, st.min_separation)
    arrivals = [Arrival(float(idx[i] + delta[i]), float(amp[i])) for i in keep]
    return StreamResult(group_repetitions(arrivals, st.group_gap), floors, thrs, float(factor), float(n_cells),
                        int(n_samples), overflow, st)


def _suppress(idx: np.ndarray, amp: np.ndarray, min_separation: int) -> list[int]:
    """Greedy non-maximum suppression (strongest first); returns kept positions sorted by index.

    Candidates farther than ``min_separation`` apart cannot suppress each other, so the greedy pass
    runs within each cluster of closer candidates (the same result as over all, at O(n log n))."""
    order = np.argsort(idx, kind="stable")
    idx_s, amp_s = idx[order], amp[order]
    breaks = np.flatnonzero(np.diff(idx_s) > min_separation) + 1
    kept: list[int] = []
    for lo, hi in zip(np.concatenate([[0], breaks]), np.concatenate([breaks, [len(idx_s)]])):
        if hi - lo == 1:
            kept.append(int(order[lo]))
            continue
        taken: list[int] = []
        for j in lo + np.argsort(-amp_s[lo:hi], kind="stable"):
            if all(abs(int(idx_s[j]) - t) > min_separation for t in taken):
                taken.append(int(idx_s[j]))
                kept.append(int(order[j]))
    return sorted(kept, key=lambda i: idx[i])


def group_repetitions(arrivals, gap: float) -> tuple[Repetition, ...]:
    """Split time-sorted arrivals into repetitions: a new one starts where the time since the previous
    arrival exceeds ``gap`` samples."""
    reps, cur = [], []
    for a in sorted(arrivals, key=lambda a: a.index):
        if cur and a.index - cur[-1].index > gap:
            reps.append(Repetition(tuple(cur)))
            cur = []
        cur.append(a)
    if cur:
        reps.append(Repetition(tuple(cur)))
    return tuple(reps)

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
chance that noise alone gives one detection or more), the threshold ``T = z sigma`` is the level the
noise envelope crosses upwards ``p_fa`` times on average over the recording (Rice's formula for the
envelope of narrowband Gaussian noise, Rice 1945 sec. 3.8; e.g. Lindgren, *Stationary Stochastic
Processes*, 2012, ch. 8)::

    E[upcrossings] = n_lags sqrt(2 pi) f_rms z exp(-z^2 / 2) = p_fa,

``f_rms`` (cycles/sample) being the rms bandwidth of matched-filtered white noise, whose spectrum is
``|X(f)|^2`` (:func:`noise_rms_bandwidth`); ``P(any crossing) <= E[crossings]``, so the bound holds.
``n_lags sqrt(2 pi) f_rms z`` is reported as the number of independent cells (``n_cells
exp(-z^2/2) = p_fa``). The envelope's exceedance is Rayleigh, ``P(env > z sigma) = exp(-z^2/2)``;
``|r|`` never exceeds the envelope, so the same ``T`` serves the ``"correlation"`` detector. The union
bound over the ``n_lags`` output samples, ``n_lags P(one sample > z sigma) = p_fa``, holds as well
(half-normal ``|r|``, Rayleigh envelope); the lower of the two levels is used (:func:`cfar_factor`):
for ``|r|`` at a few samples per carrier cycle (101 562 Hz for a 25 kHz carrier) the union bound is
the lower one (z = 7.08 instead of 7.39 for 2 h at ``p_fa`` 1e-3), so weak codes are found more often
at the same stated false-alarm probability. The noise
level ``sigma`` comes from the median of the detector output over each block (robust: a few arrivals
do not move it): ``median |r| = 0.6745 sigma`` (half-normal), ``median env = sigma sqrt(2 ln 2)``
(Rayleigh). The threshold is ``median * factor`` (:func:`cfar_factor`). Alternatively a fixed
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

__all__ = ["StreamSettings", "Arrival", "Repetition", "StreamResult", "cfar_factor", "noise_rms_bandwidth", "threshold_sigma",
           "union_threshold_sigma",
           "median_over_sigma",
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
    candidates than ``max_candidates`` (the weakest of those are lost); ``peak_abs`` the largest
    input magnitude (0: a silent recording)."""

    repetitions: tuple[Repetition, ...]
    floors: np.ndarray
    thresholds: np.ndarray
    factor: float
    n_cells: float
    n_lags: int
    overflow_blocks: int = 0
    settings: StreamSettings = field(default_factory=StreamSettings)
    peak_abs: float = 0.0

    @property
    def arrivals(self) -> tuple[Arrival, ...]:
        return tuple(a for r in self.repetitions for a in r.arrivals)


def noise_rms_bandwidth(template: np.ndarray) -> float:
    """RMS bandwidth ``f_rms`` (cycles/sample) of white noise after the matched filter: the standard
    deviation of frequency under the output spectrum ``|X(f)|^2`` (positive frequencies)."""
    x = np.asarray(template, dtype=np.float64)
    m = 1 << (4 * len(x) - 1).bit_length()
    p = np.abs(np.fft.rfft(x, m)) ** 2
    f = np.arange(p.size) / m
    f0 = np.sum(f * p) / np.sum(p)
    return float(np.sqrt(np.sum((f - f0) ** 2 * p) / np.sum(p)))


def threshold_sigma(n_lags: int, rms_bandwidth: float, p_fa: float) -> float:
    """``z`` (threshold / noise sigma) with ``n_lags sqrt(2 pi) f_rms z exp(-z^2/2) = p_fa`` (>= 1)."""
    c = math.log(max(n_lags, 1) * math.sqrt(2 * math.pi) * max(rms_bandwidth, 1e-12)) - math.log(p_fa)
    lo, hi = 1.0, 60.0
    if c + math.log(lo) - lo * lo / 2 <= 0:
        return lo
    for _ in range(100):  # ln z - z^2/2 + c decreases for z > 1
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if c + math.log(mid) - mid * mid / 2 > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def median_over_sigma(detector: str) -> float:
    """Median of the noise-only detector output in units of the noise sigma (half-normal / Rayleigh)."""
    return math.sqrt(2 * math.log(2)) if detector == "envelope" else _HALF_NORMAL_MEDIAN


def union_threshold_sigma(n_lags: int, p_fa: float, detector: str) -> float:
    """``z`` with ``n_lags P(one output > z sigma) = p_fa``: the union bound over the output samples,
    ``P(|r| > z sigma) = erfc(z / sqrt 2)`` (half-normal) or ``exp(-z^2 / 2)`` (Rayleigh envelope)."""
    q = min(1.0, p_fa / max(n_lags, 1))
    if detector == "envelope":
        return math.sqrt(-2.0 * math.log(q))
    lo, hi = 0.0, 40.0
    for _ in range(200):  # erfc decreases
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if math.erfc(mid / math.sqrt(2.0)) > q else (lo, mid)
    return 0.5 * (lo + hi)


def cfar_factor(detector: str, n_lags: int, rms_bandwidth: float, p_fa: float) -> tuple[float, float]:
    """(threshold / median of the noise-only detector output, equivalent independent cells).

    ``z`` is the lower of two levels that each keep ``P(any noise detection) <= p_fa``: Rice's
    upcrossing bound (:func:`threshold_sigma`, tight for a smooth output: the envelope, or ``|r|``
    sampled finely) and the union bound over the output samples (:func:`union_threshold_sigma`,
    tight when the samples are nearly independent: ``|r|`` at a few samples per carrier cycle, where
    it is below the envelope between the carrier's peaks). The cells are those of the bound used.
    """
    z_rice = threshold_sigma(n_lags, rms_bandwidth, p_fa)
    z_union = union_threshold_sigma(n_lags, p_fa, detector)
    if z_union < z_rice:
        return z_union / median_over_sigma(detector), float(n_lags)
    return z_rice / median_over_sigma(detector), n_lags * math.sqrt(2 * math.pi) * rms_bandwidth * z_rice


@partial(jax.jit, static_argnames=("detector", "max_candidates", "floor_stride"))
def _block(buf, template, n_valid, factor, fixed_floor, *, detector, max_candidates, floor_stride):
    """Detector output of one block's buffer (lags s - 1 .. s + L), its floor and candidates.

    Returns: (floor, threshold, n_candidates, idx [K] (1..L, lag = s - 1 + idx), is_candidate [K],
    left, mid, right [K], max |buf|).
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
    return floor, thr, count, idx, jnp.isfinite(score), out[idx - 1], out[idx], out[idx + 1], jnp.max(jnp.abs(buf))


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
    if st.threshold_db is not None:
        factor, n_cells = 10.0 ** (st.threshold_db / 20.0), float("nan")
    else:
        factor, n_cells = cfar_factor(st.detector, n_samples, noise_rms_bandwidth(x), st.p_fa)
    tj = jnp.asarray(x, dtype)
    n_blocks = -(-n_samples // L)
    floors, thrs = np.zeros(n_blocks), np.zeros(n_blocks)
    cand_idx, cand_amp, cand_delta = [], [], []
    state = {"overflow": 0, "prev_floor": 0.0, "peak": 0.0, "n_cand": 0}

    def dispatch(k):
        s = k * L
        lo, hi = s - 1, s - 1 + n_buf
        seg = np.asarray(read(max(lo, 0), min(hi, n_samples)), dtype=dtype)
        buf = np.zeros(n_buf, dtype)
        buf[max(0, -lo):max(0, -lo) + seg.size] = seg
        n_valid = min(L, n_samples - s)
        # a short last block estimates its floor badly: it keeps the previous block's (known by then:
        # the last block is dispatched after the one before it was collected)
        fixed = state["prev_floor"] if (n_valid < L // 4 and k > 0) else 0.0
        return _block(jnp.asarray(buf), tj, n_valid, jnp.asarray(factor, dtype), jnp.asarray(fixed, dtype),
                      detector=st.detector, max_candidates=st.max_candidates, floor_stride=st.floor_stride)

    def collect(k, res):
        floor, thr, count, idx, good, yl, ym, yr, peak = res
        floors[k], thrs[k] = float(floor), float(thr)
        state["prev_floor"] = floors[k]
        state["peak"] = max(state["peak"], float(peak))
        count = int(count)
        if count > st.max_candidates:
            state["overflow"] += 1
        if count:
            good = np.asarray(good)  # top_k pads with non-candidates
            delta, amp = _refine(np.asarray(yl, np.float64)[good], np.asarray(ym, np.float64)[good],
                                 np.asarray(yr, np.float64)[good])
            cand_idx.append(k * L - 1 + np.asarray(idx)[good])
            cand_amp.append(amp)
            cand_delta.append(delta)
            state["n_cand"] += int(good.sum())
        if progress is not None:
            progress(min((k + 1) * L, n_samples), n_samples, state["n_cand"])

    # one block in flight while the next is read (JAX dispatches asynchronously)
    pending = None
    for k in range(n_blocks):
        if k == n_blocks - 1 and pending is not None:
            collect(k - 1, pending)  # the last block may need the previous floor
            pending = None
        res = dispatch(k)
        if pending is not None:
            collect(k - 1, pending)
        pending = res
    collect(n_blocks - 1, pending)
    overflow = state["overflow"]
    if cand_idx:
        idx = np.concatenate(cand_idx)
        amp = np.concatenate(cand_amp)
        delta = np.concatenate(cand_delta)
    else:
        idx = np.zeros(0, np.int64)
        amp = delta = np.zeros(0)
    keep = _suppress(idx, amp, st.min_separation)
    arrivals = [Arrival(float(idx[i] + delta[i]), float(amp[i])) for i in keep]
    return StreamResult(group_repetitions(arrivals, st.group_gap), floors, thrs, factor=float(factor), n_cells=float(n_cells),
                        n_lags=int(n_samples), overflow_blocks=overflow, settings=st, peak_abs=state["peak"])


def _refine(yl, ym, yr):
    """:func:`acoustix.signals.peaks.parabolic_refine` in numpy (a few values per block: no dispatch)."""
    den = yl - 2.0 * ym + yr
    safe = np.where(den == 0, 1.0, den)
    delta = np.clip(np.where(den < 0, 0.5 * (yl - yr) / safe, 0.0), -0.5, 0.5)
    return delta, ym - 0.25 * (yl - yr) * delta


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

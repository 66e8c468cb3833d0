"""Peak picking on a matched-filter envelope: noise-floor threshold, minimum separation, sub-sample
refinement. Returns delays and amplitudes per peak (the arrivals a localiser consumes).

Procedure, per signal (vmapped over leading axes, jitted, fixed output size ``max_peaks``):

1. **Noise floor**: the median of the envelope (exact; by bisection, see :func:`noise_floor`). For a noise-only envelope (Rayleigh distributed)
   the median is ``sigma sqrt(2 ln 2) = 1.18 sigma``; with a strong signal the median is still set
   by the background (noise plus code sidelobes) because peaks are few. The threshold is
   ``floor * 10^(threshold_db / 20)``.
2. **Candidates**: local maxima (``e[n] > e[n-1]`` and ``e[n] >= e[n+1]``) above the threshold.
3. **Minimum separation**: greedy non-maximum suppression -- take the largest candidate, drop every
   candidate within ``min_separation`` samples of it, repeat (``max_peaks`` times at most).
4. **Sub-sample refinement**: a parabola through the peak sample and its two neighbours; the vertex
   gives the fractional index ``n + delta`` (``|delta| <= 0.5``) and the refined amplitude.

Peaks come out sorted by index (time); unused slots have ``valid = False``, index ``nan`` and
amplitude 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Peaks:
    """Detected peaks; all arrays [..., max_peaks], sorted by index, invalid slots last."""

    index: jnp.ndarray      # fractional sample index (lag), nan where invalid
    amplitude: jnp.ndarray  # refined envelope value at the peak, 0 where invalid
    valid: jnp.ndarray      # bool
    floor: jnp.ndarray      # [...] the noise-floor estimate used
    threshold: jnp.ndarray  # [...] the absolute threshold used

    def delay_s(self, sample_rate_hz: float, lag0: float = 0.0) -> jnp.ndarray:
        """Peak positions in seconds: ``(index - lag0) / fs`` (``lag0`` = index of zero lag)."""
        return (self.index - lag0) / sample_rate_hz


def noise_floor(env: jnp.ndarray) -> jnp.ndarray:
    """Median of the envelope over the last axis (exact, as ``jnp.median``). Returns: floor [...].

    Computed by bisection on the value (counting passes) and the order statistics recovered exactly
    from the final bracket: XLA's CPU sort, which ``jnp.median`` uses, is ~10x slower."""
    flat = env.reshape((-1, env.shape[-1]))
    return jax.lax.map(_median_1d, flat).reshape(env.shape[:-1])


def _median_1d(v):
    n = v.shape[-1]
    k_lo, k_hi = (n - 1) // 2, n // 2          # the two middle order statistics (equal for odd n)
    lo, hi = jnp.min(v), jnp.max(v)
    c_lo = jnp.sum(v <= lo)
    cap = 64 if v.dtype == jnp.float64 else 32

    # bisect until the bracket (lo, hi] holds one sample (~log2(n) passes), or the cap (ties)
    def cond(c):
        it, lo, hi, c_lo, c_hi = c
        return (it < cap) & (c_hi - c_lo > 1) & (c_lo < k_lo + 1)

    def step(c):
        it, lo, hi, c_lo, c_hi = c
        mid = 0.5 * (lo + hi)
        cm = jnp.sum(v <= mid)
        up = cm >= k_lo + 1
        return it + 1, jnp.where(up, lo, mid), jnp.where(up, mid, hi), jnp.where(up, c_lo, cm), jnp.where(up, cm, c_hi)

    _, lo, hi, c_lo, _ = jax.lax.while_loop(cond, step, (0, lo, hi, c_lo, jnp.asarray(n, c_lo.dtype)))
    # the k_lo-th value: the smallest sample in (lo, hi] (or the minimum when it has that rank already)
    a = jnp.where(c_lo >= k_lo + 1, lo, jnp.min(jnp.where((v > lo) & (v <= hi), v, jnp.inf)))
    b = jnp.where(jnp.sum(v <= a) >= k_hi + 1, a, jnp.min(jnp.where(v > a, v, jnp.inf)))
    return 0.5 * (a + b)


def parabolic_refine(y_left, y_mid, y_right):
    """Vertex of the parabola through (-1, y_left), (0, y_mid), (1, y_right).

    Returns: (delta, y_vertex); ``delta`` clipped to [-0.5, 0.5] (0 for a flat triple).
    """
    den = y_left - 2.0 * y_mid + y_right
    safe = jnp.where(den == 0, 1.0, den)
    delta = jnp.where(den < 0, 0.5 * (y_left - y_right) / safe, 0.0)
    delta = jnp.clip(delta, -0.5, 0.5)
    peak = y_mid - 0.25 * (y_left - y_right) * delta
    return delta, peak


def _pick_one(env, threshold, max_peaks, min_separation):
    n = env.shape[-1]
    left = jnp.concatenate([jnp.full((1,), -jnp.inf, env.dtype), env[:-1]])
    right = jnp.concatenate([env[1:], jnp.full((1,), -jnp.inf, env.dtype)])
    is_peak = (env > left) & (env >= right) & (env >= threshold)
    score = jnp.where(is_peak, env, -jnp.inf)
    # Greedy NMS on a two-level layout: rows of B >= 2 min_separation + 2 samples and each row's
    # maximum, so a pick costs O(n / B + B) (argmax of the row maxima, then inside the row) and a
    # suppression touches at most two rows: the same picks as argmax/where over all n samples.
    B = 1 << max(1, (2 * min_separation + 1).bit_length())
    n_rows = -(-n // B)
    S = jnp.pad(score, (0, n_rows * B - n), constant_values=-jnp.inf).reshape(n_rows, B)
    row_max = jnp.max(S, axis=1)
    lane = jnp.arange(B)

    def suppress(S, row_max, r, k):
        row = jax.lax.dynamic_index_in_dim(S, r, keepdims=False)
        row = jnp.where(jnp.abs(r * B + lane - k) <= min_separation, -jnp.inf, row)
        return jax.lax.dynamic_update_index_in_dim(S, row, r, 0), row_max.at[r].set(jnp.max(row))

    def body(carry):
        i, S, row_max, idx, ok, _ = carry
        r = jnp.argmax(row_max)
        good = jnp.isfinite(row_max[r])
        k = r * B + jnp.argmax(jax.lax.dynamic_index_in_dim(S, r, keepdims=False))
        idx = idx.at[i].set(k.astype(jnp.int32))
        ok = ok.at[i].set(good)
        r_lo = jnp.clip((k - min_separation) // B, 0, n_rows - 1)
        r_hi = jnp.clip((k + min_separation) // B, 0, n_rows - 1)
        S, row_max = suppress(S, row_max, r_lo, k)
        S, row_max = suppress(S, row_max, r_hi, k)
        return i + 1, S, row_max, idx, ok, good

    idx0 = jnp.zeros((max_peaks,), jnp.int32)
    ok0 = jnp.zeros((max_peaks,), bool)
    # stops at the first empty pick (no candidate left): the later slots would all be invalid
    _, _, _, idx, ok, _ = jax.lax.while_loop(lambda c: (c[0] < max_peaks) & c[5], body,
                                             (0, S, row_max, idx0, ok0, jnp.array(True)))
    yl = env[jnp.clip(idx - 1, 0, n - 1)]
    ym = env[idx]
    yr = env[jnp.clip(idx + 1, 0, n - 1)]
    interior = (idx > 0) & (idx < n - 1)
    delta, amp = parabolic_refine(yl, ym, yr)
    delta = jnp.where(interior, delta, 0.0)
    amp = jnp.where(interior, amp, ym)
    index = jnp.where(ok, idx + delta, jnp.nan)
    amp = jnp.where(ok, amp, 0.0)
    order = jnp.argsort(jnp.where(ok, index, jnp.inf))
    return index[order], amp[order], ok[order]


@partial(jax.jit, static_argnames=("max_peaks", "min_separation"))
def pick_peaks(env: jnp.ndarray, *, threshold_db: float = 12.0, max_peaks: int = 16, min_separation: int = 50,
               absolute_threshold=None) -> Peaks:
    """Peaks of envelope(s) ``env`` [..., n] (see the module docstring).

    Args:
        threshold_db: threshold above the median noise floor (dB, amplitude: 20 log10).
        max_peaks: most peaks returned per signal (static).
        min_separation: peaks closer than this many samples to a stronger one are dropped (static).
        absolute_threshold: if given ([...] or scalar), used instead of the floor-relative one.

    Returns: :class:`Peaks`.
    """
    floor = noise_floor(env)
    thr = floor * 10.0 ** (threshold_db / 20.0) if absolute_threshold is None else jnp.broadcast_to(
        jnp.asarray(absolute_threshold, env.dtype), floor.shape)
    flat_env = env.reshape((-1, env.shape[-1]))
    flat_thr = thr.reshape((-1,))
    # rows one after another (lax.map): the in-place row updates of the NMS stay in place (a vmapped
    # dynamic update is a scatter that copies the whole array per pick)
    index, amp, ok = jax.lax.map(lambda a: _pick_one(a[0], a[1], max_peaks, min_separation), (flat_env, flat_thr))
    lead = env.shape[:-1]
    return Peaks(index.reshape(lead + (max_peaks,)), amp.reshape(lead + (max_peaks,)),
                 ok.reshape(lead + (max_peaks,)), floor, thr)

"""Matched filtering: batched FFT cross-correlation of received signals with a template, and its
envelope through the analytic signal (thesis sec. 2.2.5: time of flight from correlation peaks).

Definition (lag ``l`` in samples; a copy of the template delayed by ``d`` samples peaks at ``l = d``)::

    r[..., l] = sum_n y[..., n + l] x[n] / sum_n x[n]^2      (y = 0 outside the recording)

normalised by the template energy, so a unit-amplitude copy peaks at 1. Three lag ranges:

* ``lags="causal"``: ``l = 0 .. n_y - 1`` (delays inside the recording);
* ``lags="full"``: ``l = -(n_x - 1) .. n_y - 1`` (index ``i`` is lag ``i - (n_x - 1)``; the thesis's
  sec. 5 indexing, with a zero-delay copy at sample ``n_x``, is this index plus one);
* ``lags="valid"``: ``l = 0 .. n_y - n_x`` (the template lies wholly inside the block: what a
  streaming receiver uses, feeding blocks that overlap by ``n_x - 1`` samples -- overlap-save).

The envelope is ``|r_a|`` with ``r_a = r + j H{r}`` the analytic correlation, computed from the same
cross-spectrum as ``r`` (negative frequencies removed before the one inverse FFT; no second forward
FFT). For a carrier-modulated signal it is the smooth curve through the correlation's carrier-rate
oscillation; its peaks do not depend on the (unknown) carrier phase of a complex arrival amplitude.
Zero padding makes it the Hilbert transform of the *aperiodic* correlation sampled on the FFT grid
(``scipy.signal.hilbert`` of the zero-padded circular correlation).

How it is computed (all inside one jitted program per shape; leading axes of ``received`` are batch
axes):

* **FFT sizes** are 5-smooth (``2^a 3^b 5^c``, :func:`~acoustix.signals.channel.next_fast_len`).
  A signal much longer than the template is cut into overlapping frames (**overlap-save**): frames of
  ``n_fft`` samples hopping by ``n_fft - n_x + 1``, each giving ``n_fft - n_x + 1`` clean lags; the
  frame size minimises ``n_frames * n_fft * log2(n_fft)`` (:func:`plan`).
* The **template spectrum** (conjugated, energy-normalised; the analytic weighting folded in for the
  envelope) is computed once per call and reused for every signal and frame.
* **Two real signals per complex FFT**: for the real correlation, ``y1 + j y2`` is transformed,
  multiplied by the template's (Hermitian) spectrum and inverted; the real and imaginary parts are
  the two correlations (linearity, real template). For the envelope the forward transform is shared
  the same way and the two half spectra are separated by conjugate symmetry.
* **Blocks sized from a memory budget**: ``lax.map`` walks the batch in blocks whose FFT buffers take
  about ``block_bytes`` (a few MiB: they stay in cache), so the working memory beyond the input and
  the output is flat in the batch size. float32 input runs in complex64 throughout.
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.parallel import devices_for, map_over_devices
from acoustix.signals.channel import next_fast_len

__all__ = ["LAGS", "Plan", "plan", "correlate", "analytic_correlate", "envelope", "n_lags", "first_lag"]

LAGS = ("causal", "full", "valid")

#: default working-memory budget of one block of FFTs (bytes): small enough to stay in the core's
#: cache. Long FFTs then go one pair per loop step, which measured fastest (the loop's overhead is
#: small beside an FFT of 2^14 points; a larger block spills to memory between the passes)
DEFAULT_BLOCK_BYTES = 1 << 20


@dataclasses.dataclass(frozen=True)
class Plan:
    """How one correlation is computed (all static integers).

    ``n_out`` lags starting at lag ``first_lag``; ``n_frames`` frames of ``n_fft`` samples hopping by
    ``hop`` (``n_frames == 1``: one FFT per signal, no framing).
    """

    n_fft: int
    hop: int
    n_frames: int
    n_out: int
    first_lag: int


def n_lags(n_y: int, n_x: int, lags: str) -> int:
    """Number of output lags for ``lags`` (see the module docstring)."""
    if lags == "causal":
        return n_y
    if lags == "full":
        return n_y + n_x - 1
    if lags == "valid":
        if n_y < n_x:
            raise ValueError(f"lags='valid' needs the signal ({n_y} samples) at least as long as the template ({n_x})")
        return n_y - n_x + 1
    raise ValueError(f"lags: expected one of {LAGS}, got {lags!r}")


def first_lag(n_x: int, lags: str) -> int:
    """Lag (samples) of output index 0: ``-(n_x - 1)`` for ``"full"``, else 0."""
    return -(n_x - 1) if lags == "full" else 0


def _cost(n_frames: int, n_fft: int) -> float:
    return n_frames * n_fft * math.log2(max(n_fft, 2))


def plan(n_y: int, n_x: int, lags: str = "causal") -> Plan:
    """FFT size and framing for ``n_y``-sample signals against an ``n_x``-sample template.

    One FFT of ``next_fast_len(span)`` (``span``: the samples the output lags touch) unless
    overlap-save frames of a smaller fast size cost less (``n_frames n_fft log2 n_fft``).
    """
    n_out = n_lags(n_y, n_x, lags)
    span = n_out + n_x - 1 if lags != "valid" else n_y
    best = Plan(next_fast_len(span), next_fast_len(span) - n_x + 1, 1, n_out, first_lag(n_x, lags))
    if lags == "full":
        # one frame reads the negative lags from the wrapped end of the circular correlation
        best = dataclasses.replace(best, n_fft=next_fast_len(n_y + n_x - 1))
    single = best.n_fft
    best_cost = _cost(1, single) * 1.05  # framing has overheads: prefer one FFT when close
    for k in (2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128):
        n_fft = next_fast_len(k * n_x)
        if n_fft >= single:
            break
        hop = n_fft - n_x + 1
        n_frames = -(-n_out // hop)
        n_frames += n_frames % 2  # frames go two per complex FFT
        if _cost(n_frames, n_fft) < best_cost:
            best, best_cost = Plan(n_fft, hop, n_frames, n_out, first_lag(n_x, lags)), _cost(n_frames, n_fft)
    return best


def _spectra(template, n_fft: int, dtype):
    """Conjugate template spectrum over all ``n_fft`` bins, energy-normalised. Returns [n_fft] complex."""
    x = template.astype(dtype)
    return jnp.conj(jnp.fft.fft(x, n=n_fft)) / jnp.sum(x * x)


def _analytic_weights(n_fft: int) -> np.ndarray:
    """Analytic-signal weights of the ``n_fft // 2 + 1`` non-negative bins (DC and Nyquist 1, others 2)."""
    w = np.full(n_fft // 2 + 1, 2.0)
    w[0] = 1.0
    if n_fft % 2 == 0:
        w[-1] = 1.0
    return w


def _run(received, template, lags: str, block_bytes: int, analytic: bool, magnitude: bool = False):
    n_y, n_x = received.shape[-1], template.shape[-1]
    p = plan(n_y, n_x, lags)
    real_dtype = jnp.result_type(received.dtype, jnp.float32)
    if not jnp.issubdtype(real_dtype, jnp.floating):
        real_dtype = jnp.float32
    received = received.astype(real_dtype)
    cbytes = 16 if real_dtype == jnp.float64 else 8
    lead = received.shape[:-1]
    flat = received.reshape((-1, n_y))
    b = flat.shape[0]
    n_fft = p.n_fft
    Xc = _spectra(template, n_fft, real_dtype)
    if analytic:
        n_half = n_fft // 2 + 1
        Xk = Xc[:n_half] * jnp.asarray(_analytic_weights(n_fft), real_dtype)
        body_op = partial(_analytic_pair_body, n_fft=n_fft)
        if magnitude:  # the envelope per block: the complex result is never held whole
            body_op = partial(_abs_of, body_op)
    else:
        Xk = Xc
        body_op = _real_pair_body
    # FFT buffers of one pair of frames: a few complex [n_fft] arrays
    pairs_per_block = max(1, block_bytes // (4 * 2 * n_fft * cbytes))

    if p.n_frames == 1 and lags != "full" and b % 2 == 0:
        # blocks of pairs written into one preallocated output (in place in the loop): no stacked
        # copy of the result, so the memory beyond input and output is one block's
        n_keep, n_pairs = p.n_out, b // 2
        c = min(pairs_per_block, n_pairs)
        steps, rem = divmod(n_pairs, c)
        out_dtype = (jnp.complex128 if real_dtype == jnp.float64 else jnp.complex64) if analytic and not magnitude \
            else real_dtype

        def pairs_at(start, count):
            z = jax.lax.dynamic_slice_in_dim(flat, 2 * start, 2 * count, axis=0).reshape(count, 2, n_y)
            return jax.vmap(lambda zz: body_op(zz, Xk, n_keep))(z).reshape(2 * count, n_keep)

        def step(i, out):
            return jax.lax.dynamic_update_slice_in_dim(out, pairs_at(i * c, c), 2 * i * c, axis=0)

        out = jax.lax.fori_loop(0, steps, step, jnp.zeros((b, n_keep), out_dtype))
        if rem:
            out = jax.lax.dynamic_update_slice_in_dim(out, pairs_at(steps * c, rem), 2 * steps * c, axis=0)
    elif p.n_frames == 1:
        n_keep = p.n_out if lags != "full" else n_y
        if b % 2:
            flat = jnp.concatenate([flat, jnp.zeros((1, n_y), flat.dtype)])
        pairs = flat.reshape((-1, 2, n_y))

        def body(z):
            return body_op(z, Xk, n_keep if lags != "full" else n_fft)

        out = jax.lax.map(body, pairs, batch_size=min(pairs_per_block, pairs.shape[0]))
        out = out.reshape((-1,) + out.shape[2:])
        if lags == "full":
            # negative lags wrap to the end of the circular correlation
            out = jnp.concatenate([out[:, n_fft - (n_x - 1):], out[:, :n_y]], axis=-1)
        out = out[:b]
    else:
        hop, nf = p.hop, p.n_frames
        front = n_x - 1 if lags == "full" else 0
        n_ext = (nf - 1) * hop + n_fft
        ext = jnp.pad(flat, ((0, 0), (front, n_ext - front - n_y)))
        starts = np.arange(0, nf, 2) * hop  # two consecutive frames per item
        rows = np.repeat(np.arange(b), len(starts))
        cols = np.tile(starts, b)

        def body(rc):
            seg = jax.lax.dynamic_slice(ext, (rc[0], rc[1]), (1, hop + n_fft))[0]
            z = jnp.stack([seg[:n_fft], seg[hop:hop + n_fft]])
            return body_op(z, Xk, hop)

        idx = jnp.asarray(np.stack([rows, cols], axis=1), jnp.int32)
        out = jax.lax.map(body, idx, batch_size=min(pairs_per_block, idx.shape[0]))
        out = out.reshape((b, nf * hop))[:, :p.n_out]
    return out.reshape(lead + out.shape[1:])


def _abs_of(fn, *args, **kwargs):
    return jnp.abs(fn(*args, **kwargs))


def _real_pair_body(z, Xc, n_keep):
    """Correlations [2, n_keep] of the two real frames packed in ``z`` [2, n] (zero-padded to n_fft)."""
    n_fft = Xc.shape[-1]
    r = jnp.fft.ifft(jnp.fft.fft(z[0] + 1j * z[1], n=n_fft) * Xc)
    return jnp.stack([r.real[:n_keep], r.imag[:n_keep]])


def _analytic_pair_body(z, Xw, n_keep, *, n_fft):
    """Analytic correlations [2, n_keep] of the two real frames in ``z`` [2, n]; ``Xw``
    [n_fft // 2 + 1] is the conjugate template half spectrum times the analytic weights."""
    n_half = Xw.shape[-1]
    Z = jnp.fft.fft(z[0] + 1j * z[1], n=n_fft)
    # conj(Z[(n_fft - k) mod n_fft]) for k = 0 .. n_half - 1
    Zr = jnp.conj(jnp.concatenate([Z[:1], Z[:n_fft - n_half:-1]]))
    Zh = Z[:n_half]
    Y = jnp.stack([(Zh + Zr) * 0.5, (Zh - Zr) * -0.5j]) * Xw
    r = jnp.fft.ifft(jnp.pad(Y, ((0, 0), (0, n_fft - n_half))), axis=-1)
    return r[:, :n_keep]


def _over_devices(fn, received: jnp.ndarray, devices: int) -> jnp.ndarray:
    """``fn(received)`` with the batch rows split evenly over ``devices`` local JAX devices (each
    device correlates its share: on a CPU started with several host devices, one core each; see
    :mod:`acoustix.parallel`). One device, or a single signal: ``fn(received)`` itself. Shares are an
    even number of rows (signals are transformed in pairs), the last padded with zero rows."""

    n_y = received.shape[-1]
    lead = received.shape[:-1]
    flat = received.reshape((-1, n_y))
    b = flat.shape[0]
    n_dev = devices_for(b, devices) if devices > 1 and received.ndim > 1 else 1
    if n_dev == 1:
        return fn(received)
    per = -(-b // n_dev)
    per += per % 2
    shares = jnp.pad(flat, ((0, per * n_dev - b), (0, 0))).reshape(n_dev, per, n_y)
    out = map_over_devices(fn, shares, n_dev)
    out = out.reshape((n_dev * per,) + out.shape[2:])[:b]
    return out.reshape(lead + out.shape[1:])


@partial(jax.jit, static_argnames=("lags", "block_bytes", "devices"))
def correlate(received: jnp.ndarray, template: jnp.ndarray, lags: str = "causal",
              block_bytes: int = DEFAULT_BLOCK_BYTES, devices: int = 1) -> jnp.ndarray:
    """Normalised cross-correlation (real), see the module docstring.

    Args:
        received: y [..., n_y] real (float32 stays float32).
        template: x [n_x] real.
        lags: "causal", "full" or "valid" (static).
        block_bytes: FFT working memory per block (static; a tuning knob, the result does not depend on it).
        devices: split the batch over this many local JAX devices (static; default 1). On a CPU, JAX
            must be started with several host devices (:func:`acoustix.parallel.request_host_devices`);
            results equal the one-device ones to rounding (signals are paired differently).

    Returns: r [..., n_lags(n_y, n_x, lags)].
    """
    return _over_devices(lambda y: _run(y, template, lags, block_bytes, analytic=False), received, devices)


@partial(jax.jit, static_argnames=("lags", "block_bytes", "devices"))
def analytic_correlate(received: jnp.ndarray, template: jnp.ndarray, lags: str = "causal",
                       block_bytes: int = DEFAULT_BLOCK_BYTES, devices: int = 1) -> jnp.ndarray:
    """Complex analytic correlation ``r + j H{r}``: ``.real`` is :func:`correlate`, ``abs`` the envelope
    (arguments as :func:`correlate`).

    Returns: r_a [..., n_lags] complex (complex64 for float32 input).
    """
    return _over_devices(lambda y: _run(y, template, lags, block_bytes, analytic=True), received, devices)


@partial(jax.jit, static_argnames=("lags", "block_bytes", "devices"))
def envelope(received: jnp.ndarray, template: jnp.ndarray, lags: str = "causal",
             block_bytes: int = DEFAULT_BLOCK_BYTES, devices: int = 1) -> jnp.ndarray:
    """Envelope of the matched-filter output, ``|analytic_correlate|`` (arguments as :func:`correlate`).

    Returns: env [..., n_lags] real, >= 0.
    """
    return _over_devices(lambda y: _run(y, template, lags, block_bytes, analytic=True, magnitude=True), received, devices)

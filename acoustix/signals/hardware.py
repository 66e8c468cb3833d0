"""Hardware-exact model of the FPGA transmitter's output, one value per clock cycle.

This is the contract between the Python reference and the Verilog transmitter (``hdl/``): the HDL
tests compare the simulated output pin with :func:`hardware_waveform` cycle by cycle and edge by edge
(:func:`transition_cycles`). The thesis's modulators (sec. 4.2) divide the board clock into a 20 kHz
and a 25 kHz square wave and multiplex them: BFSK selects 25 kHz for a 1 and 20 kHz for a 0; BPSK
selects the 25 kHz clock for a 1 and its inverse (180 degrees) for a 0.

The model
---------
* Clock ``clock_hz`` (default 3 300 000 Hz, the iCEblink40HX1K oscillator; the thesis measured 3 MHz
  on a scope, sec. 4.2). Cycle ``c`` spans ``[c, c+1) / clock_hz`` seconds after the start of
  transmission (cycle 0).
* A carrier of frequency ``f`` is a whole-period counter of ``P = round(clock_hz / f)`` cycles
  (exact when the ratio is an integer: 3.3 MHz gives P = 132 for 25 kHz and 165 for 20 kHz, i.e.
  25 000.0 Hz and 20 000.0 Hz; 3 MHz gives 120 and 150). The carrier is **high (1) for the first
  ``P // 2`` cycles of each period and low (0) for the rest** (165 -> 82 high, 83 low). All carrier
  counters are reset at cycle 0 and then **free-run**: they are never restarted at chip boundaries.
  So ``carrier[c] = (c mod P) < P // 2``.
* Chip ``k`` occupies cycles ``[k S, (k+1) S)`` with ``S = symbol_cycles``, default
  ``round(symbol_s * clock_hz)`` = 330 for 100 us at 3.3 MHz. The symbol timer starts at cycle 0 with
  the carriers, so it is aligned to them.
* BPSK: ``out[c] = carrier_one[c]`` when the chip is 1, ``1 - carrier_one[c]`` when it is 0.
  BFSK: ``out[c] = carrier_one[c]`` when the chip is 1, ``carrier_zero[c]`` when it is 0.
  (``freq_one_hz`` = 25 kHz and ``freq_zero_hz`` = 20 kHz by default.)
* The real FPGA registers its output (one clock of latency); that fixed latency is the HDL side's.

The 100 us symbol holds 2.5 periods of 25 kHz
----------------------------------------------
``S = 330 = 2.5 * 132`` (and ``300 = 2.5 * 120`` at 3 MHz), so chip boundaries fall alternately at
25 kHz carrier phase 0 (even k) and 180 degrees (odd k), always on a carrier edge (``330 mod 66 = 0``).
What the waveform does:

* where two adjacent chips are equal the output is just the free-running carrier, with the
  carrier's own edge at the boundary;
* where they differ (BPSK) the inversion cancels the carrier's edge at the boundary: the output holds
  its level for ``P`` = 132 cycles (a merged half-period pair, high or low) and then goes on inverted.
  There is never a glitch or a pulse shorter than ``P // 2``;
* the *phase* of a "1" chip relative to its own start is 0 for even k and 180 degrees for odd k, so
  the waveform is **not** a concatenation of identical per-chip waveforms. A receiver template made
  of per-chip restarted sinusoids (``sin(2 pi f (t - k T))``) would be wrong by 180 degrees on every
  odd chip. The template must be this model itself -- or, ideally, free-running carriers
  ``sin(2 pi f t)`` with the global time ``t`` (see :mod:`acoustix.signals.modulation`) -- for the
  whole chip sequence.
* BFSK at 3.3 MHz: 330 = 2 * 165 cycles of 20 kHz, so the 20 kHz carrier is at phase 0 at every
  boundary, while the 25 kHz one alternates as above. Switching between two free-running
  oscillators is *not* continuous-phase FSK: a boundary may produce a merged or a shortened
  half-period (down to the overlap of the two carriers' levels).

Everything here is NumPy on integers (exact, no tracing): it is a reference model, small (a 10 ms
signal is 33 000 cycles) and used at the edges (tests, templates, HDL checks).
"""

from __future__ import annotations

from fractions import Fraction
from typing import Sequence

import numpy as np

from acoustix.errors import AcoustixError

DEFAULT_CLOCK_HZ = 3_300_000
THESIS_MEASURED_CLOCK_HZ = 3_000_000
DEFAULT_FREQ_ONE_HZ = 25_000.0
DEFAULT_FREQ_ZERO_HZ = 20_000.0
DEFAULT_SYMBOL_S = 100e-6
SCHEMES = ("bpsk", "bfsk")


def carrier_period_cycles(freq_hz: float, clock_hz: float = DEFAULT_CLOCK_HZ) -> int:
    """``P = round(clock_hz / freq_hz)``: clock cycles per carrier period (at least 2)."""
    if not (freq_hz > 0 and clock_hz > 0):
        raise AcoustixError(f"carrier: expected freq_hz > 0 and clock_hz > 0, got {freq_hz} and {clock_hz}")
    p = int(round(clock_hz / freq_hz))
    if p < 2:
        raise AcoustixError(f"carrier: {freq_hz} Hz needs at least 2 clock cycles per period at {clock_hz} Hz")
    return p


def carrier_freq_hz(freq_hz: float, clock_hz: float = DEFAULT_CLOCK_HZ) -> float:
    """The frequency the divider actually makes: ``clock_hz / P``."""
    return clock_hz / carrier_period_cycles(freq_hz, clock_hz)


def symbol_cycles_for(symbol_s: float = DEFAULT_SYMBOL_S, clock_hz: float = DEFAULT_CLOCK_HZ) -> int:
    """``S = round(symbol_s * clock_hz)``: clock cycles per chip (at least 1)."""
    s = int(round(symbol_s * clock_hz))
    if s < 1:
        raise AcoustixError(f"symbol: {symbol_s} s is shorter than one clock cycle at {clock_hz} Hz")
    return s


def carrier_cycles(n_cycles: int, freq_hz: float, clock_hz: float = DEFAULT_CLOCK_HZ) -> np.ndarray:
    """The free-running square carrier, reset at cycle 0: ``(c mod P) < P // 2``.

    Returns: levels [n_cycles] uint8.
    """
    p = carrier_period_cycles(freq_hz, clock_hz)
    return ((np.arange(n_cycles) % p) < p // 2).astype(np.uint8)


def _check_chips(chips) -> np.ndarray:
    c = np.asarray(chips)
    if c.ndim != 1 or c.size == 0:
        raise AcoustixError(f"chips: expected a non-empty 1-D sequence of 0/1, got shape {c.shape}")
    if not np.all((c == 0) | (c == 1)):
        raise AcoustixError("chips: expected only 0 and 1")
    return c.astype(np.uint8)


def hardware_waveform(
    chips: Sequence[int] | np.ndarray,
    scheme: str = "bpsk",
    *,
    freq_one_hz: float = DEFAULT_FREQ_ONE_HZ,
    freq_zero_hz: float = DEFAULT_FREQ_ZERO_HZ,
    clock_hz: float = DEFAULT_CLOCK_HZ,
    symbol_cycles: int | None = None,
    symbol_s: float = DEFAULT_SYMBOL_S,
) -> np.ndarray:
    """The transmitter's output pin, one value per clock cycle (see the module docstring).

    Args:
        chips: code chips [n_chips] in {0, 1}.
        scheme: ``"bpsk"`` or ``"bfsk"``.
        freq_one_hz: carrier for a 1 (and the BPSK carrier).
        freq_zero_hz: BFSK carrier for a 0 (unused by BPSK).
        clock_hz: FPGA clock.
        symbol_cycles: cycles per chip; default ``round(symbol_s * clock_hz)``.

    Returns: out [n_chips * symbol_cycles] uint8 in {0, 1}; cycle ``c`` belongs to chip ``c // S``.
    """
    c = _check_chips(chips)
    s = symbol_cycles_for(symbol_s, clock_hz) if symbol_cycles is None else int(symbol_cycles)
    if s < 1:
        raise AcoustixError(f"symbol_cycles: expected >= 1, got {symbol_cycles}")
    n = c.size * s
    chip_at = np.repeat(c, s)
    one = carrier_cycles(n, freq_one_hz, clock_hz)
    if scheme == "bpsk":
        return np.where(chip_at == 1, one, 1 - one).astype(np.uint8)
    if scheme == "bfsk":
        zero = carrier_cycles(n, freq_zero_hz, clock_hz)
        return np.where(chip_at == 1, one, zero).astype(np.uint8)
    raise AcoustixError(f"scheme: expected one of {SCHEMES}, got {scheme!r}")


def transition_cycles(levels: np.ndarray) -> np.ndarray:
    """Cycles ``c >= 1`` where the output changes: ``levels[c] != levels[c-1]``.

    The level at cycle 0 is ``levels[0]``; with it the transitions reconstruct the waveform.

    Returns: cycles [n_transitions] int64, increasing.
    """
    x = np.asarray(levels).astype(np.int8)
    return (np.flatnonzero(np.diff(x)) + 1).astype(np.int64)


def transitions(levels: np.ndarray) -> list[tuple[int, int]]:
    """``[(cycle, new_level), ...]`` for every output change (rising: new_level 1, falling: 0)."""
    x = np.asarray(levels)
    return [(int(c), int(x[c])) for c in transition_cycles(x)]


def hardware_transitions(chips, scheme: str = "bpsk", **kwargs) -> tuple[int, np.ndarray]:
    """``(level at cycle 0, transition cycles)`` of :func:`hardware_waveform` -- what the HDL tests
    compare edge by edge (add the HDL's fixed output latency to the cycles)."""
    w = hardware_waveform(chips, scheme, **kwargs)
    return int(w[0]), transition_cycles(w)


def sample_levels(
    levels: np.ndarray,
    clock_hz: float,
    sample_rate_hz: float,
    *,
    method: str = "average",
) -> np.ndarray:
    """Sample a per-cycle 0/1 waveform at ``sample_rate_hz`` as a zero-mean +-1 signal.

    ``method="point"``: sample ``m`` is the level of the cycle containing ``t_m = m / fs`` (an ideal
    sampler, no anti-alias filter). ``method="average"``: sample ``m`` is the mean of the +-1 waveform
    over ``[t_m, t_m + 1/fs)`` (integrate-and-dump; a box anti-alias filter), computed exactly from
    the cumulative sum at fractional cycle positions. The sample grid is ``t_m = m / fs`` for
    ``m = 0 .. floor(n_cycles * fs / clock_hz) - 1`` (samples wholly inside the waveform).

    Returns: x [n_samples] float64 in [-1, 1].
    """
    lv = 2.0 * np.asarray(levels, dtype=np.float64) - 1.0
    n_cycles = lv.size
    if not (clock_hz > 0 and sample_rate_hz > 0):
        raise AcoustixError(f"sampling: expected clock_hz > 0 and sample_rate_hz > 0, got {clock_hz}, {sample_rate_hz}")
    ratio = Fraction(clock_hz).limit_denominator(10**9) / Fraction(sample_rate_hz).limit_denominator(10**9)
    n_samples = int(Fraction(n_cycles) / ratio)
    m = np.arange(n_samples + 1, dtype=np.int64)
    # Cycle position of each sample time, exact as a rational number num/den.
    num, den = ratio.numerator, ratio.denominator
    if method == "point":
        idx = (m[:-1] * num) // den
        return lv[idx]
    if method == "average":
        cum = np.concatenate([[0.0], np.cumsum(lv)])  # integral of the waveform up to each cycle edge
        whole = (m * num) // den
        frac = (m * num - whole * den) / den
        nxt = np.minimum(whole, n_cycles - 1)
        integral = cum[whole] + frac * lv[nxt] * (whole < n_cycles)
        return np.diff(integral) / float(ratio)
    raise AcoustixError(f"sampling method: expected 'point' or 'average', got {method!r}")


def hardware_signal(chips, scheme: str = "bpsk", sample_rate_hz: float = 1_000_000.0, *, method: str = "average",
                    **transmitter) -> np.ndarray:
    """:func:`hardware_waveform` sampled at ``sample_rate_hz`` (:func:`sample_levels`), +-1 valued.
    ``transmitter``: :func:`hardware_waveform`'s keyword arguments (``freq_one_hz``, ``freq_zero_hz``,
    ``clock_hz``, ``symbol_cycles``, ``symbol_s``).

    Returns: x [n_samples] float64.
    """
    w = hardware_waveform(chips, scheme, **transmitter)
    return sample_levels(w, transmitter.get("clock_hz", DEFAULT_CLOCK_HZ), sample_rate_hz, method=method)

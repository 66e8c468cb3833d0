"""Binary spreading codes: LFSR sequences, maximum-length sequences, Gold and Kasami codes, square pulse.

Everything here is the bit-exact reference the FPGA transmitter (``hdl/``) is checked against, so the
conventions are spelled out once and never change.

Polynomials
-----------
A feedback polynomial over GF(2) is written as its **taps**: the exponents of its non-constant terms,
highest first, with the constant term 1 implied. ``taps=(5, 2)`` is ``x^5 + x^2 + 1``;
``taps=(5, 4, 3, 2)`` is ``x^5 + x^4 + x^3 + x^2 + 1``. The degree ``n`` is ``max(taps)``. Tap order in
the tuple does not matter (it is sorted internally).

Which sequence a polynomial makes
---------------------------------
Both register conventions below produce, for ``p(x) = x^n + sum_{t in taps, t<n} x^t + 1``, output
chips ``a_k`` satisfying the linear recurrence whose *characteristic polynomial is p itself*
(Golomb, *Shift Register Sequences*, 1967, ch. III)::

    a_{k+n} = a_k XOR  XOR_{t in taps, t < n} a_{k+t}

so ``x^5 + x^2 + 1`` gives ``a_{k+5} = a_k ^ a_{k+2}``. (Some tables, e.g. Xilinx XAPP052, number the
stages so that the same tap list gives the *reciprocal* polynomial, i.e. the time-reversed sequence;
with this module's convention the tap list is the polynomial as written.)

Fibonacci (many-to-one) register -- what the FPGA implements
-------------------------------------------------------------
Stages ``s[0] .. s[n-1]``. Each clock:

1. the output chip is ``s[0]``;
2. the feedback bit is ``f = s[0] XOR s[t1] XOR s[t2] ...`` over the taps ``t < n``
   (the term ``x^t`` reads stage ``s[t]``; the constant term reads ``s[0]``);
3. shift towards the output: ``s[i] <- s[i+1]`` for ``i < n-1``, and ``s[n-1] <- f``.

In Verilog: ``out = s[0]; s <= {f, s[n-1:1]}``. The **seed string is read left to right as
s[0], s[1], ..., s[n-1]**, so the first ``n`` chips equal the seed string exactly: seed ``"01110"``
emits ``0, 1, 1, 1, 0`` and then continues by the recurrence. (The thesis, sec. 5.2-5.3, gives the
seeds ``1011``, ``01110`` and ``10110`` as "initial states of the shift register" but not the stage
order; this mapping is our choice, made so that a seed can be checked by eye on a scope.)

Galois (one-to-many) register
-----------------------------
Stages ``g[0] .. g[n-1]``; the seed string is read left to right as ``g[0] .. g[n-1]``. Each clock:

1. the output chip is ``o = g[0]``;
2. shift towards the output: ``g[i] <- g[i+1]``, ``g[n-1] <- 0``;
3. if ``o`` is 1, toggle ``g[n-1]`` and ``g[n-1-t]`` for every tap ``t < n``.

As an integer with ``g[i]`` at bit ``i``: ``o = g & 1; g >>= 1; if o: g ^= mask`` with
``mask = 2^(n-1) + sum_{t<n} 2^(n-1-t)``. The output obeys the same recurrence (the same polynomial),
so a Galois register makes the same m-sequence as the Fibonacci one, but a given seed starts it at a
different point: only the first chip equals the first seed bit. :func:`galois_seed_for_chips` gives
the Galois seed whose output starts with given chips (e.g. a Fibonacci seed).

All-zero seeds are rejected (the register would stay at zero forever).
"""

from __future__ import annotations

import math
import warnings
from typing import Sequence

import numpy as np

from acoustix.errors import AcoustixError


class CodeWarning(UserWarning):
    """A code was built from something that is not what its name promises (e.g. a non-primitive
    polynomial in a Gold pair)."""


# ---------------------------------------------------------------------------------------------
# Polynomials
# ---------------------------------------------------------------------------------------------

Taps = tuple[int, ...]


def normalise_taps(taps: Sequence[int] | str) -> Taps:
    """Taps as a sorted (descending) tuple of distinct exponents ``>= 1``; accepts ``"5,2"`` too."""
    if isinstance(taps, str):
        try:
            taps = [int(t) for t in taps.replace(" ", "").split(",") if t != ""]
        except ValueError:
            raise AcoustixError(f"taps: expected comma-separated integers like '5,2', got {taps!r}") from None
    try:
        out = tuple(sorted({int(t) for t in taps}, reverse=True))
    except (TypeError, ValueError):
        raise AcoustixError(f"taps: expected a list of integers like [5, 2], got {taps!r}") from None
    if not out or out[-1] < 1:
        raise AcoustixError(f"taps: expected exponents >= 1 (the constant term is implied), got {list(taps)}")
    if out[0] < 2:
        raise AcoustixError(f"taps: expected a degree >= 2, got {list(taps)}")
    if len(out) != len(list(taps)):
        raise AcoustixError(f"taps: repeated exponent in {list(taps)}")
    if out[0] > 32:
        raise AcoustixError(f"taps: degree {out[0]} is too large (at most 32)")
    return out


def taps_to_int(taps: Sequence[int]) -> int:
    """The polynomial as an integer with bit ``i`` the coefficient of ``x^i`` (constant term set)."""
    return 1 | sum(1 << t for t in normalise_taps(taps))


def polynomial_str(taps: Sequence[int]) -> str:
    """``(5, 2)`` -> ``'x^5 + x^2 + 1'``."""
    terms = [("x" if t == 1 else f"x^{t}") for t in normalise_taps(taps)]
    return " + ".join(terms + ["1"])


def _polymulmod(a: int, b: int, mod: int, deg: int) -> int:
    """a*b mod ``mod`` in GF(2)[x] (ints as coefficient bit masks)."""
    result = 0
    while b:
        if b & 1:
            result ^= a
        b >>= 1
        a <<= 1
        if a >> deg & 1:
            a ^= mod
    return result


def _x_power_mod(e: int, mod: int, deg: int) -> int:
    """x^e mod ``mod``, by square-and-multiply."""
    result, base = 1, 2
    while e:
        if e & 1:
            result = _polymulmod(result, base, mod, deg)
        base = _polymulmod(base, base, mod, deg)
        e >>= 1
    return result


def _prime_factors(m: int) -> list[int]:
    out, d = [], 2
    while d * d <= m:
        if m % d == 0:
            out.append(d)
            while m % d == 0:
                m //= d
        d += 1
    if m > 1:
        out.append(m)
    return out


def polynomial_order(taps: Sequence[int]) -> int:
    """The order of ``x`` modulo p: the smallest ``e >= 1`` with ``x^e = 1 (mod p)``.

    It is the period of the register's state cycle through the state ``(1, 0, ..., 0)`` (Golomb 1967,
    ch. III); p is primitive exactly when the order is ``2^n - 1``. Brute force, so only for small
    ``n`` when p is not primitive (used to explain non-primitive pairs).
    """
    taps = normalise_taps(taps)
    n, mod = taps[0], taps_to_int(taps)
    x, e = 2, 1
    while x != 1:
        x = _polymulmod(x, 2, mod, n)
        e += 1
        if e > 2 ** n:
            raise AssertionError("unreachable: order exceeds 2^n")
    return e


def is_primitive(taps: Sequence[int]) -> bool:
    """Whether the polynomial is primitive over GF(2), i.e. makes a maximum-length sequence.

    Test: ``x^(2^n-1) = 1 (mod p)`` and ``x^((2^n-1)/q) != 1`` for every prime ``q | 2^n-1``
    (Lidl & Niederreiter, *Finite Fields*, 1997, Thm. 3.16 and 3.18). A polynomial divisible by
    ``x + 1`` (even number of terms) fails the first test.
    """
    taps = normalise_taps(taps)
    n, mod = taps[0], taps_to_int(taps)
    period = 2 ** n - 1
    if _x_power_mod(period, mod, n) != 1:
        return False
    return all(_x_power_mod(period // q, mod, n) != 1 for q in _prime_factors(period))


# Primitive polynomials, one per degree (taps, highest first). Trinomials where one exists; all are
# checked by ``is_primitive`` in the tests (an independent test: polynomial arithmetic, not the
# register). Sources: Peterson & Weldon, *Error-Correcting Codes*, 1972, app. C; Xilinx XAPP052.
PRIMITIVE_TAPS: dict[int, Taps] = {
    2: (2, 1),
    3: (3, 1),
    4: (4, 1),
    5: (5, 2),
    6: (6, 1),
    7: (7, 1),
    8: (8, 4, 3, 2),
    9: (9, 4),
    10: (10, 3),
    11: (11, 2),
    12: (12, 6, 4, 1),
    13: (13, 4, 3, 1),
    14: (14, 5, 3, 1),
    15: (15, 1),
    16: (16, 5, 3, 2),
    17: (17, 3),
    18: (18, 7),
    19: (19, 5, 2, 1),
    20: (20, 3),
}


# ---------------------------------------------------------------------------------------------
# Registers
# ---------------------------------------------------------------------------------------------


def parse_seed(seed: str | Sequence[int] | None, degree: int, *, name: str = "seed") -> tuple[int, ...]:
    """A seed string such as ``"01110"`` (or a 0/1 sequence) as a tuple of bits, left to right.

    ``None`` means the seed ``"00...01"`` (the last stage set). Raises AcoustixError for a wrong
    length, a character other than 0/1, or all zeros.
    """
    if seed is None:
        return (0,) * (degree - 1) + (1,)
    if isinstance(seed, str):
        s = seed.strip()
        if not s or any(c not in "01" for c in s):
            raise AcoustixError(f"{name}: expected a string of 0 and 1 like '01110', got {seed!r}")
        bits = tuple(int(c) for c in s)
    else:
        bits = tuple(int(b) for b in seed)
        if any(b not in (0, 1) for b in bits):
            raise AcoustixError(f"{name}: expected bits 0/1, got {list(seed)}")
    if len(bits) != degree:
        raise AcoustixError(f"{name}: expected {degree} bits for a degree-{degree} register, got {len(bits)} ({seed!r})")
    if not any(bits):
        raise AcoustixError(f"{name}: the all-zero seed never leaves zero; give at least one 1")
    return bits


def _bits_to_int(bits: Sequence[int]) -> int:
    """Bit ``i`` of the result is ``bits[i]`` (stage i)."""
    return sum(b << i for i, b in enumerate(bits))


def _run_fibonacci(taps: Taps, state: int, n_chips: int) -> np.ndarray:
    n = taps[0]
    mask = 1 | sum(1 << t for t in taps if t < n)  # stages read into the feedback: s[0] and s[t]
    out = bytearray(n_chips)
    top = n - 1
    for k in range(n_chips):
        out[k] = state & 1
        fb = (state & mask).bit_count() & 1
        state = (state >> 1) | (fb << top)
    return np.frombuffer(bytes(out), dtype=np.uint8).copy()


def _galois_mask(taps: Taps) -> int:
    n = taps[0]
    return (1 << (n - 1)) | sum(1 << (n - 1 - t) for t in taps if t < n)


def _run_galois(taps: Taps, state: int, n_chips: int) -> np.ndarray:
    mask = _galois_mask(taps)
    out = bytearray(n_chips)
    for k in range(n_chips):
        o = state & 1
        out[k] = o
        state >>= 1
        if o:
            state ^= mask
    return np.frombuffer(bytes(out), dtype=np.uint8).copy()


def lfsr(taps: Sequence[int] | str, seed: str | Sequence[int] | None = None, n_chips: int | None = None,
         *, convention: str = "fibonacci") -> np.ndarray:
    """Output chips of a linear-feedback shift register (any polynomial, primitive or not).

    Args:
        taps: feedback polynomial as exponents, e.g. ``(5, 2)`` for ``x^5 + x^2 + 1``.
        seed: initial stages as a string read left to right (``s[0]`` first), see the module
            docstring; ``None`` is ``"0...01"``.
        n_chips: number of chips; default ``2^n - 1`` (one period of an m-sequence).
        convention: ``"fibonacci"`` (first ``n`` chips == seed) or ``"galois"``.

    Returns: chips [n_chips], uint8 in {0, 1}.
    """
    taps = normalise_taps(taps)
    n = taps[0]
    bits = parse_seed(seed, n)
    if n_chips is None:
        n_chips = 2 ** n - 1
    if n_chips < 0:
        raise AcoustixError(f"n_chips: expected >= 0, got {n_chips}")
    if convention == "fibonacci":
        return _run_fibonacci(taps, _bits_to_int(bits), int(n_chips))
    if convention == "galois":
        return _run_galois(taps, _bits_to_int(bits), int(n_chips))
    raise AcoustixError(f"convention: expected 'fibonacci' or 'galois', got {convention!r}")


def lfsr_states(taps: Sequence[int] | str, seed: str | Sequence[int] | None = None, n_steps: int = 1,
                *, convention: str = "fibonacci") -> np.ndarray:
    """Register contents before each of ``n_steps`` clocks, as integers with stage ``i`` at bit ``i``
    (``s[0]``/``g[0]`` = bit 0 = the output stage), for checking an HDL register state by state.

    ``states[k] & 1`` is output chip ``k``; ``states[0]`` is the seed.

    Returns: states [n_steps] int64.
    """
    taps = normalise_taps(taps)
    n = taps[0]
    state = _bits_to_int(parse_seed(seed, n))
    out = np.empty(n_steps, dtype=np.int64)
    fib_mask = 1 | sum(1 << t for t in taps if t < n)
    gal_mask = _galois_mask(taps)
    if convention not in ("fibonacci", "galois"):
        raise AcoustixError(f"convention: expected 'fibonacci' or 'galois', got {convention!r}")
    for k in range(n_steps):
        out[k] = state
        if convention == "fibonacci":
            state = (state >> 1) | (((state & fib_mask).bit_count() & 1) << (n - 1))
        else:
            o = state & 1
            state >>= 1
            if o:
                state ^= gal_mask
    return out


def galois_seed_for_chips(taps: Sequence[int] | str, first_chips: str | Sequence[int]) -> str:
    """The Galois seed string whose register emits ``first_chips`` (``n`` bits) first.

    Output chip ``k`` of the Galois register is ``g[k]`` XOR a function of ``g[0..k-1]`` only, so the
    stages are solved one at a time. With a Fibonacci seed as ``first_chips`` both registers then
    emit the same sequence forever (they obey the same recurrence).
    """
    taps = normalise_taps(taps)
    n = taps[0]
    want = parse_seed(first_chips, n, name="first_chips")
    state = 0
    for k in range(n):
        got = _run_galois(taps, state, k + 1)[k] if state else 0
        if got != want[k]:
            state |= 1 << k
    return "".join(str(state >> i & 1) for i in range(n))


def period(chips: np.ndarray) -> int:
    """Smallest ``p <= len / 2`` such that ``chips`` is ``p``-periodic over its whole length, else
    ``len(chips)`` (a period is only established when the data hold it at least twice)."""
    c = np.asarray(chips).ravel()
    n = len(c)
    values, codes_ = np.unique(c, return_inverse=True) if n else (c, c)
    if n < 2 or len(values) > 256:
        for p in range(1, n // 2 + 1):
            if np.array_equal(c[p:], c[:-p]):
                return p
        return n
    # Every period p <= n/2 repeats the first m <= n/2 symbols at p, so only the places where that
    # prefix recurs (C-speed bytes.find) are compared in full; an LFSR's window of more than its
    # degree recurs only at multiples of its period, so this is linear for the codes here (checking
    # every p was quadratic: minutes for a degree-24 register).
    b = codes_.astype(np.uint8).tobytes()
    m = min(n // 2, 256)
    head = b[:m]
    p = b.find(head, 1)
    while p != -1 and p <= n // 2:
        if b[p:] == b[:n - p]:
            return p
        p = b.find(head, p + 1)
    return n


def require_primitive(taps: Sequence[int], what: str = "taps") -> Taps:
    taps = normalise_taps(taps)
    if not is_primitive(taps):
        raise AcoustixError(
            f"{what}: {polynomial_str(taps)} is not primitive over GF(2), so it does not make a maximum-length "
            f"sequence (period 2^{taps[0]}-1 = {2 ** taps[0] - 1}); primitive degree-{taps[0]} example: "
            f"{PRIMITIVE_TAPS.get(taps[0], '(none tabulated)')}"
        )
    return taps


def mls(degree: int | None = None, *, taps: Sequence[int] | None = None, seed: str | Sequence[int] | None = None,
        n_chips: int | None = None, convention: str = "fibonacci") -> np.ndarray:
    """A maximum-length sequence (m-sequence).

    Give ``degree`` (2..20, polynomial from :data:`PRIMITIVE_TAPS`) or ``taps`` (must be primitive).
    ``n_chips`` defaults to one period ``2^n - 1``; more chips continue periodically.

    Returns: chips [n_chips], uint8.
    """
    if taps is None:
        if degree is None or degree not in PRIMITIVE_TAPS:
            raise AcoustixError(f"degree: expected an integer 2..20, got {degree!r}")
        taps = PRIMITIVE_TAPS[degree]
    taps = require_primitive(taps)
    if degree is not None and degree != taps[0]:
        raise AcoustixError(f"degree: {degree} does not match taps {list(taps)} (degree {taps[0]})")
    return lfsr(taps, seed, n_chips, convention=convention)


# ---------------------------------------------------------------------------------------------
# Correlation of binary sequences (+-1 mapping 0 -> +1, 1 -> -1: XOR becomes product)
# ---------------------------------------------------------------------------------------------


def to_bipolar(chips: np.ndarray) -> np.ndarray:
    """0 -> +1, 1 -> -1 (so that XOR of chips is the product of the bipolar values)."""
    return 1 - 2 * np.asarray(chips, dtype=np.int64)


def periodic_cross_correlation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``theta[tau] = sum_k A[k] B[(k + tau) mod N]`` of the bipolar sequences, exact integers.

    Returns: theta [N] (int64), for two chip arrays of the same length N.
    """
    A, B = to_bipolar(a), to_bipolar(b)
    if A.shape != B.shape or A.ndim != 1:
        raise AcoustixError(f"periodic correlation needs two 1-D sequences of equal length, got {A.shape} and {B.shape}")
    # Integer FFT correlation, rounded: |theta| <= N <= 2^20, far inside float64's exact range.
    spec = np.conj(np.fft.rfft(A)) * np.fft.rfft(B)
    return np.rint(np.fft.irfft(spec, n=len(A))).astype(np.int64)


def gold_t(n: int) -> int:
    """``t(n) = 1 + 2^floor((n+2)/2)``, the Gold bound (Gold 1967; Sarwate & Pursley 1980, eq. 3.6)."""
    return 1 + 2 ** ((n + 2) // 2)


def preferred_pair_values(n: int) -> set[int]:
    """The three values ``{-1, -t(n), t(n) - 2}`` of a preferred pair's periodic cross-correlation."""
    t = gold_t(n)
    return {-1, -t, t - 2}


def is_preferred_pair(taps1: Sequence[int], taps2: Sequence[int]) -> bool:
    """Whether two polynomials of the same degree form a preferred pair.

    Both must be primitive, of degree ``n`` with ``n mod 4 != 0``, and the periodic cross-correlation
    of their m-sequences must take only the values ``{-1, -t(n), t(n)-2}`` (Sarwate & Pursley 1980,
    sec. III-B). The values do not depend on the seeds (a seed only shifts each sequence).
    """
    t1, t2 = normalise_taps(taps1), normalise_taps(taps2)
    n = t1[0]
    if t2[0] != n or n % 4 == 0 or t1 == t2 or not (is_primitive(t1) and is_primitive(t2)):
        return False
    theta = periodic_cross_correlation(mls(taps=t1), mls(taps=t2))
    return set(np.unique(theta).tolist()) <= preferred_pair_values(n)


# Preferred pairs (taps1, taps2) per degree n with n mod 4 != 0. taps1 is PRIMITIVE_TAPS[n]'s m-sequence
# (or the thesis's x^5+x^2+1); taps2 is the minimal polynomial of its decimation by q = 2^k + 1
# (gcd(n, k) = 1 for odd n, 2 for n = 2 mod 4), which makes a preferred pair (Gold 1968; Sarwate &
# Pursley 1980, Thm. 3). The tests check each with is_preferred_pair. Degree 2 has none: x^2+x+1 is the
# only primitive polynomial of degree 2.
PREFERRED_PAIRS: dict[int, tuple[Taps, Taps]] = {
    3: ((3, 1), (3, 2)),
    5: ((5, 2), (5, 4, 3, 2)),
    6: ((6, 1), (6, 5, 2, 1)),
    7: ((7, 1), (7, 5, 3, 1)),
    9: ((9, 4), (9, 6, 4, 3)),
    10: ((10, 3), (10, 8, 3, 2)),
    11: ((11, 2), (11, 8, 5, 2)),
}

# The thesis's literal Gold generator (sec. 5.3): x^5+x^2+1 seed 01110 and x^5+x^4+x+1 seed 10110.
THESIS_GOLD_TAPS: tuple[Taps, Taps] = ((5, 2), (5, 4, 1))
THESIS_GOLD_SEEDS: tuple[str, str] = ("01110", "10110")
# The thesis's MLS (sec. 5.2): x^4 + x + 1, seed 1011.
THESIS_MLS_TAPS: Taps = (4, 1)
THESIS_MLS_SEED: str = "1011"


def non_primitive_explanation(taps: Sequence[int], seed: str | Sequence[int] | None = None) -> str:
    """One paragraph on what a non-primitive polynomial does to a Gold code built from it."""
    taps = normalise_taps(taps)
    n = taps[0]
    order = polynomial_order(taps) if n <= 16 else None
    text = f"{polynomial_str(taps)} is not primitive over GF(2)"
    if _is_power_of_x_plus_1(taps):
        text += f" (it is (x+1)^{n})"
    text += f": its register does not make an m-sequence of period {2 ** n - 1}"
    if seed is not None:
        p = period(lfsr(taps, seed, 4 * 2 ** n))
        text += (f"; from seed {''.join(map(str, parse_seed(seed, n)))} it repeats every {p} chips, so its XOR "
                 f"with an m-sequence of period {2 ** n - 1} repeats every lcm({2 ** n - 1}, {p}) = "
                 f"{math.lcm(2 ** n - 1, p)} chips instead of {2 ** n - 1}")
    elif order is not None:
        text += f"; its state cycles have periods dividing {order}, not {2 ** n - 1}"
    text += (", the code is not balanced, "
             "and its cross-correlation with the other codes of the family is not three-valued "
             f"{{-1, -t, t-2}} = {sorted(preferred_pair_values(n))}: it is not a Gold code")
    return text


def _is_power_of_x_plus_1(taps: Taps) -> bool:
    n = taps[0]
    return taps_to_int(taps) == sum((math.comb(n, i) & 1) << i for i in range(n + 1))


def gold(taps1: Sequence[int] | str = (5, 2), taps2: Sequence[int] | str = (5, 4, 3, 2),
         seed1: str | Sequence[int] | None = None, seed2: str | Sequence[int] | None = None,
         n_chips: int | None = None, *, strict: bool = True, convention: str = "fibonacci") -> np.ndarray:
    """A Gold code: the chip-wise XOR of two LFSR outputs (what the FPGA does with two registers).

    The relative seeds select which member ``u XOR T^k v`` of the Gold family is produced.
    ``strict=True`` (default) raises unless ``(taps1, taps2)`` is a preferred pair; ``strict=False``
    accepts any pair of equal degree and warns (:class:`CodeWarning`) when it is not a preferred pair,
    e.g. the thesis's literal ``x^5+x^4+x+1 = (x+1)^5`` (see :func:`thesis_gold`).

    Returns: chips [n_chips] uint8; default one period ``2^n - 1``.
    """
    t1, t2 = normalise_taps(taps1), normalise_taps(taps2)
    if t1[0] != t2[0]:
        raise AcoustixError(f"gold: both polynomials need the same degree, got {polynomial_str(t1)} and {polynomial_str(t2)}")
    n = t1[0]
    if not is_preferred_pair(t1, t2):
        bad = [t for t in (t1, t2) if not is_primitive(t)]
        why = non_primitive_explanation(bad[0], seed2 if bad[0] == t2 else seed1) if bad else (
            f"{polynomial_str(t1)} and {polynomial_str(t2)} are primitive but not a preferred pair "
            f"(their cross-correlation is not limited to {sorted(preferred_pair_values(n))})")
        if strict:
            raise AcoustixError(f"gold: not a preferred pair: {why}")
        warnings.warn(f"gold: not a preferred pair: {why}", CodeWarning, stacklevel=2)
    if n_chips is None:
        n_chips = 2 ** n - 1
    u = lfsr(t1, seed1, n_chips, convention=convention)
    v = lfsr(t2, seed2, n_chips, convention=convention)
    return u ^ v


def thesis_gold(n_chips: int | None = None) -> np.ndarray:
    """The thesis's literal Gold generator (sec. 5.3), reproduced bit-exactly; always warns.

    ``x^5+x^2+1`` seed ``01110`` XOR ``x^5+x^4+x+1`` seed ``10110``. The second polynomial is
    ``(x+1)^5``, not primitive: its register repeats every 8 chips or less (from seed 10110: every 8),
    so the code has period lcm(31, 8) = 248, not 31, and it is not a Gold code. The default Gold code
    of this package is the preferred pair ``x^5+x^2+1`` / ``x^5+x^4+x^3+x^2+1`` instead.
    """
    return gold(*THESIS_GOLD_TAPS, *THESIS_GOLD_SEEDS, n_chips=n_chips, strict=False)


def gold_family(taps1: Sequence[int] | str, taps2: Sequence[int] | str, *, strict: bool = True) -> np.ndarray:
    """All ``N + 2`` sequences of the Gold family of a preferred pair, ``N = 2^n - 1``.

    Rows: ``u``, ``v``, then ``u XOR T^k v`` for ``k = 0 .. N-1`` (``T^k`` = cyclic shift left by k),
    with ``u``, ``v`` the m-sequences from the default seeds.

    Returns: chips [N + 2, N] uint8.
    """
    t1, t2 = normalise_taps(taps1), normalise_taps(taps2)
    if strict and not is_preferred_pair(t1, t2):
        raise AcoustixError(f"gold_family: {polynomial_str(t1)} / {polynomial_str(t2)} is not a preferred pair")
    u, v = lfsr(t1), lfsr(t2)
    shifts = np.stack([np.roll(v, -k) for k in range(len(v))])
    return np.concatenate([u[None], v[None], u[None] ^ shifts]).astype(np.uint8)


def decimate(chips: np.ndarray, q: int) -> np.ndarray:
    """``b[k] = a[q k mod N]`` over one period (Golomb 1967): the decimation used by Gold and Kasami."""
    a = np.asarray(chips)
    return a[(q * np.arange(len(a))) % len(a)]


def kasami_small(degree: int | None = None, *, taps: Sequence[int] | None = None) -> np.ndarray:
    """The small set of Kasami sequences for an even degree ``n``.

    With ``u`` the m-sequence of ``taps`` (default :data:`PRIMITIVE_TAPS`) and ``w`` its decimation by
    ``s = 2^(n/2) + 1`` (period ``2^(n/2) - 1``, repeated), the set is ``u`` and ``u XOR T^k w`` for
    ``k = 0 .. 2^(n/2) - 2``: ``2^(n/2)`` sequences of period ``N = 2^n - 1`` whose periodic auto- and
    cross-correlations take only ``{-1, -(2^(n/2)+1), 2^(n/2)-1}`` (Kasami 1966; Sarwate & Pursley
    1980, sec. III-C).

    Returns: chips [2^(n/2), 2^n - 1] uint8.
    """
    if taps is None:
        if degree not in PRIMITIVE_TAPS:
            raise AcoustixError(f"kasami: degree: expected an even integer 2..20, got {degree!r}")
        taps = PRIMITIVE_TAPS[degree]
    taps = require_primitive(taps)
    n = taps[0]
    if n % 2:
        raise AcoustixError(f"kasami: the small Kasami set needs an even degree, got {n}")
    u = lfsr(taps)
    # q = 2^(n/2)+1 divides N, so the decimation depends on the starting phase and for some phases
    # is all zeros; the first phase that is not gives the m-sequence of period 2^(n/2) - 1.
    q = 2 ** (n // 2) + 1
    w = next(w for j in range(q) if (w := decimate(np.roll(u, -j), q)).any())
    rows = [u] + [u ^ np.roll(w, -k) for k in range(2 ** (n // 2) - 1)]
    return np.stack(rows).astype(np.uint8)


def square_pulse(n_on: int, n_total: int | None = None) -> np.ndarray:
    """A square pulse as chips: ``n_on`` ones followed by zeros up to ``n_total`` (default ``n_on``).

    The thesis's square wave generator "outputs a one for a configurable amount" of time (sec. 4.3);
    its study (sec. 5.1) uses a 10 ms pulse = 100 ones at 100 us per chip. Note that a modulator sends
    a 0 chip as the 20 kHz tone (BFSK) or the inverted carrier (BPSK), not as silence.

    Returns: chips [n_total] uint8.
    """
    n_total = n_on if n_total is None else n_total
    if n_on < 1 or n_total < n_on:
        raise AcoustixError(f"square pulse: expected 1 <= n_on <= n_total, got n_on={n_on}, n_total={n_total}")
    out = np.zeros(n_total, dtype=np.uint8)
    out[:n_on] = 1
    return out


CODE_KINDS = ("square", "mls", "gold", "kasami")


def make_code(kind: str, *, taps: Sequence[int] | str = (5, 2), taps2: Sequence[int] | str = (5, 4, 3, 2),
              seed: str | None = None, seed2: str | None = None, member: int = 0, strict: bool = True,
              n_chips: int = 100) -> np.ndarray:
    """The ``n_chips`` chips of one code, by family name (what configs and the CLI ask for).

    ``square``: ``n_chips`` ones; ``mls``: the m-sequence of ``taps`` from ``seed``; ``gold``:
    :func:`gold` (``strict`` as there); ``kasami``: row ``member`` of :func:`kasami_small` of ``taps``.
    Sequences longer than one period continue periodically. Empty seeds mean the default ``0...01``.

    Returns: chips [n_chips] uint8.
    """
    seed = seed or None
    seed2 = seed2 or None
    if n_chips < 1:
        raise AcoustixError(f"n_chips: expected >= 1, got {n_chips}")
    if kind == "square":
        return square_pulse(n_chips)
    if kind == "mls":
        return mls(taps=taps, seed=seed, n_chips=n_chips)
    if kind == "gold":
        return gold(taps, taps2, seed, seed2, n_chips, strict=strict)
    if kind == "kasami":
        K = kasami_small(taps=taps)
        if not 0 <= member < len(K):
            raise AcoustixError(f"kasami: member: expected 0..{len(K) - 1}, got {member}")
        row = K[member]
        return np.resize(row, n_chips).astype(np.uint8)
    raise AcoustixError(f"code: expected one of {CODE_KINDS}, got {kind!r}")

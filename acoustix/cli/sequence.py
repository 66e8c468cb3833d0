"""``acoustix sequence {mls,gold,kasami,square}``: print code chips (the same functions the HDL tests use).

Taps are polynomial exponents (``5,2`` is x^5 + x^2 + 1); a seed string is the register's initial
stages ``s[0] s[1] ...``, which are the first chips of a Fibonacci register (see
:mod:`acoustix.signals.codes`).
"""

from __future__ import annotations

import json
import logging
import warnings


def add_register_options(p, *, taps_default: str, taps2_default: str) -> None:
    """--taps, --taps2, --seed, --seed2: a code's shift registers (shared with ``acoustix analyse``)."""
    p.add_argument("--taps", help=f"polynomial exponents, e.g. 5,2 for x^5+x^2+1 (default: {taps_default})")
    p.add_argument("--taps2", help=f"Gold: the second polynomial, e.g. 5,4,3,2 (default: {taps2_default})")
    p.add_argument("--seed", help="initial register stages s[0]..s[n-1], e.g. 01110 (default 0...01)")
    p.add_argument("--seed2", help="Gold: the second register's seed")


def add_parser(sub) -> None:
    import argparse

    p = sub.add_parser(
        "sequence",
        help="print the chips of an MLS, Gold, Kasami code or square pulse",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("kind", choices=("mls", "gold", "kasami", "square"), help="code family")
    add_register_options(p, taps_default="from --degree", taps2_default="the preferred partner")
    p.add_argument("--degree", type=int, help="degree when --taps is not given (default 5; Kasami 6)")
    p.add_argument("--n-chips", type=int, help="number of chips (default: one period; square: 100)")
    p.add_argument("--member", type=int, default=0, help="Kasami: which sequence of the small set (default 0)")
    p.add_argument("--convention", choices=("fibonacci", "galois"), default="fibonacci",
                   help="register convention for mls (default fibonacci: the first chips are the seed)")
    p.add_argument("--allow-non-preferred", action="store_true",
                   help="Gold: accept a pair that is not preferred (e.g. the thesis's x^5+x^4+x+1), with a warning")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(func=_main)


def _main(args) -> int:
    from acoustix.errors import AcoustixError
    from acoustix.signals import codes

    kind = args.kind
    degree = args.degree if args.degree is not None else (6 if kind == "kasami" else 5)
    if args.taps:
        taps = codes.normalise_taps(args.taps)
    elif kind == "gold":
        if degree not in codes.PREFERRED_PAIRS:
            raise AcoustixError(f"--degree: no preferred pair for degree {degree}; tabulated: {sorted(codes.PREFERRED_PAIRS)}")
        taps = codes.PREFERRED_PAIRS[degree][0]
    elif kind != "square":
        if degree not in codes.PRIMITIVE_TAPS:
            raise AcoustixError(f"--degree: expected 2..20, got {degree}")
        taps = codes.PRIMITIVE_TAPS[degree]
    else:
        taps = ()
    if args.n_chips is not None and not 1 <= args.n_chips <= _MAX_CHIPS:
        raise AcoustixError(f"--n-chips: expected 1..{_MAX_CHIPS:,}, got {args.n_chips:,}")
    if args.n_chips is None and taps and 2 ** taps[0] - 1 > _MAX_CHIPS:
        raise AcoustixError(f"--n-chips: one period of a degree-{taps[0]} code is {2 ** taps[0] - 1:,} chips, more than the "
                            f"{_MAX_CHIPS:,} printed at most; give --n-chips")
    if kind == "kasami" and taps and taps[0] > 16:
        raise AcoustixError(f"--taps: a degree-{taps[0]} Kasami set is {2 ** (taps[0] // 2):,} x {2 ** taps[0] - 1:,} chips; "
                            "at most degree 16")
    info: dict = {"kind": kind}
    caught: list = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", codes.CodeWarning)
        if kind == "square":
            n = args.n_chips or 100
            chips = codes.square_pulse(n)
            gen = None
        elif kind == "mls":
            gen = lambda n: codes.mls(taps=taps, seed=args.seed, n_chips=n, convention=args.convention)
            chips = gen(args.n_chips)
            info.update(taps=list(taps), polynomial=codes.polynomial_str(taps), seed=_seed(args.seed, taps[0]),
                        convention=args.convention)
        elif kind == "gold":
            if args.taps2:
                taps2 = codes.normalise_taps(args.taps2)
            else:
                pair = codes.PREFERRED_PAIRS.get(taps[0])
                if pair is None or pair[0] != taps:
                    raise AcoustixError(f"--taps2: give the second polynomial (no tabulated partner for {codes.polynomial_str(taps)})")
                taps2 = pair[1]
            gen = lambda n: codes.gold(taps, taps2, args.seed, args.seed2, n, strict=not args.allow_non_preferred)
            try:
                chips = gen(args.n_chips)
            except AcoustixError as exc:
                raise AcoustixError(f"{exc} (--allow-non-preferred reproduces it anyway)") from None
            info.update(taps=list(taps), taps2=list(taps2), polynomial=codes.polynomial_str(taps),
                        polynomial2=codes.polynomial_str(taps2), seed=_seed(args.seed, taps[0]),
                        seed2=_seed(args.seed2, taps2[0]), preferred_pair=codes.is_preferred_pair(taps, taps2))
        else:
            K = codes.kasami_small(taps=taps)
            if not 0 <= args.member < len(K):
                raise AcoustixError(f"--member: expected 0..{len(K) - 1}, got {args.member}")
            gen = lambda n: codes.make_code("kasami", taps=taps, member=args.member, n_chips=n or K.shape[1])
            chips = gen(args.n_chips)
            info.update(taps=list(taps), polynomial=codes.polynomial_str(taps), member=args.member, set_size=len(K))
        # the generator's period: known for m-sequences, Kasami codes and the XOR of two distinct
        # primitive registers (its minimal polynomial is the product, of order 2^n - 1); otherwise
        # from enough chips to see it twice (only while that stays small)
        theory = kind in ("mls", "kasami") or (kind == "gold" and codes.is_primitive(taps) and codes.is_primitive(taps2)
                                               and tuple(taps) != tuple(taps2))
        if gen is None:
            per = None
        elif theory:
            per = 2 ** taps[0] - 1
        elif 2 ** (taps[0] + 1) + 2 > _MAX_CHIPS:
            raise AcoustixError(f"--taps: the period of a non-primitive degree-{taps[0]} register is only computed up to degree "
                                f"{_MAX_CHIPS.bit_length() - 2}")
        else:
            per = codes.period(gen(2 ** (taps[0] + 1) + 2))
        if kind == "gold" and not theory:  # a non-primitive register can make the XOR's period a multiple of 2^n - 1
            import math

            L = 2 ** (taps[0] + 1) + 2
            lcm = math.lcm(codes.period(codes.lfsr(taps, args.seed, L)), codes.period(codes.lfsr(taps2, args.seed2, L)))
            per = codes.period(gen(2 * lcm + 2)) if lcm <= 100_000 else lcm
    for w in caught[:1]:
        logging.getLogger(__name__).warning("%s", w.message)
    text = "".join(map(str, chips.tolist()))
    info.update(n_chips=len(chips), period=per, chips=text)
    if args.json:
        print(json.dumps(info))
    else:
        desc = ", ".join(f"{k}={v}" for k, v in info.items() if k not in ("chips", "kind"))
        print(f"# {kind}: {desc}")
        print(text)
    return 0


_MAX_CHIPS = 1 << 24  # chips generated or printed at most (16.8 M)


def _seed(seed, n):
    from acoustix.signals import codes

    return "".join(map(str, codes.parse_seed(seed, n)))

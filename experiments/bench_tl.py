"""Benchmark: transmission loss of the five Bellhop TL reference cases (``shared/reference/bellhop/tl``).

Each case is its ``.env`` as ``acoustix bellhop`` runs it (the file's beams, run type and beam type; the
tracer step is the file's, or a tenth of the water depth where that is longer), timed warm: one call
of :func:`acoustix.cli.tl.compute_field`, tracing the fan and summing the beams on the whole grid.
Accuracy: |TL - TL_Bellhop| (dB) where Bellhop's TL is below 80 dB and the range beyond 100 m
(median, p90, max, and the number of receivers compared). The issue's speed reference is Bellhop
-O3's whole process on these cases, 0.26-1.1 s on the CI-like 2-core machine (``timings.json`` has no
TL runs; its closest are listed).

Run: ``python experiments/bench_tl.py [--case NAME] [--out bench-results]`` (``make bench`` runs all).
"""

from __future__ import annotations

import numpy as np

from acoustix.experiments import bench

NAMES = ("tl_thesis_C", "tl_sdown_C", "tl_sdown_I", "tl_sdown_CB", "tl_munk_C")


def _setup(name):
    def setup():
        from acoustix.precision import set_precision

        set_precision("float64")
        from acoustix.cli.tl import tl_step_m
        from acoustix.io.bellhop import read_env

        path = bench.reference_dir() / "bellhop" / "tl" / f"{name}.env"
        case = read_env(path)
        fan = np.radians(np.linspace(case.angle_min_deg, case.angle_max_deg, case.n_beams))
        return dict(case=case, fan=fan, ds=tl_step_m(case.step_m, case.environment), ref=np.load(path.with_suffix(".npz")))

    return setup


def run(state):
    import jax

    from acoustix.cli.tl import compute_field

    c = state["case"]
    f, _ = compute_field(c.environment, float(c.source_depths_m[0]), state["fan"], c.receiver_depths_m, c.receiver_ranges_m,
                         state["ds"], beam=c.beam, coherence=c.coherence, source_pattern=c.source_pattern)
    return jax.block_until_ready(f)


def accuracy(state, out):
    ref = state["ref"]
    tl, tl_ref = np.asarray(out.tl_db), ref["tl_db"]
    r = np.broadcast_to(ref["receiver_ranges_m"][None, :], tl_ref.shape)
    lit = (tl_ref < 80.0) & (r > 100.0)
    err = np.abs(tl - tl_ref)[lit]
    return {"vs": "Bellhop -O3 .shd (same .env)", "n_compared": int(lit.sum()), "median_abs_dtl_db": float(np.median(err)),
            "p90_abs_dtl_db": float(np.percentile(err, 90)), "max_abs_dtl_db": float(err.max())}


_BELLHOP = {"tl_thesis_C": ("iso_A_2001_step1",), "tl_munk_C": ("munk_A",)}
_BELLHOP.update({n: ("sdown_A_2001_step1",) for n in NAMES if n.startswith("tl_sdown")})

CASES = [
    bench.Case(name, f"TL of {name}.env (whole grid, one source), warm", _setup(name), run, accuracy=accuracy,
               bellhop=_BELLHOP.get(name, ()), params={"case": name, "precision": "float64"}, n_warm=3)
    for name in NAMES
]

if __name__ == "__main__":
    raise SystemExit(bench.main(CASES, __file__))

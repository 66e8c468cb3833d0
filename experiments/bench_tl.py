"""Benchmark: transmission loss of the five Bellhop TL reference cases (``shared/reference/bellhop/tl``).

Two kinds of case per reference ``.env``:

* ``tl_<case>``: in one process, the field as ``acoustix bellhop`` computes it (the file's beams, run
  type and beam type; the tracer step is the file's, or a tenth of the water depth where that is
  longer): one call of :func:`acoustix.cli.tl.compute_field`, tracing the fan and summing the beams on
  the whole grid. ``cold_s`` is the first call (compilation), ``warm_s`` the later calls in the same
  process. Accuracy: |TL - TL_Bellhop| (dB) where Bellhop's TL is below 80 dB and the range beyond
  100 m (median, p90, max, and the number of receivers compared).
* ``cli_bellhop_<case>``: the whole process, ``python -m acoustix bellhop ROOT`` on a copy of the
  ``.env`` (reading it, tracing, summing, writing ``ROOT.shd`` and ``ROOT.prt``), each call a fresh
  process with the case's own compilation cache: ``cold_s`` the first process on a machine, ``warm_s``
  later ones (compiled programs loaded from the cache).

The issue's speed reference is Bellhop -O3's whole process on these cases. ``timings.json`` has no TL
runs; each case lists the closest runs there (same environment, beams and step, arrivals instead of
TL): thesis ``iso_A_2001_step1`` (-O3 0.256 s), sdown ``sdown_A_2001_step1`` (0.307 s), Munk
``munk_A`` (0.055 s, 1000 beams to 3 x 4 receivers: far less work than a 101 x 501 TL grid).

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
        return dict(case=case, fan=fan, ds=tl_step_m(case.step_m, case.environment, float(np.max(case.receiver_ranges_m))), ref=np.load(path.with_suffix(".npz")))

    return setup


def run(state):
    import time

    import jax

    from acoustix.cli.tl import compute_field

    c = state["case"]
    t0 = time.process_time()
    f, _ = compute_field(c.environment, float(c.source_depths_m[0]), state["fan"], c.receiver_depths_m, c.receiver_ranges_m,
                         state["ds"], beam=c.beam, coherence=c.coherence, source_pattern=c.source_pattern)
    f = jax.block_until_ready(f)
    state.setdefault("cpu_s", []).append(time.process_time() - t0)
    return f


def _cpu(state, out):
    """CPU seconds of each call (all threads): on a shared machine a steadier figure than wall time."""
    cpu = state.get("cpu_s", [])
    return {"cpu_s": cpu, "warm_cpu_s_median": float(np.median(cpu[1:])) if len(cpu) > 1 else None}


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



def _cli_setup(name):
    def setup():
        import os
        import shutil
        import tempfile
        from pathlib import Path

        src = bench.reference_dir() / "bellhop" / "tl" / f"{name}.env"
        tmp = Path(tempfile.mkdtemp(prefix="acoustix-bench-tl-"))
        shutil.copy(src, tmp / f"{name}.env")
        env = dict(os.environ, ACOUSTIX_CACHE_DIR=str(tmp / "jax-cache"), JAX_PLATFORMS="cpu", ACOUSTIX_PROGRESS="0")
        return {"tmp": tmp, "env": env, "root": str(tmp / name), "ref": np.load(src.with_suffix(".npz"))}

    return setup


def _cli_run(state):
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "acoustix", "bellhop", state["root"]], env=state["env"], capture_output=True,
                         text=True, timeout=1200, cwd=state["tmp"])
    if res.returncode != 0:
        raise RuntimeError(f"acoustix bellhop exited {res.returncode}: {res.stderr.strip()[-500:]}")
    from acoustix.io.shd import read_shd

    return read_shd(state["root"] + ".shd")


def _cli_accuracy(state, out):
    import shutil

    p = np.asarray(out.pressure)[0]
    with np.errstate(divide="ignore"):
        tl = -20.0 * np.log10(np.abs(p))
    shutil.rmtree(state["tmp"], ignore_errors=True)
    return accuracy(state, type("F", (), {"tl_db": tl})())


CASES = [
    bench.Case(name, f"TL of {name}.env (whole grid, one source), in one process: warm = later calls", _setup(name), run,
               accuracy=accuracy, bellhop=_BELLHOP.get(name, ()), params={"case": name, "precision": "float64"}, n_warm=3,
               extra=_cpu)
    for name in NAMES
] + [
    bench.Case(f"cli_bellhop_{name}", f"`acoustix bellhop {name}` whole process (read .env, trace, sum, write .shd/.prt); "
               "warm = later processes, programs from the compilation cache", _cli_setup(name), _cli_run, accuracy=_cli_accuracy,
               bellhop=_BELLHOP.get(name, ()), params={"case": name, "process": "fresh per call"}, n_warm=3)
    for name in NAMES
]

if __name__ == "__main__":
    raise SystemExit(bench.main(CASES, __file__))

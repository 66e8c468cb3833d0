"""Benchmark: transmission loss of the five Bellhop TL reference cases (``shared/reference/bellhop/tl``).

Two kinds of case per reference ``.env``:

* ``tl_<case>``: in one process, the field as ``acoustix bellhop`` computes it (the file's beams, run
  type and beam type; the tracer step is :func:`acoustix.cli.tl.tl_step_m`'s: the longest of the file's
  step, a tenth of the water depth and the step the ray curvature allows): one call of :func:`acoustix.cli.tl.compute_field`, tracing the fan and summing the beams on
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

Held-out cases (not in the Bellhop reference set; ``experiments/tl_heldout.py``):

* ``heldout_iso_C``, ``heldout_thermocline_A``, ``heldout_thermocline_I``: ``acoustix bellhop`` (a fresh
  process) on an isovelocity case (coherent TL against the image sum) and a piecewise-linear
  thermocline (eigenray delays against exact circular arcs; incoherent TL against the exact rays'
  incoherent sum);
* ``step_rule_thermocline_C``, ``step_rule_upward_CB``: the TL step rule
  (:func:`acoustix.tl.smooth_step_m`) on two refracting cases, against the same field at a fortieth of
  the water depth.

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


def _bellhop_process(state):
    """``acoustix bellhop ROOT`` as a fresh process in the case's folder (its own compilation cache)."""
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "acoustix", "bellhop", state["root"]], env=state["env"], capture_output=True,
                         text=True, timeout=1200, cwd=state["tmp"])
    if res.returncode != 0:
        raise RuntimeError(f"acoustix bellhop exited {res.returncode}: {res.stderr.strip()[-500:]}")


def _cli_run(state):
    _bellhop_process(state)
    from acoustix.io.shd import read_shd

    return read_shd(state["root"] + ".shd")


def _cli_accuracy(state, out):
    import shutil

    p = np.asarray(out.pressure)[0]
    with np.errstate(divide="ignore"):
        tl = -20.0 * np.log10(np.abs(p))
    shutil.rmtree(state["tmp"], ignore_errors=True)
    return accuracy(state, type("F", (), {"tl_db": tl})())


def _heldout():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import tl_heldout

    return tl_heldout


# held-out cases through `acoustix bellhop` (experiments/tl_heldout.py): (case, run type, depths, ranges in km)
_HELDOUT = {
    "heldout_iso_C": ("ISO", "CG", None, None),
    "heldout_thermocline_A": ("THERMOCLINE", "A", (5.0, 145.0, 5), (0.5, 4.0, 4)),
    "heldout_thermocline_I": ("THERMOCLINE", "IG", (5.0, 145.0, 4), (0.5, 4.0, 4)),
}


def _heldout_setup(name):
    def setup():
        import os
        import tempfile
        from pathlib import Path

        h = _heldout()
        key, run_type, depths, ranges = _HELDOUT[name]
        case = dict(getattr(h, key))
        if depths:
            case.update(depths=depths, ranges_km=ranges)
        tmp = Path(tempfile.mkdtemp(prefix="acoustix-bench-heldout-"))
        (tmp / f"{name}.env").write_text(h.env_text(case, run_type))
        env = dict(os.environ, ACOUSTIX_CACHE_DIR=str(tmp / "jax-cache"), JAX_PLATFORMS="cpu", ACOUSTIX_PROGRESS="0")
        return {"tmp": tmp, "env": env, "root": str(tmp / name), "case": case, "run_type": run_type}

    return setup


def _heldout_run(state):
    _bellhop_process(state)
    if state["run_type"] == "A":
        from acoustix.io.bellhop_out import read_arr_any

        return read_arr_any(state["root"] + ".arr")
    from acoustix.io.shd import read_shd

    return read_shd(state["root"] + ".shd")


def _heldout_accuracy(state, out):
    import shutil

    h = _heldout()
    case, rt = state["case"], state["run_type"]
    shutil.rmtree(state["tmp"], ignore_errors=True)
    if rt == "A":
        # every eigenray with <= 3 reflections against the exact arcs: (signature, delay), none left out
        # (arrivals within 1e-3 rad of the ray grazing the mixed-layer base included: the reference
        # refuses a depth jump between the two ray families there, the tracer seeds rays beside it)
        singular = h.node_grazing_angles_rad(case)
        near = lambda th: any(abs(th - a) < 1e-3 for a in singular)  # noqa: E731
        errs, missing, spurious, near_grazing = [], 0, 0, 0
        for rec in out["sources"][0]:
            want = h.exact_eigenrays(case, rec["depth_m"], rec["range_m"], 3)
            got = [a for a in rec["arrivals"] if a["n_surface"] + a["n_bottom"] <= 3]
            near_grazing += sum(near(np.radians(a["launch_angle_deg"])) for a in got)
            used = set()
            for w in want:
                cand = [k for k, a in enumerate(got) if k not in used and (a["n_surface"], a["n_bottom"]) == (w["n_surface"], w["n_bottom"])
                        and abs(a["delay_s"] - w["delay_s"]) < 1e-5]
                if not cand:
                    missing += 1
                    continue
                k = min(cand, key=lambda k: abs(got[k]["delay_s"] - w["delay_s"]))
                used.add(k)
                errs.append(abs(got[k]["delay_s"] - w["delay_s"]))
            spurious += len(got) - len(used)
        return {"vs": "exact circular arcs (tests/rays/exact_arcs.py), <= 3 reflections", "n_matched": len(errs),
                "n_missing": missing, "n_spurious": spurious, "n_arrivals_near_node_grazing": int(near_grazing),
                "median_abs_delay_error_s": float(np.median(errs)), "max_abs_delay_error_s": float(np.max(errs))}
    p = np.asarray(out.pressure)[0]
    rd, rr = np.asarray(out.receiver_depths_m, float), np.asarray(out.receiver_ranges_m, float)
    with np.errstate(divide="ignore"):
        tl = -20.0 * np.log10(np.abs(p))
    if rt == "CG":
        ref = -20.0 * np.log10(np.abs(h.image_field(case, rd, rr)))
        vs = "coherent image sum (60 reflections, Rayleigh bottom)"
    else:
        ref = np.array([[h.exact_incoherent_tl(case, z, r) for r in rr] for z in rd])
        vs = "incoherent sum of exact-arc eigenrays (<= 12 reflections, ray-tube spreading, Rayleigh |R|)"
    lit = (ref < 80.0) & (rr[None, :] > 100.0)
    err = np.abs(tl - ref)[lit]
    return {"vs": vs, "n_compared": int(lit.sum()), "median_abs_dtl_db": float(np.median(err)),
            "p90_abs_dtl_db": float(np.percentile(err, 90)), "max_abs_dtl_db": float(err.max())}


def _step_setup(name):
    def setup():
        import tempfile
        from pathlib import Path

        from acoustix.precision import set_precision

        set_precision("float64")
        from acoustix.cli.tl import tl_step_m
        from acoustix.io.bellhop import read_env

        text = _heldout().STEP_CASES[name.removeprefix("step_rule_")]
        tmp = Path(tempfile.mkdtemp(prefix="acoustix-bench-step-"))
        (tmp / "case.env").write_text(text)
        case = read_env(tmp / "case.env")
        fan = np.radians(np.linspace(case.angle_min_deg, case.angle_max_deg, case.n_beams))
        depth = float(np.min(np.asarray(case.environment.bathymetry.depth_m)))
        ds = tl_step_m(case.step_m, case.environment, float(np.max(case.receiver_ranges_m)))
        st = dict(case=case, fan=fan, ds=ds)
        fine = run(dict(st, ds=depth / 40.0))
        st["ref"] = {"tl_db": np.asarray(fine.tl_db), "receiver_ranges_m": np.asarray(case.receiver_ranges_m, float)}
        st["fine_ds"] = depth / 40.0
        st.pop("cpu_s", None)
        return st

    return setup


def _step_accuracy(state, out):
    acc = accuracy(state, out)
    acc.update(vs=f"the same field with a fine step ({state['fine_ds']:g} m)", rule_step_m=state["ds"])
    return acc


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
] + [
    bench.Case(name, f"held-out `acoustix bellhop` run ({_HELDOUT[name][1]}) against an independent truth (experiments/tl_heldout.py)",
               _heldout_setup(name), _heldout_run, accuracy=_heldout_accuracy, params={"case": name, "process": "fresh per call"}, n_warm=1)
    for name in _HELDOUT
] + [
    bench.Case(f"step_rule_{name}", f"TL step rule (acoustix.tl.smooth_step_m) on the held-out {name}: the rule's step against a fine step",
               _step_setup(f"step_rule_{name}"), run, accuracy=_step_accuracy, params={"case": name, "precision": "float64"}, n_warm=2,
               extra=_cpu)
    for name in ("thermocline_C", "upward_CB")
]

if __name__ == "__main__":
    raise SystemExit(bench.main(CASES, __file__))

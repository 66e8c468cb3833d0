"""Benchmark whole ``acoustix`` processes, as a user runs them (protocol: acoustix.experiments.bench).

    .venv/bin/python experiments/bench_startup.py [--out DIR] [--case NAME] [--list]

Each timed call is one fresh ``python -m acoustix ...`` process, start to exit. Every case gets its own
empty compilation cache (``ACOUSTIX_CACHE_DIR`` in a temporary folder), so ``cold_s`` is the first
process on a machine (everything compiled) and ``warm_s`` are later processes (programs loaded from
the cache). Targets (issue 12, quiet 2-core machine): ``--help`` <= 0.3 s; ``arrivals`` of the thesis
``.env`` <= 5 s cold, <= 1.5 s warm (Bellhop's one-shot: 0.46 s); ``localise`` on the isovelocity
and shallow-downward ``.env`` files <= 5 s cold, <= 1.5 s warm, within 1 cm; ``demo`` <= 20 s cold,
<= 8 s warm.

``extra.calls`` gives, per process (cold first), its wall and CPU seconds (user + system, from
``getrusage`` of the child: a loaded machine stretches wall time far more than CPU time) and the
1-minute load average when it started. The localise cases localise the grid receiver nearest
1000 m range and 40 m depth from Bellhop's own delays of its first five paths (the
strongest arrival of each bounce signature, ``../shared/reference``), so ``extra.error_m`` is the
distance to that receiver.
"""

from __future__ import annotations

import gzip
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from acoustix.experiments import bench

THESIS_ENV = "iso_A_2001_step1.env"


def _bellhop_delays(reference: str, tmp: Path) -> dict:
    """Write ``{tmp}/delays.json``: Bellhop's delays at the grid receiver nearest (1000 m, 40 m), the
    strongest arrival of each (surface bounces, bottom bounces, launch sign) group, the first five."""
    path = bench.reference_dir() / "bellhop" / reference
    with gzip.open(path, "rt") as f:
        receivers = json.load(f)["receivers"]
    rx = min(receivers, key=lambda r: abs(r["range_m"] - 1000.0) / 10.0 + abs(r["depth_m"] - 40.0))
    best: dict = {}
    for a in rx["arrivals"]:
        key = (a["n_top_bounces"], a["n_bot_bounces"], a["src_angle_deg"] < 0)
        if key not in best or a["amp_abs"] > best[key]["amp_abs"]:
            best[key] = a
    delays = sorted(a["delay_s"] for a in best.values())[:5]
    (tmp / "delays.json").write_text(json.dumps({"delays_s": delays}))
    return {"range_m": rx["range_m"], "depth_m": rx["depth_m"], "delays_s": delays}


def _cli_setup(*args: str, needs: str | None = None, out_flag: str | None = None, delays_from: str | None = None):
    def setup():
        if needs is not None:
            path = bench.reference_dir() / "bellhop" / needs
            if not path.exists():
                raise FileNotFoundError(f"{path}: Bellhop reference case not found (set ACOUSTIX_REFERENCE_DIR)")
        tmp = Path(tempfile.mkdtemp(prefix="acoustix-bench-startup-"))
        truth = _bellhop_delays(delays_from, tmp) if delays_from else None
        env = dict(os.environ, ACOUSTIX_CACHE_DIR=str(tmp / "jax-cache"), JAX_PLATFORMS="cpu", ACOUSTIX_PROGRESS="0")
        argv = [a.replace("{ref}", str(bench.reference_dir() / "bellhop")).replace("{tmp}", str(tmp)) for a in args]
        return {"tmp": tmp, "env": env, "argv": argv, "out_flag": out_flag, "calls": 0, "info": [], "truth": truth}

    return setup


def _run(state):
    argv = list(state["argv"])
    if state["out_flag"]:  # a fresh output folder per process (the demo refuses a used one)
        argv += [state["out_flag"], str(state["tmp"] / f"out-{state['calls']}")]
    state["calls"] += 1
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "acoustix", *argv], env=state["env"], capture_output=True, text=True,
                         timeout=1200, cwd=state["tmp"])
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    state["info"].append({"wall_s": round(wall, 3), "cpu_s": round(cpu, 3), "loadavg_1": load})
    if res.returncode != 0:
        raise RuntimeError(f"acoustix {' '.join(argv)} exited {res.returncode}: {res.stderr.strip()[-500:]}")
    return res.stdout


def _extra(state, out):
    cache = state["tmp"] / "jax-cache"
    files = [p for p in cache.iterdir() if p.is_file()] if cache.is_dir() else []
    info = {"cache_entries": len(files), "cache_mib": round(sum(p.stat().st_size for p in files) / 2**20, 2),
            "stdout_tail": out.strip().splitlines()[-1] if out.strip() else "", "calls": state["info"]}
    truth = state.get("truth")
    if truth is not None:
        res = json.loads(out)
        sol = res["solutions"][0] if res.get("solutions") else None
        info["truth"] = {"range_m": truth["range_m"], "depth_m": truth["depth_m"]}
        info["solution"] = sol
        info["error_m"] = (None if sol is None else
                           float(((sol["range_m"] - truth["range_m"]) ** 2 + (sol["depth_m"] - truth["depth_m"]) ** 2) ** 0.5))
        info.update({k: res.get(k) for k in ("compile_s", "runtime_s", "coarse_grid_s")})
        out = ""
    files = [p for p in cache.rglob("*") if p.is_file()] if cache.is_dir() else []
    info["cache_entries"], info["cache_mib"] = len(files), round(sum(p.stat().st_size for p in files) / 2**20, 2)
    shutil.rmtree(state["tmp"], ignore_errors=True)
    return info


CASES = [
    bench.Case("cli_help", "`acoustix --help`: whole process (JAX is not imported)", _cli_setup("--help"), _run,
               extra=_extra, params={"target_s": 0.3}),
    bench.Case("cli_version", "`acoustix --version`: whole process", _cli_setup("--version"), _run, extra=_extra,
               params={"target_s": 0.3}),
    bench.Case("cli_arrivals_thesis_env", f"`acoustix arrivals {THESIS_ENV} --json`: first process with an empty compilation "
               "cache (cold) and later processes (warm), start to exit", _cli_setup("arrivals", "{ref}/" + THESIS_ENV, "--json",
                                                                                      "{tmp}/arrivals.json", needs=THESIS_ENV),
               _run, extra=_extra, bellhop=("iso_A_2001",), n_warm=3,
               params={"env": THESIS_ENV, "n_receivers": 3116, "target_cold_s": 5.0, "target_warm_s": 1.5}),
    bench.Case("cli_localise_isovelocity_env", "`acoustix localise iso_A_2001_step1.env --delays` (Bellhop's delays at the receiver nearest 1000 m, 40 m): "
               "first process with an empty cache (cold) and later ones (warm)",
               _cli_setup("localise", "{ref}/iso_A_2001_step1.env", "--delays", "{tmp}/delays.json", needs="iso_A_2001_step1.env",
                          delays_from="thesis_isovelocity_step1m.json.gz"),
               _run, extra=_extra, n_warm=2, params={"target_cold_s": 5.0, "target_warm_s": 1.5, "target_error_m": 0.01}),
    bench.Case("cli_localise_shallow_downward_env", "`acoustix localise sdown_A_2001_step1.env --delays` (Bellhop's delays at the receiver nearest 1000 m, "
               "40 m): first process with an empty cache (cold) and later ones (warm)",
               _cli_setup("localise", "{ref}/sdown_A_2001_step1.env", "--delays", "{tmp}/delays.json", needs="sdown_A_2001_step1.env",
                          delays_from="shallow_downward_step1m.json.gz"),
               _run, extra=_extra, n_warm=2, params={"target_cold_s": 5.0, "target_warm_s": 1.5, "target_error_m": 0.01}),
    bench.Case("cli_demo", "`acoustix demo`: first process with an empty compilation cache (cold) and later ones (warm)",
               _cli_setup("demo", out_flag="--out"), _run, extra=_extra, n_warm=2,
               params={"target_cold_s": 20.0, "target_warm_s": 8.0}),
]


if __name__ == "__main__":
    # whole processes under a loaded machine can take minutes: a longer default per-case limit
    raise SystemExit(bench.main(CASES, __file__, argv=["--timeout", "1800", *sys.argv[1:]]))

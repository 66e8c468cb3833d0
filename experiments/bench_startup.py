"""Benchmark whole ``acoustix`` processes, as a user runs them (protocol: acoustix.experiments.bench).

    .venv/bin/python experiments/bench_startup.py [--out DIR] [--case NAME] [--list]

Each timed call is one fresh ``python -m acoustix ...`` process, start to exit. Every case gets its own
empty compilation cache (``ACOUSTIX_CACHE_DIR`` in a temporary folder), so ``cold_s`` is the first
process on a machine (everything compiled) and ``warm_s`` are later processes (programs loaded from
the cache). Targets (issue 12, quiet 2-core machine): ``--help`` <= 0.3 s; ``arrivals`` of the thesis
``.env`` <= 5 s cold, <= 1.5 s warm (Bellhop's one-shot: 0.46 s); ``demo`` <= 20 s cold, <= 8 s warm.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from acoustix.experiments import bench

THESIS_ENV = "iso_A_2001_step1.env"


def _cli_setup(*args: str, needs: str | None = None, out_flag: str | None = None):
    def setup():
        if needs is not None:
            path = bench.reference_dir() / "bellhop" / needs
            if not path.exists():
                raise FileNotFoundError(f"{path}: Bellhop reference case not found (set ACOUSTIX_REFERENCE_DIR)")
        tmp = Path(tempfile.mkdtemp(prefix="acoustix-bench-startup-"))
        env = dict(os.environ, ACOUSTIX_CACHE_DIR=str(tmp / "jax-cache"), JAX_PLATFORMS="cpu", ACOUSTIX_PROGRESS="0")
        argv = [a.replace("{ref}", str(bench.reference_dir() / "bellhop")).replace("{tmp}", str(tmp)) for a in args]
        return {"tmp": tmp, "env": env, "argv": argv, "out_flag": out_flag, "calls": 0}

    return setup


def _run(state):
    argv = list(state["argv"])
    if state["out_flag"]:  # a fresh output folder per process (the demo refuses a used one)
        argv += [state["out_flag"], str(state["tmp"] / f"out-{state['calls']}")]
    state["calls"] += 1
    res = subprocess.run([sys.executable, "-m", "acoustix", *argv], env=state["env"], capture_output=True, text=True,
                         timeout=1200, cwd=state["tmp"])
    if res.returncode != 0:
        raise RuntimeError(f"acoustix {' '.join(argv)} exited {res.returncode}: {res.stderr.strip()[-500:]}")
    return res.stdout


def _extra(state, out):
    cache = state["tmp"] / "jax-cache"
    files = [p for p in cache.iterdir() if p.is_file()] if cache.is_dir() else []
    info = {"cache_entries": len(files), "cache_mib": round(sum(p.stat().st_size for p in files) / 2**20, 2),
            "stdout_tail": out.strip().splitlines()[-1] if out.strip() else ""}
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
    bench.Case("cli_demo", "`acoustix demo`: first process with an empty compilation cache (cold) and later ones (warm)",
               _cli_setup("demo", out_flag="--out"), _run, extra=_extra, n_warm=2,
               params={"target_cold_s": 20.0, "target_warm_s": 8.0}),
]


if __name__ == "__main__":
    # whole processes under a loaded machine can take minutes: a longer default per-case limit
    raise SystemExit(bench.main(CASES, __file__, argv=["--timeout", "1800", *sys.argv[1:]]))

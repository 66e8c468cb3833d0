"""Benchmark: the runner's memory is flat in the number of receivers (issue #17).

The thesis box's image-method arrivals job (``configs/thesis_default.toml``, figures on) run end to
end by ``run_experiment`` at 3,116, ~30 k and ~300 k receivers (the same box, finer grids), each in
its own process. Each record's ``peak_rss_mib`` against its ``setup_peak_rss_mib`` (interpreter, JAX
and the config) is what the run itself took, and ``extra.peak_anon_rss_mib`` (sampled every 10 ms)
the part of it that is not file-backed pages of the memory-mapped arrays: chunks are computed and saved one at a time, a point's
arrays are assembled into memory-mapped files, ``results.csv`` is written in blocks of receivers and
the summary reduced in blocks, so the growth should stay far below the results' own size
(``extra.results_mib``: the chunk files' arrays). Before this change (arrays concatenated in memory,
the table built whole) 301 k receivers peaked at 535 MB against 273 MB for 3,116.

Run: ``python experiments/bench_runner_memory.py [--out bench-results]`` (``make bench`` runs all).
"""

from __future__ import annotations

import itertools
import tempfile
from pathlib import Path

import numpy as np

from acoustix.experiments import bench

CONFIG = bench.REPO_ROOT / "configs" / "thesis_default.toml"
_counter = itertools.count()
# (range step, depth step) of the 150 m x 80 m box: 76 x 41, 751 x 101 and 1501 x 201 receivers
GRIDS = {"3k": (2.0, 2.0), "76k": (0.2, 0.8), "302k": (0.1, 0.4)}


def _setup(grid):
    def setup():
        from acoustix.experiments.config import load_config

        dr, dz = GRIDS[grid]
        text = CONFIG.read_text()
        for axis, step in (("ranges_m", dr), ("depths_m", dz)):
            line = next(ln for ln in text.splitlines() if ln.startswith(f"{axis} ="))
            text = text.replace(line, line.replace("step = 2.0", f"step = {step}"))
        tmp = Path(tempfile.mkdtemp(prefix="acoustix-bench-runner-memory-"))
        (tmp / "c.toml").write_text(text + "\n[run]\nchunk_size = 4096\n")
        cfg = load_config(tmp / "c.toml")
        assert cfg.receivers.count() > 1000
        return {"cfg": cfg, "tmp": tmp}

    return setup


def _anon_mib() -> float | None:
    """This process's anonymous resident memory (Linux ``RssAnon``): the peak RSS also counts the
    pages of the memory-mapped arrays, which are file-backed and which the OS drops under pressure."""
    try:
        with open("/proc/self/status") as f:
            return next(int(ln.split()[1]) / 1024 for ln in f if ln.startswith("RssAnon:"))
    except (OSError, StopIteration):
        return None


def run(state):
    import threading

    from acoustix.experiments.runner import run_experiment

    state["out"] = out = state["tmp"] / f"run{next(_counter)}"
    peak, stop = [_anon_mib()], threading.Event()

    def sample():
        while not stop.wait(0.01):
            peak.append(_anon_mib())

    t = threading.Thread(target=sample, daemon=True)
    t.start()
    try:
        res = run_experiment(state["cfg"], out=out, progress=False, log=lambda msg: None)
    finally:
        stop.set()
        t.join()
    state["peak_anon_mib"] = max((p for p in peak if p is not None), default=None)
    assert res.chunks_computed == res.chunks_total
    return res


def extra(state, res):
    arrays = 0
    for f in sorted((state["out"] / "chunks").glob("*.npz")):
        with np.load(f) as z:
            arrays += sum(z[k].nbytes for k in z.files)
    return {"n_receivers": state["cfg"].receivers.count(), "peak_anon_rss_mib": state["peak_anon_mib"], "results_mib": arrays / 2**20,
            "results_csv_mib": (state["out"] / "results.csv").stat().st_size / 2**20,
            "figures": res.summary and sorted(p.name for p in state["out"].glob("*.png"))}


CASES = [bench.Case(f"runner_memory_{g}", f"arrivals job end to end (image method, figures on) at the {g}-receiver grid: peak memory vs setup",
                     _setup(g), run, extra=extra, params={"grid_steps_m": GRIDS[g]}, n_warm=1) for g in GRIDS]

if __name__ == "__main__":
    raise SystemExit(bench.main(CASES, __file__))

"""Benchmark: the signal study (``configs/signal_study.toml``, thesis ch. 5 plus its Monte Carlo) end to
end through the runner into a fresh temporary run folder: 5 codes x 2 modulations, 16 SNRs x 100
trials, the noise-free table and every figure. Target (issue 18): <= 60 s on 2 cores. ``cpu_s`` is
the process's CPU time for the run (all threads), which the machine's load does not inflate.

    .venv/bin/python experiments/bench_signal_study.py [--out DIR] [--case NAME] [--list]
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from acoustix.experiments import bench

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "signal_study.toml"


def _setup():
    from acoustix.experiments.config import load_config

    return {"cfg": load_config(CONFIG), "runs": []}


def _run(state):
    import resource

    from acoustix.experiments.runner import run_experiment

    folder = Path(tempfile.mkdtemp(prefix="acoustix-bench-signal-study-"))
    state["runs"].append(folder)
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    result = run_experiment(state["cfg"], out=folder / "run", fresh=True, progress=False, log=lambda *a, **k: None)
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    state["cpu_s"] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return result


def _accuracy(state, result):
    import csv

    rows = list(csv.DictReader(open(state["runs"][-1] / "run" / "results.csv")))
    out = {"rows": len(rows), "cpu_s_last_run": state["cpu_s"],
           "p_detect_at_minus_10_db": {f"{r['code']}+{r['modulation']}": float(r["p_detect"])
                                       for r in rows if float(r["snr_db"]) == -10.0}}
    for f in state["runs"]:
        shutil.rmtree(f, ignore_errors=True)
    return out


CASES = [bench.Case("signal_study_full", "configs/signal_study.toml end to end (Monte Carlo, table, figures)",
                    _setup, _run, accuracy=_accuracy, params={"config": "configs/signal_study.toml"}, n_warm=1)]

if __name__ == "__main__":
    raise SystemExit(bench.main(CASES, __file__))

"""Benchmark of the localisers (protocol: acoustix.experiments.bench; run by ``make bench``).

Cases (shared machines make timings noisy: each record carries the load average):

1. ``table7_1_experiment``: the whole ``configs/table7_1.toml`` experiment (both localisers, six rows,
   18,696 fixes each) as a fresh ``acoustix run`` process: wall time including Python start, JAX
   compilation and figures; target < 30 s on 2 cores (the thesis: about 7 hours). Its accuracy block
   holds the gradient localiser over the Table 7.1 box with exact delays: failure %, mean |e_r|, |e_z|
   (targets <= 0.5 % and <= 5 cm; the thesis's best row: 3 %, 9.9 m, 1.8 m) and every row beside the
   thesis's.
2. ``warm_fix_gradient`` / ``warm_fix_exhaustive``: one fix; cold = first call with compilation, warm =
   median of 30 calls on different receivers; target < 10 ms for the gradient localiser (thesis: 1.3 s).
3. ``noise_10us_vs_crlb``: RMSE / CRLB of the gradient localiser with 10 us delay noise over the box;
   target <= 1.2.

Usage: ``python experiments/bench_localise.py [--out DIR] [--case NAME] [--list]``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from acoustix.experiments import bench

ROOT = Path(__file__).resolve().parents[1]


def _table_setup():
    return {"tmp": Path(tempfile.mkdtemp(prefix="bench-table7_1-")), "n": 0}


def _table_run(state):
    state["n"] += 1
    out = state["tmp"] / f"run{state['n']}"
    res = subprocess.run([sys.executable, "-m", "acoustix.cli.main", "run", str(ROOT / "configs" / "table7_1.toml"),
                          "--out", str(out), "--no-progress"], capture_output=True, text=True, cwd=state["tmp"])
    if res.returncode != 0:
        raise RuntimeError(res.stderr.strip().splitlines()[-1] if res.stderr.strip() else f"exit {res.returncode}")
    return out


def _table_accuracy(state, out):
    meta = json.loads((out / "run.json").read_text())
    summary = json.loads((out / "summary.json").read_text())["result"]
    rows = [{"parameters": p["parameters"], "gradient": p["gradient"], "exhaustive": p["exhaustive"],
             "thesis": p.get("thesis_table_7_1")} for p in summary["points"]]
    g = [p["gradient"] for p in summary["points"]]
    return {
        "target_wall_s": 30.0, "stages_s": meta["stages_s"], "n_fixes_per_localiser": sum(x["n_fixes"] for x in g),
        "gradient_exact_box": {
            "fail_pct": max(x["fail_pct"] for x in g),
            "mean_abs_e_r_m": max(x["mean_abs_e_r_m"] for x in g),
            "mean_abs_e_z_m": max(x["mean_abs_e_z_m"] for x in g),
            "targets": {"fail_pct": 0.5, "mean_abs_e_m": 0.05},
        },
        "rows": rows,
    }


def _fix_setup(which):
    def setup():
        import jax
        import jax.numpy as jnp
        import numpy as np

        jax.config.update("jax_enable_x64", True)
        from acoustix.experiments import build
        from acoustix.experiments.config import load_config
        from acoustix.experiments.jobs.localise import max_delay_s
        from acoustix.localisation import exhaustive as ex
        from acoustix.localisation import gradient as gr

        cfg = load_config(ROOT / "configs" / "table7_1.toml").at({"localise.exhaustive_ds_m": 1.0, "localise.exhaustive_ray_amount": 200})
        model, box, st = build.delay_model(cfg), build.search_box(cfg), build.gradient_settings(cfg)
        if which == "gradient":
            fn, args = gr.localise_one_jit, (model, box, st)
        else:
            fan, xst = build.exhaustive_fan(cfg, max_delay_s(cfg))
            fn, args = ex.localise_one_jit, (fan, xst)
        rng = np.random.default_rng(0)
        inputs = []
        for _ in range(32):
            d = jnp.sort(model(rng.uniform(50, 200), rng.uniform(10, 90))[0])
            inputs.append((d, jnp.ones(d.shape, bool)))
        return {"fn": fn, "args": args, "inputs": inputs, "i": 0}

    return setup


def _fix_run(state):
    import jax

    d, m = state["inputs"][state["i"] % len(state["inputs"])]
    state["i"] += 1
    return jax.block_until_ready(state["fn"](*state["args"], d, m))


def _noise_setup():
    return {}


def _noise_run(state):
    from acoustix.experiments.config import load_config
    from acoustix.experiments.runner import run_experiment

    import dataclasses

    cfg = load_config(ROOT / "configs" / "table7_1.toml")
    cfg = dataclasses.replace(cfg, name="bench-crlb", sweep=type(cfg.sweep)(),
                              localise=dataclasses.replace(cfg.localise, method="gradient", scenario="noise_10us"),
                              output=dataclasses.replace(cfg.output, figures=False))
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = run_experiment(cfg, out=Path(d) / "run", progress=False, log=lambda m: None)
        wall = time.perf_counter() - t0
    g = res.summary["result"]["points"][0]["gradient"]
    return {"sigma_s": 1e-5, "n_fixes": g["n_fixes"], "fail_pct": g["fail_pct"], "rmse_m": g["rmse_m"], "crlb_rms_m": g["crlb_rms_m"],
            "rmse_over_crlb": g["rmse_over_crlb"], "target": 1.2, "meets_target": g["rmse_over_crlb"] <= 1.2, "wall_s": wall}


def _noise_accuracy(state, out):
    return out


CASES = [
    bench.Case("table7_1_experiment", "the whole configs/table7_1.toml run (2 localisers x 6 rows x 3116 fixes), fresh process",
               _table_setup, _table_run, accuracy=_table_accuracy, params={"n_fixes": 2 * 18696}, n_warm=0),
    bench.Case("warm_fix_gradient", "one gradient-refined fix (exact delays, thesis box)", _fix_setup("gradient"), _fix_run,
               params={"localiser": "gradient"}, n_warm=30),
    bench.Case("warm_fix_exhaustive", "one exhaustive fix (ds 1 m, 200 rays, x_t 3 m)", _fix_setup("exhaustive"), _fix_run,
               params={"localiser": "exhaustive"}, n_warm=30),
    bench.Case("noise_10us_vs_crlb", "gradient localiser RMSE vs the Cramer-Rao bound, 10 us delay noise, 3116 fixes",
               _noise_setup, _noise_run, accuracy=_noise_accuracy, params={"sigma_s": 1e-5}, n_warm=0),
]

if __name__ == "__main__":
    raise SystemExit(bench.main(CASES, __file__))

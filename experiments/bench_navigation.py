"""Benchmark of single-beacon navigation (protocol: acoustix.experiments.bench; run by ``make bench``).

Cases (shared machines make timings noisy: each record carries the load average):

1. ``mission_30min_image``: one 30 min mission of ``configs/navigation.toml`` (900 pings: simulate the
   truth, DVL and pings, run the EKF as one ``lax.scan``), image delay model; warm median. The
   real-time factor ``1800 s / warm`` is in ``extra``; target >= 1000.
2. ``mission_30min_image_mc50``: the same mission vmapped over 50 Monte-Carlo runs (one call); extra
   has the aggregate real-time factor (50 x 1800 s per wall second).
3. ``ekf_step_image``: one jitted EKF step (prediction, re-synchronisation, robust iterated update);
   warm median; target <= 1 ms.

Usage: ``python experiments/bench_navigation.py [--out DIR] [--case NAME] [--list]``.
"""

from __future__ import annotations

from pathlib import Path

from acoustix.experiments import bench

ROOT = Path(__file__).resolve().parents[1]


def _setup(n_runs: int):
    def setup():
        import jax

        jax.config.update("jax_enable_x64", True)
        from acoustix.experiments.config import load_config
        from acoustix.experiments.jobs.navigate import _build
        from acoustix.navigation.montecarlo import run_keys

        cfg = load_config(ROOT / "configs" / "navigation.toml")
        model, mission, sensors, pings, st = _build(cfg)
        return {"args": (model, model, mission, sensors, pings, st), "keys": run_keys(0, range(n_runs)), "n_runs": n_runs,
                "mission_s": float(mission.n_pings * cfg.navigation.ping_interval_s)}
    return setup


def _run(state):
    import jax

    from acoustix.navigation.montecarlo import run_batch

    return jax.block_until_ready(run_batch(*state["args"], state["keys"]))


def _mission_extra(state, out):
    import numpy as np

    e = out["filter_m"] - out["truth_m"]
    return {"mission_s": state["mission_s"], "n_runs": state["n_runs"],
            "final_horizontal_error_m_mean": float(np.mean(np.hypot(e[:, -1, 0], e[:, -1, 1])))}


def _step_setup():
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    from acoustix.experiments.config import load_config
    from acoustix.experiments.jobs.navigate import _build
    from acoustix.navigation import initial_state, simulate
    from acoustix.navigation.ekf import ekf_step

    cfg = load_config(ROOT / "configs" / "navigation.toml")
    model, mission, sensors, pings, st = _build(cfg)
    truth, meas = jax.jit(simulate)(model, mission, sensors, pings, jax.random.PRNGKey(0))
    x0, P0 = initial_state(truth.position_m[99], sensors)
    step = jax.jit(lambda x, P, inc, obs, mask, surf: ekf_step(model, st, x, P, inc, obs, mask, surf))
    return {"step": step, "args": (x0, P0 * 0.01, meas.dr_increment_m[100], meas.delay_s[100], meas.mask[100], jnp.asarray(False))}


def _step_run(state):
    import jax

    return jax.block_until_ready(state["step"](*state["args"]))


CASES = [
    bench.Case("mission_30min_image", "one 30 min mission (900 pings), simulate + EKF scan, image model", _setup(1), _run,
               extra=_mission_extra, params={"pings": 900, "runs": 1}, n_warm=5),
    bench.Case("mission_30min_image_mc50", "50 Monte-Carlo runs of the 30 min mission in one vmapped call", _setup(50), _run,
               extra=_mission_extra, params={"pings": 900, "runs": 50}, n_warm=2),
    bench.Case("ekf_step_image", "one jitted EKF step (predict, resync, robust iterated update: 15 starts x 3 iterations)",
               _step_setup, _step_run, params={"n_starts": 15, "n_iterations": 3}, n_warm=50),
]

if __name__ == "__main__":
    raise SystemExit(bench.main(CASES, __file__))

"""Benchmark of single-beacon navigation (protocol: acoustix.experiments.bench; run by ``make bench``).

Cases (shared machines make timings noisy: each record carries the load average):

1. ``mission_30min_image``: one 30 min mission of ``configs/navigation.toml`` (900 pings: simulate the
   truth, DVL and pings, run the EKF as one ``lax.scan``), image delay model; warm median. The
   real-time factor ``1800 s / warm`` is in ``extra``; target >= 1000.
2. ``mission_30min_image_mc50``: the same mission vmapped over 50 Monte-Carlo runs (one call); extra
   has the aggregate real-time factor (50 x 1800 s per wall second).
3. ``ekf_step_image``: one jitted EKF step (prediction, re-synchronisation, robust iterated update);
   warm median; target <= 1 ms.

4. ``unknown_bearing_particle``: 4 runs of a 5 min survey (two turns) whose start bearing is unknown
   (particles uniform on the ring of the start range): particle filter for 100 pings, then the EKF.
   accuracy: the particle cloud's bearing error at pings 0, 20, 40, 60, 80, 99 and the EKF's horizontal
   RMSE / final error afterwards.

5. ``mission_30min_rays_reuse``: one 30 min mission of ``configs/navigation_refracting.toml`` (table
   SSP, the ray tracer for truth and filter) with ray reuse on (each ping's eigenrays carried from the
   last ping's by a paraxial launch-angle prediction and early-exit Newton shooting,
   :mod:`acoustix.navigation.shoot`; a fresh search every 15 pings or when a path is lost); warm
   median; the real-time factor is in ``extra``; target >= 50.
6. ``eigenrays_fresh_vs_warm``: one evaluation of the refracting delay model at a position 3 m from the
   last: the model's fresh search (181-ray fan over the whole budget, bracketing), the same refined by
   Newton, the early-exit fresh search of :func:`acoustix.navigation.rayreuse.fresh_rays`, and the
   carried step (:func:`~acoustix.navigation.rayreuse.carry_step`: the timed call); ``extra`` has the
   times, the speed-ups and the largest delay difference against the fresh search refined by Newton.

7. ``mission_30min_waveform``: one 30 min mission of ``configs/navigation_waveform.toml`` (image
   model; every ping through the waveform chain: a 127-chip Gold code through the channel with each
   path's Doppler at 1.5 m/s, 101.6 kHz recording at 20 dB SNR, matched filter time-scaled by the DVL
   Doppler estimate, peaks), simulate + EKF; warm median (the real-time factor is ``mission_s`` over
   it); ``extra`` has the filter's RMSEs and NEES after 5 min and the peaks per heard ping.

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
        model, mission, sensors, pings, st, _ = _build(cfg)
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
    model, mission, sensors, pings, st, _ = _build(cfg)
    truth, meas = jax.jit(simulate)(model, mission, sensors, pings, jax.random.PRNGKey(0))
    x0, P0 = initial_state(truth.position_m[99], sensors)
    step = jax.jit(lambda x, P, inc, vel, obs, mask, surf: ekf_step(model, st, x, P, inc, vel, obs, mask, surf))
    return {"step": step, "args": (x0, P0 * 0.01, meas.dr_increment_m[100], meas.dvl_after_m_s[100], meas.delay_s[100], meas.mask[100], jnp.asarray(False))}


def _step_run(state):
    import jax

    return jax.block_until_ready(state["step"](*state["args"]))


def _pf_setup():
    import jax
    import jax.numpy as jnp
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from acoustix.localisation.models import ImageDelayModel
    from acoustix.navigation import PingModel, SensorModel, filter_settings, initial_state, make_mission, simulate
    from acoustix.navigation.particle import ParticleSettings, particle_then_ekf, ring_prior

    model = ImageDelayModel(jnp.asarray(65.0), jnp.asarray(100.0), jnp.asarray(1500.0), max_bounces=2)
    wp = [[60.0, -80.0, 30.0], [160.0, -80.0, 30.0], [160.0, -50.0, 40.0], [60.0, -50.0, 40.0], [60.0, -20.0, 40.0], [160.0, -20.0, 40.0]]
    m = make_mission(wp, 1.5, 2.0)
    sens = SensorModel(dvl_noise_m_s=0.02, heading_bias_rad=np.radians(0.1), scale_factor=0.01, random_walk_m_s_per_sqrt_s=5e-4,
                       initial_position_sigma_m=3.0)
    st = filter_settings(sens, 10e-6, 2.0, m.n_sub, n_starts=6, n_iterations=2)
    ps = ParticleSettings()

    def one(key):
        k1, k2, k3 = jax.random.split(key, 3)
        truth, meas = simulate(model, m, sens, PingModel(), k1)
        _, P0 = initial_state(meas.dr_start_m, sens)
        means, _, track = particle_then_ekf(model, st, ps, meas, ring_prior(k2, meas.dr_start_m, 3.0, 3.0, P0, ps.n_particles), k3, 100)
        return truth.position_m, means, track.position_m

    return {"fn": jax.jit(jax.vmap(one)), "keys": jax.random.split(jax.random.PRNGKey(0), 4)}


def _pf_run(state):
    import jax

    return jax.block_until_ready(state["fn"](state["keys"]))


def _pf_accuracy(state, out):
    import numpy as np

    tp, means, ek = (np.asarray(a) for a in out)
    n = means.shape[1]
    db = np.degrees(np.angle(np.exp(1j * (np.arctan2(means[..., 1], means[..., 0]) - np.arctan2(tp[:, :n, 1], tp[:, :n, 0])))))
    e = ek - tp[:, n:]
    h = np.hypot(e[..., 0], e[..., 1])
    pick = [0, 20, 40, 60, 80, n - 1]
    return {"bearing_error_deg_at_pings": {str(k): np.round(db[:, k], 2).tolist() for k in pick},
            "ekf_horizontal_rmse_m": np.sqrt(np.mean(h**2, axis=1)).round(3).tolist(), "ekf_final_horizontal_error_m": h[:, -1].round(3).tolist()}


def _rays_setup():
    import jax

    jax.config.update("jax_enable_x64", True)
    from acoustix.experiments.config import load_config
    from acoustix.experiments.jobs.navigate import _build
    from acoustix.navigation.montecarlo import run_keys, run_single

    cfg = load_config(ROOT / "configs" / "navigation_refracting.toml")
    model, mission, sensors, pings, st, reuse = _build(cfg)
    key = run_keys(0, [0])[0]
    fn = run_single.lower(model, model, mission, sensors, pings, st, key, reuse).compile()
    return {"fn": fn, "args": (model, model, mission, sensors, pings, st, key, reuse), "n_runs": 1,
            "mission_s": float(mission.n_pings * cfg.navigation.ping_interval_s), "reuse": reuse}


def _rays_run(state):
    import jax

    return jax.block_until_ready(state["fn"](*state["args"]))


def _rays_extra(state, out):
    import numpy as np

    e = out["filter_m"] - out["truth_m"]
    h = np.hypot(e[150:, 0], e[150:, 1])
    sh = state["reuse"].shoot
    return {"mission_s": state["mission_s"], "max_steps": sh.max_steps, "depth_tol_m": sh.depth_tol_m,
            "refresh_every": state["reuse"].refresh_every, "fresh_fraction_truth": float(np.mean(out["fresh_truth"])),
            "fresh_fraction_filter": float(np.mean(out["fresh_filter"])), "recentred_fraction_filter": float(np.mean(out["recentred_filter"])),
            "truth_traces_per_ping_mean": float(np.mean(out["traces_truth"])), "truth_traces_per_ping_max": int(np.max(out["traces_truth"])),
            "horizontal_rmse_after_300s_m": float(np.sqrt(np.mean(h**2))), "depth_rmse_after_300s_m": float(np.sqrt(np.mean(e[150:, 2] ** 2))),
            "nees_mean_after_300s": float(np.mean(out["nees"][150:]))}


def _eval_setup():
    import dataclasses
    import time

    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from acoustix.experiments.config import load_config
    from acoustix.experiments.jobs.navigate import _build
    from acoustix.navigation.rayreuse import carry_step, fresh_rays

    cfg = load_config(ROOT / "configs" / "navigation_refracting.toml")
    model, _, _, _, _, reuse = _build(cfg)
    r0, z0, r1, z1 = 150.0, 30.0, 152.8, 30.9
    rays = jax.jit(lambda r, z: fresh_rays(model, r, z, reuse))(r0, z0)
    fresh = jax.jit(lambda r, z: model(r, z))
    refined = dataclasses.replace(model, refine=True)
    fresh_newton = jax.jit(lambda r, z: refined(r, z))
    shot = jax.jit(lambda r, z: fresh_rays(model, r, z, reuse).delays(r, z))
    warm = jax.jit(lambda rays, r, z: carry_step(model, rays, r, z, 1, reuse)[0].delays(r, z))

    def timed(f, *a, n=5):
        jax.block_until_ready(f(*a))
        t = []
        for _ in range(n):
            t0 = time.perf_counter()
            jax.block_until_ready(f(*a))
            t.append(time.perf_counter() - t0)
        return float(np.median(t))

    dw, vw = warm(rays, r1, z1)
    df, vf = fresh_newton(r1, z1)
    got, want = np.sort(np.asarray(dw)[np.asarray(vw)]), np.sort(np.asarray(df)[np.asarray(vf)])
    same = len(got) == len(want)
    return {"fn": warm, "args": (rays, r1, z1), "fresh_s": timed(fresh, r1, z1), "fresh_newton_s": timed(fresh_newton, r1, z1),
            "fresh_shoot_s": timed(shot, r1, z1), "warm_s": timed(warm, rays, r1, z1), "paths": [len(got), len(want)],
            "max_delay_difference_s": float(np.max(np.abs(got - want))) if same else None}


def _eval_run(state):
    import jax

    return jax.block_until_ready(state["fn"](*state["args"]))


def _eval_extra(state, out):
    return {k: state[k] for k in ("fresh_s", "fresh_newton_s", "fresh_shoot_s", "warm_s", "paths", "max_delay_difference_s")} | {
        "speedup_vs_fresh": state["fresh_s"] / state["warm_s"], "speedup_vs_fresh_newton": state["fresh_newton_s"] / state["warm_s"]}


def _wave_setup():
    import jax

    jax.config.update("jax_enable_x64", True)
    from acoustix.experiments.config import load_config
    from acoustix.experiments.jobs.navigate import _build, _waveform
    from acoustix.navigation.montecarlo import run_batch, run_keys

    cfg = load_config(ROOT / "configs" / "navigation_waveform.toml")
    model, mission, sensors, pings, st, _ = _build(cfg)
    wave = _waveform(cfg, mission)
    keys = run_keys(0, [0])
    fn = run_batch.lower(model, model, mission, sensors, pings, st, keys, wave).compile()
    return {"fn": fn, "args": (model, model, mission, sensors, pings, st, keys, wave), "n_runs": 1,
            "mission_s": float(mission.n_pings * cfg.navigation.ping_interval_s)}


def _wave_extra(state, out):
    import numpy as np

    e = out["filter_m"][0] - out["truth_m"][0]
    h = np.hypot(e[150:, 0], e[150:, 1])
    obs, mask = np.asarray(out["observed_s"][0]), np.asarray(out["observed_mask"][0])
    return {"mission_s": state["mission_s"],
            "horizontal_rmse_after_300s_m": float(np.sqrt(np.mean(h**2))), "depth_rmse_after_300s_m": float(np.sqrt(np.mean(e[150:, 2] ** 2))),
            "nees_mean_after_300s": float(np.mean(out["nees"][0][150:])), "peaks_per_heard_ping": float(mask.sum(1)[mask.any(1)].mean()),
            "pings_used_fraction": float(np.mean(np.asarray(out["n_used"][0]) > 0))}


CASES = [
    bench.Case("mission_30min_image", "one 30 min mission (900 pings), simulate + EKF scan, image model", _setup(1), _run,
               extra=_mission_extra, params={"pings": 900, "runs": 1}, n_warm=5),
    bench.Case("mission_30min_image_mc50", "50 Monte-Carlo runs of the 30 min mission in one vmapped call", _setup(50), _run,
               extra=_mission_extra, params={"pings": 900, "runs": 50}, n_warm=2),
    bench.Case("ekf_step_image", "one jitted EKF step (predict, resync, robust iterated update: 15 starts x 3 iterations)",
               _step_setup, _step_run, params={"n_starts": 15, "n_iterations": 3}, n_warm=50),
    bench.Case("unknown_bearing_particle", "particle filter from an unknown start bearing (4000 particles, 100 pings), then EKF; 4 runs",
               _pf_setup, _pf_run, accuracy=_pf_accuracy, params={"particles": 4000, "runs": 4}, n_warm=0),
    bench.Case("mission_30min_rays_reuse", "one 30 min refracting mission (900 pings) through the ray tracer, ray reuse on", _rays_setup, _rays_run,
               extra=_rays_extra, params={"pings": 900, "runs": 1}, n_warm=1),
    bench.Case("mission_30min_waveform", "one 30 min mission (900 pings) measured through the waveform chain (channel with Doppler, "
               "matched filter, peaks), image model", _wave_setup, _rays_run, extra=_wave_extra, params={"pings": 900, "runs": 1}, n_warm=3),
    bench.Case("eigenrays_fresh_vs_warm", "one refracting eigenray evaluation: fresh fan search vs the carried step (paraxial prediction, early-exit shooting)",
               _eval_setup, _eval_run, extra=_eval_extra, params={"fan_rays": 181}, n_warm=5),
]

if __name__ == "__main__":
    raise SystemExit(bench.main(CASES, __file__))

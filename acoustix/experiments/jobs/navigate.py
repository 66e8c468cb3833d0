"""Job ``navigate``: track a moving vehicle from one beacon's multipath fused with dead reckoning.

The items are Monte-Carlo runs of the ``[navigation]`` mission: each chunk is one jitted, vmapped call
of :func:`acoustix.navigation.montecarlo.run_batch` (simulate the truth, the DVL and the pings, run the
EKF as one ``lax.scan`` over pings). The first ``fix_runs`` runs also get an independent fix of every
ping by the gradient localiser (:mod:`acoustix.localisation.gradient`), for comparison.

``summary.json`` -> ``result.navigation`` (the first sweep point; every point under ``result.points``):
``filter`` {horizontal_rmse_m, depth_rmse_m, final_horizontal_error_m, nees_mean, nees_bounds},
``dead_reckoning`` {horizontal_rmse_m, final_horizontal_error_m}, ``fixes`` {range_rmse_m, depth_rmse_m},
``realtime_factor`` (mission seconds of all runs per wall second of the compiled simulate + filter
call). RMSEs are over the pings after the first 5 minutes, per run, then averaged over runs; NEES is the
3-D position NEES, its Monte-Carlo mean per ping averaged over the same pings, with the 95 % interval
of that Monte-Carlo mean.

Through the ray tracer (``delay_model = "eigenrays"``) with ``ray_reuse`` (the default), truth and filter
carry their eigenrays from ping to ping (:mod:`acoustix.navigation.rayreuse`) and the runs are looped,
not vmapped (a fresh search is a ``lax.cond``); ``navigation.ray_reuse.fresh_search_fraction`` says how
often the filter searched afresh.

With ``measurement = "waveform"`` every ping goes through the signal chain
(:mod:`acoustix.navigation.waveform`: the ``[signal]`` code through the channel with each path's own
Doppler at the vehicle's velocity, the matched filter time-scaled by the receiver's DVL Doppler
estimate, peaks); ``delay_sigma_s`` is then only what the filter assumes.

This module is the only place that reads ``[navigation]`` (the core never sees a Config).
"""

from __future__ import annotations

import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.errors import ConfigError
from acoustix.experiments.jobs import Job, PointResult, point_report, register

SETTLE_S = 300.0  # RMSEs and NEES are taken after the first 5 minutes


def _check(cfg) -> None:
    nav, depth = cfg.navigation, cfg.environment.water_depth_m
    wp = nav.waypoints_m
    if len(wp) < 2:
        raise ConfigError(f"expected at least 2 waypoints, got {len(wp)}", key="navigation.waypoints_m")
    for i, row in enumerate(wp):
        key = f"navigation.waypoints_m[{i}]"
        if len(row) != 3:
            raise ConfigError(f"expected [x, y, depth] (3 numbers), got {list(row)}", key=key)
        if not 0 <= row[2] < depth:
            raise ConfigError(f"expected a depth in 0..{depth:g} m (environment.water_depth_m), got {row[2]:g} m", key=key)
    if nav.measurement == "waveform" and not _use_image(cfg) and not nav.ray_reuse:
        raise ConfigError("waveform measurements take the image method's paths or the ray tracer's carried eigenrays; set "
                          "navigation.ray_reuse = true or use the image method", key="navigation.measurement")
    if nav.ping_interval_s * nav.speed_m_s > 50.0:
        raise ConfigError(f"the vehicle moves {nav.ping_interval_s * nav.speed_m_s:g} m between pings; expected <= 50 m",
                          key="navigation.ping_interval_s")


def _use_image(cfg) -> bool:
    from acoustix.experiments.build import image_model_applies

    kind = cfg.navigation.delay_model
    if kind == "image" and not image_model_applies(cfg):
        raise ConfigError("the image method needs isovelocity water and a flat bottom; use 'eigenrays' or 'auto'", key="navigation.delay_model")
    return kind == "image" or (kind == "auto" and image_model_applies(cfg))


def _build(cfg):
    """Config -> (delay model, mission, sensors, pings, filter settings, ray-reuse settings or None)."""
    from acoustix.experiments import build
    from acoustix.navigation import FilterSettings, PingModel, SensorModel, make_mission

    _check(cfg)
    nav = cfg.navigation
    mission = make_mission(nav.waypoints_m, nav.speed_m_s, nav.ping_interval_s, dvl_rate_hz=nav.dvl_rate_hz, duration_s=nav.duration_s)
    reuse = None
    if _use_image(cfg):
        model = build.image_delay_model(cfg)
        n_starts, n_iter = 15, 3
    else:
        reach = float(np.max(np.hypot(np.asarray(nav.waypoints_m)[:, 0], np.asarray(nav.waypoints_m)[:, 1]))) + 20.0
        model = build.eigenray_delay_model(build.environment(cfg), cfg.source.depth_m, reach, cfg.rays.ds_m,
                                           max_bounces=cfg.arrivals.max_bounces, source_range_m=cfg.source.range_m)
        n_starts, n_iter = 3, 2
        if nav.ray_reuse:
            from acoustix.environment.environment import sound_speed_extremes
            from acoustix.navigation.rayreuse import reuse_settings

            c_min, c_max = sound_speed_extremes(model.env)
            nodes = max(0, len(cfg.environment.ssp.depths_m) - 2)
            reuse = reuse_settings(reach, cfg.environment.water_depth_m, cfg.rays.ds_m, cfg.arrivals.max_bounces, c_max / c_min, nodes,
                                   refresh_every=nav.ray_refresh_pings)
            # the update's model is the carried eigenrays' travel-time field: as cheap as the image method's
            n_starts, n_iter = 15, 3
    sensors = SensorModel(
        dvl_noise_m_s=nav.dvl_noise_m_s, heading_bias_rad=np.radians(nav.heading_bias_deg), scale_factor=nav.scale_factor_error,
        random_walk_m_s_per_sqrt_s=nav.dvl_random_walk_m_s_per_sqrt_s, initial_position_sigma_m=nav.initial_position_sigma_m,
        clock_offset_sigma_s=nav.clock_offset_sigma_s, clock_drift=nav.clock_drift_ppm * 1e-6, synchronised=nav.synchronised,
    )
    pings = PingModel(delay_sigma_s=nav.delay_sigma_s, ping_loss=nav.ping_loss, n_spurious=nav.spurious_peaks,
                      fixed_point_iterations=2 if _use_image(cfg) else 0)
    f = lambda v: jnp.asarray(v, dtype=float)  # noqa: E731
    st = FilterSettings(
        delay_sigma_s=f(max(nav.delay_sigma_s, 1e-6)), ping_interval_s=f(nav.ping_interval_s),
        dvl_dt_s=f(nav.ping_interval_s / mission.n_sub), dvl_noise_m_s=f(nav.dvl_noise_m_s),
        random_walk_m_s_per_sqrt_s=f(nav.dvl_random_walk_m_s_per_sqrt_s), gate_sigmas=f(nav.gate_sigmas),
        resync_sigma_s=f(sensors.resync_sigma_s), n_iterations=n_iter, n_starts=n_starts, synchronised=nav.synchronised,
    )
    return model, mission, sensors, pings, st, reuse


def _waveform(cfg, mission):
    """The waveform measurement chain of ``cfg`` (``navigation.measurement = "waveform"``), else None:
    the ``[signal]`` code modulated at ``navigation.waveform_sample_rate_hz``, a recording long enough
    for the latest path of up to ``arrivals.max_bounces`` reflections anywhere on the mission (plus
    the clock's offset and drift and the code's length)."""
    nav = cfg.navigation
    if nav.measurement != "waveform":
        return None
    import dataclasses
    import math

    from acoustix.environment.environment import sound_speed_extremes
    from acoustix.experiments import build
    from acoustix.experiments.jobs.signal_study import chips_for, template_for
    from acoustix.navigation.waveform import WaveformSettings, template_table

    fs = float(nav.waveform_sample_rate_hz)
    sig = dataclasses.replace(cfg.signal, sample_rate_hz=fs)
    x = jnp.asarray(template_for(sig, chips_for(sig.code), sig.modulation), dtype=float)
    env = build.environment(cfg)
    c_min, _ = sound_speed_extremes(env)
    wp = np.asarray(nav.waypoints_m, dtype=float)
    reach = float(np.max(np.hypot(wp[:, 0], wp[:, 1]))) + 20.0
    longest = math.hypot(reach, (cfg.arrivals.max_bounces + 1) * cfg.environment.water_depth_m) / c_min
    clock = 0.0 if nav.synchronised else 5.0 * nav.clock_offset_sigma_s + nav.clock_drift_ppm * 1e-6 * mission.n_pings * nav.ping_interval_s
    n_out = int(math.ceil(((longest + clock) * 1.05 + 2e-3) * fs)) + x.shape[0]
    n_out = 1024 * -(-n_out // 1024)
    return WaveformSettings(
        template=x, table=template_table(x, fs), snr_db=jnp.asarray(nav.waveform_snr_db, dtype=float),
        sound_speed_m_s=jnp.asarray(cfg.environment.sound_speed_m_s, dtype=float), env=env, sample_rate_hz=fs, n_out=n_out,
        detector=sig.detector, threshold_db=float(sig.threshold_db), min_separation=max(1, int(round(sig.min_separation_s * fs))),
        max_peaks=int(sig.max_peaks), relative_threshold_db=float(nav.waveform_relative_threshold_db),
        compensate=bool(nav.waveform_doppler_compensation))


def _n_items(cfg) -> int:
    _check(cfg)
    return cfg.navigation.monte_carlo


def _fixes(cfg, model, observed_s, observed_mask, truth_m):
    """Independent per-ping fixes (gradient localiser) of one run: range and depth errors [n_pings]."""
    from acoustix.localisation.gradient import GradientSettings, localise_batch, search_box

    nav = cfg.navigation
    reach = float(np.max(np.hypot(truth_m[:, 0], truth_m[:, 1]))) + 30.0
    box = search_box((1.0, reach), (0.5, cfg.environment.water_depth_m - 0.5), step_m=5.0)
    st = GradientSettings(sigma_s=jnp.asarray(max(nav.delay_sigma_s, 1e-6)), unsynchronised=not nav.synchronised)
    fix = localise_batch(model, box, st, jnp.asarray(observed_s), jnp.asarray(observed_mask), batch_size=32)
    ok = np.asarray(fix.converged) & np.asarray(observed_mask).any(axis=1)
    r_true = np.hypot(truth_m[:, 0], truth_m[:, 1])
    e_r = np.where(ok, np.asarray(fix.range_m)[:, 0] - r_true, np.nan)
    e_z = np.where(ok, np.asarray(fix.depth_m)[:, 0] - truth_m[:, 2], np.nan)
    return e_r, e_z


def _compute(cfg, idx: np.ndarray) -> dict[str, np.ndarray]:
    from acoustix.navigation.montecarlo import run_batch, run_keys

    model, mission, sensors, pings, st, reuse = _build(cfg)
    wave = _waveform(cfg, mission)
    keys = run_keys(cfg.navigation.seed, idx)
    t0 = time.perf_counter()
    if reuse is None:
        compiled = run_batch.lower(model, model, mission, sensors, pings, st, keys, wave).compile()
        t1 = time.perf_counter()
        out = jax.block_until_ready(compiled(model, model, mission, sensors, pings, st, keys, wave))
    else:  # one run at a time: a vmap would make every ping's (conditional) fresh eigenray search
        from acoustix.navigation.montecarlo import run_single

        compiled = run_single.lower(model, model, mission, sensors, pings, st, keys[0], reuse, wave).compile()
        t1 = time.perf_counter()
        runs = [jax.block_until_ready(compiled(model, model, mission, sensors, pings, st, k, reuse, wave)) for k in keys]
        out = jax.tree_util.tree_map(lambda *a: np.stack([np.asarray(v) for v in a]), *runs)
    t2 = time.perf_counter()
    out = {k: np.asarray(v) for k, v in out.items()}
    n = len(idx)
    fix_r = np.full((n, mission.n_pings), np.nan)
    fix_z = np.full((n, mission.n_pings), np.nan)
    for j, run in enumerate(idx):
        if run < cfg.navigation.fix_runs and (j == 0 or idx[j - 1] != run):
            fix_r[j], fix_z[j] = _fixes(cfg, model, out["observed_s"][j], out["observed_mask"][j], out["truth_m"][j])
    keep = ("truth_m", "filter_m", "dead_reckoning_m", "covariance_m2", "nees", "n_used", "nis", "clock_offset_s", "clock_offset_est_s")
    res = {k: out[k] for k in keep}
    if reuse is not None:
        res.update(fresh_search_fraction=np.mean(out["fresh_filter"], axis=1))
    res.update(fix_range_error_m=fix_r, fix_depth_error_m=fix_z,
               exec_s=np.full(n, (t2 - t1) / n), compile_s=np.full(n, t1 - t0),
               time_s=np.broadcast_to(np.asarray((np.arange(mission.n_pings) + 1.0) * cfg.navigation.ping_interval_s), (n, mission.n_pings)).copy())
    return res


def navigation_stats(cfg, arrays: dict[str, np.ndarray]) -> dict:
    """The ``navigation`` summary of one sweep point's assembled arrays (see the module docstring)."""
    from acoustix.navigation.metrics import nees_bounds, rms_after

    t = arrays["time_s"][0]
    e = arrays["filter_m"] - arrays["truth_m"]
    e_dr = arrays["dead_reckoning_m"] - arrays["truth_m"]
    h, h_dr = np.hypot(e[..., 0], e[..., 1]), np.hypot(e_dr[..., 0], e_dr[..., 1])
    n_runs = e.shape[0]
    after = t > SETTLE_S if t[-1] > SETTLE_S else np.ones_like(t, bool)
    settle = SETTLE_S if t[-1] > SETTLE_S else -1.0
    nees_mc = np.mean(arrays["nees"], axis=0)
    lo, hi = nees_bounds(3, n_runs)
    fr, fz = arrays["fix_range_error_m"], arrays["fix_depth_error_m"]
    fixed = np.isfinite(fr[:, after]).any()
    mission_s = float(t[-1])
    return {
        "filter": {
            "horizontal_rmse_m": float(np.mean(rms_after(h, t, settle))),
            "depth_rmse_m": float(np.mean(rms_after(e[..., 2], t, settle))),
            "final_horizontal_error_m": float(np.mean(h[:, -1])),
            "nees_mean": float(np.mean(nees_mc[after])),
            "nees_bounds": [lo, hi],
            "nees_fraction_inside": float(np.mean((nees_mc[after] >= lo) & (nees_mc[after] <= hi))),
            "pings_used_fraction": float(np.mean(arrays["n_used"] > 0)),
        },
        "dead_reckoning": {
            "horizontal_rmse_m": float(np.mean(rms_after(h_dr, t, settle))),
            "final_horizontal_error_m": float(np.mean(h_dr[:, -1])),
        },
        "fixes": {
            "range_rmse_m": float(np.sqrt(np.nanmean(fr[:, after] ** 2))) if fixed else None,
            "depth_rmse_m": float(np.sqrt(np.nanmean(fz[:, after] ** 2))) if fixed else None,
            "converged_fraction": float(np.mean(np.isfinite(fr[: max(1, cfg.navigation.fix_runs)]))) if fixed else None,
            "runs": int(min(cfg.navigation.fix_runs, n_runs)),
        },
        "realtime_factor": float(n_runs * mission_s / np.sum(arrays["exec_s"])),
        "ray_reuse": {"fresh_search_fraction": float(np.mean(arrays["fresh_search_fraction"]))} if "fresh_search_fraction" in arrays else None,
        "compile_s": float(np.max(arrays["compile_s"])),
        "monte_carlo": int(n_runs),
        "mission_s": mission_s,
        "n_pings": int(len(t)),
        "settle_s": SETTLE_S,
    }


def _table(cfg, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    from acoustix.navigation.metrics import rms_after

    t = arrays["time_s"][0]
    settle = SETTLE_S if t[-1] > SETTLE_S else -1.0
    e = arrays["filter_m"] - arrays["truth_m"]
    e_dr = arrays["dead_reckoning_m"] - arrays["truth_m"]
    h, h_dr = np.hypot(e[..., 0], e[..., 1]), np.hypot(e_dr[..., 0], e_dr[..., 1])
    return {
        "run": np.arange(e.shape[0]),
        "filter_horizontal_rmse_m": rms_after(h, t, settle),
        "filter_depth_rmse_m": rms_after(e[..., 2], t, settle),
        "filter_final_horizontal_error_m": h[:, -1],
        "filter_nees_mean": np.mean(arrays["nees"][:, t > settle], axis=1),
        "dr_horizontal_rmse_m": rms_after(h_dr, t, settle),
        "dr_final_horizontal_error_m": h_dr[:, -1],
    }


def _summarise(cfg, points: list[PointResult]) -> dict:
    pts = [{"parameters": p.values, "navigation": navigation_stats(p.config, p.arrays)} for p in points]
    return {"navigation": pts[0]["navigation"], "points": pts,
            "delay_model": "image" if _use_image(cfg) else "eigenrays",
            "error_convention": "e = estimate - truth; RMSE over pings after settle_s, per run, averaged over runs"}


def _figures(cfg, points: list[PointResult], run_dir: Path) -> list[str]:
    from acoustix.navigation.metrics import nees_bounds
    from acoustix.plotting.navigation import plot_navigation

    written = []
    for i, p in enumerate(points[:6]):
        suffix = f"_p{i:03d}" if len(points) > 1 else ""
        written += plot_navigation(p.arrays, run_dir, suffix=suffix, bounds=nees_bounds(3, p.arrays["nees"].shape[0]),
                                   water_depth_m=p.config.environment.water_depth_m, beacon_depth_m=p.config.source.depth_m)
    return written


def _report_point(p: dict, params: str) -> str:
    n = p["navigation"]
    f, d = n["filter"], n["dead_reckoning"]
    return (f"  {params}: {n['monte_carlo']} runs of {n['mission_s'] / 60:.1f} min; filter horizontal RMSE {f['horizontal_rmse_m']:.3f} m, "
            f"depth RMSE {f['depth_rmse_m']:.3f} m, final {f['final_horizontal_error_m']:.2f} m; dead reckoning final "
            f"{d['final_horizontal_error_m']:.1f} m; NEES {f['nees_mean']:.2f} (95 % {f['nees_bounds'][0]:.2f}..{f['nees_bounds'][1]:.2f}); "
            f"{n['realtime_factor']:.0f}x real time")


JOB = register(Job("navigate", "track a moving vehicle from one beacon's multipath delays fused with dead reckoning (EKF, Monte Carlo)",
                   _n_items, _compute, _table, _summarise, _figures, lambda s: point_report(s, _report_point)))

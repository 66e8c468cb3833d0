"""``acoustix demo``: the main job on the embedded default configuration (the thesis scenario)."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

# What the pipeline can do today, stage by stage; the demo prints this so nobody mistakes a
# missing stage for a result.
STAGES = (
    ("environment", True, "isovelocity water, flat surface and bottom (from config)"),
    ("eigenrays", True, "exact image method (isovelocity, flat boundaries)"),
    ("ray tracer", True, "batched RK4 tracer with exact boundary hits, eigenrays (bracketing + root refinement), arrivals (arrivals.method = 'rays')"),
    ("signals (codes, modulation, channel, correlation)", True, "MLS/Gold/Kasami, BPSK/BFSK (ideal + FPGA-exact), eq. 6.1 channel, matched filter, peaks"),
    ("localisation", True, "gradient-refined (robust LM, CRLB) and exhaustive (thesis 7.1) localisers"),
)


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="run the main job on the embedded default (thesis) configuration")
    p.add_argument("--out", type=Path, help="run folder (default: runs/demo-<timestamp>)")
    p.set_defaults(func=_main)


def _main(args) -> int:
    from acoustix.cli.run import execute
    from acoustix.experiments.config import default_config
    from acoustix.precision import set_precision

    cfg = replace(default_config(), name="demo", description="embedded default: the thesis scenario")
    set_precision(cfg.run.precision)
    env, src = cfg.environment, cfg.source
    lines = [
        "acoustix demo: the thesis scenario",
        f"  water {env.water_depth_m:g} m deep, c = {env.sound_speed_m_s:g} m/s; transmitter at range {src.range_m:g} m, "
        f"depth {src.depth_m:g} m; {cfg.receivers.count()} receivers "
        f"({cfg.receivers.ranges_m.values[0]:g}..{cfg.receivers.ranges_m.values[-1]:g} m range x "
        f"{cfg.receivers.depths_m.values[0]:g}..{cfg.receivers.depths_m.values[-1]:g} m depth)",
        "stages:",
    ]
    for name, ok, what in STAGES:
        lines.append(f"  [{'x' if ok else ' '}] {name}: {what}")
    from acoustix.cli.main import START_S
    from acoustix.progress import stage

    stages = {"startup_s": time.perf_counter() - START_S}  # interpreter, JAX import, config
    result = execute(cfg, out=args.out, source_text=None, fresh=True, progress=None, load_s=0.0, header="\n".join(lines))
    with stage("eigenrays of the example receiver (150 m, 30 m)", record=stages, key="example_receiver_s"):
        _print_example(cfg)
    _full_chain(cfg, result.run_dir, stages=stages)
    _complete_run_json(result.run_dir, result.stages_s, stages, START_S)
    return 0


def _complete_run_json(run_dir: Path, job_stages: dict, demo_stages: dict, start_s: float) -> None:
    """run.json as the runner wrote it, plus the demo's own stages (the example receiver, the full
    chain, its figures), ``total_s`` for the whole command, and every file in the run folder."""
    import json

    from acoustix.experiments.io import atomic_write_json

    meta = json.loads((run_dir / "run.json").read_text())
    stages = {**{k: v for k, v in job_stages.items() if k != "total_s"}, "job_total_s": job_stages["total_s"], **demo_stages}
    stages["total_s"] = time.perf_counter() - start_s
    meta["stages_s"] = {k: round(float(v), 6) for k, v in stages.items()}
    files = sorted(p.relative_to(run_dir).as_posix() for p in run_dir.rglob("*") if p.is_file())
    meta["figures"] = [f for f in files if f.endswith(".png")]
    meta["files"] = sorted(set(files) | {"run.json"})
    atomic_write_json(run_dir / "run.json", meta)


def _full_chain(cfg, run_dir: Path, receiver=(150.0, 30.0), stages: dict | None = None) -> None:
    """Receiver -> eigenrays -> Gold/BPSK -> channel at 101,562 Hz + noise -> peaks -> both localisers."""
    import numpy as np

    from acoustix.experiments.demo_chain import mismatch_surface, run_chain
    from acoustix.experiments.io import atomic_write_json
    from acoustix.plotting import chain as plots

    r, z = receiver
    # degree-7 Gold (127 chips, one period): see acoustix.experiments.demo_chain for why not degree 5
    code = replace(cfg.signal.code, kind="gold", taps=(7, 1), taps2=(7, 5, 3, 1), n_chips=127)
    cfg = replace(cfg, signal=replace(cfg.signal, code=code))
    from acoustix.progress import stage

    stages = {} if stages is None else stages
    with stage(f"full chain at ({r:g} m, {z:g} m): eigenrays, Gold/BPSK through the channel, matched filter, both localisers",
               record=stages, key="chain_s"):
        out = run_chain(cfg, r, z)
    s = out["summary"]
    stages.update({f"chain_{k}": v for k, v in s["times_s"].items()})
    sig = s["signal"]
    print(f"full chain at receiver (range {r:g} m, depth {z:g} m): {sig['code']} code, {sig['n_chips']} chips, "
          f"{sig['modulation'].upper()}, channel at {sig['sample_rate_hz']:,.0f} Hz, SNR {sig['snr_db']:g} dB")
    print("  eigenrays (ray tracer): " + ", ".join(f"{e['n_surface']}S{e['n_bottom']}B {e['delay_s'] * 1e3:.4f} ms" for e in s["eigenrays"]))
    print("  detected peaks:         " + ", ".join(f"{d * 1e3:.4f} ms" for d in s["detected_delays_s"]))
    print(f"  {'localiser':<11} {'range (m)':>10} {'depth (m)':>10} {'e_r (m)':>9} {'e_z (m)':>9} {'std r (m)':>10} {'std z (m)':>10} {'fix (ms)':>9} {'compile (s)':>11}")
    print(f"  {'truth':<11} {r:10.3f} {z:10.3f}")
    for name in ("gradient", "exhaustive"):
        o = s[name]
        if not o["converged"]:
            print(f"  {name:<11} no fix (not converged)")
            continue
        std_r = f"{o['std_range_m']:10.4f}" if o.get("std_range_m") is not None else f"{'-':>10}"
        std_z = f"{o['std_depth_m']:10.4f}" if o.get("std_depth_m") is not None else f"{'-':>10}"
        print(f"  {name:<11} {o['range_m']:10.3f} {o['depth_m']:10.3f} {o['e_r_m']:9.3f} {o['e_z_m']:9.3f} {std_r} {std_z} "
              f"{o['runtime_s'] * 1e3:9.3f} {o['compile_s']:11.2f}" + ("  (ambiguous)" if o["ambiguous"] else ""))
    print(f"  gradient std for delay noise sigma = {s['sigma_s'] * 1e6:.2f} us (a tenth of a sample); "
          f"exhaustive: ray_amount {s['exhaustive']['ray_amount']}, ds {s['exhaustive']['ds_m']:g} m, x_t {s['exhaustive']['x_t_m']:g} m")
    # figures
    fig_stage = stage("full chain: tracing the eigenray paths and drawing four figures", record=stages, key="chain_figures_s")
    fig_stage.__enter__()
    env = cfg.environment
    paths = [(r_k, z_k, f"{e['n_surface']}S{e['n_bottom']}B")
             for (r_k, z_k), e in zip(_eigenray_paths(out["env"], cfg.source.depth_m, out["launch_angle_rad"], out["fan"], r,
                                                      cfg.localise.exhaustive_ds_m), s["eigenrays"])]
    figs = [plots.plot_eigenrays(paths, (cfg.source.range_m, cfg.source.depth_m), receiver, env.water_depth_m, run_dir / "chain_eigenrays.png"),
            plots.plot_received(out["received"], out["sample_rate_hz"], out["true_delays_s"], run_dir / "chain_received.png"),
            plots.plot_correlation(out["detector"], out["sample_rate_hz"], out["peaks_s"], out["true_delays_s"], run_dir / "chain_correlation.png")]
    ranges = np.arange(40.0, 210.0, 1.0)
    depths = np.arange(0.0, env.water_depth_m + 0.5, 1.0)
    surf = mismatch_surface(out["model"], out["observed"], ranges, depths)
    est = {n: ((s[n]["range_m"], s[n]["depth_m"]) if s[n]["converged"] else None) for n in ("gradient", "exhaustive")}
    figs.append(plots.plot_cost_surface(ranges, depths, surf, receiver, est, run_dir / "chain_cost_surface.png"))
    fig_stage.__exit__(None, None, None)
    atomic_write_json(run_dir / "chain.json", s)
    print("  figures: " + ", ".join(Path(f).name for f in figs) + f"; chain.json in {run_dir}")


def _eigenray_paths(env, source_depth_m: float, launch_angle_rad, fan, receiver_range_m: float, ds_m: float) -> list:
    """(range_m, depth_m) of each eigenray's trajectory from the source to ``receiver_range_m``, traced
    by the exhaustive localiser's compiled fan program (``fan`` gives its shape: the eigenray launch
    angles padded to its ray count, the same step and budget), so the figure compiles no tracer of its
    own; the last step is cut at the receiver range by linear interpolation."""
    import jax.numpy as jnp
    import numpy as np

    from acoustix.localisation.exhaustive import fan_table

    launch = np.asarray(launch_angle_rad, float)
    n_rays, n_points = fan.range_m.shape
    if len(launch) > n_rays:
        raise ValueError(f"{len(launch)} eigenrays exceed the fan's {n_rays} rays")
    ang = np.zeros(n_rays)
    ang[:len(launch)] = launch
    valid = np.arange(n_rays) < len(launch)
    # a fan table holds the source point and the n_steps + 1 points of the trajectories
    tr = fan_table(env, jnp.asarray(source_depth_m, dtype=float), jnp.asarray(ang), jnp.asarray(ds_m, dtype=float), n_points - 2,
                   jnp.asarray(valid))
    if tr.range_m.shape != fan.range_m.shape:
        raise AssertionError(f"fan table shape {tr.range_m.shape} != {fan.range_m.shape}")
    paths = []
    for k in range(len(launch)):
        rk, zk = np.asarray(tr.range_m[k]), np.asarray(tr.depth_m[k])
        act = np.asarray(tr.active[k])
        n = int(np.argmax(~act)) if not act.all() else len(act)  # the ray's points up to where it ended
        rk, zk = rk[:n], zk[:n]
        past = np.nonzero(rk >= receiver_range_m)[0]
        if len(past) and past[0] > 0:
            i = past[0]
            u = (receiver_range_m - rk[i - 1]) / (rk[i] - rk[i - 1])
            rk = np.append(rk[:i], receiver_range_m)
            zk = np.append(zk[:i], zk[i - 1] + u * (zk[i] - zk[i - 1]))
        paths.append((rk, zk))
    return paths


def _print_example(cfg) -> None:
    import numpy as np

    from acoustix.experiments.jobs import get_job

    r, z = 150.0, 30.0
    ranges, depths = cfg.receivers.positions()
    i = int(np.argmin((ranges - r) ** 2 + (depths - z) ** 2))
    a = get_job("arrivals").compute(cfg, np.array([i]))
    print(f"eigenrays at receiver (range {ranges[i]:g} m, depth {depths[i]:g} m):")
    print("  #  surface bottom   delay (ms)  launch (deg)  arrival (deg)")
    for k in range(a["delay_s"].shape[1]):
        print(f"  {k + 1}  {a['n_surface'][0, k]:7d} {a['n_bottom'][0, k]:6d}  {a['delay_s'][0, k] * 1e3:11.6f}  "
              f"{a['launch_angle_deg'][0, k]:12.3f}  {a['arrival_angle_deg'][0, k]:13.3f}")

"""``acoustix arrivals ENV_OR_CONFIG --json OUT.json [--arr OUT.arr]``: ray-traced arrivals."""

from __future__ import annotations

from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("arrivals", help="ray-traced arrivals of a Bellhop .env or an acoustix config, as JSON / Bellhop .arr")
    p.add_argument("input", type=Path, help="a Bellhop 2-D .env file or an acoustix config (.toml)")
    p.add_argument("--json", type=Path, required=True, help="write the arrivals here (JSON)")
    p.add_argument("--arr", type=Path, help="also write Bellhop's ASCII .arr layout")
    p.add_argument("--max-memory", type=float, metavar="GB", help="refuse a trace estimated past this memory (default 8)")
    p.set_defaults(func=_main)


def load_case(path: Path) -> dict:
    """(environment, source depth, receiver grid, fan, step) from a .env or a .toml config."""
    import numpy as np

    from acoustix.errors import AcoustixError

    if path.suffix.lower() == ".env":
        from acoustix.io.bellhop import read_env

        case = read_env(path)
        n_beams = case.n_beams
        if n_beams == 0:  # Bellhop's default beam count for NBEAMS = 0
            c0 = float(np.asarray(case.environment.ssp.coef)[0, 0]) if case.environment.ssp.kind != "munk" else 1500.0
            n_beams = max(int(0.3 * float(np.max(case.receiver_ranges_m)) * float(case.environment.frequency_hz) / c0), 300)
        fan = np.radians(np.linspace(case.angle_min_deg, case.angle_max_deg, n_beams))
        return dict(env=case.environment, source_depth_m=float(case.source_depths_m[0]), ranges_m=case.receiver_ranges_m,
                    depths_m=case.receiver_depths_m, fan=fan, ds_m=case.step_m, n_max=64, min_amp=0.005, order=4, n_steps=0,
                    frequency_hz=float(case.environment.frequency_hz), rbox_m=case.rbox_m)
    if path.suffix.lower() == ".toml":
        from acoustix.environment import from_config
        from acoustix.environment.config_bridge import fan_from_config
        from acoustix.experiments.config import load_config

        cfg = load_config(path)
        if cfg.receivers.positions_m is not None:
            raise AcoustixError(f"{path}: receivers.positions_m: acoustix arrivals needs a ranges_m x depths_m grid")
        rc = cfg.rays
        return dict(env=from_config(cfg), source_depth_m=cfg.source.depth_m,
                    ranges_m=cfg.receivers.ranges_m.to_numpy() - cfg.source.range_m, depths_m=cfg.receivers.depths_m.to_numpy(),
                    fan=fan_from_config(cfg), ds_m=rc.ds_m, n_max=rc.max_arrivals, min_amp=rc.min_boundary_amplitude, order=rc.order,
                    n_steps=rc.max_steps, frequency_hz=cfg.environment.frequency_hz, rbox_m=None)
    raise AcoustixError(f"{path}: expected a Bellhop .env file or an acoustix .toml config")


def compute(case: dict):
    import jax
    import jax.numpy as jnp
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from acoustix.rays.arrivals import grid_arrivals
    from acoustix.rays.trace import steps_for

    from acoustix.experiments.guards import check_memory, fan_bytes

    env = case["env"]
    n_steps = case["n_steps"] or steps_for(env, case["source_depth_m"], float(np.max(case["ranges_m"])), case["ds_m"],
                                           float(np.max(np.abs(case["fan"]))))
    n_rays, n_rec = len(case["fan"]), len(case["ranges_m"]) * len(case["depths_m"])
    check_memory(fan_bytes(n_rays, n_steps) + 2.0 * n_rays * len(case["ranges_m"]) * 8 * 8 + n_rec * case["n_max"] * 10 * 8 * 4,
                 f"tracing {n_rays:,} rays x {n_steps:,} steps to {n_rec:,} receivers", limit_gb=case.get("max_memory_gb"))
    return grid_arrivals(env, case["source_depth_m"], case["ranges_m"], case["depths_m"], launch_angles_rad=jnp.asarray(case["fan"]),
                         ds_m=case["ds_m"], n_steps=n_steps, n_max=case["n_max"], order=case["order"],
                         min_boundary_amplitude=case["min_amp"])


def _main(args) -> int:
    import numpy as np

    from acoustix.io.bellhop import arrivals_to_records, write_arr, write_arrivals_json

    from acoustix.validation import check_output_file

    check_output_file(args.json, "--json")
    check_output_file(args.arr, "--arr")
    case = load_case(args.input)
    if args.max_memory is not None:
        from acoustix.validation import check_finite_number

        case["max_memory_gb"] = check_finite_number(args.max_memory, "--max-memory", gt=0)
    eig, n_found = compute(case)
    d, r = np.meshgrid(case["depths_m"], case["ranges_m"], indexing="ij")
    recs = arrivals_to_records(eig, r.ravel(), d.ravel())
    write_arrivals_json(args.json, case["frequency_hz"], case["source_depth_m"], recs)
    if args.arr:
        write_arr(args.arr, case["frequency_hz"], case["source_depth_m"], case["depths_m"], case["ranges_m"], recs)
    n = sum(len(x["arrivals"]) for x in recs)
    print(f"{len(recs)} receivers, {n} arrivals -> {args.json}" + (f", {args.arr}" if args.arr else ""))
    if int(np.max(np.asarray(n_found))) > case["n_max"]:
        print(f"warning: some receivers have more than {case['n_max']} eigenrays; the extra ones were dropped")
    return 0

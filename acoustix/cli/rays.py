"""``acoustix rays ENV_OR_CONFIG --plot rays.png``: a ray plot (thesis figs. 2.1, 6.2)."""

from __future__ import annotations

from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("rays", help="trace a fan of rays of a Bellhop .env or an acoustix config and plot it")
    p.add_argument("input", type=Path, help="a Bellhop 2-D .env file or an acoustix config (.toml)")
    p.add_argument("--plot", type=Path, required=True, help="write the figure here (PNG)")
    p.add_argument("--n-rays", type=int, default=0, help="rays to draw (default: the file's beams, at most 101)")
    p.add_argument("--max-range-m", type=float, default=0.0, help="trace to this range (default: the farthest receiver)")
    p.set_defaults(func=_main)


def _main(args) -> int:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from acoustix.cli.arrivals import load_case
    from acoustix.experiments.build import step_budget
    from acoustix.plotting.rays import plot_rays
    from acoustix.rays.trace import trace_trajectories

    from acoustix.experiments.guards import check_memory, fan_bytes
    from acoustix.validation import check_count, check_finite_number, check_output_file

    check_output_file(args.plot, "--plot")
    check_count(args.n_rays, "--n-rays (0: the file's beams)", lo=0, hi=100_000)
    check_finite_number(args.max_range_m, "--max-range-m (0: the farthest receiver)", ge=0)
    case = load_case(args.input)  # (sets the precision)
    tracer = case["tracer"]
    fan = tracer.launch_angles_rad
    n = args.n_rays or min(len(fan), 101)
    fan = np.linspace(fan[0], fan[-1], n)
    max_r = args.max_range_m or case.get("rbox_m") or float(np.max(case["ranges_m"]))
    env = case["env"]
    n_steps = step_budget(env, case["source_depth_m"], tracer.ds_m, float(np.max(np.abs(fan))), max_range_m=max_r)
    check_memory(fan_bytes(n, n_steps), f"tracing {n:,} rays x {n_steps:,} steps to {max_r:g} m")
    # rays end when their boundary losses pass 0.005, as in Bellhop's ray mode
    from acoustix.progress import stage

    with stage(f"tracing {n} rays to {max_r:g} m"):
        out = jax.block_until_ready(trace_trajectories(env, case["source_depth_m"], jnp.asarray(fan), tracer.ds_m, n_steps,
                                              stop_range_m=max_r, min_boundary_amplitude=0.005))
    with stage(f"plotting {args.plot}"):
        plot_rays(out.trajectories, env, case["source_depth_m"], max_r, args.plot, title=str(args.input.name))
    print(f"{n} rays to {max_r:g} m -> {args.plot}")
    return 0

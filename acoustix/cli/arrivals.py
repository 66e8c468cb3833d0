"""``acoustix arrivals ENV_OR_CONFIG --json OUT.json [--arr OUT.arr]``: ray-traced arrivals."""

from __future__ import annotations

import logging
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("arrivals", help="ray-traced arrivals of a Bellhop .env or an acoustix config, as JSON / Bellhop .arr")
    p.add_argument("input", type=Path, help="a Bellhop 2-D .env file or an acoustix config (.toml)")
    p.add_argument("--json", type=Path, required=True, help="write the arrivals here (JSON)")
    p.add_argument("--arr", type=Path, help="also write Bellhop's ASCII .arr layout")
    p.add_argument("--max-memory", type=float, metavar="GB", help="refuse a trace estimated past this memory (default 8)")
    p.add_argument("--max-arrivals", type=int, metavar="N",
                   help="eigenray slots per receiver; the earliest N by delay are kept (default: 64 for a .env, rays.max_arrivals of a config)")
    p.set_defaults(func=_main)


def load_case(path: Path) -> dict:
    """(environment, source depth, receiver grid, tracer settings) of a .env or a .toml config.

    This is the command's entry point into the library, so it sets JAX's precision first (from
    ``run.precision`` of a config; float64 for a Bellhop file), then builds the objects
    (:mod:`acoustix.experiments.build`).
    """
    from acoustix.errors import AcoustixError
    from acoustix.precision import set_precision

    if path.suffix.lower() == ".env":
        from acoustix.experiments import build
        from acoustix.io.bellhop import read_env

        set_precision("float64")  # Bellhop's precision (a config's run.precision default; not the config layer's import)
        case = read_env(path)
        return dict(env=case.environment, source_depth_m=float(case.source_depths_m[0]), ranges_m=case.receiver_ranges_m,
                    depths_m=case.receiver_depths_m, tracer=build.bellhop_tracer_settings(case),
                    frequency_hz=float(case.environment.frequency_hz), rbox_m=case.rbox_m,
                    source_depths_m=[float(v) for v in case.source_depths_m], bellhop=case)
    if path.suffix.lower() == ".toml":
        import numpy as np

        from acoustix.experiments import build
        from acoustix.experiments.config import load_config

        cfg = load_config(path)
        if cfg.receivers.positions_m is not None:
            raise AcoustixError(f"{path}: receivers.positions_m: acoustix arrivals needs a ranges_m x depths_m grid")
        set_precision(cfg.run.precision)
        env = build.environment(cfg)
        ranges = cfg.receivers.ranges_m.to_numpy() - cfg.source.range_m
        return dict(env=env, source_depth_m=cfg.source.depth_m, ranges_m=ranges, depths_m=cfg.receivers.depths_m.to_numpy(),
                    tracer=build.tracer_settings(cfg, env, float(np.max(ranges))), frequency_hz=cfg.environment.frequency_hz, rbox_m=None)
    raise AcoustixError(f"{path}: expected a Bellhop .env file or an acoustix .toml config")


def compute(case: dict):
    """The case's arrivals on its receiver grid (:func:`acoustix.rays.arrivals.grid_arrivals`).

    The fan, the sample ranges and the step budget are padded to bucket sizes
    (:func:`acoustix.experiments.buckets.bucketed_arrivals_kwargs`; results unchanged), so a case of
    similar size reuses the compiled (and disk-cached) programs of an earlier one."""
    from acoustix.experiments.buckets import bucketed_arrivals_kwargs
    from acoustix.rays.arrivals import grid_arrivals

    from acoustix.experiments.guards import arrivals_fan_bytes, check_memory

    tr = case["tracer"]
    from acoustix.rays.eigenrays import isovelocity_flat

    if isovelocity_flat(case["env"]):
        # the step and budget the tracer will use there (straight rays: every step ends at an event), so the
        # memory estimate is that of the real trace, not of the .env's STEP
        import dataclasses

        import numpy as np

        from acoustix.rays.arrivals import straight_ray_step

        ds, ns = straight_ray_step(case["env"], float(np.max(case["ranges_m"])), tr.ds_m, np.asarray(tr.launch_angles_rad), tr.n_steps,
                                   min_boundary_amplitude=tr.min_boundary_amplitude)
        tr = dataclasses.replace(tr, ds_m=ds, n_steps=ns)
    n_rays, n_rec = len(tr.launch_angles_rad), len(case["ranges_m"]) * len(case["depths_m"])
    check_memory(arrivals_fan_bytes(n_rays, tr.n_steps) + 2.0 * n_rays * len(case["ranges_m"]) * 8 * 8 + n_rec * tr.n_max * 10 * 8 * 4,
                 f"tracing {n_rays:,} rays x {tr.n_steps:,} steps to {n_rec:,} receivers", limit_gb=case.get("max_memory_gb"))
    kw = bucketed_arrivals_kwargs(tr.arrivals_kwargs(), case["ranges_m"])
    return grid_arrivals(case["env"], case["source_depth_m"], case["ranges_m"], case["depths_m"], **kw)


def _main(args) -> int:
    import numpy as np

    import jax

    from acoustix.io.bellhop import arrivals_json_lines, arrivals_to_records, write_arr, write_arrivals_json
    from acoustix.progress import stage
    from acoustix.validation import check_output_file

    check_output_file(args.json, "--json")
    check_output_file(args.arr, "--arr")
    with stage(f"reading {args.input}"):
        case = load_case(args.input)
    bc = case.get("bellhop")
    if bc is not None and bc.receiver_grid == "irregular":
        from acoustix.errors import AcoustixError

        raise AcoustixError(f"{args.input}: an irregular receiver grid (RunType position 5 'I'): `acoustix arrivals` writes "
                            "depth x range grids; `acoustix bellhop` computes the (depth i, range i) pairs")
    if args.max_memory is not None:
        from acoustix.validation import check_finite_number

        case["max_memory_gb"] = check_finite_number(args.max_memory, "--max-memory", gt=0)
    if args.max_arrivals is not None:
        import dataclasses

        from acoustix.errors import AcoustixError

        if not 1 <= args.max_arrivals <= 1024:
            raise AcoustixError(f"--max-arrivals: expected 1..1024 eigenray slots, got {args.max_arrivals}")
        case["tracer"] = dataclasses.replace(case["tracer"], n_max=args.max_arrivals)
    n_rx = len(case["ranges_m"]) * len(case["depths_m"])
    with stage(f"tracing {len(case['tracer'].launch_angles_rad)} rays to {n_rx} receivers "
               "(the first run on a machine also compiles the tracer)"):
        eig, n_found = jax.block_until_ready(compute(case))
    n_max = case["tracer"].n_max
    n_found = np.asarray(n_found).ravel()
    warnings = cut_warnings(n_found, n_max, "--max-arrivals" if args.input.suffix.lower() == ".env" else "--max-arrivals or rays.max_arrivals")
    with stage(f"writing {args.json}" + (f" and {args.arr}" if args.arr else "")):
        d, r = np.meshgrid(case["depths_m"], case["ranges_m"], indexing="ij")
        lines = arrivals_json_lines(eig, r.ravel(), d.ravel(), n_found)
        write_arrivals_json(args.json, case["frequency_hz"], case["source_depth_m"], lines, warnings=warnings)
        if args.arr:
            recs = arrivals_to_records(eig, r.ravel(), d.ravel())
            write_arr(args.arr, case["frequency_hz"], case["source_depth_m"], case["depths_m"], case["ranges_m"], recs)
    n = int(np.sum(np.asarray(eig.valid)))
    print(f"{len(lines)} receivers, {n} arrivals -> {args.json}" + (f", {args.arr}" if args.arr else ""))
    for w in warnings:
        logging.getLogger(__name__).warning("%s", w)
    return 0


def cut_warnings(n_found, n_max: int, setting: str) -> list[str]:
    """One warning line when some receiver found more eigenrays (``n_found``, [n]) than its ``n_max``
    slots (the latest by delay were dropped), naming the ``setting`` that raises the slot count; else []."""
    import numpy as np

    n_found = np.asarray(n_found).ravel()
    cut = n_found > n_max
    if not cut.any():
        return []
    lost = int(np.sum(n_found[cut] - n_max))
    return [f"{int(cut.sum())} of {n_found.size} receivers found more eigenrays than the {n_max} slots (up to {int(n_found.max())}): "
            f"{lost} eigenrays were dropped (the latest by delay); raise {setting} to keep them"]

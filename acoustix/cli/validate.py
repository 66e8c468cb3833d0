"""``acoustix validate CONFIG.toml``: check a config and print it fully resolved."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("validate", help="check a config file and print the fully resolved config")
    p.add_argument("config", help="TOML config file")
    p.set_defaults(func=_main)


def _main(args) -> int:
    from acoustix.experiments.config import load_config
    from acoustix.experiments.jobs import get_job

    cfg = load_config(args.config)
    print(cfg.to_toml(), end="")
    job = get_job(cfg.job)
    points = cfg.sweep.points()
    n_items = job.n_items(cfg)
    n_chunks = sum(-(-job.n_items(cfg.at(p)) // cfg.run.chunk_size) for p in points) if len(points) <= 10_000 else "many"
    from acoustix.experiments.guards import check_run

    est = check_run(cfg)  # a run the guards would refuse is not valid either
    print(f"\n# OK: {args.config} is valid: job {cfg.job!r}, {len(points)} sweep point(s) x {n_items} item(s), {n_chunks} chunk(s)")
    print(f"# estimate: {est.describe()}")
    return 0

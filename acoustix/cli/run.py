"""``acoustix run CONFIG.toml [--out DIR]``: run an experiment into a run folder (resumable)."""

from __future__ import annotations

import logging
import time
from pathlib import Path


_JOBS_MARK = "{jobs}"


def add_parser(sub) -> None:
    import argparse

    class _JobsHelp(argparse.RawDescriptionHelpFormatter):
        """Lists the registered jobs only when ``run --help`` is printed: the job modules import JAX."""

        def add_text(self, text):
            if text and _JOBS_MARK in text:
                from acoustix.experiments.jobs import get_job, job_names

                text = text.replace(_JOBS_MARK, "\n".join(f"  {n}: {get_job(n).summary}" for n in job_names()))
            super().add_text(text)

    p = sub.add_parser(
        "run",
        help="run an experiment config into a run folder (resumes an unfinished run of the same config)",
        description=f"Run an experiment. Jobs (the config's `job` key):\n{_JOBS_MARK}",
        formatter_class=_JobsHelp,
    )
    p.add_argument("config", help="TOML config file")
    p.add_argument("--out", type=Path, help="run folder (default: <output.dir>/<name>-<timestamp>)")
    p.add_argument("--fresh", action="store_true", help="start a new run folder instead of resuming an unfinished one")
    p.add_argument("--no-progress", action="store_true", help="never show a progress bar")
    p.add_argument("--max-memory", type=float, metavar="GB", help="refuse past this estimated memory (default: run.max_memory_gb, 8)")
    p.add_argument("--max-hours", type=float, metavar="H", help="refuse past this estimated compute time (default: run.max_hours, 2)")
    dist = p.add_argument_group("distributed (dask.distributed; each chunk is one task, results identical to in-process)")
    where = dist.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N", help="start a local Dask cluster of N worker processes")
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="submit the chunks to an existing Dask scheduler")
    dist.add_argument("--host", default="127.0.0.1",
                      help="interface the local cluster (scheduler and workers) binds to (default: %(default)s, loopback only)")
    dist.add_argument("--dashboard", metavar="[HOST]:PORT",
                      help="serve the local cluster's dashboard here (needs bokeh; a bare :PORT binds to --host); default: off")
    dist.add_argument("--tls-ca-file", metavar="CA.pem", help="require TLS on the cluster: the certificate authority ...")
    dist.add_argument("--tls-cert", metavar="CERT.pem", help="... this process's, the scheduler's and the workers' certificate ...")
    dist.add_argument("--tls-key", metavar="KEY.pem", help="... and its private key (all three together; a --scheduler is then tls://)")
    p.set_defaults(func=_main)


def _main(args) -> int:
    from acoustix.experiments.config import load_config

    t0 = time.perf_counter()
    cfg = load_config(args.config)
    cfg = with_limits(cfg, args)
    text = Path(args.config).read_text(encoding="utf-8")
    executor = None
    if args.workers is None:
        from acoustix.errors import AcoustixError

        for flag, given in (("--dashboard", args.dashboard is not None), ("--host", args.host != "127.0.0.1"),
                            ("--tls-*", args.scheduler is None and any((args.tls_ca_file, args.tls_cert, args.tls_key)))):
            if given:
                raise AcoustixError(f"{flag} applies to the local cluster of --workers N only")
    if args.workers is not None or args.scheduler is not None:
        from acoustix.experiments.executors import DaskExecutor

        tls = (args.tls_ca_file, args.tls_cert, args.tls_key)
        executor = DaskExecutor(workers=args.workers, scheduler=args.scheduler, host=args.host, dashboard=args.dashboard,
                                log=logging.getLogger("acoustix.experiments.executors").info, tls=tls if any(tls) else None)
    try:
        execute(cfg, out=args.out, source_text=text, fresh=args.fresh, progress=False if args.no_progress else None,
                load_s=time.perf_counter() - t0, executor=executor)
        return 0
    finally:
        if executor is not None:
            executor.close()


def with_limits(cfg, args):
    """``cfg`` with ``--max-memory`` / ``--max-hours`` in its ``[run]`` limits (they are not part of
    the config hash, so a run resumed with other limits is the same run)."""
    import dataclasses

    from acoustix.validation import check_finite_number

    changes = {}
    if getattr(args, "max_memory", None) is not None:
        changes["max_memory_gb"] = check_finite_number(args.max_memory, "--max-memory", gt=0)
    if getattr(args, "max_hours", None) is not None:
        changes["max_hours"] = check_finite_number(args.max_hours, "--max-hours", gt=0)
    return dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, **changes)) if changes else cfg


def execute(cfg, *, out, source_text, fresh, progress, load_s, header: str | None = None, executor=None):
    """Run ``cfg`` and print its summary; returns the runner's RunResult (``run_dir`` and all)."""
    from acoustix.experiments.runner import run_experiment

    result = run_experiment(cfg, out=out, source_text=source_text, fresh=fresh, progress=progress,
                            extra_stages_s={"load_config_s": load_s}, executor=executor)
    if header:
        print(header)
    print(f"{cfg.name}: job {cfg.job}, {result.chunks_total} chunk(s) "
          f"({result.chunks_computed} computed, {result.chunks_resumed} resumed) in {result.stages_s['total_s']:.2f} s")
    if result.report:
        print(result.report)
    print(f"results: {result.run_dir}")
    return result

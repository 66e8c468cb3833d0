"""The experiment runner: sweep points x item chunks, saved atomically, resumable after any kill.

Layout of a run folder::

    <run>/config.toml          the fully resolved config (all defaults filled in)
    <run>/config.source.toml   the file as the user wrote it (when run from a file)
    <run>/run.json             metadata: versions, git commit, JAX backend, status, stage wall times
    <run>/chunks/pPPPP-cCCCCC.npz   one finished chunk (sweep point P, chunk C)
    <run>/.assembled/pPPPP/*.npy    while assembling only: point P's arrays, memory-mapped
    <run>/results.csv          one table for all points (parameter columns first)
    <run>/summary.json         the job's summary, plus config hash and sweep
    <run>/*.png                figures

Resuming: a chunk whose file exists, belongs to this config and passes its checksum
(:mod:`acoustix.experiments.chunks`) is loaded, not recomputed; a damaged one is recomputed with a
warning. Results are assembled only from chunk files, so an interrupted and resumed run writes
exactly the bytes an uninterrupted one does. While a run writes into a folder it holds
``<run>/.lock`` (a second run into the same folder stops with a message); a run that fails is
marked ``"status": "failed"`` with the error in run.json.
"""

from __future__ import annotations

import csv
import json
import logging
import platform
import shutil
import subprocess
import sys
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from acoustix.errors import AcoustixError
from acoustix.experiments.config import Config
from acoustix.experiments.executors import ChunkTask, Executor, InProcessExecutor
from acoustix.experiments.chunks import load_chunk, lock_run_dir, save_chunk
from acoustix.experiments.io import atomic_write_json, atomic_write_text, remove_stale_temporaries
from acoustix.experiments.jobs import Job, PointResult, get_job
from acoustix.precision import set_precision
from acoustix.progress import stage


class RunInterrupted(AcoustixError):
    """Ctrl-C during a run; the finished chunks are kept."""

    def __init__(self, run_dir: Path, done: int, total: int):
        self.run_dir, self.done, self.total = run_dir, done, total
        super().__init__(
            f"interrupted: {done}/{total} chunks are saved in {run_dir}; run the same command again to resume"
        )


@dataclass
class RunResult:
    run_dir: Path
    summary: dict
    report: str
    chunks_total: int
    chunks_computed: int
    chunks_resumed: int
    stages_s: dict = field(default_factory=dict)
    # chunk file stem ("p0000-c00001") -> the process that computed it in this session
    # ("in-process" or a Dask worker address); resumed chunks are absent
    computed_by: dict = field(default_factory=dict)


def git_commit() -> str | None:
    """The commit of the acoustix source tree, with '-dirty' if it has local changes; None outside git."""
    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if sha.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True, timeout=5)
        return sha.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def environment_metadata() -> dict:
    import jax

    import acoustix

    return {
        "acoustix_version": acoustix.__version__,
        "git_commit": git_commit(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "jax_version": jax.__version__,
        "jax_backend": jax.default_backend(),
        "jax_devices": [str(d) for d in jax.devices()],
        "jax_enable_x64": bool(jax.config.jax_enable_x64),
    }


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _read_run_json(run_dir: Path) -> dict | None:
    try:
        return json.loads((run_dir / "run.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def resolve_run_dir(cfg: Config, out: Path | None, *, fresh: bool = False) -> tuple[Path, bool]:
    """Where this run goes, and whether it resumes an earlier one.

    With ``out``: that folder; if it already holds a run of another config, that is an error.
    Without: the newest unfinished ``<output.dir>/<name>-*`` run of the same config is resumed
    (unless ``fresh``), else a new ``<output.dir>/<name>-<UTC timestamp>`` is made.
    """
    h = cfg.hash()
    if out is not None:
        out = Path(out)
        meta = _read_run_json(out)
        if meta is None:
            if out.exists() and any(p.name != ".gitkeep" for p in out.iterdir()):
                raise AcoustixError(f"--out {out}: folder exists, is not empty and holds no acoustix run (no run.json)")
            return out, False
        if meta.get("config_hash") != h:
            raise AcoustixError(
                f"--out {out}: holds a run of a different config (hash {meta.get('config_hash')}, this one {h}); "
                "choose another folder or delete it"
            )
        return out, True
    parent = Path(cfg.output.dir)
    if not fresh and parent.is_dir():
        candidates = sorted(parent.glob(f"{cfg.name}-*"), key=lambda p: p.name, reverse=True)
        for cand in candidates:
            meta = _read_run_json(cand)
            if meta and meta.get("config_hash") == h and meta.get("status") != "complete":
                return cand, True
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    from acoustix.validation import check_run_name

    check_run_name(cfg.name)  # a Config built in code skips load_config: the run folder stays inside output.dir
    run_dir = parent / f"{cfg.name}-{stamp}"
    n = 2
    while run_dir.exists():
        run_dir = parent / f"{cfg.name}-{stamp}-{n}"
        n += 1
    return run_dir, False


def _chunk_path(run_dir: Path, point: int, chunk: int) -> Path:
    return run_dir / "chunks" / f"p{point:04d}-c{chunk:05d}.npz"


def _progress(total: int, initial: int, enabled: bool | None, desc: str | None = None):
    from tqdm import tqdm

    # disable=None: tqdm shows the bar only on a terminal, so CI logs stay quiet
    return tqdm(total=total, initial=initial, disable=enabled if enabled is None else not enabled, unit="chunk", leave=False,
                dynamic_ncols=True, desc=desc)


def _fmt(v) -> str:
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, (np.integer,)):
        return str(int(v))
    return str(v)


_ASSEMBLED = ".assembled"  # <run>/.assembled/pPPPP/<array>.npy while the run assembles (removed after)


def _assemble_point(run_dir: Path, pi: int, chunks: list[tuple[int, int]], cfg_hash: str, folder: Path) -> dict[str, np.ndarray]:
    """The arrays of sweep point ``pi`` from its chunk files (``chunks``: (chunk number, rows)), each
    concatenated into an ``.npy`` file in ``folder`` and returned memory-mapped (copy-on-write), so
    assembling a point costs one chunk of memory whatever its item count: summaries, ``results.csv``
    and figures then read pages of the files, which the OS can drop and read again."""
    arrays: dict[str, np.ndarray] = {}
    total = sum(n for _, n in chunks)
    offset = 0
    for ci, n_rows in chunks:
        path = _chunk_path(run_dir, pi, ci)
        c, _ = load_chunk(path, cfg_hash)
        if c is None:
            raise AcoustixError(f"{run_dir}: chunk {path.name} of point {pi} vanished or was damaged while assembling; run again to recompute it")
        if not arrays:
            folder.mkdir(parents=True, exist_ok=True)
            for k, v in c.items():
                shape = (total, *v.shape[1:])
                arrays[k] = (np.lib.format.open_memmap(folder / f"{k}.npy", mode="w+", dtype=v.dtype, shape=shape)
                             if total and int(np.prod(shape)) else np.empty(shape, v.dtype))
        for k, v in c.items():
            if k not in arrays or v.shape[1:] != arrays[k].shape[1:] or len(v) != n_rows or v.dtype != arrays[k].dtype:
                raise AcoustixError(f"{path}: array {k!r} of shape {v.shape} ({v.dtype}) does not match the point's other chunks; "
                                    "run again with --fresh")
            arrays[k][offset:offset + n_rows] = v
        offset += n_rows
        del c
    for k, a in list(arrays.items()):
        if isinstance(a, np.memmap):
            a.flush()
            del a
            arrays[k] = np.load(folder / f"{k}.npy", mmap_mode="c")
    return arrays


def _write_csv(path: Path, points: list[PointResult], job: Job, block_rows: int = 65536, block_items: int = 4096) -> None:
    """``results.csv`` streamed to a temporary file in blocks of rows, then renamed into place: one
    sweep point at a time, never the whole text (several times the arrays' size as Python strings) in
    memory. A job whose table is row-wise in its items (``job.table_by_items``) is asked for its
    table ``block_items`` items at a time, so the columns, too, take bounded memory."""
    from acoustix.experiments.io import atomic_writer

    with atomic_writer(path) as f:
        w = csv.writer(f, lineterminator="\n")
        param_names = list(points[0].values) if points else []
        header = None
        for i, p in enumerate(points):
            prefix = [str(i), *(_fmt(p.values[k]) for k in param_names)]
            for cols in _point_tables(job, p, block_items):
                names = list(cols)
                if header is None:
                    header = ["point", *param_names, *names]
                    w.writerow(header)
                n = len(cols[names[0]]) if names else 0
                for start in range(0, n, block_rows):
                    block = [_column_text(np.asarray(cols[k])[start:start + block_rows]) for k in names]
                    w.writerows(prefix + list(row) for row in zip(*block))
                del cols


def _point_tables(job: Job, p: PointResult, block_items: int):
    """The table of one point, whole or (``job.table_by_items``) in blocks of items."""
    if not job.table_by_items:
        yield job.table(p.config, p.arrays)
        return
    n = len(next(iter(p.arrays.values()))) if p.arrays else 0
    for start in range(0, max(n, 1), block_items):
        stop = min(start + block_items, n)
        yield job.table(p.config, {k: np.asarray(v[start:stop]) for k, v in p.arrays.items()}, items=np.arange(start, stop))


def _column_text(col) -> list[str]:
    """``_fmt`` of every entry of a column, converted as a whole (one ``tolist`` instead of a numpy
    scalar per cell: the same strings, several times faster)."""
    a = np.asarray(col)
    if a.dtype.kind == "f":
        return list(map(repr, a.tolist()))
    if a.dtype.kind in "iub":
        return list(map(str, a.tolist()))
    return [_fmt(v) for v in a]


def run_experiment(
    cfg: Config,
    *,
    out: Path | None = None,
    source_text: str | None = None,
    fresh: bool = False,
    progress: bool | None = None,
    extra_stages_s: dict | None = None,
    log=logging.getLogger(__name__).info,
    executor: Executor | None = None,
) -> RunResult:
    """Run ``cfg`` (all sweep points, all chunks) into a run folder; resume whatever is saved.

    ``executor`` says where the missing chunks are computed (default: in this process, in plan
    order; :class:`~acoustix.experiments.executors.DaskExecutor` for a Dask cluster). Whatever
    computes them, this function writes every file, so resuming and the results do not depend on it.
    The caller owns (and closes) an executor it passes in.
    """

    t0 = time.perf_counter()
    stages = dict(extra_stages_s or {})
    set_precision(cfg.run.precision)  # the runner is an entry point (in-process chunks run at this precision)
    job: Job = get_job(cfg.job)
    from acoustix.experiments.guards import check_run

    check_run(cfg, log=log)  # refuse before any folder is made or any chunk computed
    run_dir, resuming = resolve_run_dir(cfg, out, fresh=fresh)
    (run_dir / "chunks").mkdir(parents=True, exist_ok=True)
    with lock_run_dir(run_dir):
        # temporaries of a killed writer (only now: a concurrent run's would be live)
        remove_stale_temporaries(run_dir / "chunks")
        remove_stale_temporaries(run_dir)
        return _run_locked(cfg, job, run_dir, resuming, t0, stages, source_text, progress, log, executor)


def _run_locked(cfg, job, run_dir, resuming, t0, stages, source_text, progress, log, executor) -> RunResult:
    cfg_hash = cfg.hash()
    prior = _read_run_json(run_dir) or {}
    meta = {
        **environment_metadata(),
        "name": cfg.name,
        "job": cfg.job,
        "config_hash": cfg_hash,
        "started_utc": prior.get("started_utc", _now()),
        "resumed_utc": [*prior.get("resumed_utc", []), _now()] if resuming else [],
        "status": "running",
    }
    try:
        return _run_body(cfg, job, run_dir, resuming, t0, stages, source_text, progress, log, executor, meta, prior)
    except (KeyboardInterrupt, RunInterrupted):
        raise
    except BaseException as exc:
        # a config that validates but fails at run time must not leave a folder that says "running"
        meta.update(status="failed", failed_utc=_now(), error=f"{type(exc).__name__}: {exc}"[:2000])
        try:
            atomic_write_json(run_dir / "run.json", meta)
        except OSError:
            pass
        raise


def _run_body(cfg, job, run_dir, resuming, t0, stages, source_text, progress, log, executor, meta, prior) -> RunResult:
    cfg_hash = meta["config_hash"]
    points = cfg.sweep.points()
    point_cfgs = [cfg.at(p) for p in points]
    counts = [job.n_items(pcfg) for pcfg in point_cfgs]
    # A chunk is padded to its size: never pad past the largest point (chunk_size = 1e9 is one chunk).
    size = max(1, min(cfg.run.chunk_size, max(counts, default=1)))
    plan = []  # (point, chunk, indices, n_real)
    for pi, (pcfg, n) in enumerate(zip(point_cfgs, counts)):
        for ci, start in enumerate(range(0, n, size)):
            idx = np.arange(start, min(start + size, n))
            plan.append((pi, ci, idx))
    # Which chunks are saved and sound; a damaged one is recomputed, with a warning.
    done = set()
    for pi, ci, _ in plan:
        path = _chunk_path(run_dir, pi, ci)
        arrays, reason = load_chunk(path, cfg_hash)
        if arrays is not None:
            done.add((pi, ci))
        elif reason:
            log(f"warning: chunk {path} {reason}; recomputing it")
    # A finished run that is run again with every chunk sound stays "complete" while it re-assembles.
    if prior.get("status") == "complete" and len(done) == len(plan):
        meta["status"] = "complete"
    atomic_write_text(run_dir / "config.toml", cfg.to_toml())
    if source_text is not None:
        atomic_write_text(run_dir / "config.source.toml", source_text)
    atomic_write_json(run_dir / "run.json", meta)
    if resuming:
        log(f"resuming {run_dir}")
    stages["setup_s"] = time.perf_counter() - t0

    # Compute what is missing.
    t1 = time.perf_counter()
    resumed = len(done)
    computed = 0
    executor = executor or InProcessExecutor()
    meta["executor"] = executor.describe()
    todo = [ChunkTask(pi, ci, idx) for pi, ci, idx in plan if (pi, ci) not in done]
    computed_by = {}
    what = f"job {cfg.job}: computing {len(todo)} of {len(plan)} chunk(s) (the first run on a machine also compiles)"
    bar = _progress(len(plan), resumed, progress, desc=f"{cfg.job} chunks")
    # without a bar (not a terminal, or --no-progress), a stage line says what the silence is
    notice = stage(what) if (bar.disable and progress is not False) else nullcontext()
    results_iter = executor.run(cfg.job, cfg.run.precision, size, todo, point_cfgs, key_prefix=f"acoustix-{cfg_hash[:12]}")
    notice.__enter__()
    try:
        for task, arrays, where in results_iter:
            path = _chunk_path(run_dir, task.point, task.chunk)
            save_chunk(path, dict(arrays), cfg_hash)
            computed_by[path.stem] = where
            computed += 1
            bar.update(1)
    except KeyboardInterrupt:
        bar.close()
        meta["status"] = "interrupted"
        atomic_write_json(run_dir / "run.json", meta)
        raise RunInterrupted(run_dir, resumed + computed, len(plan)) from None
    finally:
        results_iter.close()  # an executor drops what it still has queued (Ctrl-C, a failed chunk)
        notice.__exit__(None, None, None)
    bar.close()
    stages["compute_s"] = time.perf_counter() - t1

    # Assemble from the chunk files only (identical whether or not the run was resumed).
    t2 = time.perf_counter()
    results = []
    assembled = run_dir / _ASSEMBLED
    shutil.rmtree(assembled, ignore_errors=True)  # a killed run's leftovers
    for pi, (values, pcfg) in enumerate(zip(points, point_cfgs)):
        chunks = [(ci, len(idx)) for ppi, ci, idx in plan if ppi == pi]
        arrays = _assemble_point(run_dir, pi, chunks, cfg_hash, assembled / f"p{pi:04d}")
        results.append(PointResult(values=values, config=pcfg, arrays=arrays))
    _write_csv(run_dir / "results.csv", results, job)
    job_summary = job.summarise(cfg, results)
    summary = {
        "name": cfg.name,
        "description": cfg.description,
        "job": cfg.job,
        "config_hash": cfg_hash,
        "sweep": {k: list(v) for k, v in cfg.sweep.params},
        "n_points": len(points),
        "result": job_summary,
    }
    # the job's headline keys (e.g. ``navigation``) also stand at the top, where they do not collide
    summary.update({k: v for k, v in job_summary.items() if k not in summary and k != "points"} if isinstance(job_summary, dict) else {})
    atomic_write_json(run_dir / "summary.json", summary)
    stages["assemble_s"] = time.perf_counter() - t2

    t3 = time.perf_counter()
    with stage(f"job {cfg.job}: drawing figures"):
        figures = job.figures(cfg, results, run_dir) if (cfg.output.figures and job.figures) else []
    stages["figures_s"] = time.perf_counter() - t3
    del results
    shutil.rmtree(assembled, ignore_errors=True)
    stages["total_s"] = time.perf_counter() - t0 + stages.get("load_config_s", 0.0)

    meta.update(
        status="complete",
        finished_utc=_now(),
        chunks_total=len(plan),
        chunks_computed=computed,
        chunks_resumed=resumed,
        figures=[Path(f).name for f in figures],
        stages_s={k: round(v, 6) for k, v in stages.items()},
        executor=executor.describe(),
    )
    atomic_write_json(run_dir / "run.json", meta)
    report = job.report(job_summary) if job.report else ""
    return RunResult(run_dir, summary, report, len(plan), computed, resumed, stages, computed_by)

"""The registry of experiment jobs that ``acoustix run`` can execute.

A job is data plus pure-ish functions (see :class:`Job`); a module registers one with
:func:`register`. New jobs slot in by adding their module to ``_JOB_MODULES``.

The runner splits a job's items (receivers, Monte-Carlo trials, ...) into fixed-size chunks, pads the
last one to the same size (so each sweep point reuses one compiled shape), calls ``compute`` per chunk,
and saves each chunk atomically; ``table``, ``summarise``, ``figures`` and ``report`` then turn the
assembled arrays (memory-mapped, so assembling costs one chunk of memory) into the run folder's CSV,
summary, PNGs and the lines printed on the terminal.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

_JOB_MODULES = ("acoustix.experiments.jobs.arrivals", "acoustix.experiments.jobs.signal_study", "acoustix.experiments.jobs.localise",
                "acoustix.experiments.jobs.tl", "acoustix.experiments.jobs.self_calibration",
                "acoustix.experiments.jobs.self_calibration_refracting", "acoustix.experiments.jobs.navigate")
_REGISTRY: dict[str, "Job"] = {}

__all__ = ["Job", "PointResult", "figure_points", "get_job", "job_names", "per_config_cache", "point_label", "point_report",
           "receiver_items", "register"]


@dataclass(frozen=True)
class PointResult:
    """One sweep point: its parameter values, the config at that point, and its assembled arrays."""

    values: dict[str, Any]
    config: Any
    arrays: dict[str, np.ndarray]


@dataclass(frozen=True)
class Job:
    """An experiment the runner can execute.

    Attributes:
        name: the config's ``job`` value.
        summary: one line for ``acoustix run --help``.
        n_items: config -> number of items to batch over (e.g. receivers).
        compute: (config at a sweep point, item indices [chunk_size]) -> dict of arrays, each with
            leading dimension chunk_size. Indices past the real items repeat the last one (padding);
            the runner drops those rows.
        table: (config, arrays of one point [n_items, ...]) -> dict of equal-length 1-D columns.
            With ``table_by_items``, the table is row-wise in the items and is called as
            ``table(config, arrays of items[k] only, items=indices)`` on blocks of items, so a run's
            ``results.csv`` is written in bounded memory whatever its item count.
        summarise: (config, [PointResult]) -> JSON-able dict for summary.json.
        figures: (config, [PointResult], run folder) -> list of written PNG paths, or None.
        report: summary dict -> text printed at the end of the run.
    """

    name: str
    summary: str
    n_items: Callable[[Any], int]
    compute: Callable[[Any, np.ndarray], dict[str, np.ndarray]]
    table: Callable[[Any, dict[str, np.ndarray]], dict[str, np.ndarray]]
    summarise: Callable[[Any, list[PointResult]], dict]
    figures: Callable[[Any, list[PointResult], Path], list[str]] | None = None
    report: Callable[[dict], str] | None = None
    table_by_items: bool = False


def per_config_cache(max_entries: int):
    """Decorator: memoise a function of a config by the config's hash (configs hold dicts, so they are
    not hashable themselves); chunks of one sweep point then share what it builds (compiled models,
    traced fans, templates). The store is emptied when it holds more than ``max_entries``."""

    def decorate(fn):
        store: dict = {}

        def wrapper(cfg):
            key = cfg.hash()
            if key not in store:
                if len(store) > max_entries:
                    store.clear()
                store[key] = fn(cfg)
            return store[key]

        return wrapper

    return decorate


def point_label(values: dict, default: str = "(single point)") -> str:
    """A sweep point's parameters as ``k=v, ...`` (``default`` for a run without a sweep)."""
    return ", ".join(f"{k}={v}" for k, v in values.items()) or default


def point_report(summary: dict, line: Callable[[dict, str], str]) -> str:
    """The text printed at the end of a run: ``line(point, label)`` for every point of ``summary``
    (``label`` from :func:`point_label`), one point per line."""
    return "\n".join(line(p, point_label(p["parameters"])) for p in summary["points"])


def receiver_items(check: Callable[[Any], None] | None = None) -> Callable[[Any], int]:
    """The ``n_items`` of a job whose items are the config's receivers; ``check(cfg)`` runs first."""

    def n_items(cfg) -> int:
        if check is not None:
            check(cfg)
        return cfg.receivers.count()

    return n_items


def figure_points(points: list, run_dir, stem: str, max_points: int = 6):
    """(point, path, title) of the first ``max_points`` points: ``<stem>.png`` for one point, else
    ``<stem>_pNNN.png``; the title is the point's parameters (the config's name without a sweep)."""
    for i, p in enumerate(points[:max_points]):
        yield p, run_dir / (f"{stem}_p{i:03d}.png" if len(points) > 1 else f"{stem}.png"), point_label(p.values, p.config.name)


def register(job: Job) -> Job:
    if job.name in _REGISTRY and _REGISTRY[job.name] is not job:
        raise ValueError(f"job {job.name!r} registered twice")
    _REGISTRY[job.name] = job
    return job


def _load_all() -> None:
    for mod in _JOB_MODULES:
        importlib.import_module(mod)


def job_names() -> list[str]:
    _load_all()
    return sorted(_REGISTRY)


def get_job(name: str) -> Job:
    _load_all()
    return _REGISTRY[name]

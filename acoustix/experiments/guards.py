"""Resource estimates made before any work starts, and the refusals and warnings they lead to.

A run (``acoustix run``/``validate``) or a one-off fix (``acoustix localise``) first estimates the
memory its largest array will take and, for runs, a rough compute time. Past the memory limit
(``run.max_memory_gb``, ``--max-memory GB``; default 8 GB) or the time limit (``run.max_hours``,
``--max-hours H``; default 2 h) it is refused with one line that says what was asked for and how to
raise the limit; a run estimated above :data:`WARN_S` starts with a warning giving the estimate.

The estimates are deliberately on the low side (array sizes of the dominant buffers; throughputs of
a 2-core laptop-class CPU), so a refusal means the work is certainly past the limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from acoustix.errors import AcoustixError

__all__ = ["RunEstimate", "estimate_run", "check_run", "check_memory", "check_disk", "fan_bytes", "arrivals_fan_bytes", "DEFAULT_MAX_MEMORY_GB", "WARN_S"]

DEFAULT_MAX_MEMORY_GB = 8.0
WARN_S = 600.0
_F8 = 8  # bytes of a float64

# Rough throughputs (items per second of one core) of each job's compute, measured order of magnitude
# on a 2-core x86 CPU: image eigenrays per receiver, traced ray-steps, localiser fixes, signal samples.
_IMAGE_RECEIVERS_PER_S = 2e5
_RAY_STEPS_PER_S = 2e7
_GRADIENT_FIXES_PER_S = 300.0
_EXHAUSTIVE_FIXES_PER_S = 50.0
_SIGNAL_SAMPLES_PER_S = 2e7
_CHUNK_OVERHEAD_S = 0.01  # dispatch, npz save with fsync
_ITEM_OVERHEAD_S = 1e-6  # bookkeeping of one item


@dataclass(frozen=True)
class RunEstimate:
    """n_points: sweep points; n_items: items over all points; chunk_bytes: the working memory of the
    largest chunk, plus the per-item temporaries of the largest point's summary (the assembled arrays
    are memory-mapped files, so they cost disk, not memory); results_bytes: what the run writes to
    disk (chunk files, the assembled arrays while it assembles, results.csv); seconds: compute time."""

    n_points: int
    n_items: int
    chunk_bytes: float
    results_bytes: float
    seconds: float
    what: str

    def describe(self) -> str:
        return (f"{self.n_points:,} sweep point(s), {self.n_items:,} item(s); about {_gb(self.chunk_bytes)} per chunk, "
                f"{_gb(self.results_bytes)} of results on disk, {_duration(self.seconds)} of compute ({self.what})")


def _gb(b: float) -> str:
    return f"{b / 1e9:.3g} GB" if b >= 1e8 else f"{b / 1e6:.3g} MB"


def _duration(s: float) -> str:
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    if s < 2 * 86400:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.3g} days"


def fan_bytes(n_rays: int, n_steps: int, fields: int = 8) -> float:
    """Memory of a traced fan: ``fields`` float64 arrays [n_rays, n_steps], twice (the trace's
    working copy and the table kept)."""
    return 2.0 * float(n_rays) * float(n_steps) * fields * _F8


def arrivals_fan_bytes(n_rays: int, n_steps: int) -> float:
    """Memory of ``rays.arrivals.receiver_arrivals``' fan: :func:`fan_bytes`, but its knot buffers are
    traced in ray chunks that fit the tracer's memory budget, so never more than that budget (and the
    chunk's working copy)."""
    from acoustix.rays.arrivals import MEMORY_BUDGET_BYTES

    return min(fan_bytes(n_rays, n_steps), 2.0 * MEMORY_BUDGET_BYTES)


def check_memory(need_bytes: float, what: str, *, limit_gb: float | None = None, how_to_raise: str = "--max-memory GB") -> None:
    """Refuse (one line) when ``need_bytes`` exceeds ``limit_gb`` (default :data:`DEFAULT_MAX_MEMORY_GB`)."""
    limit = float(limit_gb if limit_gb is not None else DEFAULT_MAX_MEMORY_GB)
    if not math.isfinite(need_bytes) or need_bytes > limit * 1e9:
        raise AcoustixError(f"{what} would need about {_gb(need_bytes) if math.isfinite(need_bytes) else 'unbounded memory'}, "
                            f"more than the {limit:g} GB limit; reduce it, or raise the limit ({how_to_raise})")


def check_disk(need_bytes: float, folder, what: str) -> None:
    """Refuse (one line) when ``need_bytes`` will not fit in the free space of ``folder`` (or of its
    nearest existing parent: the run folder is made later)."""
    import shutil
    from pathlib import Path

    here = Path(folder).absolute()
    while not here.exists() and here != here.parent:
        here = here.parent
    try:
        free = shutil.disk_usage(here).free
    except OSError:
        return  # nothing to measure against: the writes themselves report a full disk
    if not math.isfinite(need_bytes) or need_bytes > free:
        raise AcoustixError(f"{what} would write about {_gb(need_bytes) if math.isfinite(need_bytes) else 'unbounded data'} into "
                            f"{folder}, which has {_gb(free)} free; shrink the sweep or the receivers, or set output.dir to a larger disk")


def _n_image_paths(max_bounces: int) -> int:
    # direct + two families of images per bounce count (Jensen et al. 2011, 3.2)
    return 2 * int(max_bounces) + 1


# On disk per eigenray slot of an item: the job's 9 arrays in its chunk file and in the assembled copy,
# and one results.csv row (about 150 characters).
_SLOT_BYTES = 2 * 9 * _F8 + 150
_SUMMARY_ITEM_BYTES = 16 * _F8  # a summary's per-item temporaries (positions, masks, per-item statistics)
_CSV_ROW_S = 3e-6  # one results.csv row as text


def _arrivals_point(cfg, n: int, chunk: int) -> tuple[float, float, float, str]:
    from acoustix.rays.trace import steps_needed

    from acoustix.experiments.build import arrivals_method

    if arrivals_method(cfg) == "image":
        paths = _n_image_paths(cfg.arrivals.max_bounces)
        return chunk * paths * 10 * _F8 * 4.0, n * paths * _SLOT_BYTES, n / _IMAGE_RECEIVERS_PER_S + n * paths * _CSV_ROW_S, \
            "image eigenrays"
    rc = cfg.rays
    rng, _ = cfg.receivers.positions() if n <= 10_000_000 else (None, None)
    r_max = float(rng.max() - cfg.source.range_m) if rng is not None else 1e4
    angle = math.radians(max(abs(rc.angle_min_deg), abs(rc.angle_max_deg)))
    depths = [cfg.environment.water_depth_m, *cfg.environment.bathymetry.depths_m]
    n_steps = rc.max_steps or steps_needed(max(r_max, 1.0), rc.ds_m, angle, min(depths))
    n_cols = len(set(rng.tolist())) if rng is not None and n <= 1_000_000 else n
    fan = arrivals_fan_bytes(rc.ray_amount, n_steps) + 2.0 * rc.ray_amount * n_cols * 8 * _F8
    n_chunks = -(-n // chunk)
    secs = n_chunks * rc.ray_amount * n_steps / _RAY_STEPS_PER_S + n * _CSV_ROW_S
    return fan + chunk * rc.max_arrivals * 10 * _F8 * 4.0, n * rc.max_arrivals * _SLOT_BYTES, secs, \
        f"{rc.ray_amount:,} rays x {n_steps:,} steps"


def _localise_point(cfg, n: int, chunk: int) -> tuple[float, float, float, str]:
    from acoustix.localisation.exhaustive import fan_steps

    loc = cfg.localise
    paths = _n_image_paths(cfg.arrivals.max_bounces)
    per_item = 2 * 40 * _F8 + 800  # about 40 result fields (chunk file and assembled copy) and their CSV text
    mem = min(chunk, loc.batch_size) * paths * 64 * _F8
    secs = 0.0
    what = []
    env = cfg.environment
    reach_m = math.hypot(max(abs(loc.search_ranges_m[1]), 1.0), env.water_depth_m) * (cfg.arrivals.max_bounces + 1)
    if loc.method in ("gradient", "both"):
        grid = (loc.search_ranges_m[1] - loc.search_ranges_m[0]) / loc.grid_step_m * env.water_depth_m / loc.grid_step_m
        mem += max(grid, 1.0) * paths * 4 * _F8
        secs += n / _GRADIENT_FIXES_PER_S
        what.append("gradient fixes")
    if loc.method in ("exhaustive", "both"):
        n_steps = fan_steps(reach_m / env.sound_speed_m_s + 2e-3, min(loc.exhaustive_ds_m, 1.0), env.sound_speed_m_s,
                            env.water_depth_m, math.radians(max(abs(a) for a in loc.angle_span_deg)))
        mem += fan_bytes(max(loc.exhaustive_ray_amount, loc.pad_rays_to), n_steps)
        secs += n / _EXHAUSTIVE_FIXES_PER_S
        what.append(f"exhaustive fan of {max(loc.exhaustive_ray_amount, loc.pad_rays_to):,} rays x {n_steps:,} steps")
    return mem, n * per_item, secs, ", ".join(what)


def _signal_point(cfg, n: int, chunk: int) -> tuple[float, float, float, str]:
    samples = cfg.signal_study.window_s * cfg.signal.sample_rate_hz
    return chunk * samples * 6 * _F8, n * 8 * _F8, n * samples * 4 / _SIGNAL_SAMPLES_PER_S, f"{samples:,.0f} samples per trial"


_POINT = {"arrivals": _arrivals_point, "localise": _localise_point, "signal_study": _signal_point}


def estimate_run(cfg) -> RunEstimate:
    """Estimate a run of ``cfg`` (all sweep points) without computing anything."""
    from acoustix.experiments.jobs import get_job

    job = get_job(cfg.job)
    points = cfg.sweep.points()
    # Every point of a sweep usually has the same item count; estimating the first, last and a few
    # between keeps a 500 k-point sweep's estimate quick.
    sample = sorted({0, len(points) - 1, *range(0, len(points), max(1, len(points) // 16))})
    chunk_bytes = results_bytes = 0.0
    seconds_per_point = []
    n_items_sample = []
    what = ""
    for i in sample:
        pcfg = cfg.at(points[i]) if points[i] else cfg
        n = job.n_items(pcfg)
        chunk = min(cfg.run.chunk_size, max(n, 1))
        est = _POINT.get(cfg.job)
        if est is None:
            mem, res, secs, what = chunk * 1e3, n * 1e3, 0.0, cfg.job
        else:
            mem, res, secs, what = est(pcfg, n, chunk)
        chunk_bytes, results_bytes = max(chunk_bytes, mem + n * _SUMMARY_ITEM_BYTES), results_bytes + res
        seconds_per_point.append(secs)
        n_items_sample.append(n)
    scale = len(points) / len(sample)
    n_items = int(round(sum(n_items_sample) * scale))
    # each chunk is saved (npz, fsync) and each item becomes CSV rows: a per-chunk and per-item cost
    n_chunks = sum(-(-n // min(cfg.run.chunk_size, max(n, 1))) for n in n_items_sample) * scale
    seconds = sum(seconds_per_point) * scale + n_chunks * _CHUNK_OVERHEAD_S + n_items * _ITEM_OVERHEAD_S
    return RunEstimate(len(points), n_items, chunk_bytes, results_bytes * scale, seconds, what)


def check_run(cfg, *, max_memory_gb: float | None = None, max_hours: float | None = None, log=None) -> RunEstimate:
    """Estimate ``cfg``'s run and refuse it past the limits (arguments, else ``cfg.run``); warn through
    ``log`` when it is estimated to take longer than :data:`WARN_S`."""
    est = estimate_run(cfg)
    mem_gb = max_memory_gb if max_memory_gb is not None else getattr(cfg.run, "max_memory_gb", DEFAULT_MAX_MEMORY_GB)
    hours = max_hours if max_hours is not None else getattr(cfg.run, "max_hours", 2.0)
    how = "run.max_memory_gb in the config or --max-memory GB"
    check_memory(est.chunk_bytes, f"one chunk of {min(cfg.run.chunk_size, max(est.n_items, 1)):,} item(s) ({est.what}) with the largest point's summary",
                 limit_gb=mem_gb, how_to_raise=how + "; or lower run.chunk_size")
    if est.seconds > hours * 3600.0:
        raise AcoustixError(f"this run is estimated at {_duration(est.seconds)} of compute ({est.describe()}), more than the "
                            f"{hours:g} h limit; shrink the sweep or the receivers, or raise the limit (run.max_hours or --max-hours H)")
    check_disk(est.results_bytes, cfg.output.dir, f"the results of {est.n_items:,} item(s) over {est.n_points:,} sweep point(s)")
    if log is not None and est.seconds > WARN_S:
        log(f"warning: this run is estimated at {_duration(est.seconds)} ({est.describe()}); Ctrl-C keeps the finished chunks")
    return est

"""Job ``arrivals``: eigenrays (delays, angles, bounce counts) for every receiver.

``arrivals.method = "image"``: the exact image method (isovelocity water between flat boundaries,
:mod:`acoustix.rays.image`). ``"rays"``: the batched ray tracer (:mod:`acoustix.rays.arrivals`) with
the ``[rays]`` settings; each chunk of receivers is one batched call whose shapes do not depend on
the chunk (the fan is sampled at every receiver range of the config), so a sweep compiles once per
static setting (``ray_amount``, the step budget from ``ds_m``). ``"auto"`` (the default) is the image
method where it is exact and the ray tracer otherwise (:func:`acoustix.experiments.build.arrivals_method`).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.experiments.jobs import Job, PointResult, figure_points, point_report, receiver_items, register
from acoustix.rays.image import image_arrivals


@lru_cache(maxsize=None)
def _batched_image(max_bounces: int):
    """One jitted, receiver-vmapped image solver per static path count (values stay traced)."""

    def one(zs, r, z, depth, c):
        arr = image_arrivals(zs, r, z, depth, c, max_bounces=max_bounces)
        order = jnp.argsort(arr.delay_s)
        return jax.tree_util.tree_map(lambda a: a[order], arr)

    return jax.jit(jax.vmap(one, in_axes=(None, 0, 0, None, None)))


def _compute(cfg, idx: np.ndarray) -> dict[str, np.ndarray]:
    ranges, depths = cfg.receivers.positions()
    r = ranges[idx] - cfg.source.range_m
    z = depths[idx]
    if np.any(r < 0):
        raise ValueError("receivers must not lie at a smaller range than the source")
    from acoustix.experiments.build import arrivals_method

    if arrivals_method(cfg) == "rays":
        return _compute_rays(cfg, r, z, np.unique(ranges - cfg.source.range_m))
    env = cfg.environment
    arr = _batched_image(cfg.arrivals.max_bounces)(
        jnp.asarray(cfg.source.depth_m), jnp.asarray(r), jnp.asarray(z),
        jnp.asarray(env.water_depth_m), jnp.asarray(env.sound_speed_m_s),
    )
    n_s, n_b = np.asarray(arr.n_surface), np.asarray(arr.n_bottom)
    amp, phase = _image_amplitude(cfg, np.asarray(arr.path_length_m), np.asarray(arr.arrival_angle_rad), n_s, n_b)
    return {
        "delay_s": np.asarray(arr.delay_s),
        "path_length_m": np.asarray(arr.path_length_m),
        "launch_angle_deg": np.degrees(np.asarray(arr.launch_angle_rad)),
        "arrival_angle_deg": np.degrees(np.asarray(arr.arrival_angle_rad)),
        "n_surface": np.asarray(n_s, dtype=np.int32),
        "n_bottom": np.asarray(n_b, dtype=np.int32),
        "amplitude": amp,
        "phase_rad": phase,
        "valid": np.ones(n_s.shape, bool),
    }


def _image_amplitude(cfg, length, arrival_rad, n_s, n_b):
    """Spherical spreading 1/L times the plane-wave reflection coefficients (Jensen et al. 2011, 3.2)."""
    from acoustix.environment.boundaries import reflection_coefficient
    from acoustix.experiments.build import boundary_pair

    e = cfg.environment
    graze = np.abs(arrival_rad)
    surface, bottom = boundary_pair(cfg)
    rb = np.asarray(reflection_coefficient(bottom, graze, e.sound_speed_m_s, e.frequency_hz))
    rs = np.asarray(reflection_coefficient(surface, graze, e.sound_speed_m_s, e.frequency_hz))
    a = rb**n_b * rs**n_s / length
    return np.abs(a), np.angle(rs) * n_s + np.angle(rb) * n_b


def _compute_rays(cfg, r, z, all_ranges):
    from acoustix.experiments import build
    from acoustix.experiments.buckets import bucketed_arrivals_kwargs
    from acoustix.rays.arrivals import receiver_arrivals

    env = build.environment(cfg)
    tracer = build.tracer_settings(cfg, env, float(np.max(all_ranges)))
    # fan, step budget and sample ranges padded to bucket sizes (results unchanged): sweep points and
    # configs of similar size share compiled programs
    kw = bucketed_arrivals_kwargs({**tracer.arrivals_kwargs(), "sample_ranges_m": all_ranges}, all_ranges)
    arr, _ = receiver_arrivals(env, cfg.source.depth_m, r, z, **kw)
    n_s, n_b = np.asarray(arr.n_surface, np.int32), np.asarray(arr.n_bottom, np.int32)
    valid = np.asarray(arr.valid) & (n_s + n_b <= cfg.arrivals.max_bounces)
    return {
        "delay_s": np.where(valid, np.asarray(arr.delay_s), np.inf),
        "path_length_m": np.asarray(arr.path_length_m),
        "launch_angle_deg": np.degrees(np.asarray(arr.launch_angle_rad)),
        "arrival_angle_deg": np.degrees(np.asarray(arr.arrival_angle_rad)),
        "n_surface": n_s,
        "n_bottom": n_b,
        "amplitude": np.asarray(arr.amplitude),
        "phase_rad": np.asarray(arr.phase_rad),
        "valid": valid,
    }


_COLUMNS = ("n_surface", "n_bottom", "delay_s", "launch_angle_deg", "arrival_angle_deg", "path_length_m", "amplitude", "phase_rad")


def _table(cfg, arrays: dict[str, np.ndarray], items: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """One row per valid eigenray of the receivers ``items`` (default all; ``arrays`` hold those)."""
    n, n_paths = arrays["delay_s"].shape
    items = np.arange(n) if items is None else np.asarray(items)
    valid = arrays.get("valid", np.ones((n, n_paths), bool))
    # rank among the valid eigenrays of a receiver (padding slots of the ray tracer are dropped)
    rank = np.cumsum(valid, axis=1) - 1
    ranges, depths = cfg.receivers.positions()
    keep = valid.ravel()
    cols = {
        "receiver": np.repeat(items, n_paths)[keep],
        "range_m": np.repeat(ranges[items], n_paths)[keep],
        "depth_m": np.repeat(depths[items], n_paths)[keep],
        "path": rank.ravel()[keep],
    }
    for key in _COLUMNS:
        cols[key] = arrays[key].ravel()[keep]
    return cols


def _summarise(cfg, points: list[PointResult]) -> dict:
    out = []
    for p in points:
        out.append({"parameters": p.values, **_delay_stats(p.arrays)})
    from acoustix.experiments.build import arrivals_method

    return {"method": arrivals_method(cfg), "method_setting": cfg.arrivals.method, "points": out}


def _delay_stats(arrays: dict[str, np.ndarray], block: int = 65536) -> dict:
    """First-arrival and delay-spread statistics of one point, reduced ``block`` receivers at a time
    (bounded memory for any receiver count); NaN where no receiver has an eigenray."""
    d_all = arrays["delay_s"]
    n = d_all.shape[0]
    n_paths, spread_max = 0, -np.inf
    first_min, first_max, spread_sum, n_spread = np.inf, -np.inf, 0.0, 0
    for start in range(0, n, block):
        d = np.asarray(d_all[start:start + block])
        valid = np.asarray(arrays["valid"][start:start + block]) if "valid" in arrays else np.ones(d.shape, bool)
        has = valid.any(axis=1)
        n_paths = max(n_paths, int(valid.sum(axis=1).max(initial=0)))
        if not has.any():
            continue
        first = np.min(np.where(valid, d, np.inf), axis=1)
        spread = np.where(has, np.max(np.where(valid, d, -np.inf), axis=1) - first, 0.0)  # zeros where nanmean drops
        first_min, first_max = min(first_min, float(first[has].min())), max(first_max, float(first[has].max()))
        spread_max = max(spread_max, float(spread[has].max()))
        spread_sum, n_spread = spread_sum + float(spread.sum()), n_spread + int(has.sum())
    nan = float("nan")
    return {
        "n_receivers": int(n),
        "n_paths_per_receiver": int(max(n_paths, 0)),
        "first_arrival_s": {"min": first_min if n_spread else nan, "max": first_max if n_spread else nan},
        "delay_spread_s": {"mean": spread_sum / n_spread if n_spread else nan, "max": spread_max if n_spread else nan},
    }


def _figures(cfg, points: list[PointResult], run_dir: Path) -> list[str]:
    from acoustix.plotting.maps import plot_path_delay_maps

    if cfg.receivers.positions_m is not None:
        return []
    written = []
    for p, path, title in figure_points(points, run_dir, "delays"):
        ranges, depths = p.config.receivers.ranges_m.to_numpy(), p.config.receivers.depths_m.to_numpy()
        # a map shows at most ~_MAP_CELLS cells a side: larger grids are drawn on every k-th receiver
        ir = np.arange(0, len(ranges), -(-len(ranges) // _MAP_CELLS))
        iz = np.arange(0, len(depths), -(-len(depths) // _MAP_CELLS))
        rows = (iz[:, None] * len(ranges) + ir[None, :]).ravel()  # depth-major receiver order
        a = {k: np.asarray(p.arrays[k][rows]) for k in ("delay_s", "n_surface", "n_bottom", "valid") if k in p.arrays}
        plot_path_delay_maps(ranges[ir], depths[iz], np.where(a.get("valid", True), a["delay_s"], np.nan), a["n_surface"], a["n_bottom"],
                             path, title=title)
        written.append(str(path))
    return written


_MAP_CELLS = 400  # a 3.2-inch panel at 110 dpi is ~350 pixels wide


def _report_point(p: dict, params: str) -> str:
    fa = p["first_arrival_s"]
    return (f"  {params}: {p['n_receivers']} receivers x {p['n_paths_per_receiver']} eigenrays; "
            f"first arrival {fa['min'] * 1e3:.3f}..{fa['max'] * 1e3:.3f} ms, "
            f"mean delay spread {p['delay_spread_s']['mean'] * 1e3:.3f} ms")


JOB = register(Job("arrivals", "eigenray delays, angles and bounce counts for every receiver",
                   receiver_items(), _compute, _table, _summarise, _figures, lambda s: point_report(s, _report_point),
                   table_by_items=True))

"""Job ``tl``: transmission loss at every receiver.

The fan of ``[rays]`` (``ray_amount`` beams over ``angle_min_deg..angle_max_deg``, step ``ds_m``) is
traced once per sweep point and summed as beams on the receivers' distinct depths x ranges
(:func:`acoustix.tl.pressure_field`); each chunk of receivers then reads its entries. ``[tl]`` chooses
the field (``coherence``: coherent / incoherent / semicoherent, Bellhop's run types C / I / S) and the
beams (``beam``: hat = Bellhop 'G', gaussian = 'B'). Columns: ``tl_db``, ``pressure_re``,
``pressure_im`` per receiver; a TL image per point for grids. Sweepable like every job (frequency,
source depth, sound speed, ``tl.coherence``, ...).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from acoustix.experiments.jobs import Job, PointResult, figure_points, per_config_cache, point_report, receiver_items, register


@per_config_cache(max_entries=4)
def _grid_field(cfg):
    """(pressure [n_depths, n_ranges], unique depths, unique ranges) of the config's receivers."""
    import jax.numpy as jnp

    from acoustix.experiments import build
    from acoustix.rays.trace import steps_for
    from acoustix.tl import FieldSettings, pressure_field, trial_steps_for

    ranges, depths = cfg.receivers.positions()
    r = ranges - cfg.source.range_m
    if np.any(r < 0):
        raise ValueError("receivers must not lie at a smaller range than the source")
    ur, uz = np.unique(r), np.unique(depths)
    env = build.environment(cfg)
    fan = build.launch_angles_rad(cfg)
    ds = cfg.rays.ds_m
    r_max, max_angle = float(max(ur.max(), 1.0)), float(np.max(np.abs(fan)))
    if cfg.rays.max_steps:
        n_steps, trial = cfg.rays.max_steps, None
    else:
        n_steps = min(steps_for(env, cfg.source.depth_m, r_max, ds, max_angle), 16000)
        trial = trial_steps_for(env, cfg.source.depth_m, r_max, ds, max_angle, n_steps)
    f = pressure_field(env, cfg.source.depth_m, jnp.asarray(fan), jnp.asarray(uz), jnp.asarray(ur), ds, n_steps=n_steps, trial_steps=trial,
                       settings=FieldSettings(beam=cfg.tl.beam, coherence=cfg.tl.coherence,
                                              min_boundary_amplitude=cfg.rays.min_boundary_amplitude))
    return np.asarray(f.pressure), uz, ur


def _compute(cfg, idx: np.ndarray) -> dict[str, np.ndarray]:
    p, uz, ur = _grid_field(cfg)
    ranges, depths = cfg.receivers.positions()
    iz = np.searchsorted(uz, depths[idx])
    ir = np.searchsorted(ur, ranges[idx] - cfg.source.range_m)
    v = p[iz, ir]
    with np.errstate(divide="ignore"):
        tl = -20.0 * np.log10(np.abs(v))
    return {"tl_db": tl, "pressure_re": v.real, "pressure_im": v.imag}


def _table(cfg, arrays: dict[str, np.ndarray], items: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """One row per receiver of ``items`` (default all; ``arrays`` hold those)."""
    ranges, depths = cfg.receivers.positions()
    items = np.arange(len(ranges)) if items is None else np.asarray(items)
    return {"receiver": items, "range_m": ranges[items], "depth_m": depths[items], **{k: arrays[k] for k in ("tl_db", "pressure_re", "pressure_im")}}


def _summarise(cfg, points: list[PointResult]) -> dict:
    out = []
    for p in points:
        tl = p.arrays["tl_db"]
        fin = tl[np.isfinite(tl)]
        out.append({"parameters": p.values, "n_receivers": int(tl.size),
                    "tl_db": {"min": float(fin.min()) if fin.size else None, "median": float(np.median(fin)) if fin.size else None,
                              "max": float(fin.max()) if fin.size else None}})
    return {"beam": cfg.tl.beam, "coherence": cfg.tl.coherence, "points": out}


def _figures(cfg, points: list[PointResult], run_dir: Path) -> list[str]:
    if cfg.receivers.positions_m is not None:
        return []
    from types import SimpleNamespace

    from acoustix.experiments import build
    from acoustix.plotting.tl import plot_tl

    written = []
    for p, path, title in figure_points(points, run_dir, "tl"):
        c = p.config
        nz, nr = len(c.receivers.depths_m), len(c.receivers.ranges_m)
        field = SimpleNamespace(tl_db=p.arrays["tl_db"].reshape(nz, nr), depths_m=c.receivers.depths_m.to_numpy(),
                                ranges_m=c.receivers.ranges_m.to_numpy())
        plot_tl(field, env=build.environment(c), path=path, title=f"TL ({c.tl.coherence}, {c.tl.beam} beams): {title}")
        written.append(str(path))
    return written


def _report_point(p: dict, params: str) -> str:
    t = p["tl_db"]
    span = f"TL {t['min']:.1f}..{t['max']:.1f} dB (median {t['median']:.1f})" if t["min"] is not None else "no field"
    return f"  {params}: {p['n_receivers']} receivers, {span}"


JOB = register(Job("tl", "transmission loss (coherent / incoherent / semi-coherent sum of hat or Gaussian beams, [tl]) at every receiver",
                   receiver_items(), _compute, _table, _summarise, _figures, lambda s: point_report(s, _report_point),
                   table_by_items=True))

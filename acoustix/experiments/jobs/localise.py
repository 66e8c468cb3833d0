"""Job ``localise``: both localisers on every receiver of the box (thesis Table 7.1 and beyond).

For every receiver the observed delays are the exact image-method eigenray delays
(``arrivals.max_bounces``), perturbed as ``localise.scenario`` says (Gaussian noise, one path dropped,
one spurious peak) and, when ``localise.unsynchronised``, shifted by a random emission offset in
[0, 1) s. Each perturbation is drawn from a generator seeded by ``(localise.seed, receiver index)``, so a
resumed run draws the same numbers. The gradient localiser uses the image delay model; the exhaustive
localiser traces its fan once per sweep point with :func:`acoustix.rays.trace_fan` (exact boundary
hits) and reuses it for every receiver; unsynchronised, both localisers estimate the emission time.
With ``method = "both"`` the two run in parallel threads. Errors follow the thesis:
``e = true - estimated``.
"""

from __future__ import annotations

import time
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.errors import ConfigError
from acoustix.experiments import build
from acoustix.experiments.jobs import Job, PointResult, per_config_cache, receiver_items, register

# Thesis Table 7.1 (ds m, ray_amount) -> its row: fail %, max (r, z) solved, mean e_r, mean e_z,
# max e_r, max e_z (m), mean time per fix (s).
THESIS_TABLE_7_1 = {
    (10.0, 30): dict(fail_pct=83.0, max_r_solved_m=132.0, max_z_solved_m=10.0, mean_e_r_m=5.3, mean_e_z_m=2.5, max_e_r_m=27.1, max_e_z_m=37.6, mean_time_s=1.3018),
    (10.0, 100): dict(fail_pct=55.0, max_r_solved_m=200.0, max_z_solved_m=90.0, mean_e_r_m=6.0, mean_e_z_m=2.5, max_e_r_m=71.0, max_e_z_m=26.4, mean_time_s=1.2837),
    (10.0, 200): dict(fail_pct=46.0, max_r_solved_m=200.0, max_z_solved_m=90.0, mean_e_r_m=6.0, mean_e_z_m=2.5, max_e_r_m=28.1, max_e_z_m=78.9, mean_time_s=1.3119),
    (1.0, 30): dict(fail_pct=79.0, max_r_solved_m=187.0, max_z_solved_m=84.0, mean_e_r_m=9.6, mean_e_z_m=0.5, max_e_r_m=28.3, max_e_z_m=29.9, mean_time_s=1.2419),
    (1.0, 100): dict(fail_pct=21.0, max_r_solved_m=200.0, max_z_solved_m=90.0, mean_e_r_m=9.4, mean_e_z_m=1.0, max_e_r_m=30.9, max_e_z_m=73.0, mean_time_s=1.3705),
    (1.0, 200): dict(fail_pct=3.0, max_r_solved_m=200.0, max_z_solved_m=90.0, mean_e_r_m=9.9, mean_e_z_m=1.8, max_e_r_m=30.9, max_e_z_m=73.4, mean_time_s=1.6407),
}

_NOISE_S = {"noise_1us": 1e-6, "noise_10us": 1e-5, "noise_100us": 1e-4}
_UNSYNC_OFFSET_S = 1.0


def _check(cfg) -> None:
    loc = cfg.localise
    if not build.image_model_applies(cfg):
        raise ConfigError("job localise synthesises the observed delays with the image method, which needs isovelocity water "
                          "and a flat bottom (environment.ssp.kind = 'isovelocity', no environment.bathymetry)", key="environment")
    if build.arrivals_method(cfg) != "image":
        raise ConfigError(f"job localise synthesises delays with the image method; got arrivals.method = {cfg.arrivals.method!r}", key="arrivals.method")
    lo, hi = loc.search_ranges_m
    if not 0 <= lo < hi:
        raise ConfigError(f"expected 0 <= min < max, got {list(loc.search_ranges_m)}", key="localise.search_ranges_m")
    if loc.search_depths_m is not None:
        lo, hi = loc.search_depths_m
        if not 0 <= lo < hi <= cfg.environment.water_depth_m:
            raise ConfigError(f"expected 0 <= min < max <= water depth, got {list(loc.search_depths_m)}", key="localise.search_depths_m")
    a, b = loc.angle_span_deg
    if not a < b:
        raise ConfigError(f"expected min < max, got {list(loc.angle_span_deg)}", key="localise.angle_span_deg")


def noise_sigma_s(loc) -> float:
    """The delay noise of the scenario, or the assumed ``sigma_s`` for noise-free scenarios."""
    return _NOISE_S.get(loc.scenario, loc.sigma_s)


@partial(jax.jit, static_argnames=("max_bounces",))
def _image_delay_s(source_depth_m, range_m, depth_m, water_depth_m, sound_speed_m_s, max_bounces: int):
    """Exact image-method delays [n, n_paths], compiled once per shape (eager, its ~20 operations
    would each be compiled on first use)."""
    from acoustix.rays.image import image_arrivals

    return image_arrivals(source_depth_m, range_m, depth_m, water_depth_m, sound_speed_m_s, max_bounces=max_bounces).delay_s


def observations(cfg, idx: np.ndarray):
    """Observed delays of receivers ``idx``.

    Returns:
        observed_s [n, n_paths + 1] (sorted, padding last), observed_mask [n, n_paths + 1],
        true_path_mask [n, n_paths] (which image paths, in signature order, are observed),
        true_delay_s [n, n_paths] (signature order).
    """
    loc = cfg.localise
    ranges, depths = cfg.receivers.positions()
    r = ranges[idx] - cfg.source.range_m
    z = depths[idx]
    env = cfg.environment
    true = np.asarray(_image_delay_s(cfg.source.depth_m, r, z, env.water_depth_m, env.sound_speed_m_s, max_bounces=cfg.arrivals.max_bounces))
    n, n_paths = true.shape
    obs = np.full((n, n_paths + 1), np.inf)
    obs[:, :n_paths] = true
    path_mask = np.ones((n, n_paths), bool)
    for row, i in enumerate(idx):
        rng = np.random.default_rng([loc.seed, int(i)])
        if loc.scenario in _NOISE_S:
            obs[row, :n_paths] += rng.normal(0.0, _NOISE_S[loc.scenario], n_paths)
        elif loc.scenario == "drop_path":
            k = rng.integers(n_paths)
            obs[row, k] = np.inf
            path_mask[row, k] = False
        elif loc.scenario == "spurious_peak":
            lo, hi = true[row].min(), true[row].max()
            obs[row, n_paths] = rng.uniform(lo, hi + 1e-3)
        if loc.unsynchronised:
            obs[row] += rng.uniform(0.0, _UNSYNC_OFFSET_S)
    obs.sort(axis=1)
    mask = np.isfinite(obs)
    return np.where(mask, obs, 0.0), mask, path_mask, true


# chunks of a point share the compiled model and, for the exhaustive localiser, the traced fan
_cached = per_config_cache(max_entries=8)


@_cached
def _gradient_parts(cfg):
    """(delay model, search box, settings, the truth's image model for the CRLB) of a point."""
    st = build.gradient_settings(cfg, sigma_s=noise_sigma_s(cfg.localise))
    return build.delay_model(cfg), build.search_box(cfg), st, build.image_delay_model(cfg, cfg.arrivals.max_bounces)


@_cached
def _coarse_grid(cfg):
    """The ray-traced model on the coarse grid: one batched fan (see
    :func:`acoustix.localisation.gradient.coarse_grid_predictions`), shared by every chunk."""
    from acoustix.localisation.gradient import coarse_grid_predictions

    model, box, _, _ = _gradient_parts(cfg)
    return coarse_grid_predictions(model, box)


def max_delay_s(cfg, first: bool = False) -> float:
    """Latest exact eigenray delay over the receiver box (the exhaustive fan is traced this far); with
    ``first``, the latest first arrival."""
    ranges, depths = cfg.receivers.positions()
    env = cfg.environment
    d = np.asarray(_image_delay_s(cfg.source.depth_m, ranges - cfg.source.range_m, depths, env.water_depth_m, env.sound_speed_m_s,
                                  max_bounces=cfg.arrivals.max_bounces))
    return float(np.max(d.min(axis=1) if first else d))


@_cached
def _exhaustive_parts(cfg):
    """The exhaustive localiser's fan (traced as far as the box's latest eigenray) and settings."""
    return build.exhaustive_fan(cfg, max_delay_s(cfg))


def _compute(cfg, idx: np.ndarray) -> dict[str, np.ndarray]:
    _check(cfg)
    loc = cfg.localise
    ranges, depths = cfg.receivers.positions()
    obs, mask, path_mask, _ = observations(cfg, idx)
    if loc.scenario != "spurious_peak":
        # the slot for a spurious peak is padding in every other scenario: both localisers would
        # still do its work
        obs, mask = obs[:, :-1], mask[:, :-1]
    out = {"true_range_m": ranges[idx], "true_depth_m": depths[idx]}
    obs, mask = jnp.asarray(obs), jnp.asarray(mask)
    if loc.method == "both":
        # The two localisers are independent: the exhaustive one runs in a second thread (XLA
        # compiles and executes without holding the GIL), so compilation and execution of one overlap
        # those of the other on a two-core machine. Each localiser's time per fix is its own wall time.
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=1) as pool:
            exhaustive = pool.submit(_exhaustive_fixes, cfg, obs, mask, len(idx))
            out.update(_gradient_fixes(cfg, idx, obs, mask, path_mask))
            out.update(exhaustive.result())
    elif loc.method == "gradient":
        out.update(_gradient_fixes(cfg, idx, obs, mask, path_mask))
    else:
        out.update(_exhaustive_fixes(cfg, obs, mask, len(idx)))
    return out


def _gradient_fixes(cfg, idx, obs, mask, path_mask) -> dict[str, np.ndarray]:
    from acoustix.localisation import gradient as gr
    from acoustix.localisation.uncertainty import crlb_batch

    loc = cfg.localise
    ranges, depths = cfg.receivers.positions()
    model, box, st, truth_model = _gradient_parts(cfg)
    grid_pred = _coarse_grid(cfg) if hasattr(model, "grid_delays") else None
    t0 = time.perf_counter()
    fix = jax.block_until_ready(gr.localise_batch(model, box, st, obs, mask, batch_size=min(loc.batch_size, len(idx)), grid_pred=grid_pred))
    dt = (time.perf_counter() - t0) / len(idx)
    fix = jax.tree_util.tree_map(np.asarray, fix)  # (slicing device arrays would compile each slice)
    cov = fix.covariance_m2[:, 0]
    conv = fix.converged
    bound = np.asarray(crlb_batch(truth_model, jnp.asarray(ranges[idx]), jnp.asarray(depths[idx]), st.sigma_s,
                                  jnp.asarray(path_mask), unsynchronised=loc.unsynchronised))
    second = np.asarray(fix.valid[:, 1])
    return dict(
        gradient_converged=conv, gradient_ambiguous=np.asarray(fix.ambiguous),
        gradient_range_m=np.where(conv, np.asarray(fix.range_m[:, 0]), np.nan),
        gradient_depth_m=np.where(conv, np.asarray(fix.depth_m[:, 0]), np.nan),
        gradient_emission_s=np.where(conv, np.asarray(fix.emission_s[:, 0]), np.nan),
        gradient_cost=np.asarray(fix.cost[:, 0]),
        gradient_std_range_m=np.where(conv, np.sqrt(cov[:, 0, 0]), np.nan),
        gradient_std_depth_m=np.where(conv, np.sqrt(cov[:, 1, 1]), np.nan),
        gradient_alt_range_m=np.where(second, np.asarray(fix.range_m[:, 1]), np.nan),
        gradient_alt_depth_m=np.where(second, np.asarray(fix.depth_m[:, 1]), np.nan),
        gradient_n_inliers=np.asarray(fix.n_inliers[:, 0]),
        crlb_std_range_m=np.sqrt(bound[:, 0, 0]), crlb_std_depth_m=np.sqrt(bound[:, 1, 1]),
        gradient_time_s=np.full(len(idx), dt),
    )


def _exhaustive_fixes(cfg, obs, mask, n: int) -> dict[str, np.ndarray]:
    from acoustix.localisation import exhaustive as ex

    loc = cfg.localise
    fan, st = _exhaustive_parts(cfg)
    # Unsynchronised: candidate emission times for first-arrival travel times up to the box's latest
    # (see acoustix.localisation.exhaustive.localise_one_unsynchronised).
    n_offsets = ex.offset_candidates(max_delay_s(cfg, first=True) + 2e-3, 2.0 * float(st.delay_threshold_s)) if loc.unsynchronised else None
    t0 = time.perf_counter()
    fix = jax.block_until_ready(ex.localise_batch(fan, st, obs, mask, batch_size=min(loc.batch_size, n), n_offsets=n_offsets))
    dt = (time.perf_counter() - t0) / n
    fix = jax.tree_util.tree_map(np.asarray, fix)
    conv = fix.converged
    return dict(
        exhaustive_converged=conv,
        exhaustive_range_m=np.asarray(fix.range_m[:, 0]), exhaustive_depth_m=np.asarray(fix.depth_m[:, 0]),
        exhaustive_emission_s=np.asarray(fix.emission_s[:, 0]),
        exhaustive_ambiguous=np.asarray(fix.ambiguous),
        exhaustive_alt_range_m=np.asarray(fix.range_m[:, 1]), exhaustive_alt_depth_m=np.asarray(fix.depth_m[:, 1]),
        exhaustive_n_complete=np.asarray(fix.n_complete), exhaustive_time_s=np.full(n, dt),
    )


def _table(cfg, arrays: dict[str, np.ndarray], items: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """One row per receiver of ``items`` (default all; ``arrays`` hold those)."""
    n = len(arrays["true_range_m"])
    return {"receiver": np.arange(n) if items is None else np.asarray(items), **{k: v for k, v in arrays.items()}}


def localiser_stats(arrays: dict[str, np.ndarray], name: str) -> dict | None:
    """Table 7.1's columns (and more) for one localiser over one sweep point."""
    if f"{name}_converged" not in arrays:
        return None
    ok = arrays[f"{name}_converged"].astype(bool)
    r, z = arrays["true_range_m"], arrays["true_depth_m"]
    e_r = r - arrays[f"{name}_range_m"]
    e_z = z - arrays[f"{name}_depth_m"]
    n_ok = int(ok.sum())
    t = arrays[f"{name}_time_s"]
    stats = {
        "n_fixes": int(len(ok)),
        "fail_pct": 100.0 * (1.0 - n_ok / len(ok)),
        "max_r_solved_m": float(r[ok].max()) if n_ok else None,
        "max_z_solved_m": float(z[ok].max()) if n_ok else None,
        "mean_e_r_m": float(e_r[ok].mean()) if n_ok else None,
        "mean_e_z_m": float(e_z[ok].mean()) if n_ok else None,
        "mean_abs_e_r_m": float(np.abs(e_r[ok]).mean()) if n_ok else None,
        "mean_abs_e_z_m": float(np.abs(e_z[ok]).mean()) if n_ok else None,
        "max_abs_e_r_m": float(np.abs(e_r[ok]).max()) if n_ok else None,
        "max_abs_e_z_m": float(np.abs(e_z[ok]).max()) if n_ok else None,
        "rmse_m": float(np.sqrt(np.mean(e_r[ok] ** 2 + e_z[ok] ** 2))) if n_ok else None,
        "ambiguous_pct": 100.0 * float(arrays[f"{name}_ambiguous"].mean()),
        # chunk wall time / chunk size; the first chunk of a run also holds the compilation
        "mean_time_per_fix_s": float(np.nanmedian(t)),
    }
    if name == "gradient" and n_ok:
        crlb2 = arrays["crlb_std_range_m"][ok] ** 2 + arrays["crlb_std_depth_m"][ok] ** 2
        stats["crlb_rms_m"] = float(np.sqrt(np.mean(crlb2)))
        stats["rmse_over_crlb"] = stats["rmse_m"] / stats["crlb_rms_m"] if stats["crlb_rms_m"] > 0 else None
        stats["mean_std_range_m"] = float(np.mean(arrays["gradient_std_range_m"][ok]))
        stats["mean_std_depth_m"] = float(np.mean(arrays["gradient_std_depth_m"][ok]))
        stats["wrong_over_1m_pct"] = 100.0 * float(np.mean(np.hypot(e_r, e_z)[ok] > 1.0))
    return stats


def _summarise(cfg, points: list[PointResult]) -> dict:
    out = []
    for p in points:
        loc = p.config.localise
        entry = {"parameters": p.values, "scenario": loc.scenario, "unsynchronised": loc.unsynchronised,
                 "n_receivers": int(len(p.arrays["true_range_m"]))}
        for name in ("gradient", "exhaustive"):
            s = localiser_stats(p.arrays, name)
            if s is not None:
                entry[name] = s
        if "exhaustive" in entry:
            entry["exhaustive_parameters"] = {"ds_m": loc.exhaustive_ds_m, "ray_amount": loc.exhaustive_ray_amount,
                                              "intersection_threshold_m": loc.intersection_threshold_m,
                                              "angle_span_deg": list(loc.angle_span_deg)}
        row = THESIS_TABLE_7_1.get((float(loc.exhaustive_ds_m), int(loc.exhaustive_ray_amount)))
        if row is not None and loc.scenario == "exact" and not loc.unsynchronised:
            entry["thesis_table_7_1"] = row
        out.append(entry)
    return {"points": out, "error_convention": "e = true - estimated (thesis ch. 7.3); mean_e_* are signed means over solved fixes"}


def _same_fixes(a: dict, b: dict, name: str) -> bool:
    keys = (f"{name}_converged", f"{name}_range_m", f"{name}_depth_m", "true_range_m", "true_depth_m")
    return all(np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f") for k in keys)


def _figures(cfg, points: list[PointResult], run_dir: Path) -> list[str]:
    from acoustix.plotting.localisation import plot_error_histograms, plot_error_map, plot_scenario_comparison

    written = []
    grid = cfg.receivers.positions_m is None
    # "exhaustive_ds_m=10.0" reads as "ds_m=10.0" inside a figure that names its localiser
    short = lambda k: k.split(".")[-1].removeprefix("exhaustive_")  # noqa: E731
    label = lambda p: ", ".join(f"{short(k)}={v}" for k, v in p.values.items()) or cfg.name  # noqa: E731
    for name in ("gradient", "exhaustive"):
        panels = [(label(p), p.arrays) for p in points if f"{name}_converged" in p.arrays]
        if not panels:
            continue
        if len(panels) > 1 and all(_same_fixes(panels[0][1], arr, name) for _, arr in panels[1:]):
            # e.g. the gradient localiser over a sweep of exhaustive parameters: one panel says it all
            panels = [(f"all {len(panels)} sweep points (identical fixes)", panels[0][1])]
        written.append(plot_error_histograms(panels, name, run_dir / f"hist_{name}.png"))
        if grid:
            written.append(plot_error_map(cfg.receivers.ranges_m.to_numpy(), cfg.receivers.depths_m.to_numpy(), panels, name,
                                          run_dir / f"errmap_{name}.png"))
    if len(points) > 1:
        written.append(plot_scenario_comparison(_summarise(cfg, points), run_dir / "comparison.png"))
    return [str(w) for w in written if w]


def _fmt(v, spec=".2f"):
    return "-" if v is None else format(v, spec)


def _report(summary: dict) -> str:
    lines = ["  localiser   point                                      fail %  max(r,z)    mean e_r  mean e_z  max|e_r|  max|e_z|  rmse      t/fix (ms)"]
    for p in summary["points"]:
        params = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in p["parameters"].items()) or "(single point)"
        for name in ("gradient", "exhaustive"):
            s = p.get(name)
            if s is None:
                continue
            mx = f"({_fmt(s['max_r_solved_m'], '.0f')},{_fmt(s['max_z_solved_m'], '.0f')})"
            lines.append(
                f"  {name:<11} {params[:42]:<42} {s['fail_pct']:6.2f}  {mx:<10}  {_fmt(s['mean_e_r_m'], '8.3f')}  {_fmt(s['mean_e_z_m'], '8.3f')}  "
                f"{_fmt(s['max_abs_e_r_m'], '8.3f')}  {_fmt(s['max_abs_e_z_m'], '8.3f')}  {_fmt(s['rmse_m'], '.3g'):<8}  {s['mean_time_per_fix_s'] * 1e3:8.4f}"
                + (f"  rmse/crlb {s['rmse_over_crlb']:.3f}" if s.get("rmse_over_crlb") is not None else "")
            )
        t = p.get("thesis_table_7_1")
        if t:
            lines.append(f"  thesis      {params[:42]:<42} {t['fail_pct']:6.2f}  ({t['max_r_solved_m']:.0f},{t['max_z_solved_m']:.0f})   "
                         f"{t['mean_e_r_m']:8.3f}  {t['mean_e_z_m']:8.3f}  {t['max_e_r_m']:8.3f}  {t['max_e_z_m']:8.3f}  -         {t['mean_time_s'] * 1e3:8.1f}")
    return "\n".join(lines)


JOB = register(Job("localise", "gradient-refined and exhaustive (thesis 7.1) localisers on every receiver, with noise/dropped/spurious/unsynchronised scenarios",
                   receiver_items(_check), _compute, _table, _summarise, _figures, _report, table_by_items=True))

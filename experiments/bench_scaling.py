"""Scaling series: arrivals time against the number of rays (201, 2001, 20001) and receivers
(380, 3116, 12,464), so the growth of cost is visible; writes ``scaling.csv`` and ``scaling.png``.

Geometry: the thesis case (100 m of 1500 m/s water, source at 65 m, fluid bottom 1600 m/s,
1.8 g/cm3, 0.2 dB/wavelength) with the receiver box 50..200 m x 10..90 m sampled at 20 x 19,
76 x 41 (the thesis grid) and 152 x 82 points. Each point is one case in its own process (cold =
compile included; peak memory its own).

Engine ``rays`` (the default when :mod:`acoustix.rays.arrivals` exists): one batched
``receiver_arrivals`` call, fan -89..89 deg as in Bellhop's case 1, step 1 km (rays are straight here,
boundary hits are exact events and receiver ranges are dense output, so the step does not limit
accuracy: every step ends at a boundary), rays end when their boundary loss product falls below 0.005. Two series
crossing at the thesis point: rays 201/2001/20001 at 3116 receivers, receivers 380/3116/12,464 at
2001 rays (5 cases; the largest get one warm run, the others three, to keep ``make bench`` short).
Accuracy: the delays of the direct, S, B, SB and BS eigenrays against the exact image method.

Engine ``image`` (``ACOUSTIX_BENCH_SCALING_ENGINE=image``, or when the tracer is absent): the exact
image method, which traces no rays: the receiver axis only.

Run: ``python experiments/bench_scaling.py [--out bench-results]`` (``make bench`` runs all).
"""

from __future__ import annotations

import csv
import importlib.util
import os
from pathlib import Path

import numpy as np

from acoustix.experiments import bench

RAYS = (201, 2001, 20001)
GRIDS = {380: (20, 19), 3116: (76, 41), 12464: (152, 82)}  # n_receivers: (n_ranges, n_depths)
SOURCE_DEPTH_M, WATER_DEPTH_M, SOUND_SPEED_M_S = 65.0, 100.0, 1500.0


def _engine() -> str:
    forced = os.environ.get("ACOUSTIX_BENCH_SCALING_ENGINE")
    if forced:
        return forced
    try:
        return "rays" if importlib.util.find_spec("acoustix.rays.arrivals") is not None else "image"
    except ModuleNotFoundError:
        return "image"


def _grid(n_receivers: int):
    n_r, n_z = GRIDS[n_receivers]
    depth, rng = np.meshgrid(np.linspace(10.0, 90.0, n_z), np.linspace(50.0, 200.0, n_r), indexing="ij")
    return rng.ravel(), depth.ravel()  # depth-major, like Bellhop's


# -- image method ---------------------------------------------------------------------------------
def _image_setup(n_receivers: int):
    def setup():
        import jax
        import jax.numpy as jnp

        from acoustix.experiments.jobs.arrivals import _batched_image

        jax.config.update("jax_enable_x64", True)
        r, z = _grid(n_receivers)
        args = (jnp.asarray(SOURCE_DEPTH_M), jnp.asarray(r), jnp.asarray(z), jnp.asarray(WATER_DEPTH_M), jnp.asarray(SOUND_SPEED_M_S))
        return {"fn": _batched_image(2), "args": args}

    return setup


def _image_run(state):
    import jax

    return jax.block_until_ready(state["fn"](*state["args"]))


# -- ray tracer -----------------------------------------------------------------------------------
RAY_STEP_M = 1000.0
MIN_BOUNDARY_AMPLITUDE = 0.005
N_MAX = 32


def _rays_setup(n_rays: int, n_receivers: int):
    def setup():
        import jax
        import jax.numpy as jnp

        from acoustix.environment import isovelocity_waveguide
        from acoustix.environment.boundaries import boundary
        from acoustix.rays.trace import steps_for

        jax.config.update("jax_enable_x64", True)
        env = isovelocity_waveguide(WATER_DEPTH_M, SOUND_SPEED_M_S, bottom=boundary("fluid", 1600.0, 1.8, 0.2))
        r, z = _grid(n_receivers)
        n_steps = steps_for(env, SOURCE_DEPTH_M, float(r.max()), RAY_STEP_M, np.radians(89.0))
        return {"env": env, "r": r, "z": z, "launch": jnp.radians(jnp.linspace(-89.0, 89.0, n_rays)), "n_steps": n_steps}

    return setup


def _rays_run(state):
    import jax

    from acoustix.rays.arrivals import receiver_arrivals

    return jax.block_until_ready(receiver_arrivals(
        state["env"], SOURCE_DEPTH_M, state["r"], state["z"], launch_angles_rad=state["launch"], ds_m=RAY_STEP_M,
        n_steps=state["n_steps"], n_max=N_MAX, min_boundary_amplitude=MIN_BOUNDARY_AMPLITUDE,
    ))


def _rays_accuracy(state, out):
    """Delay errors of the <= 2-bounce eigenrays against the exact image method, matched by signature."""
    from acoustix.rays.image import image_arrivals

    eig, n_found = out
    im = image_arrivals(SOURCE_DEPTH_M, state["r"], state["z"], WATER_DEPTH_M, SOUND_SPEED_M_S, max_bounces=2)
    valid = np.asarray(eig.valid)
    errs, missing = [], 0
    for k in range(im.delay_s.shape[-1]):
        match = (valid & (np.asarray(eig.n_surface) == np.asarray(im.n_surface[:, k])[:, None])
                 & (np.asarray(eig.n_bottom) == np.asarray(im.n_bottom[:, k])[:, None])
                 & (np.sign(np.asarray(eig.launch_angle_rad)) == np.sign(np.asarray(im.launch_angle_rad[:, k]))[:, None]))
        found = match.any(axis=1)
        missing += int((~found).sum())
        got = np.where(match, np.asarray(eig.delay_s), np.inf).min(axis=1)
        errs.append(np.abs(got[found] - np.asarray(im.delay_s[:, k])[found]))
    errs = np.concatenate(errs)
    return {"vs": "image method, direct/S/B/SB/BS", "paths_compared": int(errs.size), "paths_missing": missing,
            "max_abs_delay_error_us": float(errs.max() * 1e6) if errs.size else None,
            "slots_overflowed": int((np.asarray(n_found) > N_MAX).sum())}


def _cases(engine: str) -> list[bench.Case]:
    cases = []
    if engine == "image":
        for n in GRIDS:
            cases.append(bench.Case(
                f"image_{n}_receivers", f"image-method eigenrays (<= 2 bounces), {n} receivers, one batched call",
                _image_setup(n), _image_run, params={"engine": "image", "n_rays": None, "n_receivers": n}, n_warm=10,
            ))
        return cases
    if engine == "rays":
        points = [(n, 3116) for n in RAYS] + [(2001, n) for n in GRIDS if n != 3116]
        for n_rays, n_rx in points:
            big = n_rays * n_rx > 2001 * 3116
            cases.append(bench.Case(
                f"rays_{n_rays}_rays_{n_rx}_receivers",
                f"ray-traced arrivals (receiver_arrivals), {n_rays} rays, {n_rx} receivers, one batched call",
                _rays_setup(n_rays, n_rx), _rays_run, accuracy=_rays_accuracy,
                bellhop=(f"iso_A_{n_rays}",) if n_rx == 3116 else (),
                params={"engine": "rays", "n_rays": n_rays, "n_receivers": n_rx, "ray_step_m": RAY_STEP_M,
                        "min_boundary_amplitude": MIN_BOUNDARY_AMPLITUDE, "precision": "float64"},
                n_warm=1 if big else 3,
            ))
        return cases
    raise ValueError(f"unknown scaling engine {engine!r} (image, rays)")


def finish(records: list[dict], out_dir: Path | None) -> list[str]:
    """scaling.csv (one row per case) and scaling.png (warm time against receivers, per ray count)."""
    if out_dir is None:
        return []
    rows = []
    for r in records:
        p = r.get("params", {})
        rows.append({
            "engine": p.get("engine"), "n_rays": p.get("n_rays") or "", "n_receivers": p.get("n_receivers"),
            "cold_s": r.get("cold_s", ""), "warm_s_median": r.get("warm_s_median", ""),
            "ray_steps_per_s": r.get("ray_steps_per_s") or "", "peak_rss_mib": r.get("peak_rss_mib", ""),
            "error": r.get("error", ""),
        })
    csv_path = out_dir / "scaling.csv"
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [row for row in rows if not row["error"] and row["warm_s_median"] not in ("", None)]
    engine = rows[0]["engine"]
    # two series through the thesis point: cost against receivers (2001 rays) and against rays (3116 receivers)
    series = [("receivers", "n_receivers", [row for row in ok if row["n_rays"] in ("", 2001)])]
    if engine == "rays":
        series.append(("rays", "n_rays", [row for row in ok if row["n_receivers"] == 3116]))
    fig, axes = plt.subplots(1, len(series), figsize=(5.2 * len(series), 4), squeeze=False)
    for ax, (label, key, pts) in zip(axes[0], series):
        pts = sorted(pts, key=lambda row: row[key])
        x = [row[key] for row in pts]
        ax.loglog(x, [row["warm_s_median"] for row in pts], "o-", label="warm (median)")
        ax.loglog(x, [row["cold_s"] for row in pts], "s--", alpha=0.6, label="cold (with compile)")
        fixed = "2001 rays" if (engine == "rays" and key == "n_receivers") else ("3116 receivers" if key == "n_rays" else "image method")
        ax.set_xlabel(label)
        ax.set_ylabel("wall time (s)")
        ax.set_title(f"arrivals ({engine}), {fixed}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    png_path = out_dir / "scaling.png"
    fig.savefig(png_path, dpi=120)
    plt.close(fig)
    return [str(csv_path), str(png_path)]


CASES = _cases(_engine())

if __name__ == "__main__":
    raise SystemExit(bench.main(CASES, __file__, finish=finish))

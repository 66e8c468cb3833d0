"""One fix from a list of delays, as plain data (what ``acoustix localise`` and the demo print).

:func:`localise_delays` runs either localiser on one delay list for a configured scenario (or a
Bellhop case) and returns the stable JSON layout: ``solutions`` (best first, each ``{range_m,
depth_m, cost, std_range_m, std_depth_m, ...}``), ``ambiguous``, ``converged``, ``search_box`` (the
region searched: ``ranges_m``, ``depths_m``, the coarse grid's ``n_range`` x ``n_depth``),
``runtime_s`` (the fix itself; ``compile_s`` is the one-off JAX compilation; with a ray-traced delay
model ``coarse_grid_s`` is the batched coarse-grid evaluation, compilation included) and, when
nothing explains the delays, ``message`` instead of a made-up position. The objects come from
:mod:`acoustix.experiments.build`; this module only assembles and calls.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from acoustix.errors import AcoustixError
from acoustix.experiments import build

__all__ = ["compile_and_run", "localise_delays", "stored_program"]


def _validate(delays_s, unsynchronised: bool, where: str) -> np.ndarray:
    if not isinstance(delays_s, (list, tuple)) or not delays_s:
        raise AcoustixError(f"{where}: expected a non-empty list of delays in seconds, got {delays_s!r:.60}")
    out = []
    for i, d in enumerate(delays_s):
        if isinstance(d, int) and not isinstance(d, bool) and abs(d) > 1e300:
            d = float("inf")  # (an integer with 400 digits: not a float, and not a delay)
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d):
            raise AcoustixError(f"{where}[{i}]: expected a finite number of seconds, got {d!r}")
        if not unsynchronised and d < 0:
            raise AcoustixError(f"{where}[{i}]: expected a delay since emission >= 0 s, got {d!r} (use --unsynchronised for relative delays)")
        out.append(float(d))
    need = 4 if unsynchronised else 3
    if len(out) < need:
        raise AcoustixError(
            f"{where}: expected at least {need} delays ({'range, depth and emission time' if unsynchronised else 'range and depth'} "
            f"plus one to check them), got {len(out)}"
        )
    return np.asarray(out)


def _interval(value, name: str):
    if value is None:
        return None
    lo, hi = (float(v) for v in value)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise AcoustixError(f"{name}: expected 0 <= min < max, got {lo:g},{hi:g}")
    return lo, hi


def localise_delays(cfg, delays_s, *, method: str = "gradient", unsynchronised: bool = False, sigma_s: float | None = None,
                    where: str = "delays_s", bellhop_case=None, search_ranges_m=None, search_depths_m=None,
                    max_memory_gb: float | None = None) -> dict:
    """Localise one receiver from its observed delays under config ``cfg``.

    Args:
        cfg: :class:`~acoustix.experiments.config.Config` (environment, source, ``[localise]`` settings).
        delays_s: list of observed delays (s), since emission or, when ``unsynchronised``, with an
            unknown common offset.
        method: 'gradient' or 'exhaustive'.
        sigma_s: assumed delay noise std (default ``cfg.localise.sigma_s``); scales cost and std.
        bellhop_case: a parsed Bellhop ``.env`` (:func:`acoustix.io.bellhop.read_env`): its environment
            and source replace ``cfg``'s, the delay model is the image method where it is exact, else
            the ray tracer's (:func:`~acoustix.experiments.build.bellhop_delay_model`) and the exhaustive fan is traced
            in that environment; the search box is the whole water column out to the case's RBOX.
        search_ranges_m, search_depths_m: (min, max) in m, replacing the search box's default
            (``localise.search_ranges_m`` / ``search_depths_m`` of a config; RBOX and the water column
            of a Bellhop case).
        max_memory_gb: refuse an exhaustive fan estimated past this (default ``run.max_memory_gb``).
    Returns:
        JSON-able dict (see module docstring).
    """
    import jax
    import jax.numpy as jnp

    from acoustix.localisation import exhaustive as ex
    from acoustix.localisation import gradient as gr
    from acoustix.precision import as_float_array

    if method not in ("gradient", "exhaustive"):
        raise AcoustixError(f"--method: expected 'gradient' or 'exhaustive', got {method!r}")
    d = _validate(delays_s, unsynchronised, where)
    sigma = float(sigma_s if sigma_s is not None else cfg.localise.sigma_s)
    if not (math.isfinite(sigma) and sigma > 0):
        raise AcoustixError(f"--sigma: expected a finite delay noise std > 0 s, got {sigma}")
    ranges, depths = _interval(search_ranges_m, "--search-ranges"), _interval(search_depths_m, "--search-depths")
    loc = dataclasses.replace(cfg.localise, unsynchronised=unsynchronised, scenario="exact", sigma_s=sigma)
    if bellhop_case is None and loc.delay_model == "image" and not build.image_model_applies(cfg):
        # the image method would silently describe another ocean: use the ray tracer's eigenrays
        loc = dataclasses.replace(loc, delay_model="eigenrays")
    if bellhop_case is None:
        loc = dataclasses.replace(loc, search_ranges_m=ranges or loc.search_ranges_m, search_depths_m=depths or loc.search_depths_m)
    cfg = dataclasses.replace(cfg, localise=loc)
    st = build.gradient_settings(cfg)
    if bellhop_case is None:
        box = build.search_box(cfg)
        model = build.delay_model(cfg)
        env, source_depth_m, source_range_m = None, cfg.source.depth_m, cfg.source.range_m
    else:
        box = build.bellhop_search_box(bellhop_case, loc.grid_step_m, ranges, depths)
        model = build.bellhop_delay_model(bellhop_case, box, cfg.arrivals.max_bounces)
        env, source_depth_m, source_range_m = bellhop_case.environment, float(bellhop_case.source_depths_m[0]), 0.0
    # host arrays put on the device (jnp.asarray / jnp.ones would each be a compiled program of their own)
    obs = as_float_array(d)
    mask = jax.device_put(np.ones(d.shape, bool))
    extra = {}
    if method == "gradient":
        # The observation count padded to a bucket (8, 12, 16, ...; padding masked out, which the
        # localiser ignores), so that a new count reuses the compiled localiser.
        from acoustix.experiments.buckets import bucket

        n_pad = bucket(len(d)) - len(d)
        obs = as_float_array(np.concatenate([d, np.full(n_pad, d[-1])]))
        mask = jax.device_put(np.arange(len(d) + n_pad) < len(d))
        if hasattr(model, "grid_delays"):
            # One batched fan over the whole coarse grid (compilation included), in a second thread
            # while the localiser compiles: the compiled program needs only the grid's shape.
            from concurrent.futures import ThreadPoolExecutor

            def grid():
                t0 = time.perf_counter()
                out = jax.block_until_ready(gr.coarse_grid_predictions(model, box))
                return out, time.perf_counter() - t0

            with ThreadPoolExecutor(max_workers=1) as pool:
                pending = pool.submit(grid)
                shape = (box.n_range * box.n_depth, model.n_paths)
                spec = (jax.ShapeDtypeStruct(shape, obs.dtype), jax.ShapeDtypeStruct(shape, jnp.bool_))
                t0 = time.perf_counter()
                compiled = stored_program(gr.localise_one_jit, compiler_options=_options(model)).compile(model, box, st, obs, mask, spec)
                compile_s = time.perf_counter() - t0
                grid_pred, extra["coarse_grid_s"] = pending.result()
            t1 = time.perf_counter()
            fix = jax.block_until_ready(compiled(model, box, st, obs, mask, grid_pred))
            runtime = time.perf_counter() - t1
        else:
            compile_s, runtime, fix = compile_and_run(gr.localise_one_jit, model, box, st, obs, mask, compiler_options=_options(model))
        fix = jax.device_get(fix)  # numpy: indexing it below is no small compiled program per field
        solutions = []
        for k in np.nonzero(np.asarray(fix.valid))[0]:
            cov = np.asarray(fix.covariance_m2[k])
            sol = {"range_m": float(fix.range_m[k]), "depth_m": float(fix.depth_m[k]), "cost": float(fix.cost[k]),
                   "std_range_m": float(np.sqrt(cov[0, 0])), "std_depth_m": float(np.sqrt(cov[1, 1])),
                   "n_inliers": int(fix.n_inliers[k])}
            if unsynchronised:
                sol["emission_offset_s"] = float(fix.emission_s[k])
            solutions.append(sol)
        converged, ambiguous = bool(fix.converged), bool(fix.ambiguous)
        best_inliers = int(np.max(np.asarray(fix.n_inliers)))
    else:
        # The fan is traced as far as the latest delay since emission; unsynchronised, that is the
        # longest first-arrival travel time in the search region plus the observed spread.
        first_max_s = _first_arrival_reach_s(cfg, env, box, source_range_m)
        reach_s = float(d.max() - d.min()) + first_max_s if unsynchronised else float(d.max())
        _check_fan_memory(cfg, env, reach_s, max_memory_gb)
        fan, xst = build.exhaustive_fan(cfg, reach_s, env=env, source_depth_m=source_depth_m)
        if unsynchronised:
            n_offsets = ex.offset_candidates(first_max_s, 2.0 * float(xst.delay_threshold_s))
            compile_s, runtime, fix = compile_and_run(ex.localise_one_unsynchronised_jit, fan, xst, obs, mask, n_offsets=n_offsets)
        else:
            compile_s, runtime, fix = compile_and_run(ex.localise_one_jit, fan, xst, obs, mask)
        solutions = []
        # A complete set E' is not yet a fix: its position must explain the delays under the same
        # gate as the gradient localiser (inliers within gate_sigmas * sigma, at most max_outliers
        # left over), with sigma widened to the exhaustive search's own resolution (x_t at the
        # slowest sound speed plus d_t); else delays that no position explains get "converged".
        c_min = _slowest_speed(cfg, env)
        resolution_s = float(xst.intersection_threshold_m) / c_min + float(xst.delay_threshold_s)
        gate_st = dataclasses.replace(st, sigma_s=jnp.asarray(max(sigma, resolution_s / float(st.gate_sigmas)),
                                                              dtype=jnp.asarray(st.sigma_s).dtype))
        gate_tol_s = float(gate_st.gate_sigmas) * float(gate_st.sigma_s)
        rejected = []
        for k in range(2):
            if bool(fix.found[k]):
                r, z, t0 = float(fix.range_m[k]), float(fix.depth_m[k]), float(fix.emission_s[k])
                cost = float(gr.candidate_cost(model, st, obs, mask, r, z, t0))
                n_in, ok = _gate_at(model, gate_st, obs, mask, r, z, t0)
                if not ok:
                    rejected.append((r, z, n_in))
                    continue
                # The exhaustive estimate has no noise model of its own: its error is set by x_t and the
                # ray spacing, so no standard deviation is claimed.
                sol = {"range_m": r, "depth_m": z, "cost": cost, "std_range_m": None, "std_depth_m": None,
                       "first_ray": int(fix.first_ray[k])}
                if unsynchronised:
                    sol["emission_offset_s"] = t0
                solutions.append(sol)
        converged, ambiguous = bool(solutions), len(solutions) > 1
        best_inliers = None
    out = {"method": method, "unsynchronised": unsynchronised, "sigma_s": sigma, "n_delays": int(len(d)),
           "solutions": solutions, "ambiguous": ambiguous, "converged": converged,
           "search_box": {"ranges_m": [float(box.range_min_m), float(box.range_max_m)],
                          "depths_m": [float(box.depth_min_m), float(box.depth_max_m)],
                          "n_range": box.n_range, "n_depth": box.n_depth},
           "runtime_s": runtime, "compile_s": compile_s, **extra}
    if not converged:
        if method == "gradient":
            out["message"] = (f"no position in the search box explains the delays: the best candidate matches {best_inliers} of {len(d)} "
                              f"within {loc.gate_sigmas:g} sigma = {loc.gate_sigmas * sigma:.3g} s "
                              f"(need at least {max(len(d) - loc.max_outliers, 4 if unsynchronised else 3)})")
        elif rejected:
            r, z, n_in = rejected[0]
            out["message"] = (f"the exhaustive search's complete set at ({r:.1f} m, {z:.1f} m) does not explain the delays: "
                              f"{n_in} of {len(d)} lie within {gate_tol_s:.3g} s of its paths "
                              f"(need at least {max(len(d) - loc.max_outliers, 4 if unsynchronised else 3)})")
        else:
            out["message"] = "no complete set E' of traced rays matches every delay (thesis section 7.1 failure)"
    return out


_STORED: dict = {}

# XLA's options for the one-fix localiser of the layered (closed-form) delay model: LLVM without
# optimisation compiles it about 3x faster (the shallow-downward .env's program: 3.2 s -> 1.2 s of
# CPU) and runs it about 2x slower (0.04 s -> 0.1 s): one fix per process, so the compile is what the
# user waits for. The image model's program is small either way (there level 0 only made the stored
# program slower to load); models that trace rays keep XLA's default (their loops run long).
FAST_COMPILE_OPTIONS = {"xla_backend_optimization_level": 0}


def _options(model) -> dict | None:
    from acoustix.localisation.layered import LayeredDelayModel

    return FAST_COMPILE_OPTIONS if isinstance(model, LayeredDelayModel) else None


def stored_program(jitted, static_argnames: tuple[str, ...] = (), compiler_options: dict | None = None):
    """``jitted`` (a ``jax.jit`` function) as :func:`acoustix.cache.persistent_jit`, made once per
    function (and XLA ``compiler_options``): a later process loads its compiled program instead of
    tracing and compiling it."""
    from acoustix.cache import persistent_jit

    key = (jitted, static_argnames, tuple(sorted((compiler_options or {}).items())))
    if key not in _STORED:
        _STORED[key] = persistent_jit(getattr(jitted, "__wrapped__", jitted), static_argnames=static_argnames,
                                      compiler_options=compiler_options)
    return _STORED[key]


def compile_and_run(jitted, *args, compiler_options: dict | None = None, **static):
    """Compile ``jitted`` for ``args`` ahead of time (or load the program a previous process stored:
    :func:`stored_program`), then time the call alone.

    Returns:
        (compile_s, runtime_s, result).
    """
    import jax

    t0 = time.perf_counter()
    compiled = stored_program(jitted, tuple(static), compiler_options).compile(*args, **static)
    t1 = time.perf_counter()
    out = jax.block_until_ready(compiled(*args))
    return t1 - t0, time.perf_counter() - t1, out


def _gate_at(model, st, obs, mask, r, z, emission_s=0.0) -> tuple[int, bool]:
    """(inlier count, passes the gradient localiser's convergence gate) at one position."""
    import jax.numpy as jnp

    from acoustix.localisation.gradient import _assess

    theta = jnp.stack([jnp.asarray(r, dtype=float), jnp.asarray(z, dtype=float), jnp.asarray(emission_s, dtype=float)])
    _, n_in, _, ok = _assess(model, st, jnp.asarray(obs, dtype=float), mask, theta)
    return int(n_in), bool(ok)


def _slowest_speed(cfg, env) -> float:
    """Slowest sound speed of the water column (m/s), for turning distances into delays."""
    if env is None and build.image_model_applies(cfg):
        return float(cfg.environment.sound_speed_m_s)
    from acoustix.environment import sound_speed_extremes

    c_min, _ = sound_speed_extremes(build.environment(cfg) if env is None else env)
    return float(c_min)


def _check_fan_memory(cfg, env, reach_s: float, max_memory_gb: float | None) -> None:
    """Refuse an exhaustive fan that would not fit (a delay of 1e6 s asks for terabytes)."""
    from acoustix.experiments.guards import check_memory, fan_bytes
    from acoustix.localisation.exhaustive import fan_steps
    from acoustix.validation import check_finite_number

    loc = cfg.localise
    if env is None:
        depth, c_max = cfg.environment.water_depth_m, cfg.environment.sound_speed_m_s
    else:
        depth, c_max = float(np.min(np.asarray(env.bathymetry.depth_m))), 1500.0
    n_rays = max(loc.exhaustive_ray_amount, loc.pad_rays_to)
    n_steps = fan_steps(reach_s + 2e-3, min(loc.exhaustive_ds_m, 1.0), c_max, depth, math.radians(max(abs(a) for a in loc.angle_span_deg)))
    limit = check_finite_number(max_memory_gb, "--max-memory", gt=0) if max_memory_gb is not None else cfg.run.max_memory_gb
    check_memory(fan_bytes(n_rays, n_steps), f"the exhaustive localiser's fan of {n_rays} rays traced to {reach_s:.6g} s "
                 f"({n_steps:,} steps)", limit_gb=limit, how_to_raise="--max-memory GB")


def _first_arrival_reach_s(cfg, env, box, source_range_m: float) -> float:
    """Longest first-arrival travel time to the search region: the straight line to its far corner
    at the slowest sound speed (a bound for the direct path in any profile)."""
    if env is None and build.image_model_applies(cfg):
        c_min = cfg.environment.sound_speed_m_s
    else:
        from acoustix.environment import sound_speed_extremes

        c_min, _ = sound_speed_extremes(build.environment(cfg) if env is None else env)
    return math.hypot(float(box.range_max_m) - source_range_m, float(box.depth_max_m)) / c_min

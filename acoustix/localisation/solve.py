"""One fix from a list of delays, as plain data (what ``acoustix localise`` and the demo print).

:func:`localise_delays` runs either localiser on one delay list for a configured scenario and returns
the stable JSON layout: ``solutions`` (best first, each ``{range_m, depth_m, cost, std_range_m,
std_depth_m, ...}``), ``ambiguous``, ``converged``, ``runtime_s`` (the fix itself; ``compile_s`` is the one-off JAX
compilation; with a ray-traced delay model ``coarse_grid_s`` is the batched coarse-grid evaluation,
compilation included) and, when nothing explains the delays, ``message`` instead of a made-up
position.
"""

from __future__ import annotations

import math
import time

import numpy as np

from acoustix.errors import AcoustixError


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


def localise_delays(cfg, delays_s, *, method: str = "gradient", unsynchronised: bool = False,
                    sigma_s: float | None = None, where: str = "delays_s", bellhop_case=None,
                    max_memory_gb: float | None = None) -> dict:
    """Localise one receiver from its observed delays under config ``cfg``.

    Args:
        cfg: :class:`~acoustix.experiments.config.Config` (environment, source, ``[localise]`` settings).
        delays_s: list of observed delays (s), since emission or, when ``unsynchronised``, with an
            unknown common offset.
        method: 'gradient' or 'exhaustive'.
        sigma_s: assumed delay noise std (default ``cfg.localise.sigma_s``); scales cost and std.
        bellhop_case: a parsed Bellhop ``.env`` (:func:`acoustix.io.bellhop.read_env`): its environment
            and source replace ``cfg``'s, the delay model is the ray tracer's
            (:class:`~acoustix.localisation.models.EigenrayDelayModel`) and the exhaustive fan is
            traced in that environment; the search box spans the case's receiver ranges and depths.
    Returns:
        JSON-able dict (see module docstring).
    """
    import dataclasses

    import jax
    import jax.numpy as jnp

    from acoustix.experiments.jobs import localise as job
    from acoustix.localisation import exhaustive as ex
    from acoustix.localisation import gradient as gr

    if method not in ("gradient", "exhaustive"):
        raise AcoustixError(f"--method: expected 'gradient' or 'exhaustive', got {method!r}")
    d = _validate(delays_s, unsynchronised, where)
    sigma = float(sigma_s if sigma_s is not None else cfg.localise.sigma_s)
    if not (math.isfinite(sigma) and sigma > 0):
        raise AcoustixError(f"--sigma: expected a finite delay noise std > 0 s, got {sigma}")
    cfg = dataclasses.replace(cfg, localise=dataclasses.replace(cfg.localise, unsynchronised=unsynchronised, scenario="exact", sigma_s=sigma))
    from acoustix.localisation.models import image_model_applies

    if bellhop_case is None and cfg.localise.delay_model == "image" and not image_model_applies(cfg):
        # the image method would silently describe another ocean: use the ray tracer's eigenrays
        cfg = dataclasses.replace(cfg, localise=dataclasses.replace(cfg.localise, delay_model="eigenrays"))
    model, box, st, _ = job._gradient_parts(cfg)
    if bellhop_case is not None:
        model, box = _bellhop_model(bellhop_case, cfg)
    obs = jnp.asarray(d)
    mask = jnp.ones(d.shape, bool)
    extra = {}
    if method == "gradient":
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
                compiled = gr.localise_one_jit.lower(model, box, st, obs, mask, spec).compile()
                compile_s = time.perf_counter() - t0
                grid_pred, extra["coarse_grid_s"] = pending.result()
            t1 = time.perf_counter()
            fix = jax.block_until_ready(compiled(model, box, st, obs, mask, grid_pred))
            runtime = time.perf_counter() - t1
        else:
            compile_s, runtime, fix = _timed(gr.localise_one_jit, model, box, st, obs, mask)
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
        first_max_s = _first_arrival_reach_s(cfg, bellhop_case)
        reach_s = float(d.max() - d.min()) + first_max_s if unsynchronised else float(d.max())
        _check_fan_memory(cfg, bellhop_case, reach_s, max_memory_gb)
        if bellhop_case is not None:
            fan, xst = _bellhop_fan(bellhop_case, cfg, reach_s)
        else:
            fan, xst = job._exhaustive_parts(dataclasses.replace(cfg, receivers=_receivers_reaching(cfg, reach_s)))
        if unsynchronised:
            n_offsets = ex.offset_candidates(first_max_s, 2.0 * float(xst.delay_threshold_s))
            compile_s, runtime, fix = _timed(ex.localise_one_unsynchronised_jit, fan, xst, obs, mask, n_offsets=n_offsets)
        else:
            compile_s, runtime, fix = _timed(ex.localise_one_jit, fan, xst, obs, mask)
        solutions = []
        # A complete set E' is not yet a fix: its position must explain the delays under the same
        # gate as the gradient localiser (inliers within gate_sigmas * sigma, at most max_outliers
        # left over), with sigma widened to the exhaustive search's own resolution (x_t at the
        # slowest sound speed plus d_t), else e.g. delays no position explains get "converged".
        c_min = _slowest_speed(cfg, bellhop_case)
        resolution_s = float(xst.intersection_threshold_m) / c_min + float(xst.delay_threshold_s)
        gate_st = dataclasses.replace(st, sigma_s=jnp.asarray(max(sigma, resolution_s / float(st.gate_sigmas)), dtype=jnp.asarray(st.sigma_s).dtype))
        rejected = []
        for k in range(2):
            if bool(fix.found[k]):
                r, z, t0 = float(fix.range_m[k]), float(fix.depth_m[k]), float(fix.emission_s[k])
                cost = _cost_at(model, st, obs, mask, r, z, t0)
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
        gate_tol_s = float(gate_st.gate_sigmas) * float(gate_st.sigma_s)
    out = {"method": method, "unsynchronised": unsynchronised, "sigma_s": sigma, "n_delays": int(len(d)),
           "solutions": solutions, "ambiguous": ambiguous, "converged": converged, "runtime_s": runtime,
           "compile_s": compile_s, **extra}
    if not converged:
        if method == "gradient":
            out["message"] = (f"no position in the search box explains the delays: the best candidate matches {best_inliers} of {len(d)} "
                              f"within {cfg.localise.gate_sigmas:g} sigma = {cfg.localise.gate_sigmas * sigma:.3g} s "
                              f"(need at least {max(len(d) - cfg.localise.max_outliers, 4 if unsynchronised else 3)})")
        elif rejected:
            r, z, n_in = rejected[0]
            out["message"] = (f"the exhaustive search's complete set at ({r:.1f} m, {z:.1f} m) does not explain the delays: "
                              f"{n_in} of {len(d)} lie within {gate_tol_s:.3g} s of its paths "
                              f"(need at least {max(len(d) - cfg.localise.max_outliers, 4 if unsynchronised else 3)})")
        else:
            out["message"] = "no complete set E' of traced rays matches every delay (thesis section 7.1 failure)"
    return out


def _bellhop_model(case, cfg):
    """Eigenray delay model and search box for a Bellhop case."""
    import math

    import jax.numpy as jnp
    import numpy as np

    from acoustix.localisation.gradient import search_box
    from acoustix.localisation.models import EigenrayDelayModel
    from acoustix.rays.trace import steps_needed

    env = case.environment
    depth_max = float(np.max(np.asarray(env.bathymetry.depth_m)))
    depth_min = float(np.min(np.asarray(env.bathymetry.depth_m)))
    r_max = float(np.max(case.receiver_ranges_m))
    span = math.radians(min(80.0, max(abs(case.angle_min_deg), abs(case.angle_max_deg))))
    ds = float(case.step_m)  # Bellhop's STEP (read_env fills in its default, depth / 10, for 0)
    zs = float(case.source_depths_m[0])
    c = _sound_speeds(env, np.append(np.linspace(0.0, depth_max, 256), zs))
    ratio = max(1.0, float(c[-1]) / float(c[:-1].min()))
    # Bracket-interpolated eigenrays with the slowness Jacobian: one trace per evaluation and no
    # derivative of the tracer to compile (see EigenrayDelayModel); the coarse grid is one batched
    # grid_arrivals call (EigenrayDelayModel.grid_delays).
    model = EigenrayDelayModel(env=env, source_depth_m=jnp.asarray(zs), launch_angles_rad=jnp.linspace(-span, span, 181),
                               ds_m=jnp.asarray(ds), n_steps=steps_needed(1.2 * r_max, ds, span, depth_min, ratio), n_max=16,
                               max_bounces=cfg.arrivals.max_bounces, refine=False, jacobian="slowness")
    box = search_box((max(1.0, float(np.min(case.receiver_ranges_m))), r_max),
                     (float(np.min(case.receiver_depths_m)), float(np.max(case.receiver_depths_m))), cfg.localise.grid_step_m)
    return model, box


def _bellhop_fan(case, cfg, max_delay_s: float):
    """The exhaustive localiser's fan traced in a Bellhop case's environment."""
    import math

    import jax.numpy as jnp
    import numpy as np

    from acoustix.localisation import exhaustive as ex

    env = case.environment
    loc = cfg.localise
    span = tuple(math.radians(a) for a in loc.angle_span_deg)
    ang, valid = ex.launch_fan(loc.exhaustive_ray_amount, span)
    depth_max = float(np.max(np.asarray(env.bathymetry.depth_m)))
    c = _sound_speeds(env, np.linspace(0.0, depth_max, 256))
    c_max, c_ref = float(c.max()), float(c.min())
    n_steps = ex.fan_steps(max_delay_s + 2e-3, loc.exhaustive_ds_m, c_max, depth_max, max(abs(a) for a in span))
    fan = ex.fan_table(env, jnp.asarray(float(case.source_depths_m[0])), jnp.asarray(ang), jnp.asarray(loc.exhaustive_ds_m), n_steps, jnp.asarray(valid))
    d_t = loc.delay_threshold_s if loc.delay_threshold_s is not None else loc.exhaustive_ds_m / (2.0 * c_ref)
    return fan, ex.ExhaustiveSettings(jnp.asarray(loc.intersection_threshold_m), jnp.asarray(d_t), jnp.asarray(10.0))


def _sound_speeds(env, depths_m) -> np.ndarray:
    """c(z) of an environment at concrete depths, in one compiled call (eagerly, each of the
    profile's operations would be compiled on its own)."""
    import jax

    from acoustix.environment.ssp import sound_speed

    return np.asarray(jax.jit(sound_speed)(env.ssp, np.asarray(depths_m, dtype=float)))


def _timed(jitted, *args, **static):
    """Compile ahead of time, then time the call alone. Returns (compile_s, runtime_s, result)."""
    import jax

    t0 = time.perf_counter()
    compiled = jitted.lower(*args, **static).compile()
    t1 = time.perf_counter()
    out = jax.block_until_ready(compiled(*args))
    return t1 - t0, time.perf_counter() - t1, out


def _first_arrival_reach_s(cfg, case) -> float:
    """Longest first-arrival travel time to the search region: the straight line to its far corner
    at the slowest sound speed (a bound for the direct path in any profile)."""
    import math

    if case is None:
        loc = cfg.localise
        depth = cfg.environment.water_depth_m
        r_max, c_min = loc.search_ranges_m[1] - cfg.source.range_m, cfg.environment.sound_speed_m_s
        if not (cfg.environment.ssp is None or cfg.environment.ssp.kind == "isovelocity"):
            from acoustix.environment import from_config

            env = from_config(cfg)
            c_min = float(np.min(_sound_speeds(env, np.linspace(0.0, float(np.max(np.asarray(env.bathymetry.depth_m))), 256))))
    else:
        env = case.environment
        depth = float(np.max(np.asarray(env.bathymetry.depth_m)))
        r_max = float(np.max(case.receiver_ranges_m))
        c_min = float(np.min(_sound_speeds(env, np.linspace(0.0, depth, 256))))
    return math.hypot(r_max, depth) / c_min


def _check_fan_memory(cfg, case, reach_s: float, max_memory_gb: float | None) -> None:
    """Refuse an exhaustive fan that would not fit (a delay of 1e6 s asks for terabytes)."""
    import math

    from acoustix.experiments.guards import check_memory, fan_bytes
    from acoustix.localisation.exhaustive import fan_steps

    loc = cfg.localise
    if case is None:
        depth, c_max = cfg.environment.water_depth_m, cfg.environment.sound_speed_m_s
    else:
        depth, c_max = float(np.max(np.asarray(case.environment.bathymetry.depth_m))), 1500.0
    n_rays = max(loc.exhaustive_ray_amount, loc.pad_rays_to)
    n_steps = fan_steps(reach_s + 2e-3, min(loc.exhaustive_ds_m, 1.0), c_max, depth, math.radians(max(abs(a) for a in loc.angle_span_deg)))
    from acoustix.validation import check_finite_number

    limit = check_finite_number(max_memory_gb, "--max-memory", gt=0) if max_memory_gb is not None else cfg.run.max_memory_gb
    check_memory(fan_bytes(n_rays, n_steps), f"the exhaustive localiser's fan of {n_rays} rays traced to {reach_s:.6g} s "
                 f"({n_steps:,} steps)", limit_gb=limit, how_to_raise="--max-memory GB")


def _gate_at(model, st, obs, mask, r, z, emission_s=0.0) -> tuple[int, bool]:
    """(inlier count, passes the gradient localiser's convergence gate) at one position."""
    import jax.numpy as jnp

    from acoustix.localisation.gradient import _assess

    _, n_in, _, ok = _assess(model, st, obs, mask, jnp.asarray([r, z, emission_s]))
    return int(n_in), bool(ok)


def _slowest_speed(cfg, case) -> float:
    """Slowest sound speed of the water column (m/s), for turning distances into delays."""
    if case is None and (cfg.environment.ssp is None or cfg.environment.ssp.kind == "isovelocity"):
        return float(cfg.environment.sound_speed_m_s)
    if case is None:
        from acoustix.environment import from_config

        env = from_config(cfg)
    else:
        env = case.environment
    depth = float(np.max(np.asarray(env.bathymetry.depth_m)))
    return float(np.min(_sound_speeds(env, np.linspace(0.0, depth, 256))))


def _cost_at(model, st, obs, mask, r, z, emission_s=0.0) -> float:
    import jax.numpy as jnp

    from acoustix.localisation.gradient import _assess

    cost, _, _, _ = _assess(model, st, obs, mask, jnp.asarray([r, z, emission_s]))
    return float(cost)


def _receivers_reaching(cfg, max_delay_s: float):
    """A one-receiver stand-in whose latest eigenray is at least ``max_delay_s`` (sizes the fan)."""
    import dataclasses

    from acoustix.experiments.config import ReceiversConfig

    reach = max_delay_s * cfg.environment.sound_speed_m_s
    return dataclasses.replace(ReceiversConfig(), ranges_m=None, depths_m=None, positions_m=((max(reach, 1.0), cfg.source.depth_m),))

"""Job ``self_calibration_refracting``: the refracting variant of issue 16 -- low-order sound-speed
profile coefficients (and the water depth) estimated with the positions through the ray tracer.

The ``[environment]`` table is the *nominal* ocean: a tabulated profile (``environment.ssp.kind =
"table"``, or isovelocity, taken as a two-node table) over a flat bottom. The *true* ocean is the
nominal profile plus ``self_calibration.true_profile_coefficients`` times the terms
``self_calibration.profile_terms`` (:func:`acoustix.localisation.joint.linear_profile_basis`: an
offset in m/s, a linear gradient in 1/s about the table's mid-depth, a zero-mean curvature), and,
when ``"water_depth"`` is in ``self_calibration.estimate``, the water depth
``self_calibration.true_water_depth_m``.

Observed delays are the ray model's own eigenray delays (:class:`~acoustix.localisation.models.
EigenrayDelayModel`, bracket-interpolated, ``rays.ds_m`` step) in the true ocean plus Gaussian noise of
``noise_s`` -- the estimator is tested against its model here; the tracer's physics is tested against
the image method and Bellhop elsewhere.

Per chunk, consecutive groups of ``fit_receivers`` receivers share one ocean (receptions of one
transmitter by a short array, or pings of a slowly moving vehicle):

(a) **nominal**: the gradient localiser with the ray-traced nominal model (``nominal_sigma_s``).
(b) **joint**: :func:`acoustix.localisation.joint.joint_refine_pings` -- the group's positions and
    the profile coefficients (and water depth) together, from the nominal fixes and the nominal ocean.
    Its Jacobian is forward-mode (``jax.jacfwd``) through the eigenrays.

Bounds: the joint Cramer-Rao bound (environment unknown) and the known-ocean bound of each position,
and the environment's CRLB, at the truth (:func:`acoustix.localisation.identifiability.schur_covariance`).
Identifiability (rank, condition number of the Jacobi-scaled Fisher information) is reported per group.
"""

from __future__ import annotations

import dataclasses
import time
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.errors import ConfigError
from acoustix.experiments import build
from acoustix.experiments.jobs import Job, PointResult, point_suffixes, register, summarise_points
from acoustix.experiments.jobs.self_calibration import finite_stats, receiver_table

_TIMES: dict[str, float] = {}


def _check(cfg) -> None:
    sc = cfg.self_calibration
    e = cfg.environment
    if e.ssp.kind not in ("table", "isovelocity"):
        raise ConfigError(f"job self_calibration_refracting perturbs a tabulated profile: expected environment.ssp.kind 'table' (or "
                          f"'isovelocity'), got {e.ssp.kind!r}", key="environment.ssp.kind")
    if e.bathymetry.ranges_m:
        raise ConfigError("job self_calibration_refracting estimates a flat water depth: expected no environment.bathymetry", key="environment.bathymetry")
    if not sc.profile_terms:
        raise ConfigError("expected at least one profile term", key="self_calibration.profile_terms")
    if len(set(sc.profile_terms)) != len(sc.profile_terms):
        raise ConfigError(f"a term is named twice: {list(sc.profile_terms)}", key="self_calibration.profile_terms")
    if len(sc.true_profile_coefficients) != len(sc.profile_terms):
        raise ConfigError(f"expected {len(sc.profile_terms)} coefficients (one per profile term {list(sc.profile_terms)}), got "
                          f"{len(sc.true_profile_coefficients)}", key="self_calibration.true_profile_coefficients")
    bad = [n for n in sc.estimate if n != "water_depth"]
    if bad:
        raise ConfigError(f"the refracting variant estimates the profile terms (profile_terms) and optionally water_depth; {bad} cannot be "
                          "estimated here (ssp_offset plays the part of sound_speed)", key="self_calibration.estimate")
    if cfg.run.chunk_size % sc.fit_receivers:
        raise ConfigError(f"expected a multiple of self_calibration.fit_receivers = {sc.fit_receivers} (groups must not straddle chunks), "
                          f"got {cfg.run.chunk_size}", key="run.chunk_size")
    _, depths = cfg.receivers.positions()
    bottom = min(e.water_depth_m, sc.true_water_depth_m if "water_depth" in sc.estimate else e.water_depth_m)
    if np.max(depths) >= bottom:
        raise ConfigError(f"a receiver at {np.max(depths):g} m lies below the (true) bottom at {bottom:g} m", key="receivers.depths_m")


def _nodes(cfg) -> tuple[np.ndarray, np.ndarray, str]:
    e = cfg.environment
    if e.ssp.kind == "isovelocity":
        return np.array([0.0, e.water_depth_m]), np.full(2, e.sound_speed_m_s), "c-linear"
    return np.asarray(e.ssp.depths_m, float), np.asarray(e.ssp.speeds_m_s, float), e.ssp.interpolation


def parts(cfg):
    """(ProfileParametrisation, true p [K], nominal eigenray model (slowness Jacobian), box, joint
    settings, nominal settings, JointSettings) of a config."""
    from acoustix.environment import ssp
    from acoustix.localisation import joint as J

    _check(cfg)
    sc = cfg.self_calibration
    z, c, interp = _nodes(cfg)
    env = dataclasses.replace(build.environment(cfg), ssp=ssp.tabulated(z, c, interp))
    box = build.search_box(cfg)
    bounces = cfg.arrivals.max_bounces if cfg.localise.model_max_bounces is None else cfg.localise.model_max_bounces
    nominal = build.eigenray_delay_model(env, cfg.source.depth_m, float(box.range_max_m), cfg.rays.ds_m, max_bounces=bounces,
                                         source_range_m=cfg.source.range_m)
    basis, names, units = J.linear_profile_basis(z, tuple(sc.profile_terms))
    wd = "water_depth" in sc.estimate
    K = len(names) + int(wd)
    param = J.ProfileParametrisation(model=dataclasses.replace(nominal, jacobian="autodiff"), nominal_speed_m_s=jnp.asarray(c),
                                     basis=jnp.asarray(basis), prior_std=jnp.full(K, jnp.inf), depths_m=tuple(float(v) for v in z),
                                     names=names + (("water_depth",) if wd else ()), units=units + (("m",) if wd else ()),
                                     water_depth=wd, interpolation=interp)
    p_true = np.asarray(list(sc.true_profile_coefficients) + ([sc.true_water_depth_m] if wd else []), float)
    st = build.gradient_settings(cfg, sc.noise_s)
    st_nom = build.gradient_settings(cfg, sc.nominal_sigma_s)
    return param, jnp.asarray(p_true), nominal, box, st, st_nom, J.JointSettings()


@jax.jit
def _truth(param, p_true, range_m, depth_m):
    """Delays, valid and joint Jacobian [n, n_paths(, 2 + K)] at the truth (one compiled program)."""
    from acoustix.localisation.joint import delays_and_joint_jacobian

    return jax.vmap(delays_and_joint_jacobian, in_axes=(None, None, 0, 0))(param, p_true, range_m, depth_m)


@partial(jax.jit, static_argnames=("unsynchronised",))
def _bounds(jac, valid, sigma_s, unsynchronised: bool):
    """Per group [G, P, n_paths, 2 + K]: joint and known-ocean position CRLB std [G, P], environment CRLB std [G, K]."""
    from acoustix.localisation.identifiability import schur_covariance

    def one(jg, vg):
        Jp = jg[..., :2]
        if unsynchronised:
            Jp = jnp.concatenate([Jp, jnp.ones_like(Jp[..., :1])], axis=-1)
        pos, known, env = schur_covariance(Jp, jg[..., 2:], vg.astype(jg.dtype), sigma_s)
        return jnp.sqrt(pos[:, 0, 0] + pos[:, 1, 1]), jnp.sqrt(known[:, 0, 0] + known[:, 1, 1]), jnp.sqrt(jnp.diag(env))

    return jax.vmap(one)(jac, valid)


@jax.jit
def _fit_groups(param, box, st, js, obs, mask, pos0, p0):
    from acoustix.localisation.joint import joint_refine_pings

    return jax.vmap(joint_refine_pings, in_axes=(None, None, None, None, 0, 0, 0, None))(param, box, st, js, obs, mask, pos0, p0)


def _timed(name, fn, *args, **kw):
    t0 = time.perf_counter()
    out = jax.tree_util.tree_map(np.asarray, jax.block_until_ready(fn(*args, **kw)))
    dt = time.perf_counter() - t0
    _TIMES.setdefault(f"{name}_first_s", dt)  # the first call of a process includes compilation
    _TIMES[f"{name}_last_s"] = dt
    return out


def _n_items(cfg) -> int:
    _check(cfg)
    return cfg.receivers.count()


def _compute(cfg, idx: np.ndarray) -> dict[str, np.ndarray]:
    from acoustix.localisation import gradient as gr

    sc = cfg.self_calibration
    param, p_true, nominal, box, st, st_nom, js = parts(cfg)
    P = sc.fit_receivers
    ranges, depths = cfg.receivers.positions()
    r, z = ranges[idx], depths[idx]
    n = len(idx)
    G = n // P
    d_true, valid, jac = _timed("truth_delays_and_jacobian", _truth, param, p_true, jnp.asarray(r), jnp.asarray(z))
    obs = np.zeros_like(d_true)
    for row, i in enumerate(idx):
        rng = np.random.default_rng([sc.seed, int(i)])
        obs[row] = d_true[row] + rng.normal(0.0, sc.noise_s, d_true.shape[1])
        if cfg.localise.unsynchronised:
            obs[row] += rng.uniform(0.0, 1.0)
    obs = np.where(valid, obs, 0.0)
    out = {"true_range_m": r, "true_depth_m": z, "group": idx // P}
    # (a) nominal model
    grid = _timed("nominal_coarse_grid", gr.coarse_grid_predictions, nominal, box)
    nom = _timed("nominal_fixes", gr.localise_batch, nominal, box, st_nom, jnp.asarray(obs), jnp.asarray(valid),
                 batch_size=min(cfg.localise.batch_size, n), grid_pred=grid)
    ok = nom.converged
    out.update(nominal_converged=ok, nominal_range_m=np.where(ok, nom.range_m[:, 0], np.nan), nominal_depth_m=np.where(ok, nom.depth_m[:, 0], np.nan))
    # (b) joint fit of each group, from the nominal localiser's best candidates (converged or not: a
    # nominal fix that fails the gate is still near; where there is none, the box centre)
    has = np.isfinite(nom.range_m[:, 0]) & np.isfinite(nom.depth_m[:, 0])
    r0 = np.where(has, nom.range_m[:, 0], 0.5 * (float(box.range_min_m) + float(box.range_max_m)))
    z0 = np.where(has, nom.depth_m[:, 0], 0.5 * (float(box.depth_min_m) + float(box.depth_max_m)))
    e0 = np.where(has, np.nan_to_num(nom.emission_s[:, 0]), 0.0)
    pos0 = np.stack([r0, z0, e0], axis=1).reshape(G, P, 3)
    fx = _timed("joint_fit", _fit_groups, param, box, st, js, jnp.asarray(obs.reshape(G, P, -1)), jnp.asarray(valid.reshape(G, P, -1)),
                jnp.asarray(pos0), param.nominal())
    conv = fx.converged.reshape(n)
    rep = lambda a: np.repeat(a, P, axis=0)  # noqa: E731  per group -> per receiver
    env_std = np.sqrt(np.diagonal(fx.environment_covariance, axis1=-2, axis2=-1))
    out.update(joint_converged=conv, joint_range_m=np.where(conv, fx.range_m.reshape(n), np.nan),
               joint_depth_m=np.where(conv, fx.depth_m.reshape(n), np.nan),
               joint_std_range_m=np.sqrt(fx.covariance_m2[..., 0, 0]).reshape(n), joint_std_depth_m=np.sqrt(fx.covariance_m2[..., 1, 1]).reshape(n),
               joint_environment=rep(fx.environment), joint_std_environment=rep(env_std), joint_identifiable=rep(fx.identifiable),
               joint_rank=rep(fx.rank), joint_condition_number=rep(fx.condition_number))
    crlb, known, crlb_env = _bounds(jnp.asarray(jac.reshape(G, P, *jac.shape[1:])), jnp.asarray(valid.reshape(G, P, -1)), st.sigma_s,
                                    st.unsynchronised)
    out.update(crlb_joint_m=np.asarray(crlb).reshape(n), crlb_known_m=np.asarray(known).reshape(n), crlb_environment=rep(np.asarray(crlb_env)))
    out.update({f"time_{k}": np.full(n, v) for k, v in _TIMES.items()})
    return out


# --------------------------------------------------------------------------------------------------
# tables, summary, figures


def _names(cfg) -> list[str]:
    sc = cfg.self_calibration
    return list(sc.profile_terms) + (["water_depth"] if "water_depth" in sc.estimate else [])


def _truth_values(cfg) -> dict:
    sc = cfg.self_calibration
    out = dict(zip(sc.profile_terms, sc.true_profile_coefficients))
    if "water_depth" in sc.estimate:
        out["water_depth"] = sc.true_water_depth_m
    return out


def _table(cfg, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return receiver_table(arrays, _names(cfg), "time_")


def point_summary(cfg, a: dict) -> dict:
    sc = cfg.self_calibration
    names = _names(cfg)
    tv = _truth_values(cfg)
    first = np.unique(a["group"], return_index=True)[1]  # one row per group
    out = {"n_receivers": int(len(a["true_range_m"])), "n_groups": int(len(first)), "receivers_per_fit": sc.fit_receivers,
           "truth": tv, "noise_s": sc.noise_s, "unsynchronised": cfg.localise.unsynchronised,
           "timings_s": {k[5:]: float(np.max(a[k])) for k in a if k.startswith("time_")},
           "timings_note": "*_first_s: the first call of the process, compilation included; *_last_s: the last chunk's call"}
    e_nom = np.hypot(a["true_range_m"] - a["nominal_range_m"], a["true_depth_m"] - a["nominal_depth_m"])
    out["nominal"] = {"converged_pct": 100.0 * float(np.mean(a["nominal_converged"])), "error_m": finite_stats(e_nom),
                      "mean_e_r_m": float(np.nanmean(a["true_range_m"] - a["nominal_range_m"])),
                      "mean_e_z_m": float(np.nanmean(a["true_depth_m"] - a["nominal_depth_m"]))}
    ok = a["joint_converged"].astype(bool)
    e = np.hypot(a["true_range_m"] - a["joint_range_m"], a["true_depth_m"] - a["joint_depth_m"])
    crlb = a["crlb_joint_m"]
    j = {"converged_pct": 100.0 * float(ok.mean()), "identifiable_groups_pct": 100.0 * float(np.mean(a["joint_identifiable"][first])),
         "condition_number": finite_stats(a["joint_condition_number"][first]), "error_m": finite_stats(e), "crlb_joint_m": finite_stats(crlb),
         "crlb_known_environment_m": finite_stats(a["crlb_known_m"]),
         "mean_error_over_mean_crlb": float(np.nanmean(e) / np.mean(crlb)),
         "rmse_over_rms_crlb": float(np.sqrt(np.nanmean(e**2)) / np.sqrt(np.mean(crlb**2))), "environment": {}}
    # a group's ocean counts where its fit is identifiable (a ping that did not converge leaves the
    # shared estimate standing: its delays are down-weighted, not fitted)
    okg = a["joint_identifiable"][first].astype(bool)
    j["groups_all_pings_converged_pct"] = 100.0 * float(np.mean([np.all(ok[a["group"] == g]) for g in a["group"][first]]))
    for k, n in enumerate(names):
        est = a["joint_environment"][first, k]
        std = a["joint_std_environment"][first, k]
        zsc = (est - tv[n]) / std
        j["environment"][n] = {"truth": tv[n], "mean": float(np.nanmean(est)), "bias": float(np.nanmean(est) - tv[n]),
                               "rmse": float(np.sqrt(np.nanmean((est - tv[n]) ** 2))), "mean_std": float(np.nanmean(std)),
                               "crlb_std": finite_stats(a["crlb_environment"][first, k]),
                               "within_3_sigma_pct": 100.0 * float(np.mean(np.where(okg, np.abs(zsc) <= 3.0, False))),
                               "z_scores": [float(v) for v in zsc]}
    out["joint"] = j
    return out



def _figures(cfg, points: list[PointResult], run_dir: Path) -> list[str]:
    from acoustix.plotting.calibration import plot_crlb_vs_error, plot_profile_estimates

    written = []
    for p, suffix in point_suffixes(points):
        c = p.config
        z, cn, _ = _nodes(c)
        from acoustix.localisation.joint import linear_profile_basis

        basis, _, _ = linear_profile_basis(z, tuple(c.self_calibration.profile_terms))
        first = np.unique(p.arrays["group"], return_index=True)[1]
        K = basis.shape[0]
        written.append(plot_profile_estimates(z, cn, basis, np.asarray(c.self_calibration.true_profile_coefficients),
                                              p.arrays["joint_environment"][first, :K], p.arrays["joint_std_environment"][first, :K],
                                              run_dir / f"profile_estimates{suffix}.png",
                                              names=list(c.self_calibration.profile_terms)))
        written.append(plot_crlb_vs_error(p.arrays, run_dir / f"crlb_vs_rmse{suffix}.png"))
    return [str(w) for w in written if w]


def _report(summary: dict) -> str:
    lines = []
    for p in summary["points"]:
        n, j = p["nominal"], p["joint"]
        f = lambda d, k="mean": "-" if d is None else f"{d[k]:.3g}"  # noqa: E731
        lines.append(f"  {p['n_receivers']} receivers in {p['n_groups']} fits of {p['receivers_per_fit']}, truth {p['truth']}")
        lines.append(f"    nominal model : converged {n['converged_pct']:.1f} %, mean |e| {f(n['error_m'])} m, max {f(n['error_m'], 'max')} m")
        lines.append(f"    joint         : converged {j['converged_pct']:.1f} % of pings ({j['groups_all_pings_converged_pct']:.0f} % of fits "
                     f"entirely), identifiable {j['identifiable_groups_pct']:.0f} % of fits, "
                     f"mean |e| {f(j['error_m'])} m vs mean joint CRLB {f(j['crlb_joint_m'])} m (known ocean {f(j['crlb_known_environment_m'])} m)")
        for name, e in j["environment"].items():
            lines.append(f"      {name:<13}: mean {e['mean']:.4g} (truth {e['truth']:g}), rmse {e['rmse']:.3g}, mean std {e['mean_std']:.3g}, "
                         f"CRLB {f(e['crlb_std'])}, within 3 sigma {e['within_3_sigma_pct']:.0f} % of fits")
        lines.append("    timings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in p["timings_s"].items()))
    return "\n".join(lines)


_ERROR_CONVENTION = ("position e = true - estimated; environment error = estimate - truth; crlb_* are Cramer-Rao std "
    "bounds at the true positions in the true ocean, per group of fit_receivers receivers")

JOB = register(
    Job(
        name="self_calibration_refracting",
        summary="self-calibrating localisation through the ray tracer: sound-speed-profile coefficients (and water depth) with positions",
        n_items=_n_items,
        compute=_compute,
        table=_table,
        summarise=summarise_points(point_summary, _ERROR_CONVENTION),
        figures=_figures,
        report=_report,
    )
)

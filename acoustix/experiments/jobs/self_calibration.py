"""Job ``self_calibration``: localisation when the ocean is not what the model says (issue 16).

For every receiver of the box the observed delays are the exact image-method delays in the *true*
ocean (``self_calibration.true_*``), plus Gaussian noise of ``self_calibration.noise_s`` (and, when
``localise.unsynchronised``, a random emission offset in [0, 1) s), drawn from a generator seeded by
``(seed, receiver)``. The ``[environment]`` table is the *nominal* ocean the localisers are given.

(a) **nominal**: the gradient localiser with the nominal image model, assuming a delay std of
    ``nominal_sigma_s`` (noise plus model error, so its biased fixes pass the gate); the bias this
    leaves is the cost of an unknown ocean.
(b) **joint, one ping**: :func:`acoustix.localisation.joint.joint_localise_batch`: position, (emission
    time) and the ``estimate``d parameters per receiver, with the weak prior ``prior_std_*``.
(c) **joint, N pings**: every ``track_stride``-th receiver starts a track of ``max(n_pings)`` pings
    ``track_step_m`` apart in range at its depth (turning back at the search box's far edge), each with
    its own noise; for each N of ``n_pings`` the first N pings are fixed together
    (:func:`~acoustix.localisation.joint.joint_localise_pings`), sharing one environment.

Bounds: the joint Cramer-Rao bound (environment unknown) and the known-environment bound at the true
position in the true ocean (:mod:`acoustix.localisation.identifiability`), per receiver and per track.
Errors are ``estimate - truth`` for the environment and ``true - estimated`` for positions (the
thesis's convention).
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
from acoustix.experiments.jobs import Job, PointResult, point_suffixes, receiver_items, register, summarise_points

_UNSYNC_OFFSET_S = 1.0


def _check(cfg) -> None:
    if not build.image_model_applies(cfg):
        raise ConfigError("job self_calibration synthesises delays and models them with the image method: it needs isovelocity water "
                          "and a flat bottom (environment.ssp.kind = 'isovelocity', no environment.bathymetry)", key="environment")
    sc = cfg.self_calibration
    if not sc.estimate:
        raise ConfigError("expected at least one parameter to estimate", key="self_calibration.estimate")
    if len(set(sc.estimate)) != len(sc.estimate):
        raise ConfigError(f"a parameter is named twice: {list(sc.estimate)}", key="self_calibration.estimate")
    if len(set(sc.n_pings)) != len(sc.n_pings):
        raise ConfigError(f"values repeat: {list(sc.n_pings)}", key="self_calibration.n_pings")
    zs = sc.true_source_depth_m or cfg.source.depth_m
    if not zs < sc.true_water_depth_m:
        raise ConfigError(f"expected a true source depth above the true bottom ({sc.true_water_depth_m:g} m), got {zs:g} m",
                          key="self_calibration.true_water_depth_m")
    _, depths = cfg.receivers.positions()
    if np.max(depths) >= sc.true_water_depth_m:
        raise ConfigError(f"a receiver at {np.max(depths):g} m lies below the true bottom at {sc.true_water_depth_m:g} m",
                          key="self_calibration.true_water_depth_m")


def _prior(sc) -> dict:
    return {"sound_speed": sc.prior_std_sound_speed_m_s, "water_depth": sc.prior_std_water_depth_m, "source_depth": sc.prior_std_source_depth_m}


def _truth_values(cfg) -> dict:
    sc = cfg.self_calibration
    return {"sound_speed": sc.true_sound_speed_m_s, "water_depth": sc.true_water_depth_m,
            "source_depth": sc.true_source_depth_m or cfg.source.depth_m}


def _parts(cfg):
    """(param, truth param, box, joint settings, nominal settings, joint settings object)."""
    import dataclasses

    from acoustix.experiments.fix_joint import joint_parametrisation
    from acoustix.localisation.joint import JointSettings

    sc = cfg.self_calibration
    param = joint_parametrisation(cfg, tuple(sc.estimate), _prior(sc))
    tv = _truth_values(cfg)
    truth_model = dataclasses.replace(param.model, sound_speed_m_s=jnp.asarray(tv["sound_speed"], dtype=float),
                                      water_depth_m=jnp.asarray(tv["water_depth"], dtype=float),
                                      source_depth_m=jnp.asarray(tv["source_depth"], dtype=float))
    truth = dataclasses.replace(param, model=truth_model)
    box = build.search_box(cfg)
    st = build.gradient_settings(cfg, sc.noise_s)
    st_nominal = build.gradient_settings(cfg, sc.nominal_sigma_s)
    return param, truth, box, st, st_nominal, JointSettings()


@partial(jax.jit, static_argnames=("max_bounces",))
def _true_delays(truth_model, range_m, depth_m, max_bounces: int):
    del max_bounces
    return jax.vmap(truth_model)(range_m, depth_m)[0]


def _observe(cfg, truth, ranges, depths, keys) -> tuple[np.ndarray, np.ndarray]:
    """Noisy (and, unsynchronised, offset) sorted delays [n, n_paths] for positions and rng keys."""
    sc = cfg.self_calibration
    true = np.asarray(_true_delays(truth.model, jnp.asarray(ranges), jnp.asarray(depths), truth.model.max_bounces))
    obs = np.empty_like(true)
    for row, key in enumerate(keys):
        rng = np.random.default_rng(key)
        obs[row] = true[row] + rng.normal(0.0, sc.noise_s, true.shape[1])
        if cfg.localise.unsynchronised:
            obs[row] += rng.uniform(0.0, _UNSYNC_OFFSET_S)
    obs.sort(axis=1)
    return obs, np.ones(obs.shape, bool)


_truth_bounds_jit = None


def _truth_bounds(truth, st, ranges, depths):
    """Joint and known-environment CRLB std of position at the truth, and the environment's CRLB std."""
    global _truth_bounds_jit
    if _truth_bounds_jit is None:
        from acoustix.localisation.identifiability import schur_covariance
        from acoustix.localisation.joint import delays_and_joint_jacobian

        def one(param, sigma_s, unsync, r, z):
            _, valid, jac = delays_and_joint_jacobian(param, param.nominal(), r, z)
            Jp = jac[:, :2]
            if unsync:
                Jp = jnp.concatenate([Jp, jnp.ones_like(Jp[:, :1])], axis=1)
            info = jnp.where(jnp.isfinite(param.prior_std), 1.0 / param.prior_std**2, 0.0)
            pos, known, env = schur_covariance(Jp[None], jac[None, :, 2:], valid[None].astype(jac.dtype), sigma_s, info)
            return jnp.sqrt(pos[0, 0, 0] + pos[0, 1, 1]), jnp.sqrt(known[0, 0, 0] + known[0, 1, 1]), jnp.sqrt(jnp.diag(env))

        _truth_bounds_jit = jax.jit(jax.vmap(one, in_axes=(None, None, None, 0, 0)), static_argnums=2)
    return [np.asarray(a) for a in _truth_bounds_jit(truth, st.sigma_s, st.unsynchronised, jnp.asarray(ranges), jnp.asarray(depths))]


def _compute(cfg, idx: np.ndarray) -> dict[str, np.ndarray]:
    from acoustix.localisation import gradient as gr
    from acoustix.localisation import joint as J

    _check(cfg)
    sc = cfg.self_calibration
    param, truth, box, st, st_nom, js = _parts(cfg)
    ranges, depths = cfg.receivers.positions()
    r, z = ranges[idx], depths[idx]
    obs, mask = _observe(cfg, truth, r, z, [[sc.seed, int(i)] for i in idx])
    obs_j, mask_j = jnp.asarray(obs), jnp.asarray(mask)
    batch = min(cfg.localise.batch_size, len(idx))
    out = {"true_range_m": r, "true_depth_m": z}
    # (a) nominal model
    t0 = time.perf_counter()
    nom = jax.tree_util.tree_map(np.asarray, jax.block_until_ready(gr.localise_batch(param.model, box, st_nom, obs_j, mask_j, batch_size=batch)))
    out["nominal_time_s"] = np.full(len(idx), (time.perf_counter() - t0) / len(idx))
    ok = nom.converged
    out.update(nominal_converged=ok, nominal_range_m=np.where(ok, nom.range_m[:, 0], np.nan), nominal_depth_m=np.where(ok, nom.depth_m[:, 0], np.nan))
    # (b) joint, one ping
    t0 = time.perf_counter()
    fx = jax.tree_util.tree_map(np.asarray, jax.block_until_ready(J.joint_localise_batch(param, box, st, js, obs_j, mask_j, batch_size=batch)))
    out["joint_time_s"] = np.full(len(idx), (time.perf_counter() - t0) / len(idx))
    ok = fx.converged[:, 0]
    env_std = np.sqrt(np.diagonal(fx.environment_covariance, axis1=-2, axis2=-1))
    out.update(
        joint_converged=ok, joint_ambiguous=fx.ambiguous[:, 0], joint_identifiable=fx.identifiable,
        joint_range_m=np.where(ok, fx.range_m[:, 0], np.nan), joint_depth_m=np.where(ok, fx.depth_m[:, 0], np.nan),
        joint_std_range_m=np.sqrt(fx.covariance_m2[:, 0, 0, 0]), joint_std_depth_m=np.sqrt(fx.covariance_m2[:, 0, 1, 1]),
        joint_environment=np.where(ok[:, None], fx.environment, np.nan), joint_std_environment=env_std,
        joint_condition_number=fx.condition_number,
    )
    crlb_joint, crlb_known, crlb_env = _truth_bounds(truth, st, r, z)
    out.update(crlb_joint_m=crlb_joint, crlb_known_m=crlb_known, crlb_environment=crlb_env)
    out.update(_tracks(cfg, idx, param, truth, box, st, js))
    return out


def _track_positions(cfg, box, r0: float, z0: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    step = cfg.self_calibration.track_step_m
    k = np.arange(n)
    sign = 1.0 if r0 + (n - 1) * step <= float(box.range_max_m) else -1.0
    return r0 + sign * step * k, np.full(n, z0)


_track_fit = {}


def _fit_tracks(param, box, st, js, obs, mask, single):
    """vmap of joint_localise_pings over tracks: obs, mask [T, N, n_obs], single: JointFix [T, N, 1]."""
    from acoustix.localisation.joint import joint_localise_pings

    key = (obs.shape, st.unsynchronised, param.names)
    if key not in _track_fit:
        _track_fit.clear()
        _track_fit[key] = jax.jit(jax.vmap(lambda p, b, s, j, o, m, sg: joint_localise_pings(p, b, s, j, o, m, single=sg),
                                           in_axes=(None, None, None, None, 0, 0, 0)))
    return _track_fit[key](param, box, st, js, obs, mask, single)


def _tracks(cfg, idx, param, truth, box, st, js) -> dict[str, np.ndarray]:
    from acoustix.localisation import joint as J

    sc = cfg.self_calibration
    ranges, depths = cfg.receivers.positions()
    L, K, n_max = len(sc.n_pings), param.n_params, max(sc.n_pings)
    starts = [row for row, i in enumerate(idx) if int(i) % sc.track_stride == 0 and (row == 0 or idx[row] != idx[row - 1])]
    # fixed number of track slots per chunk (one compiled shape): copies of the first track pad it
    n_slots = -(-len(idx) // sc.track_stride) + 1
    res = {"track_environment": np.full((len(idx), L, K), np.nan), "track_std_environment": np.full((len(idx), L, K), np.nan),
           "track_crlb_environment": np.full((len(idx), L, K), np.nan), "track_rmse_m": np.full((len(idx), L), np.nan),
           "track_crlb_m": np.full((len(idx), L), np.nan), "track_converged": np.zeros((len(idx), L), bool)}
    if not starts:
        return res
    slots = (starts + [starts[0]] * n_slots)[:n_slots]
    tr, tz, keys = [], [], []
    for row in slots:
        i = int(idx[row])
        a, b = _track_positions(cfg, box, ranges[i], depths[i], n_max)
        tr.append(a), tz.append(b)
        keys += [[sc.seed, i, 1, k] for k in range(n_max)]
    tr, tz = np.array(tr), np.array(tz)
    obs, mask = _observe(cfg, truth, tr.ravel(), tz.ravel(), keys)
    single = J.joint_localise_batch(param, box, st, js, jnp.asarray(obs), jnp.asarray(mask), batch_size=min(32, len(obs)))
    single = jax.tree_util.tree_map(lambda a: a.reshape(n_slots, n_max, *a.shape[1:]), single)
    obs, mask = obs.reshape(n_slots, n_max, -1), mask.reshape(n_slots, n_max, -1)
    for li, n in enumerate(sc.n_pings):
        take = lambda a: a[:, :n]  # noqa: E731
        fx = _fit_tracks(param, box, st, js, jnp.asarray(obs[:, :n]), jnp.asarray(mask[:, :n]), jax.tree_util.tree_map(take, single))
        fx = jax.tree_util.tree_map(np.asarray, fx)
        err2 = (fx.range_m - tr[:, :n]) ** 2 + (fx.depth_m - tz[:, :n]) ** 2
        bound = _track_bound(truth, st, tr[:, :n], tz[:, :n])
        for s, row in enumerate(slots[:len(starts)]):
            ok = bool(np.all(fx.converged[s]))
            res["track_converged"][row, li] = ok
            res["track_environment"][row, li] = fx.environment[s] if ok else np.nan
            res["track_std_environment"][row, li] = np.sqrt(np.diag(fx.environment_covariance[s]))
            res["track_rmse_m"][row, li] = np.sqrt(np.mean(err2[s])) if ok else np.nan
            res["track_crlb_m"][row, li] = bound[0][s]
            res["track_crlb_environment"][row, li] = bound[1][s]
    return res


_track_bound_jit = {}


def _track_bound(truth, st, tr, tz):
    """Per track: rms over its pings of the joint position CRLB std, and the environment CRLB std [T, K]."""
    from acoustix.localisation.identifiability import schur_covariance
    from acoustix.localisation.joint import delays_and_joint_jacobian

    key = (tr.shape, st.unsynchronised)
    if key not in _track_bound_jit:
        def one(param, sigma_s, r, z):
            _, valid, jac = jax.vmap(lambda a, b: delays_and_joint_jacobian(param, param.nominal(), a, b))(r, z)
            Jp = jac[..., :2]
            if st.unsynchronised:
                Jp = jnp.concatenate([Jp, jnp.ones_like(Jp[..., :1])], axis=-1)
            info = jnp.where(jnp.isfinite(param.prior_std), 1.0 / param.prior_std**2, 0.0)
            pos, _, env = schur_covariance(Jp, jac[..., 2:], valid.astype(jac.dtype), sigma_s, info)
            return jnp.sqrt(jnp.mean(pos[:, 0, 0] + pos[:, 1, 1])), jnp.sqrt(jnp.diag(env))

        _track_bound_jit.clear()
        _track_bound_jit[key] = jax.jit(jax.vmap(one, in_axes=(None, None, 0, 0)))
    a, b = _track_bound_jit[key](truth, st.sigma_s, jnp.asarray(tr), jnp.asarray(tz))
    return np.asarray(a), np.asarray(b)


# --------------------------------------------------------------------------------------------------
# tables, summary, figures


def receiver_table(arrays: dict[str, np.ndarray], names: list[str], skip_prefix: str) -> dict[str, np.ndarray]:
    """One row per receiver: its 1-D arrays, and one ``<array>_<name>`` column per estimated
    environment parameter of the [n, len(names)] ones; arrays named ``skip_prefix...`` are left out."""
    out = {"receiver": np.arange(len(arrays["true_range_m"]))}
    for k, v in arrays.items():
        if k.startswith(skip_prefix):
            continue
        if v.ndim == 1:
            out[k] = v
        elif v.ndim == 2 and v.shape[1] == len(names):
            for j, name in enumerate(names):
                out[f"{k}_{name}"] = v[:, j]
    return out


def _table(cfg, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return receiver_table(arrays, list(cfg.self_calibration.estimate), "track_")  # per-track curves live in summary.json


def _errors(a: dict, name: str):
    e_r = a["true_range_m"] - a[f"{name}_range_m"]
    e_z = a["true_depth_m"] - a[f"{name}_depth_m"]
    return e_r, e_z, np.hypot(e_r, e_z)


def finite_stats(v):
    """mean, median, p99 and max of the finite entries of ``v`` (None when there are none)."""
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if not len(v):
        return None
    return {"mean": float(v.mean()), "median": float(np.median(v)), "p99": float(np.percentile(v, 99)), "max": float(v.max())}


def point_summary(cfg, a: dict) -> dict:
    sc = cfg.self_calibration
    names = list(sc.estimate)
    tv = _truth_values(cfg)
    out = {"n_receivers": int(len(a["true_range_m"])), "truth": {n: tv[n] for n in names},
           "nominal_environment": {"sound_speed": cfg.environment.sound_speed_m_s, "water_depth": cfg.environment.water_depth_m,
                                   "source_depth": cfg.source.depth_m},
           "noise_s": sc.noise_s, "unsynchronised": cfg.localise.unsynchronised}
    e_r, e_z, e = _errors(a, "nominal")
    ok = a["nominal_converged"].astype(bool)
    out["nominal"] = {"converged_pct": 100.0 * ok.mean(), "mean_e_r_m": float(np.nanmean(e_r)), "mean_e_z_m": float(np.nanmean(e_z)),
                      "error_m": finite_stats(e), "assumed_sigma_s": sc.nominal_sigma_s,
                      "mean_time_per_fix_s": float(np.median(a["nominal_time_s"]))}
    e_r, e_z, e = _errors(a, "joint")
    ok = a["joint_converged"].astype(bool)
    crlb = a["crlb_joint_m"]
    j = {"converged_pct": 100.0 * ok.mean(), "ambiguous_pct": 100.0 * a["joint_ambiguous"].mean(),
         "identifiable_pct": 100.0 * a["joint_identifiable"].mean(),
         "mean_e_r_m": float(np.nanmean(e_r)), "mean_e_z_m": float(np.nanmean(e_z)), "error_m": finite_stats(e),
         "crlb_joint_m": finite_stats(crlb), "crlb_known_environment_m": finite_stats(a["crlb_known_m"]),
         "mean_error_over_mean_crlb": float(np.nanmean(e) / np.mean(crlb)),
         "rmse_over_rms_crlb": float(np.sqrt(np.nanmean(e**2)) / np.sqrt(np.mean(crlb**2))),
         "receivers_error_within_2_crlb_pct": 100.0 * float(np.mean(np.where(ok, e <= 2.0 * crlb * 1.0, False))),
         "mean_time_per_fix_s": float(np.median(a["joint_time_s"])), "environment": {}}
    for k, n in enumerate(names):
        est = a["joint_environment"][:, k]
        z = (est - tv[n]) / a["joint_std_environment"][:, k]
        j["environment"][n] = {"truth": tv[n], "mean": float(np.nanmean(est)), "bias": float(np.nanmean(est) - tv[n]),
                               "rmse": float(np.sqrt(np.nanmean((est - tv[n]) ** 2))), "mean_std": float(np.nanmean(a["joint_std_environment"][:, k])),
                               "crlb_std": finite_stats(a["crlb_environment"][:, k]),
                               "within_3_sigma_pct": 100.0 * float(np.mean(np.where(ok, np.abs(z) <= 3.0, False)))}
    out["joint"] = j
    # tracks
    conv = a["track_converged"]
    has = np.any(np.isfinite(a["track_crlb_m"]), axis=1)
    rows = []
    for li, n in enumerate(sc.n_pings):
        env = a["track_environment"][has, li]
        ok_t = conv[has, li]
        row = {"n_pings": int(n), "n_tracks": int(has.sum()), "converged_pct": 100.0 * float(ok_t.mean()) if has.any() else None,
               "position_rmse_m": float(np.sqrt(np.nanmean(a["track_rmse_m"][has, li] ** 2))) if has.any() else None,
               "position_crlb_m": float(np.sqrt(np.nanmean(a["track_crlb_m"][has, li] ** 2))) if has.any() else None, "environment": {}}
        for k, name in enumerate(names):
            err = env[:, k] - tv[name]
            row["environment"][name] = {
                "rmse": float(np.sqrt(np.nanmean(err**2))) if np.isfinite(err).any() else None,
                "mean_std": float(np.nanmean(a["track_std_environment"][has, li, k])) if has.any() else None,
                "crlb_std": float(np.sqrt(np.nanmean(a["track_crlb_environment"][has, li, k] ** 2))) if has.any() else None,
                "within_3_sigma_pct": 100.0 * float(np.nanmean(np.abs(err) <= 3 * a["track_std_environment"][has, li, k])) if has.any() else None}
        rows.append(row)
    if rows and rows[0]["environment"]:
        first = rows[0]
        for row in rows:
            for name in names:
                s0, s = first["environment"][name]["mean_std"], row["environment"][name]["mean_std"]
                row["environment"][name]["std_times_sqrt_n_over_single"] = (s * np.sqrt(row["n_pings"] / first["n_pings"]) / s0) if s0 and s else None
    out["tracks"] = rows
    return out



def _figures(cfg, points: list[PointResult], run_dir: Path) -> list[str]:
    from acoustix.plotting.calibration import plot_bias_maps, plot_crlb_vs_error, plot_error_vs_pings

    written = []
    grid = cfg.receivers.positions_m is None
    for p, suffix in point_suffixes(points):
        c = p.config
        names = list(c.self_calibration.estimate)
        if grid:
            written.append(plot_bias_maps(c.receivers.ranges_m.to_numpy(), c.receivers.depths_m.to_numpy(), p.arrays, names, _truth_values(c),
                                          run_dir / f"bias_maps{suffix}.png"))
        written.append(plot_crlb_vs_error(p.arrays, run_dir / f"crlb_vs_rmse{suffix}.png"))
        s = point_summary(c, p.arrays)
        if s["tracks"] and s["tracks"][0]["n_tracks"]:
            written.append(plot_error_vs_pings(s["tracks"], names, run_dir / f"error_vs_pings{suffix}.png"))
    return [str(w) for w in written if w]


def _fmt(v, spec=".3g"):
    return "-" if v is None else format(v, spec)


def _report(summary: dict) -> str:
    lines = []
    for p in summary["points"]:
        params = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in p["parameters"].items()) or "(single point)"
        n, j = p["nominal"], p["joint"]
        lines.append(f"  {params}: {p['n_receivers']} receivers, truth {p['truth']}, nominal {p['nominal_environment']}")
        lines.append(f"    nominal model   : converged {n['converged_pct']:.1f} %, mean |e| {_fmt(n['error_m']['mean'] if n['error_m'] else None)} m, "
                     f"max {_fmt(n['error_m']['max'] if n['error_m'] else None)} m, mean e_r {n['mean_e_r_m']:.3f} m, mean e_z {n['mean_e_z_m']:.3f} m")
        lines.append(f"    joint, one ping : converged {j['converged_pct']:.1f} %, mean |e| {_fmt(j['error_m']['mean'] if j['error_m'] else None)} m "
                     f"vs mean joint CRLB {_fmt(j['crlb_joint_m']['mean'])} m (x{j['mean_error_over_mean_crlb']:.2f}; known ocean "
                     f"{_fmt(j['crlb_known_environment_m']['mean'])} m), {j['mean_time_per_fix_s'] * 1e3:.2f} ms/fix")
        for name, e in j["environment"].items():
            lines.append(f"      {name:<13}: mean {e['mean']:.4f} (truth {e['truth']:g}), rmse {e['rmse']:.3g}, mean std {e['mean_std']:.3g}, "
                         f"within 3 sigma {e['within_3_sigma_pct']:.1f} %")
        for row in p["tracks"]:
            env = "; ".join(f"{k} rmse {_fmt(v['rmse'])} std {_fmt(v['mean_std'])} (x sqrt N / single {_fmt(v.get('std_times_sqrt_n_over_single'))})"
                            for k, v in row["environment"].items())
            lines.append(f"    track N={row['n_pings']:<3}: {row['n_tracks']} tracks, converged {_fmt(row['converged_pct'], '.1f')} %, position rmse "
                         f"{_fmt(row['position_rmse_m'])} m (CRLB {_fmt(row['position_crlb_m'])}); {env}")
    return "\n".join(lines)


_ERROR_CONVENTION = ("position e = true - estimated; environment error = estimate - truth; "
    "crlb_* are Cramer-Rao std bounds at the true position in the true ocean")

JOB = register(Job("self_calibration", "self-calibrating localisation: nominal-model fixes vs joint position + ocean estimation from one ping and from tracks",
                   receiver_items(_check), _compute, _table, summarise_points(point_summary, _ERROR_CONVENTION), _figures, _report))

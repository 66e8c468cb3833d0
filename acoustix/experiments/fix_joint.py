"""Self-calibrating fixes as plain data: ``acoustix localise ... --estimate sound_speed,water_depth``.

:func:`joint_parametrisation` is the assembly step (a config's image model and the names to estimate
-> an :class:`~acoustix.localisation.joint.ImageParametrisation`); :func:`localise_joint_delays` runs
:mod:`acoustix.localisation.joint` on one ping or on several pings that share the ocean and returns
the JSON layout of ``acoustix localise`` with an ``environment`` object beside ``solutions`` (one
ping) or beside ``pings`` (one ``{solutions, converged, ...}`` per ping, in order):

``environment``: ``sound_speed_m_s``, ``std_sound_speed_m_s``, ``water_depth_m``,
``std_water_depth_m``, ``source_depth_m``, ``std_source_depth_m`` (a parameter not estimated keeps
its nominal value with std 0), ``estimated`` (names), ``nominal``, ``prior_std`` (null: none),
``identifiable``, ``condition_number``, ``prior_chi2`` and ``prior_chi2_p`` (how far the estimate lies
from the prior: its chi-square and tail probability; with no prior, absent) and, when the delays
cannot separate the unknowns,
``inseparable`` (the weakest combination, name -> component) and a ``message``; the stds are then
null rather than numbers that mean nothing.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from acoustix.errors import AcoustixError
from acoustix.experiments import build

__all__ = ["DEFAULT_PRIOR_STD", "ESTIMABLE", "bellhop_nominal_config", "joint_parametrisation", "localise_joint_delays", "parse_estimate"]

ESTIMABLE = ("sound_speed", "water_depth", "source_depth")
# Weak priors (m/s, m, m): wide against any plausible error of a nominal ocean, narrow against the
# exact rival oceans a single ping admits (see acoustix.localisation.joint).
DEFAULT_PRIOR_STD = {"sound_speed": 25.0, "water_depth": 5.0, "source_depth": 1.0}
_KEYS = {"sound_speed": ("sound_speed_m_s", "std_sound_speed_m_s"), "water_depth": ("water_depth_m", "std_water_depth_m"),
         "source_depth": ("source_depth_m", "std_source_depth_m")}


def parse_estimate(text: str, where: str = "--estimate") -> tuple[str, ...]:
    """``"sound_speed,water_depth"`` -> ``("sound_speed", "water_depth")``, checked."""
    names = tuple(n.strip() for n in str(text).split(",") if n.strip())
    if not names:
        raise AcoustixError(f"{where}: expected a comma-separated list of {', '.join(ESTIMABLE)}, got {text!r}")
    for n in names:
        if n not in ESTIMABLE:
            raise AcoustixError(f"{where}: unknown parameter {n!r}; expected some of {', '.join(ESTIMABLE)}")
    if len(set(names)) != len(names):
        raise AcoustixError(f"{where}: a parameter is named twice in {text!r}")
    return names


def joint_parametrisation(cfg, names, prior_std: dict | None = None):
    """The image model of ``cfg`` (its ``[environment]`` is the nominal ocean) with ``names``
    unknown; ``prior_std``: name -> std or None (default :data:`DEFAULT_PRIOR_STD`)."""
    from acoustix.localisation.joint import image_parametrisation

    if not build.image_model_applies(cfg):
        raise AcoustixError("--estimate: the joint estimate of the environment needs the image model (isovelocity water, flat bottom); "
                            f"the config's environment has ssp.kind = {cfg.environment.ssp.kind!r}"
                            + (" and a bathymetry" if cfg.environment.bathymetry.ranges_m else "")
                            + " (acoustix.localisation.joint.ProfileParametrisation estimates profile coefficients through the ray tracer)")
    prior = dict(DEFAULT_PRIOR_STD if prior_std is None else prior_std)
    stds = [math.inf if prior.get(n) is None else float(prior[n]) for n in names]
    bounces = cfg.arrivals.max_bounces if cfg.localise.model_max_bounces is None else cfg.localise.model_max_bounces
    return image_parametrisation(build.image_delay_model(cfg, bounces), names, stds)


def bellhop_nominal_config(cfg, case, where: str = "ENV_OR_CONFIG"):
    """``cfg`` with a Bellhop case's ocean as the nominal one: its sound speed, flat water depth, first
    source depth (at range 0), and its search region (1 m to RBOX, the water column) unless ``cfg``'s
    localise settings are given explicitly by the caller afterwards.

    The joint estimate of sound speed / water depth / source depth uses the image model, which is
    exact only for isovelocity water between flat boundaries; a case whose profile varies with depth
    or whose bottom is not flat is refused (naming what varies) rather than silently approximated.
    """
    import jax.numpy as jnp

    from acoustix.environment import ssp as _ssp

    env = case.environment
    zb = np.asarray(env.bathymetry.depth_m, dtype=float)
    if zb.size == 0 or np.ptp(zb) > 1e-9 * max(1.0, float(np.max(zb))):
        raise AcoustixError(f"{where}: --estimate with a Bellhop .env needs a flat bottom (the image model); this case's bathymetry "
                            f"spans {float(np.min(zb)):g}..{float(np.max(zb)):g} m")
    depth = float(zb[0])
    if env.ssp.kind == "munk":
        raise AcoustixError(f"{where}: --estimate with a Bellhop .env needs isovelocity water (the image model); this case has a Munk profile")
    z = np.linspace(0.0, depth, 64)
    c = np.asarray(_ssp.evaluate(env.ssp, jnp.asarray(z))[0], dtype=float)
    if np.ptp(c) > 1e-6 * float(np.mean(c)):
        raise AcoustixError(f"{where}: --estimate with a Bellhop .env needs isovelocity water (the image model); this case's sound speed "
                            f"varies from {float(np.min(c)):.2f} to {float(np.max(c)):.2f} m/s over the water column")
    zs = float(np.asarray(case.source_depths_m, dtype=float).reshape(-1)[0])
    e = dataclasses.replace(cfg.environment, sound_speed_m_s=float(c[0]), water_depth_m=depth,
                            ssp=dataclasses.replace(cfg.environment.ssp, kind="isovelocity"),
                            bathymetry=dataclasses.replace(cfg.environment.bathymetry, ranges_m=(), depths_m=()),
                            frequency_hz=float(env.frequency_hz))
    src = dataclasses.replace(cfg.source, depth_m=zs, range_m=0.0)
    loc = dataclasses.replace(cfg.localise, search_ranges_m=(1.0, float(case.rbox_m)), search_depths_m=(0.0, depth))
    return dataclasses.replace(cfg, environment=e, source=src, localise=loc)


def _pad(rows: list[np.ndarray]):
    n = max(len(r) for r in rows)
    obs = np.zeros((len(rows), n))
    mask = np.zeros((len(rows), n), bool)
    for i, r in enumerate(rows):
        obs[i, :len(r)] = r
        mask[i, :len(r)] = True
    return obs, mask


def _environment(param, fix, names, prior_std: dict, ping: int | None = None) -> dict:
    from acoustix.localisation.identifiability import describe_null_direction

    p = np.asarray(fix.environment, dtype=float)
    cov = np.asarray(fix.environment_covariance, dtype=float)
    nominal = {n: float(getattr(param.model, param._FIELDS[n])) for n in ESTIMABLE}
    ident = bool(fix.identifiable)
    out = {}
    for n in ESTIMABLE:
        key, std_key = _KEYS[n]
        if n in names:
            i = names.index(n)
            out[key] = float(p[i])
            out[std_key] = float(math.sqrt(cov[i, i])) if ident and math.isfinite(cov[i, i]) else None
        else:
            out[key], out[std_key] = nominal[n], 0.0
    out.update(estimated=list(names), nominal={_KEYS[n][0]: nominal[n] for n in ESTIMABLE},
               prior_std={_KEYS[n][0]: prior_std.get(n) for n in names}, identifiable=ident,
               condition_number=float(fix.condition_number) if math.isfinite(float(fix.condition_number)) else None)
    # how far the data pulled the ocean from the prior: its chi-square and tail probability (K dof).
    # A single ping's exact rival oceans sit far out (tens of m/s, metres); a small p says "check
    # this ocean" -- it is reported, not thresholded into the fix
    finite = [n for n in names if prior_std.get(n) is not None]
    if finite:
        from scipy.stats import chi2

        x = float(sum(((p[names.index(n)] - nominal[n]) / prior_std[n]) ** 2 for n in finite))
        out["prior_chi2"], out["prior_chi2_p"] = x, float(chi2.sf(x, len(finite)))
    if not ident:
        P = np.asarray(fix.range_m).shape[0]
        per = ["range_m", "depth_m"] + (["emission_s"] if np.asarray(fix.null_direction).shape[0] > 2 * P + len(names) else [])
        labels = [f"{k}[{j}]" if P > 1 else k for j in range(P) for k in per] + list(names)
        weak = describe_null_direction(fix.null_direction, labels)
        out["inseparable"] = {k: round(v, 4) for k, v in weak}
        out["message"] = ("the delays cannot separate " + ", ".join(k for k, _ in weak) + " (rank " + str(int(fix.rank)) + " of "
                          + str(len(labels)) + "): estimate fewer parameters or give them a prior (--prior-std)")
    return out


def _solutions(fix, j: int, names, unsynchronised: bool) -> list[dict]:
    if not bool(fix.converged[j]):
        return []
    cov = np.asarray(fix.covariance_m2[j])
    known = np.asarray(fix.covariance_known_m2[j])
    sol = {"range_m": float(fix.range_m[j]), "depth_m": float(fix.depth_m[j]), "cost": float(fix.cost[j]),
           "std_range_m": float(np.sqrt(cov[0, 0])), "std_depth_m": float(np.sqrt(cov[1, 1])),
           "std_range_known_environment_m": float(np.sqrt(known[0, 0])), "std_depth_known_environment_m": float(np.sqrt(known[1, 1])),
           "n_inliers": int(fix.n_inliers[j])}
    if unsynchronised:
        sol["emission_offset_s"] = float(fix.emission_s[j])
    out = [sol]
    if bool(fix.ambiguous[j]) and math.isfinite(float(fix.alt_range_m[j])):
        alt = {"range_m": float(fix.alt_range_m[j]), "depth_m": float(fix.alt_depth_m[j]), "cost": float(fix.alt_cost[j]),
               "std_range_m": None, "std_depth_m": None}
        env = np.asarray(fix.alt_environment, dtype=float)
        alt["environment"] = {_KEYS[n][0]: float(env[i]) for i, n in enumerate(names)}
        out.append(alt)
    return out


def localise_joint_delays(cfg, pings, names, *, unsynchronised: bool = False, sigma_s: float | None = None, prior_std: dict | None = None,
                          where: str = "delays_s", search_ranges_m=None, search_depths_m=None, validate=None) -> dict:
    """Joint fix of one ping (``pings`` a list of delays) or several (a list of such lists).

    Args:
        cfg: config (nominal environment, source, ``[localise]`` settings).
        pings: ``[d0, d1, ...]`` (one ping) or ``[[...], [...]]`` (pings sharing the ocean).
        names: parameters to estimate (:data:`ESTIMABLE`).
        prior_std: name -> std (None: none); default :data:`DEFAULT_PRIOR_STD`.
        validate: ``(delays, unsynchronised, where) -> np.ndarray`` checking one ping's list
            (default: :func:`acoustix.experiments.fix._validate`).
    Returns:
        JSON-able dict (see the module docstring).
    """
    import jax
    import jax.numpy as jnp

    from acoustix.experiments.fix import _interval, _validate
    from acoustix.localisation import joint as J

    validate = validate or _validate
    multi = bool(pings) and isinstance(pings, (list, tuple)) and all(isinstance(p, (list, tuple)) for p in pings)
    rows = [validate(p, unsynchronised, f"{where}[{i}].delays_s") for i, p in enumerate(pings)] if multi else [validate(pings, unsynchronised, where)]
    sigma = float(sigma_s if sigma_s is not None else cfg.localise.sigma_s)
    if not sigma > 0:
        raise AcoustixError(f"--sigma: expected a delay noise std > 0 s, got {sigma}")
    ranges, depths = _interval(search_ranges_m, "--search-ranges"), _interval(search_depths_m, "--search-depths")
    loc = dataclasses.replace(cfg.localise, unsynchronised=unsynchronised, sigma_s=sigma, search_ranges_m=ranges or cfg.localise.search_ranges_m,
                              search_depths_m=depths or cfg.localise.search_depths_m)
    cfg = dataclasses.replace(cfg, localise=loc)
    prior = dict(DEFAULT_PRIOR_STD if prior_std is None else prior_std)
    param = joint_parametrisation(cfg, names, prior)
    box, st, js = build.search_box(cfg), build.gradient_settings(cfg), J.JointSettings()
    obs, mask = _pad(rows)
    t0 = time.perf_counter()
    if multi:
        fix = J.joint_localise_pings(param, box, st, js, jnp.asarray(obs), jnp.asarray(mask))
        fix = jax.tree_util.tree_map(np.asarray, jax.block_until_ready(fix))
        compile_s, runtime = None, time.perf_counter() - t0
    else:
        compiled = J.joint_localise_one_jit.lower(param, box, st, js, jnp.asarray(obs[0]), jnp.asarray(mask[0])).compile()
        t1 = time.perf_counter()
        fix = jax.block_until_ready(compiled(param, box, st, js, jnp.asarray(obs[0]), jnp.asarray(mask[0])))
        runtime, compile_s = time.perf_counter() - t1, t1 - t0
        fix = jax.tree_util.tree_map(np.asarray, fix)
    env = _environment(param, fix, names, prior)
    out = {"method": "joint", "unsynchronised": unsynchronised, "sigma_s": sigma, "estimate": list(names)}
    if multi:
        out["n_pings"] = len(rows)
        out["pings"] = []
        for j in range(len(rows)):
            entry = {"solutions": _solutions(fix, j, names, unsynchronised), "converged": bool(fix.converged[j]),
                     "ambiguous": bool(fix.ambiguous[j]), "n_delays": int(len(rows[j]))}
            if not entry["converged"]:
                entry["message"] = _message(fix, j, len(rows[j]), cfg, sigma)
            out["pings"].append(entry)
        out["converged"] = bool(np.all(fix.converged))
    else:
        out["n_delays"] = int(len(rows[0]))
        out["solutions"] = _solutions(fix, 0, names, unsynchronised)
        out["ambiguous"] = bool(fix.ambiguous[0])
        out["converged"] = bool(fix.converged[0])
        if not out["converged"]:
            out["message"] = _message(fix, 0, len(rows[0]), cfg, sigma)
    out["environment"] = env
    out["search_box"] = {"ranges_m": [float(box.range_min_m), float(box.range_max_m)], "depths_m": [float(box.depth_min_m), float(box.depth_max_m)],
                         "n_range": box.n_range, "n_depth": box.n_depth}
    out["runtime_s"] = runtime
    out["compile_s"] = compile_s
    return out


def _message(fix, j: int, n: int, cfg, sigma: float) -> str:
    if not bool(fix.identifiable):
        return "the delays cannot separate the unknowns (see environment.inseparable)"
    return (f"no position and environment explain the delays: the best candidate matches {int(fix.n_inliers[j])} of {n} within "
            f"{cfg.localise.gate_sigmas:g} sigma = {cfg.localise.gate_sigmas * sigma:.3g} s")

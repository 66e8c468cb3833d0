"""Figures of self-calibrating localisation (jobs ``self_calibration``, ``self_calibration_refracting``):
bias maps, error vs number of pings, Cramer-Rao bound vs achieved error, estimated profiles."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from acoustix.plotting.maps import _pyplot

_DPI = 100
#: units of the estimated environment parameters (profile coefficients have their own)
_UNITS = {"sound_speed": "m/s", "water_depth": "m", "source_depth": "m"}


def _map(ax, fig, ranges_m, depths_m, values, title, label, cmap="viridis", symmetric=False):
    img = np.asarray(values, float).reshape(len(depths_m), len(ranges_m))
    finite = img[np.isfinite(img)]
    # colour limits from the 1st/99th percentiles: a handful of outliers (e.g. fixes in a rival
    # ocean) would otherwise flatten the map; they saturate instead (the title says so)
    if symmetric and finite.size:
        m = float(np.percentile(np.abs(finite), 99)) or 1.0
        vmin, vmax = -m, m
    else:
        vmin, vmax = (float(np.percentile(finite, 1)), float(np.percentile(finite, 99))) if finite.size else (0.0, 1.0)
    n_out = int(np.sum((finite < vmin) | (finite > vmax)))
    if n_out:
        title = f"{title}  [{n_out} beyond the colour scale]"
    im = ax.imshow(img, origin="upper", aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax,
                   extent=(ranges_m[0], ranges_m[-1], depths_m[-1], depths_m[0]), interpolation="nearest")
    ax.set_title(title, fontsize=8)
    ax.set_xlabel("range (m)", fontsize=7)
    ax.set_ylabel("depth (m)", fontsize=7)
    ax.tick_params(labelsize=7)
    cb = fig.colorbar(im, ax=ax, shrink=0.85)
    cb.set_label(label, fontsize=7)
    cb.ax.tick_params(labelsize=7)


def plot_bias_maps(ranges_m, depths_m, arrays: dict, names: list[str], truth: dict, path: Path):
    """Position error |e| of the nominal-model fixes and of the joint fixes over the receiver grid,
    the joint error in units of its CRLB, and each estimated parameter's error (estimate - truth)."""
    plt = _pyplot()
    n_panels = 3 + len(names)
    cols = 3
    rows = -(-n_panels // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
    e_nom = np.hypot(arrays["true_range_m"] - arrays["nominal_range_m"], arrays["true_depth_m"] - arrays["nominal_depth_m"])
    e_j = np.hypot(arrays["true_range_m"] - arrays["joint_range_m"], arrays["true_depth_m"] - arrays["joint_depth_m"])
    panels = [(e_nom, "nominal model: |e| (m)", "|e| (m)", "magma", False),
              (e_j, "joint (one ping): |e| (m)", "|e| (m)", "magma", False),
              (e_j / arrays["crlb_joint_m"], "joint |e| / joint CRLB", "|e| / CRLB", "magma", False)]
    for k, n in enumerate(names):
        unit = f" ({_UNITS[n]})" if n in _UNITS else ""
        panels.append((arrays["joint_environment"][:, k] - truth[n], f"{n}: estimate - truth{unit}", f"error{unit}", "coolwarm", True))
    for ax, (v, title, label, cmap, sym) in zip(axes.ravel(), panels):
        _map(ax, fig, ranges_m, depths_m, v, title, label, cmap, sym)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    fig.subplots_adjust(left=0.06, right=0.97, bottom=0.1, top=0.93, wspace=0.35, hspace=0.45)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def plot_error_vs_pings(tracks: list[dict], names: list[str], path: Path):
    """Environment RMSE, mean reported std and CRLB vs the number of pings (log-log, with the
    1/sqrt(N) line through N = 1), and position RMSE vs its CRLB."""
    plt = _pyplot()
    n = np.array([t["n_pings"] for t in tracks], float)
    fig, axes = plt.subplots(1, len(names) + 1, figsize=(4.0 * (len(names) + 1), 3.2), squeeze=False)
    for ax, name in zip(axes[0], names):
        get = lambda k: np.array([np.nan if t["environment"][name][k] is None else t["environment"][name][k] for t in tracks], float)  # noqa: E731
        rmse, std, crlb = get("rmse"), get("mean_std"), get("crlb_std")
        ax.loglog(n, rmse, "o-", label="RMSE (over tracks)")
        ax.loglog(n, std, "s--", label="mean reported std")
        ax.loglog(n, crlb, "^:", label="CRLB")
        if np.isfinite(crlb[0]):
            ax.loglog(n, crlb[0] * np.sqrt(n[0] / n), "k-", lw=0.6, label="1/sqrt(N)")
        ax.set_title(name, fontsize=8)
        ax.set_xlabel("pings N", fontsize=7)
        ax.set_ylabel(f"{name} std / RMSE" + (f" ({_UNITS[name]})" if name in _UNITS else ""), fontsize=7)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=6)
    ax = axes[0][-1]
    ax.loglog(n, [t["position_rmse_m"] for t in tracks], "o-", label="position RMSE")
    ax.loglog(n, [t["position_crlb_m"] for t in tracks], "^:", label="joint CRLB")
    ax.set_title("position (m)", fontsize=8)
    ax.set_xlabel("pings N", fontsize=7)
    ax.set_ylabel("position RMSE / CRLB (m)", fontsize=7)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.16, top=0.9, wspace=0.3)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def plot_crlb_vs_error(arrays: dict, path: Path, n_bins: int = 12):
    """Achieved error vs the Cramer-Rao bound per receiver (joint fixes): receivers binned by their
    joint CRLB, RMSE per bin against the bound (y = x line), and the known-environment bound."""
    plt = _pyplot()
    e = np.hypot(arrays["true_range_m"] - arrays["joint_range_m"], arrays["true_depth_m"] - arrays["joint_depth_m"])
    crlb, known = arrays["crlb_joint_m"], arrays["crlb_known_m"]
    ok = np.isfinite(e)
    fig, ax = plt.subplots(1, 1, figsize=(4.6, 3.6))
    if ok.any():
        edges = np.quantile(crlb[ok], np.linspace(0, 1, n_bins + 1))
        mid, rmse, kn = [], [], []
        for lo, hi in zip(edges[:-1], edges[1:]):
            sel = ok & (crlb >= lo) & (crlb <= hi)
            if sel.sum() >= 3:
                mid.append(np.sqrt(np.mean(crlb[sel] ** 2)))
                rmse.append(np.sqrt(np.mean(e[sel] ** 2)))
                kn.append(np.sqrt(np.mean(known[sel] ** 2)))
        ax.scatter(crlb[ok], e[ok], s=2, alpha=0.3, color="0.6", label="receivers |e|")
        ax.loglog(mid, rmse, "o-", label="RMSE per CRLB bin")
        ax.loglog(mid, kn, "s:", label="known-ocean CRLB")
        lim = [min(np.min(crlb[ok]), np.min(known[ok])) * 0.8, max(np.max(crlb[ok]), np.nanmax(e[ok]) if ok.any() else 1.0) * 1.2]
        ax.plot(lim, lim, "k-", lw=0.6, label="y = x")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("joint CRLB std at the truth (m)", fontsize=8)
    ax.set_ylabel("position error (m)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6)
    fig.subplots_adjust(left=0.16, right=0.97, bottom=0.14, top=0.95)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def plot_profile_estimates(depths_m, nominal_m_s, basis, true_coefficients, estimates, stds, path: Path, names=None, n_depths: int = 101):
    """The refracting variant (job ``self_calibration_refracting``): left, the nominal, true and
    estimated sound-speed profiles (one thin line per joint fit; the profile terms are linear in the
    nodes, so the profile is interpolated linearly between ``depths_m``); right, each coefficient's
    estimate - truth per fit with its 1-sigma bar.

    Args:
        depths_m [n_nodes], nominal_m_s [n_nodes], basis [K, n_nodes], true_coefficients [K],
        estimates [n_fits, K], stds [n_fits, K]; names [K] (legend).
    """
    plt = _pyplot()
    z = np.asarray(depths_m, float)
    zz = np.linspace(z[0], z[-1], n_depths)
    prof = lambda coef: np.interp(zz, z, np.asarray(nominal_m_s) + np.asarray(coef) @ np.asarray(basis))  # noqa: E731
    est = np.asarray(estimates, float)
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(8.0, 3.6))
    for row in est:
        if np.all(np.isfinite(row)):
            a0.plot(prof(row), zz, color="tab:blue", lw=0.5, alpha=0.5)
    a0.plot(prof(np.zeros(len(true_coefficients))), zz, "k--", lw=1.0, label="nominal")
    a0.plot(prof(true_coefficients), zz, "r-", lw=1.2, label="truth")
    a0.plot([], [], color="tab:blue", lw=0.8, label="joint estimates")
    a0.invert_yaxis()
    a0.set_xlabel("sound speed (m/s)", fontsize=8)
    a0.set_ylabel("depth (m)", fontsize=8)
    a0.legend(fontsize=6)
    K = est.shape[1]
    for k in range(K):
        ok = np.isfinite(est[:, k])
        x = np.arange(int(ok.sum())) + 0.15 * k
        a1.errorbar(x, (est[ok, k] - true_coefficients[k]) / np.where(np.isfinite(stds[ok, k]), stds[ok, k], np.nan), fmt="o", ms=3,
                    label=names[k] if names else f"term {k}")
    a1.axhline(0.0, color="k", lw=0.6)
    for s in (-3, 3):
        a1.axhline(s, color="0.5", lw=0.5, ls=":")
    a1.set_xlabel("joint fit", fontsize=8)
    a1.set_ylabel("(estimate - truth) / std", fontsize=8)
    a1.legend(fontsize=6)
    for ax in (a0, a1):
        ax.tick_params(labelsize=7)
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.14, top=0.95, wspace=0.3)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path

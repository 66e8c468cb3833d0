"""Navigation figures: plan view, depth over time, position error with +-3 sigma, NEES."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from acoustix.plotting.maps import _pyplot


def plot_navigation(arrays: dict, run_dir: Path, *, suffix: str = "", bounds=None, water_depth_m: float | None = None,
                    beacon_depth_m: float | None = None, run: int = 0) -> list[str]:
    """Write ``nav_plan``, ``nav_depth``, ``nav_error`` and ``nav_nees`` PNGs for one sweep point.

    Args:
        arrays: the navigate job's arrays (``truth_m``, ``filter_m``, ``dead_reckoning_m``
            [n_runs, n_pings, 3], ``covariance_m2`` [n_runs, n_pings, 3, 3], ``nees``, ``time_s``).
        bounds: (lo, hi) of the Monte-Carlo mean NEES.
        run: which Monte-Carlo run the track figures show.
    Returns:
        the written paths.
    """
    plt = _pyplot()
    run_dir = Path(run_dir)
    t = arrays["time_s"][run] / 60.0
    tru, est, dr = arrays["truth_m"][run], arrays["filter_m"][run], arrays["dead_reckoning_m"][run]
    cov = arrays["covariance_m2"][run]
    out = []

    fig, ax = plt.subplots(figsize=(6.5, 6))
    ax.plot(tru[:, 0], tru[:, 1], "k-", lw=1.2, label="truth")
    ax.plot(dr[:, 0], dr[:, 1], "-", color="tab:orange", lw=1, label="dead reckoning")
    ax.plot(est[:, 0], est[:, 1], "--", color="tab:blue", lw=1, label="filter")
    ax.plot([0], [0], "r*", ms=14, label="beacon" + (f" ({beacon_depth_m:g} m deep)" if beacon_depth_m is not None else ""))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"plan view (run {run})")
    out.append(_save(fig, run_dir / f"nav_plan{suffix}.png", plt))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, tru[:, 2], "k-", lw=1.2, label="truth")
    ax.plot(t, dr[:, 2], "-", color="tab:orange", lw=1, label="dead reckoning")
    ax.plot(t, est[:, 2], "--", color="tab:blue", lw=1, label="filter")
    if water_depth_m is not None:
        ax.axhline(water_depth_m, color="saddlebrown", lw=1)
    ax.invert_yaxis()
    ax.set_xlabel("time (min)")
    ax.set_ylabel("depth (m)")
    ax.legend(loc="best", fontsize=8)
    out.append(_save(fig, run_dir / f"nav_depth{suffix}.png", plt))

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, ("x", "y", "depth"))):
        e = est[:, i] - tru[:, i]
        s = 3.0 * np.sqrt(np.maximum(cov[:, i, i], 0.0))
        ax.fill_between(t, -s, s, color="tab:blue", alpha=0.2, label="+-3 sigma")
        ax.plot(t, e, color="tab:blue", lw=0.8, label="filter error")
        ax.set_ylabel(f"{name} error (m)")
        lim = np.nanpercentile(np.abs(np.concatenate([e, s])), 99) * 1.3 + 1e-6
        ax.set_ylim(-lim, lim)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time (min)")
    out.append(_save(fig, run_dir / f"nav_error{suffix}.png", plt))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    tt = arrays["time_s"][0] / 60.0
    ax.semilogy(tt, np.mean(arrays["nees"], axis=0), lw=0.8, label=f"Monte-Carlo mean NEES ({arrays['nees'].shape[0]} runs)")
    ax.axhline(3.0, color="k", lw=0.8, ls=":", label="expected (3)")
    if bounds is not None:
        for b in bounds:
            ax.axhline(b, color="tab:red", lw=0.8, ls="--")
    ax.set_xlabel("time (min)")
    ax.set_ylabel("NEES (3-D position)")
    ax.legend(loc="best", fontsize=8)
    out.append(_save(fig, run_dir / f"nav_nees{suffix}.png", plt))
    return out


def _save(fig, path: Path, plt) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)

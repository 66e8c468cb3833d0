"""Ray plots: trajectories in range-depth with surface, bottom and source (thesis figs. 2.1, 6.2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["RAY_COLOURS", "draw_ray", "plot_rays", "ray_class"]


#: colour of each class of ray (as arlpy and Bellhop's plotray draw them)
RAY_COLOURS = {"no reflection": "k", "surface only": "tab:blue", "bottom only": "tab:brown", "surface and bottom": "tab:purple"}


def ray_class(n_surface: int, n_bottom: int) -> str:
    """A ray's class from its reflection counts (a key of :data:`RAY_COLOURS`)."""
    if n_surface == n_bottom == 0:
        return "no reflection"
    return "surface only" if n_bottom == 0 else "bottom only" if n_surface == 0 else "surface and bottom"


def draw_ray(ax, range_m, depth_m, n_surface: int, n_bottom: int, drawn: set) -> None:
    """One ray in its class's colour; the first ray of each class (not yet in ``drawn``) gets the
    legend entry, so a legend has one entry per class however many rays it has."""
    kind = ray_class(n_surface, n_bottom)
    ax.plot(range_m, depth_m, lw=0.6, color=RAY_COLOURS[kind], label=None if kind in drawn else f"rays: {kind}")
    drawn.add(kind)


def plot_rays(trajectories, env, source_depth_m: float, max_range_m: float, path: Path, *, title: str = "") -> str:
    """Draw ``trajectories`` ([n_rays, n_steps+1] RayState) coloured by their reflections (a legend
    names each colour), with surface, bottom and source; write a PNG. Ranges and depths in m."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = np.asarray(trajectories.range_m)
    z = np.asarray(trajectories.depth_m)
    ns = np.asarray(trajectories.n_surface)[:, -1]
    nb = np.asarray(trajectories.n_bottom)[:, -1]
    fig, ax = plt.subplots(figsize=(9, 4.5))
    drawn: set = set()
    for i in range(r.shape[0]):
        draw_ray(ax, r[i], z[i], ns[i], nb[i], drawn)
    br = np.asarray(env.bathymetry.range_m)
    bd = np.asarray(env.bathymetry.depth_m)
    xs = np.concatenate([[0.0], br[(br > 0) & (br < max_range_m)], [max_range_m]])
    ys = np.interp(xs, br, bd)
    ax.fill_between(xs, ys, ys.max() * 1.05, color="peru", alpha=0.5, label="bottom")
    ax.axhline(0.0, color="tab:cyan", lw=2, label="surface")
    ax.plot([0.0], [source_depth_m], "r*", ms=12, label="source")
    ax.set_xlim(0, max_range_m)
    ax.set_ylim(ys.max() * 1.05, -0.02 * ys.max())
    ax.set_xlabel("range (m)")
    ax.set_ylabel("depth (m)")
    ax.set_title(title or "rays")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return str(path)

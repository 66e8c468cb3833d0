"""Arrival and ray plots for arlpy users: each returns its matplotlib Axes (``ax=None`` makes a figure)."""

from __future__ import annotations

import numpy as np


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(8, 4))
    return ax


def plot_arrivals(table, *, ax=None, db: bool = False, color: str = "tab:blue"):
    """Stem plot of arrival amplitude against delay (rows of an
    :func:`acoustix.arrivals_table.arrivals_table`, usually one receiver's). ``db``: 20 log10 |A|."""
    ax = _axes(ax)
    t = np.asarray(table["time_of_arrival_s"], float)
    a = np.abs(np.asarray(table["arrival_amplitude"]))
    y = 20 * np.log10(np.maximum(a, 1e-300)) if db else a
    base = (np.min(y) - 10.0) if (db and y.size) else 0.0
    ax.vlines(t, base, y, color=color)
    ax.plot(t, y, "o", color=color, ms=3)
    ax.set_xlabel("arrival time (s)")
    ax.set_ylabel("amplitude (dB re 1 m)" if db else "|amplitude| (re pressure at 1 m)")
    return ax


def plot_ray_paths(rays, *, ax=None, env=None, invert_colors: bool = False):
    """Ray paths (a list from :func:`acoustix.io.bellhop_out.read_ray`, or of (r, z) pairs) coloured by
    bounces like arlpy: black direct, blue surface only, brown bottom only, purple both
    (:data:`acoustix.plotting.rays.RAY_COLOURS`), with a legend entry per class."""
    from acoustix.plotting.rays import draw_ray

    ax = _axes(ax)
    r_max = 0.0
    drawn: set = set()
    for ray in rays:
        if isinstance(ray, dict):
            r, z, nt, nb = ray["range_m"], ray["depth_m"], ray.get("n_top", 0), ray.get("n_bottom", 0)
        else:
            (r, z), nt, nb = ray, 0, 0
        draw_ray(ax, r, z, nt, nb, drawn)
        r_max = max(r_max, float(np.max(r)) if len(r) else 0.0)
    if env is not None:
        br, bd = np.asarray(env.bathymetry.range_m, float), np.asarray(env.bathymetry.depth_m, float)
        xs = np.concatenate([[0.0], br[(br > 0) & (br < r_max)], [r_max]])
        ax.plot(xs, np.interp(xs, br, bd), color="peru", lw=2, label="bottom")
    if not ax.yaxis_inverted():
        ax.invert_yaxis()
    ax.set_xlabel("range (m)")
    ax.set_ylabel("depth (m)")
    if drawn:
        ax.legend(loc="lower right", fontsize=8)
    return ax

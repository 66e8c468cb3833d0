"""Transmission-loss images (range x depth), as Bellhop's ``plotshd`` draws them."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_tl(field, *, env=None, ax=None, path: Path | None = None, title: str = "", tl_range_db: tuple | None = None,
            cmap: str = "jet_r"):
    """Draw a :class:`~acoustix.tl.PressureField` (or anything with ``tl_db`` [n_z, n_r], ``depths_m``,
    ``ranges_m``) as a TL image; returns the matplotlib Axes. ``env``: draw its bottom. ``path``: also
    save a PNG. ``tl_range_db``: colour limits (default: the median TL +- 25 dB, rounded to 10 dB, as
    the toolbox does)."""
    import matplotlib

    if ax is None and path is not None:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tl = np.asarray(field.tl_db, float)
    r = np.asarray(field.ranges_m, float)
    z = np.asarray(field.depths_m, float)
    if tl_range_db is None:
        fin = tl[np.isfinite(tl)]
        med = 10.0 * round(float(np.median(fin)) / 10.0) if fin.size else 60.0
        tl_range_db = (med - 25.0, med + 25.0)
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(9, 4.5))
    km = r.max() > 5000.0
    x = r / 1000.0 if km else r
    img = np.where(np.isfinite(tl), tl, np.nan)
    mesh = ax.pcolormesh(x, z, img, shading="nearest", cmap=matplotlib.colormaps[cmap].with_extremes(bad="white"),
                         vmin=tl_range_db[0], vmax=tl_range_db[1])
    ax.figure.colorbar(mesh, ax=ax, label="TL (dB)")
    if env is not None:
        br = np.asarray(env.bathymetry.range_m, float)
        bd = np.asarray(env.bathymetry.depth_m, float)
        xs = np.concatenate([[r.min()], br[(br > r.min()) & (br < r.max())], [r.max()]])
        ys = np.interp(xs, br, bd)
        ax.fill_between(xs / 1000.0 if km else xs, ys, max(ys.max(), z.max()) * 1.02, color="peru", alpha=0.6)
    ax.set_ylim(max(z.max(), 0.0), min(z.min(), 0.0))
    ax.set_xlabel("range (km)" if km else "range (m)")
    ax.set_ylabel("depth (m)")
    ax.set_title(title or "transmission loss")
    if path is not None:
        ax.figure.tight_layout()
        ax.figure.savefig(path, dpi=120)
        if own:
            plt.close(ax.figure)
    return ax

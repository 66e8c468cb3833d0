"""Figures of localisation results: error histograms (thesis figs. 7.3, 7.4), error maps, comparisons."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from acoustix.plotting.maps import _pyplot


# Layout is fixed by hand (no tight_layout: it measures every tick label of every panel, which cost
# more than the rest of a six-panel figure), histograms are one stairs artist per panel rather than a
# hundred bar patches, and maps are one image per panel.
_DPI = 100


def _few_ticks(ax, n: int = 4):
    """At most ``n`` labelled ticks per axis, small labels (tick objects dominate drawing time)."""
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(n))
    ax.yaxis.set_major_locator(MaxNLocator(n))
    ax.tick_params(labelsize=7)


def plot_error_histograms(panels: list[tuple[str, dict]], name: str, path: Path, *, bins: int = 100):
    """Histograms of e_r and e_z (true - estimated, solved fixes only), 100 bins like the thesis's
    figs. 7.3 and 7.4: one row per (label, arrays) panel, e.g. per Table 7.1 row."""
    plt = _pyplot()
    n = len(panels)
    height = 2.0 * n + 0.8
    fig, axes = plt.subplots(n, 2, figsize=(9, height), squeeze=False)
    for row, (label, arrays) in enumerate(panels):
        ok = arrays[f"{name}_converged"].astype(bool)
        e_r = (arrays["true_range_m"] - arrays[f"{name}_range_m"])[ok]
        e_z = (arrays["true_depth_m"] - arrays[f"{name}_depth_m"])[ok]
        for ax, e, what in ((axes[row][0], e_r, "e_r (m)"), (axes[row][1], e_z, "e_z (m)")):
            if len(e):
                counts, edges = np.histogram(e, bins=bins)
                ax.stairs(counts, edges, fill=True, color="tab:blue")
                ax.set_title(f"{label}\n{what}: mean {e.mean():.3g}, std {e.std():.3g}", fontsize=7)
            else:
                ax.text(0.5, 0.5, "no solved fixes", ha="center", va="center", transform=ax.transAxes)
                ax.set_title(label, fontsize=7)
            ax.set_ylabel("fixes", fontsize=7)
            _few_ticks(ax)
            if row == n - 1:
                ax.set_xlabel(what, fontsize=8)
    fig.suptitle(f"{name} localiser: error histograms (e = true - estimated)", fontsize=10)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.5 / height, top=1.0 - 0.75 / height, hspace=0.75, wspace=0.22)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def plot_error_map(ranges_m, depths_m, panels: list[tuple[str, dict]], name: str, path: Path):
    """|e| over the receiver box (log colour scale), failed fixes in grey; one panel per (label,
    arrays). Arrays are depth-major over the ``ranges_m`` x ``depths_m`` grid."""
    plt = _pyplot()
    from matplotlib.colors import LogNorm
    from matplotlib.ticker import FormatStrFormatter, LogLocator, NullLocator

    ranges_m, depths_m = np.asarray(ranges_m, float), np.asarray(depths_m, float)
    n_r, n_z = len(ranges_m), len(depths_m)
    # cell edges of the uniform grid, so every receiver is the centre of its pixel
    dr = (ranges_m[-1] - ranges_m[0]) / max(n_r - 1, 1) if n_r > 1 else 1.0
    dz = (depths_m[-1] - depths_m[0]) / max(n_z - 1, 1) if n_z > 1 else 1.0
    extent = (ranges_m[0] - dr / 2, ranges_m[-1] + dr / 2, depths_m[-1] + dz / 2, depths_m[0] - dz / 2)
    n_col = min(3, len(panels))
    n_row = -(-len(panels) // n_col)
    height = 2.9 * n_row + 0.5
    fig, axes = plt.subplots(n_row, n_col, figsize=(4.6 * n_col, height), squeeze=False)
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.6")
    for k, (label, arrays) in enumerate(panels):
        ax = axes[k // n_col][k % n_col]
        ok = arrays[f"{name}_converged"].astype(bool)
        err = np.hypot(arrays["true_range_m"] - arrays[f"{name}_range_m"], arrays["true_depth_m"] - arrays[f"{name}_depth_m"])
        err = np.where(ok, np.maximum(err, 1e-9), np.nan).reshape(n_z, n_r)
        finite = err[np.isfinite(err)]
        norm = LogNorm(vmin=max(finite.min(), 1e-9), vmax=max(finite.max(), finite.min() * 10)) if finite.size else None
        im = ax.imshow(np.ma.masked_invalid(err), extent=extent, aspect="auto", cmap=cmap, norm=norm, interpolation="nearest")
        if finite.size:
            cb = fig.colorbar(im, ax=ax)
            cb.set_label("|error| (m)", fontsize=7)
            # decades only, labelled plainly (mathtext minor labels cost more than the image)
            cb.ax.yaxis.set_major_locator(LogLocator(numticks=4))
            cb.ax.yaxis.set_major_formatter(FormatStrFormatter("%.0e"))
            cb.ax.yaxis.set_minor_locator(NullLocator())
            cb.ax.tick_params(labelsize=7)
        ax.set_xlabel("range (m)", fontsize=8)
        ax.set_ylabel("depth (m)", fontsize=8)
        _few_ticks(ax)
        ax.set_title(f"{label}\n(grey: failed, {100 * (1 - ok.mean()):.1f} %)", fontsize=7)
    for k in range(len(panels), n_row * n_col):
        axes[k // n_col][k % n_col].axis("off")
    fig.suptitle(f"{name} localiser: |error| over the receiver box", fontsize=10)
    width = 4.6 * n_col
    fig.subplots_adjust(left=0.6 / width, right=1.0 - 0.1 / width, bottom=0.5 / height, top=1.0 - 0.65 / height, hspace=0.6, wspace=0.3)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def plot_scenario_comparison(summary: dict, path: Path):
    """RMSE (log), failure % and RMSE/CRLB of each localiser at every sweep point."""
    plt = _pyplot()
    pts = summary["points"]
    labels = [", ".join(f"{k.split('.')[-1]}={v}" for k, v in p["parameters"].items()) for p in pts]
    x = np.arange(len(pts))
    fig, axes = plt.subplots(3, 1, figsize=(max(6, 0.7 * len(pts)), 8), sharex=True)
    for j, name in enumerate(("gradient", "exhaustive")):
        rmse = [p.get(name, {}).get("rmse_m") for p in pts]
        fail = [p.get(name, {}).get("fail_pct") for p in pts]
        off = (j - 0.5) * 0.38
        axes[0].bar(x + off, [v if v is not None else 0 for v in rmse], width=0.38, label=name)
        axes[1].bar(x + off, [v if v is not None else 0 for v in fail], width=0.38, label=name)
    ratio = [p.get("gradient", {}).get("rmse_over_crlb") for p in pts]
    axes[2].bar(x, [v if v is not None else 0 for v in ratio], width=0.5, color="tab:blue")
    axes[2].axhline(1.0, color="k", lw=0.8)
    axes[0].set_yscale("log")
    axes[0].set_ylabel("RMSE (m)")
    axes[1].set_ylabel("failures (%)")
    axes[2].set_ylabel("gradient RMSE / CRLB")
    axes[0].legend(fontsize=8)
    axes[2].set_xticks(x, labels, rotation=60, ha="right", fontsize=7)
    fig.subplots_adjust(left=0.12, right=0.98, top=0.97, bottom=0.28, hspace=0.15)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path

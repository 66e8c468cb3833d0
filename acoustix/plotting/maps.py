"""Maps over a receiver box."""

from __future__ import annotations

from pathlib import Path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def path_name(n_surface: int, n_bottom: int, nth: int = 0) -> str:
    """A path type's name from its reflection counts: 'direct', '1 surface', '2 bottom', '1 surface +
    1 bottom' (with ', 2nd' for the later of two paths with the same counts, e.g. SB and BS)."""
    if n_surface == n_bottom == 0:
        name = "direct"
    else:
        name = " + ".join(f"{n} {what}" for n, what in ((n_surface, "surface"), (n_bottom, "bottom")) if n)
    return name + ("" if nth == 0 else f", {nth + 1}{'nd' if nth == 1 else 'rd' if nth == 2 else 'th'}")


def path_types(delay_s, n_surface, n_bottom):
    """Group eigenrays by path type rather than by arrival rank (ranks swap across a receiver box).

    Args:
        delay_s, n_surface, n_bottom [n_receivers, n_paths] (NaN/inf delays are missing paths).
    Returns:
        list of (name, delay_s [n_receivers] with NaN where the receiver lacks that path), ordered by
        how many receivers have the path, then by mean delay.
    """
    import numpy as np

    delay_s = np.asarray(delay_s, float)
    n_rec, n_paths = delay_s.shape
    ok = np.isfinite(delay_s)
    d = np.where(ok, delay_s, np.inf)
    order = np.argsort(d, axis=1, kind="stable")
    take = lambda a: np.take_along_axis(np.asarray(a), order, axis=1)  # noqa: E731
    d, ok, ns, nb = take(d), take(ok), take(n_surface).astype(int), take(n_bottom).astype(int)
    groups: dict[tuple[int, int, int], np.ndarray] = {}
    for i in range(n_rec):
        seen: dict[tuple[int, int], int] = {}
        for k in range(n_paths):
            if not ok[i, k]:
                continue
            sig = (int(ns[i, k]), int(nb[i, k]))
            nth = seen.get(sig, 0)
            seen[sig] = nth + 1
            groups.setdefault((*sig, nth), np.full(n_rec, np.nan))[i] = d[i, k]
    rank = sorted(groups.items(), key=lambda kv: (-int(np.isfinite(kv[1]).sum()), float(np.nanmean(kv[1]))))
    return [(path_name(*key), values) for key, values in rank]


def plot_path_delay_maps(ranges_m, depths_m, delay_s, n_surface, n_bottom, path: Path, *, title: str = "", max_panels: int = 5):
    """One panel per path type (direct, surface, bottom, ...; :func:`path_types`): its delay (ms)
    over the (range, depth) grid, blank where a receiver has no such path.

    Args:
        ranges_m [n_r], depths_m [n_z]: the grid axes; delay_s, n_surface, n_bottom [n_z * n_r, n_paths]
        in depth-major receiver order (NaN delays: missing paths).
    """
    plt = _pyplot()
    n_r, n_z = len(ranges_m), len(depths_m)
    types = path_types(delay_s, n_surface, n_bottom)[:max_panels]
    n_panels = max(len(types), 1)
    fig, axes = plt.subplots(1, n_panels, figsize=(3.2 * n_panels, 3.2), sharey=True, squeeze=False)
    for k, ax in enumerate(axes[0]):
        ax.set_xlabel("range (m)")
        if k == 0:
            ax.set_ylabel("depth (m)")
        if k >= len(types):
            ax.text(0.5, 0.5, "no eigenrays", ha="center", va="center", transform=ax.transAxes)
            continue
        name, values = types[k]
        grid = values.reshape(n_z, n_r) * 1e3
        im = ax.pcolormesh(ranges_m, depths_m, grid, shading="nearest", cmap="viridis")
        fig.colorbar(im, ax=ax, label="delay (ms)")
        ax.set_title(name)
    axes[0][0].invert_yaxis()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

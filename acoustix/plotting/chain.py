"""Figures of the demo's full chain: eigenrays, received signal, correlation with peaks, cost surface."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from acoustix.plotting.maps import _pyplot


def plot_eigenrays(trajectories: list[tuple[np.ndarray, np.ndarray, str]], source, receiver, water_depth_m, path: Path):
    """Eigenray paths ``[(range_m, depth_m, label), ...]`` with surface, bottom, source and receiver."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.6))
    labels = [label for _, _, label in trajectories]
    for (r, z, label), n in zip(trajectories, _nth(labels)):
        # two paths with the same reflection counts (SB and BS) get distinct entries
        ax.plot(r, z, lw=1.2, label=label if labels.count(label) == 1 else f"{label} ({n + 1})")
    ax.axhline(0.0, color="tab:blue", lw=0.8, label="surface")
    ax.axhline(water_depth_m, color="saddlebrown", lw=1.5, label="bottom")
    ax.plot(*source, "k^", ms=8, label="transmitter")
    ax.plot(*receiver, "ro", ms=6, label="receiver")
    ax.set_ylim(water_depth_m * 1.05, -water_depth_m * 0.05)
    ax.set_xlabel("range (m)")
    ax.set_ylabel("depth (m)")
    ax.legend(fontsize=7, ncol=2, loc="lower right")
    ax.set_title("eigenrays (ray tracer)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _nth(labels: list[str]) -> list[int]:
    """For each label, how many times it occurred before."""
    seen: dict[str, int] = {}
    out = []
    for label in labels:
        out.append(seen.get(label, 0))
        seen[label] = out[-1] + 1
    return out


def plot_received(y, fs_hz: float, true_delays_s, path: Path):
    plt = _pyplot()
    t = np.arange(len(y)) / fs_hz
    fig, ax = plt.subplots(figsize=(7, 2.8))
    ax.plot(t * 1e3, y, lw=0.4)
    for d in true_delays_s:
        ax.axvline(d * 1e3, color="tab:red", lw=0.6, ls="--")
    ax.set_xlabel("time since emission (ms)")
    ax.set_ylabel("pressure (arb. units)")
    ax.set_title(f"received signal at {fs_hz:,.0f} Hz (dashed: true arrivals)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_correlation(detector, fs_hz: float, peaks_s, true_delays_s, path: Path):
    plt = _pyplot()
    t = np.arange(len(detector)) / fs_hz
    fig, ax = plt.subplots(figsize=(7, 2.8))
    ax.plot(t * 1e3, detector, lw=0.5)
    idx = np.clip(np.round(np.asarray(peaks_s) * fs_hz).astype(int), 0, len(detector) - 1)
    ax.plot(np.asarray(peaks_s) * 1e3, detector[idx], "rv", ms=6, label="detected peaks")
    for d in true_delays_s:
        ax.axvline(d * 1e3, color="k", lw=0.5, ls=":")
    ax.set_xlabel("lag (ms)")
    ax.set_ylabel("|matched filter| (arb. units)")
    ax.legend(fontsize=7)
    ax.set_title("correlation with the detected peaks (dotted: true delays)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_cost_surface(ranges_m, depths_m, mismatch_s, truth, estimates: dict, path: Path):
    """The localiser's objective over the box (log colour scale spanning its whole range, so neither
    the minimum nor the far field saturates), with truth and estimates. mismatch_s [n_z, n_r] (s)."""
    plt = _pyplot()
    from matplotlib.colors import LogNorm

    fig, ax = plt.subplots(figsize=(7, 3.6))
    m = np.asarray(mismatch_s, float) * 1e3
    positive = m[m > 0]
    floor = positive.min() if positive.size else 1e-9
    m = np.maximum(m, floor)  # an exact zero (the truth on a grid node) would be off a log scale
    im = ax.pcolormesh(ranges_m, depths_m, m, norm=LogNorm(vmin=floor, vmax=max(m.max(), floor * 10)), cmap="viridis", shading="nearest")
    fig.colorbar(im, ax=ax, label="delay mismatch (ms)")
    ax.plot(*truth, "o", mfc="none", mec="cyan", ms=12, mew=2, label="truth")
    markers = {"gradient": ("x", "lime"), "exhaustive": ("+", "white")}
    for name, pos in estimates.items():
        if pos is not None:
            mk, col = markers.get(name, ("*", "w"))
            ax.plot(*pos, mk, color=col, ms=10, mew=2, label=name)
    ax.invert_yaxis()
    ax.set_xlabel("range (m)")
    ax.set_ylabel("depth (m)")
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title("cost surface: sum of |observed - nearest predicted delay|", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

"""Figures a reviewer accepts: one legend entry per class of ray, a label (with units) on every
colour bar and value axis of the self-calibration figures."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture
def kept_figures(monkeypatch):
    """Figures the plotting functions would close stay open for inspection."""
    plt.close("all")
    monkeypatch.setattr(plt, "close", lambda *a, **k: None)
    yield lambda: [plt.figure(n) for n in plt.get_fignums()]
    monkeypatch.undo()
    plt.close("all")


def test_ray_paths_legend_has_one_entry_per_class():
    from acoustix.plotting.arrivals import plot_ray_paths
    from acoustix.plotting.rays import RAY_COLOURS, ray_class

    r = np.linspace(0.0, 100.0, 5)
    rays = [{"range_m": r, "depth_m": r * 0.1 + k, "n_top": nt, "n_bottom": nb}
            for k, (nt, nb) in enumerate([(0, 0), (1, 0), (1, 0), (0, 2), (2, 1), (0, 0)])]
    ax = plot_ray_paths(rays)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert sorted(labels) == sorted(f"rays: {k}" for k in RAY_COLOURS)
    assert [ray_class(*c) for c in [(0, 0), (3, 0), (0, 1), (1, 1)]] == list(RAY_COLOURS)
    assert ax.get_xlabel() == "range (m)" and ax.get_ylabel() == "depth (m)"
    plt.close("all")


def test_self_calibration_figures_label_every_scale(tmp_path, kept_figures):
    from acoustix.plotting.calibration import plot_bias_maps, plot_error_vs_pings

    rng = np.random.default_rng(0)
    n = 12  # 3 depths x 4 ranges
    truth = {"sound_speed": 1500.0, "water_depth": 100.0}
    arrays = {"true_range_m": rng.uniform(50, 150, n), "true_depth_m": rng.uniform(10, 90, n),
              "nominal_range_m": rng.uniform(50, 150, n), "nominal_depth_m": rng.uniform(10, 90, n),
              "joint_range_m": rng.uniform(50, 150, n), "joint_depth_m": rng.uniform(10, 90, n),
              "crlb_joint_m": rng.uniform(0.1, 1.0, n),
              "joint_environment": np.stack([1500 + rng.normal(size=n), 100 + rng.normal(size=n)], axis=1)}
    plot_bias_maps(np.arange(4.0) * 10 + 50, np.arange(3.0) * 20 + 10, arrays, list(truth), truth, tmp_path / "b.png")
    env = {k: {"rmse": 1.0, "mean_std": 0.9, "crlb_std": 0.8} for k in truth}
    tracks = [{"n_pings": p, "environment": env, "position_rmse_m": 1.0 / p, "position_crlb_m": 0.9 / p} for p in (1, 4, 16)]
    plot_error_vs_pings(tracks, list(truth), tmp_path / "e.png")
    bias, pings = kept_figures()
    bars = [a for a in bias.axes if hasattr(a, "_colorbar")]
    assert len(bars) == 5 and all(a.get_ylabel() for a in bars), [a.get_ylabel() for a in bars]
    assert "(m/s)" in bars[3].get_ylabel() and "(m)" in bars[0].get_ylabel()
    assert [a.get_xlabel() for a in pings.axes] == ["pings N"] * 3
    assert all(a.get_ylabel().endswith("(m/s)") or a.get_ylabel().endswith("(m)") for a in pings.axes), [a.get_ylabel() for a in pings.axes]


def test_refracting_profile_figure_labels_axes_and_terms(tmp_path, kept_figures):
    from acoustix.plotting.calibration import plot_profile_estimates

    z = np.array([0.0, 120.0])
    basis = np.stack([np.ones(2), z - 60.0])
    est = np.array([[4.1, 0.051], [3.9, 0.049], [np.nan, np.nan]])
    plot_profile_estimates(z, np.array([1500.0, 1488.0]), basis, np.array([4.0, 0.05]), est, np.full((3, 2), 0.5), tmp_path / "p.png",
                           names=["ssp_offset", "ssp_gradient"])
    (fig,) = kept_figures()
    prof, err = fig.axes
    assert prof.get_xlabel() == "sound speed (m/s)" and prof.get_ylabel() == "depth (m)"
    assert prof.get_ylim()[0] > prof.get_ylim()[1]  # depth grows downward
    assert [t.get_text() for t in err.get_legend().get_texts()] == ["ssp_offset", "ssp_gradient"]
    # the truth curve is the nominal plus the true terms
    truth = [ln for ln in prof.get_lines() if ln.get_label() == "truth"][0]
    np.testing.assert_allclose(truth.get_xdata()[[0, -1]], [1500.0 + 4.0 - 3.0, 1488.0 + 4.0 + 3.0])

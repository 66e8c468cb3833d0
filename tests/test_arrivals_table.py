"""Arrivals table, impulse response and the arlpy-style plots."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from acoustix.arrivals_table import arrivals_table, impulse_response, to_dataframe
from acoustix.io.bellhop_out import write_arr_ascii
from acoustix.plotting.arrivals import plot_arrivals, plot_ray_paths
from acoustix.plotting.tl import plot_tl

ARR = [dict(delay_s=0.1000, amplitude=0.01, phase_rad=0.0, launch_angle_deg=-2.0, arrival_angle_deg=2.0, n_surface=0, n_bottom=0),
       dict(delay_s=0.1010, amplitude=0.005, phase_rad=np.pi, launch_angle_deg=-8.0, arrival_angle_deg=8.0, n_surface=1, n_bottom=0),
       dict(delay_s=0.10225, amplitude=0.002, phase_rad=np.pi / 2, launch_angle_deg=9.0, arrival_angle_deg=-9.0, n_surface=0, n_bottom=1)]


def test_table_from_an_arr_file_and_impulse_response(tmp_path):
    recs = [dict(depth_m=20.0, range_m=150.0, arrivals=ARR), dict(depth_m=20.0, range_m=300.0, arrivals=ARR[:1])]
    write_arr_ascii(tmp_path / "x.arr", 1000.0, [65.0], [20.0], [150.0, 300.0], [recs])
    t = arrivals_table(tmp_path / "x.arr")
    assert len(t) == 4 and set(t.rx_range_ndx) == {0, 1} and t.tx_depth_m[0] == 65.0
    one = t[t.rx_range_ndx == 0]
    np.testing.assert_allclose(one.arrival_amplitude, [0.01, -0.005, 0.002j], atol=1e-9)
    ir = impulse_response(one, fs=4000.0)
    # first arrival at sample 0, then 1 ms (4 samples) and 2.25 ms (9 samples) later
    assert ir.shape == (10,)
    np.testing.assert_allclose(ir[[0, 4, 9]], [0.01, -0.005, 0.002j], atol=1e-9)
    assert np.count_nonzero(ir) == 3
    ir_abs = impulse_response(ARR, fs=1000.0, abs_time=True)
    assert ir_abs.shape == (103,) and abs(ir_abs[100] - 0.01) < 1e-12


def test_dataframe_and_plots_return_axes():
    t = arrivals_table([dict(depth_m=20.0, range_m=150.0, arrivals=ARR)], source_depth_m=65.0)
    ax = plot_arrivals(t, db=True)
    assert len(ax.lines) == 1 and ax.get_xlabel() == "arrival time (s)"
    ax = plot_ray_paths([dict(range_m=np.array([0.0, 100.0]), depth_m=np.array([65.0, 100.0]), n_top=0, n_bottom=1)])
    assert ax.yaxis_inverted() and ax.lines[0].get_color() == "tab:brown"

    class Field:
        tl_db = np.array([[40.0, 50.0], [45.0, np.inf]])
        depths_m = np.array([10.0, 20.0])
        ranges_m = np.array([100.0, 200.0])

    assert plot_tl(Field()).get_ylabel() == "depth (m)"
    pd = pytest.importorskip("pandas", reason="pandas is optional (acoustix[arlpy])")
    df = to_dataframe(t)
    assert isinstance(df, pd.DataFrame) and list(df.surface_bounces) == [0, 1, 0]

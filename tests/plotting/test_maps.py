"""delays.png groups eigenrays by path type, not by arrival rank (ranks swap across a box)."""

from __future__ import annotations

import numpy as np

from acoustix.plotting.maps import path_name, path_types


def test_path_types_follow_the_path_not_the_rank():
    # receiver 0: direct, surface, bottom; receiver 1: the bottom bounce arrives before the surface one;
    # receiver 2 lacks the bottom path (NaN) and has SB and BS (same counts) instead
    delay = np.array([[0.10, 0.20, 0.30, np.nan], [0.10, 0.25, 0.15, np.nan], [0.11, 0.21, 0.40, 0.45]])
    n_s = np.array([[0, 1, 0, 0], [0, 1, 0, 0], [0, 1, 1, 1]])
    n_b = np.array([[0, 0, 1, 0], [0, 0, 1, 0], [0, 0, 1, 1]])
    types = dict(path_types(delay, n_s, n_b))
    assert list(types)[:3] == ["direct", "1 surface", "1 bottom"]
    np.testing.assert_array_equal(types["direct"], [0.10, 0.10, 0.11])
    np.testing.assert_array_equal(types["1 surface"], [0.20, 0.25, 0.21])
    np.testing.assert_array_equal(types["1 bottom"], [0.30, 0.15, np.nan])
    np.testing.assert_array_equal(types["1 surface + 1 bottom"], [np.nan, np.nan, 0.40])
    np.testing.assert_array_equal(types["1 surface + 1 bottom, 2nd"], [np.nan, np.nan, 0.45])


def test_path_names():
    assert path_name(0, 0) == "direct"
    assert path_name(2, 1) == "2 surface + 1 bottom"
    assert path_name(0, 3, 2) == "3 bottom, 3rd"

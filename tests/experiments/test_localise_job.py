"""Job ``localise`` through the runner on a small box: Table 7.1 columns, thesis rows, scenarios."""

from __future__ import annotations

import json

import numpy as np

from acoustix.experiments.config import config_from_mapping
from acoustix.experiments.jobs.localise import observations
from acoustix.experiments.runner import run_experiment


def small(**extra):
    data = {
        "name": "loc-test", "job": "localise",
        "receivers": {"ranges_m": {"start": 60.0, "stop": 180.0, "step": 40.0}, "depths_m": [20.0, 55.0, 80.0]},
        "localise": {"exhaustive_ray_amount": 100, "pad_rays_to": 100},
        "run": {"chunk_size": 8},
    }
    for k, v in extra.items():
        data.setdefault(k, {}).update(v) if isinstance(v, dict) else data.__setitem__(k, v)
    return config_from_mapping(data)


def test_table_columns_and_thesis_rows(tmp_path):
    cfg = small(sweep={"localise.exhaustive_ds_m": [10.0, 1.0]})
    res = run_experiment(cfg, out=tmp_path / "run", progress=False, log=lambda m: None)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    pts = summary["result"]["points"]
    assert len(pts) == 2
    for p in pts:
        g = p["gradient"]
        assert g["n_fixes"] == 12 and g["fail_pct"] == 0.0
        assert g["mean_abs_e_r_m"] < 1e-3 and g["mean_abs_e_z_m"] < 1e-3
        assert {"fail_pct", "max_r_solved_m", "max_z_solved_m", "mean_e_r_m", "mean_e_z_m", "max_abs_e_r_m",
                "max_abs_e_z_m", "mean_time_per_fix_s"} <= set(p["exhaustive"])
        assert p["thesis_table_7_1"]["fail_pct"] in (55.0, 21.0)
    ex = pts[1]["exhaustive"]  # ds = 1 m, 100 rays
    assert ex["fail_pct"] < 100 and ex["max_abs_e_r_m"] < 5 and ex["max_abs_e_z_m"] < 5
    assert "exhaustive" in res.report and "thesis" in res.report
    for name in ("hist_gradient.png", "errmap_exhaustive.png", "hist_exhaustive.png", "comparison.png", "results.csv"):
        assert (tmp_path / "run" / name).is_file(), name


def test_scenarios_perturb_as_documented():
    idx = np.arange(9)
    base, m0, _, true = observations(small(), idx)
    np.testing.assert_allclose(base[:, :5], np.sort(true, axis=1))
    assert not m0[:, 5].any()
    d, m, pm, _ = observations(small(localise={"scenario": "drop_path"}), idx)
    assert (m.sum(1) == 4).all() and (pm.sum(1) == 4).all()
    d, m, _, _ = observations(small(localise={"scenario": "spurious_peak"}), idx)
    assert (m.sum(1) == 6).all()
    d, m, _, _ = observations(small(localise={"scenario": "noise_10us"}), idx)
    assert 3e-6 < np.std(d[:, :5] - base[:, :5]) < 3e-5
    d, m, _, _ = observations(small(localise={"unsynchronised": True}), idx)
    off = d[:, :5] - base[:, :5]
    np.testing.assert_allclose(off, off[:, :1].repeat(5, 1), atol=1e-12)
    again, _, _, _ = observations(small(localise={"unsynchronised": True}), idx)
    np.testing.assert_array_equal(d, again)  # seeded per receiver: a resumed run draws the same


def test_unsynchronised_both_localisers(tmp_path):
    cfg = small(localise={"unsynchronised": True})
    run_experiment(cfg, out=tmp_path / "run", progress=False, log=lambda m: None)
    p = json.loads((tmp_path / "run" / "summary.json").read_text())["result"]["points"][0]
    assert p["gradient"]["fail_pct"] == 0.0 and p["gradient"]["mean_abs_e_r_m"] < 1e-3
    ex = p["exhaustive"]
    assert ex["n_fixes"] == 12
    # 100 rays at ds = 1 m: the synchronised search's resolution is a few metres, so is this one's
    assert ex["fail_pct"] < 50 and ex["max_abs_e_r_m"] < 6 and ex["max_abs_e_z_m"] < 6

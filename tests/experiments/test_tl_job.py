"""The ``tl`` job: a sweep over source depth on the thesis water, the 65 m point against Bellhop's field."""

from __future__ import annotations

import numpy as np
import pytest

from acoustix.experiments.config import load_config
from acoustix.experiments.runner import run_experiment
from tests.conftest import reference_dir

TOML = """
name = "tl-test"
job = "tl"
[receivers]
ranges_m = {start = 50.0, stop = 200.0, step = 30.0}
depths_m = {start = 10.0, stop = 90.0, step = 20.0}
[run]
chunk_size = 16
[output]
figures = false
[sweep]
"source.depth_m" = [65.0, 40.0]
"""


def test_tl_job_sweeps_and_matches_bellhop(tmp_path):
    ref_path = reference_dir() / "bellhop" / "tl" / "tl_thesis_C.npz"
    if not ref_path.exists():
        pytest.skip(f"Bellhop TL reference not found at {ref_path}")
    (tmp_path / "tl.toml").write_text(TOML)
    cfg = load_config(tmp_path / "tl.toml")
    res = run_experiment(cfg, out=tmp_path / "run", progress=False, log=lambda m: None)
    lines = (res.run_dir / "results.csv").read_text().splitlines()
    header = lines[0].split(",")
    rows = [dict(zip(header, ln.split(","))) for ln in lines[1:]]
    assert len(rows) == 2 * 30
    ref = np.load(ref_path)
    err = []
    for row in rows:
        if float(row["source.depth_m"]) != 65.0:
            continue
        iz = int(np.argmin(np.abs(ref["receiver_depths_m"] - float(row["depth_m"]))))
        ir = int(np.argmin(np.abs(ref["receiver_ranges_m"] - float(row["range_m"]))))
        if ref["tl_db"][iz, ir] < 80 and float(row["range_m"]) > 100:
            err.append(abs(float(row["tl_db"]) - ref["tl_db"][iz, ir]))
    assert len(err) >= 10 and np.median(err) < 0.2, (len(err), np.median(err))
    tl40 = np.array([float(r["tl_db"]) for r in rows if float(r["source.depth_m"]) == 40.0])
    tl65 = np.array([float(r["tl_db"]) for r in rows if float(r["source.depth_m"]) == 65.0])
    assert np.all(np.isfinite(tl40)) and np.max(np.abs(tl40 - tl65)) > 1.0  # the sweep moved the source


SDOWN_TOML = """
name = "tl-sdown"
job = "tl"
[environment]
frequency_hz = 1000.0
[environment.ssp]
kind = "table"
depths_m = [0.0, 100.0]
speeds_m_s = [1520.0, 1490.0]
[source]
depth_m = 20.0
[receivers]
ranges_m = {start = 300.0, stop = 1900.0, step = 400.0}
depths_m = {start = 15.0, stop = 85.0, step = 20.0}
[run]
chunk_size = 32
[output]
figures = false
[sweep]
"tl.coherence" = ["incoherent", "coherent"]
"""


def test_tl_section_chooses_the_field_as_bellhops_run_types(tmp_path):
    """[tl] coherence = incoherent / coherent against Bellhop's I and C fields of the same water."""
    refs = {c: reference_dir() / "bellhop" / "tl" / f"tl_sdown_{c[0].upper()}.npz" for c in ("incoherent", "coherent")}
    if not all(p.exists() for p in refs.values()):
        pytest.skip("Bellhop TL reference not found")
    (tmp_path / "tl.toml").write_text(SDOWN_TOML)
    res = run_experiment(load_config(tmp_path / "tl.toml"), out=tmp_path / "run", progress=False, log=lambda m: None)
    lines = (res.run_dir / "results.csv").read_text().splitlines()
    header = lines[0].split(",")
    rows = [dict(zip(header, ln.split(","))) for ln in lines[1:]]
    assert len(rows) == 2 * 20
    tl = {}
    for coherence, path in refs.items():
        ref = np.load(path)
        err = []
        for row in (r for r in rows if r["tl.coherence"] == coherence):
            iz = int(np.argmin(np.abs(ref["receiver_depths_m"] - float(row["depth_m"]))))
            ir = int(np.argmin(np.abs(ref["receiver_ranges_m"] - float(row["range_m"]))))
            assert abs(ref["receiver_depths_m"][iz] - float(row["depth_m"])) < 1e-6
            if ref["tl_db"][iz, ir] < 80:
                err.append(abs(float(row["tl_db"]) - ref["tl_db"][iz, ir]))
        assert len(err) >= 15 and np.median(err) < 0.2 and np.max(err) < 3.0, (coherence, np.median(err), np.max(err))
        tl[coherence] = np.array([float(r["tl_db"]) for r in rows if r["tl.coherence"] == coherence])
    # the two fields differ (interference), so the setting reached the beam sum
    assert np.max(np.abs(tl["coherent"] - tl["incoherent"])) > 1.0

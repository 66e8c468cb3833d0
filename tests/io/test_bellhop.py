"""Bellhop file formats: the reference .env inputs parse to what their JSON twins describe; .arr round trip."""

import numpy as np
import pytest

from acoustix.errors import AcoustixError
from acoustix.io.bellhop import read_arr, read_env, write_arr
from tests.conftest import load_reference, reference_dir


@pytest.mark.parametrize("name, ref", [("iso_A_2001_step1.env", "thesis_isovelocity_step1m.json.gz"),
                                       ("sdown_A_2001_step1.env", "shallow_downward_step1m.json.gz"),
                                       ("munk_A_fine.env", "munk_deep_fine.json")])
def test_reference_env_files_parse_to_their_described_cases(name, ref):
    data = load_reference(ref)
    case = read_env(reference_dir() / "bellhop" / name)
    e = data["environment"]
    assert float(case.environment.frequency_hz) == e["frequency_hz"]
    np.testing.assert_allclose(np.asarray(case.environment.ssp.depth_m), e["ssp"]["z_m"], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(case.environment.ssp.coef[:, 0]), e["ssp"]["c_mps"][:-1], rtol=1e-6)
    assert case.environment.bottom.kind == "fluid"
    assert float(case.environment.bottom.sound_speed_m_s) == pytest.approx(e["bottom"]["cp_mps"])
    assert float(case.environment.bottom.attenuation_db_per_wavelength) == pytest.approx(e["bottom"]["attenuation_p"])
    np.testing.assert_allclose(case.receiver_depths_m, e["receivers"]["depths_m"])
    np.testing.assert_allclose(case.receiver_ranges_m, e["receivers"]["ranges_m"], rtol=1e-12)
    assert case.n_beams == e["beams"]["n_beams"]
    assert (case.angle_min_deg, case.angle_max_deg) == (e["beams"]["angle_min_deg"], e["beams"]["angle_max_deg"])
    assert case.step_m == e["step_m_used"]
    assert float(case.source_depths_m[0]) == e["source"]["depth_m"]


def test_unsupported_option_names_it_and_the_line(tmp_path):
    text = (reference_dir() / "bellhop" / "iso_A_2001_step1.env").read_text() if (reference_dir() / "bellhop").exists() else None
    if text is None:
        pytest.skip("reference data missing")
    bad = tmp_path / "bad.env"
    bad.write_text(text.replace("'CVW'", "'QVW'"))
    with pytest.raises(AcoustixError, match=r"bad.env: line 4: .*'Q'"):
        read_env(bad)
    bad.write_text(text.replace("1             ! NMEDIA", "2             ! NMEDIA"))
    with pytest.raises(AcoustixError, match="line 3: NMEDIA"):
        read_env(bad)
    bad.write_text(text.replace("'A'           ! RunType", "'Z'           ! RunType"))
    with pytest.raises(AcoustixError, match="run type"):
        read_env(bad)


def test_bty_file_is_read(tmp_path):
    src = reference_dir() / "bellhop" / "iso_A_2001_step1.env"
    if not src.exists():
        pytest.skip(f"Bellhop reference data not found at {src} (set ACOUSTIX_REFERENCE_DIR)")
    text = src.read_text()
    env = tmp_path / "slope.env"
    env.write_text(text.replace("'A' 0.0", "'A*' 0.0"))
    (tmp_path / "slope.bty").write_text("'L'\n3\n0.0 100.0\n0.1 95.0\n0.3 120.0\n")
    case = read_env(env)
    np.testing.assert_allclose(np.asarray(case.environment.bathymetry.range_m), [0.0, 100.0, 300.0], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(case.environment.bathymetry.depth_m), [100.0, 95.0, 120.0], rtol=1e-6)


def test_arr_round_trip(tmp_path):
    recs = [dict(range_m=r, depth_m=z, arrivals=[dict(delay_s=0.1 + r * 1e-4, amplitude=1e-3, phase_rad=np.pi, launch_angle_deg=-10.0,
                                                     arrival_angle_deg=10.0, n_surface=1, n_bottom=0)] * (1 + int(r > 60)))
            for z in (10.0, 20.0) for r in (50.0, 70.0)]
    write_arr(tmp_path / "a.arr", 25e3, 65.0, [10.0, 20.0], [50.0, 70.0], recs)
    back = read_arr(tmp_path / "a.arr")
    assert back["frequency_hz"] == 25e3 and back["source_depth_m"] == 65.0
    for a, b in zip(recs, back["receivers"]):
        assert (a["range_m"], a["depth_m"]) == (b["range_m"], b["depth_m"])
        assert len(a["arrivals"]) == len(b["arrivals"])
        for x, y in zip(a["arrivals"], b["arrivals"]):
            assert y["delay_s"] == pytest.approx(x["delay_s"], rel=1e-10)
            assert y["phase_rad"] == pytest.approx(x["phase_rad"], rel=1e-6)
            assert (y["n_surface"], y["n_bottom"]) == (x["n_surface"], x["n_bottom"])


def test_arrivals_json_lines_are_json_dumps_of_the_records():
    """The fast receiver lines of ``acoustix arrivals`` are byte for byte ``json.dumps`` of the records
    (delay order, padding left out, ``n_found`` appended), and a non-finite value takes json's spelling."""
    import json

    from acoustix.io.bellhop import arrivals_json_lines, arrivals_to_records
    from acoustix.rays.eigenrays import Eigenrays

    rng = np.random.default_rng(3)
    n, k = 5, 4
    valid = rng.random((n, k)) < 0.7
    f = dict(delay_s=np.where(valid, rng.random((n, k)) * 0.1, np.inf), amplitude=rng.random((n, k)) * 1e-3,
             phase_rad=rng.choice([0.0, np.pi, 1.2345678901234567], (n, k)), launch_angle_rad=rng.normal(size=(n, k)),
             arrival_angle_rad=rng.normal(size=(n, k)), n_surface=rng.integers(0, 3, (n, k)).astype(np.int32),
             n_bottom=rng.integers(0, 3, (n, k)).astype(np.int32), n_caustic=np.zeros((n, k), np.int32),
             path_length_m=np.ones((n, k)), valid=valid)
    eig = Eigenrays(**f)
    ranges, depths = np.array([10.0, 20.5, 30.0, 1e-3, 7.0]), np.array([1.0, 2.0, 3.25, 4.0, 99.9])
    found = np.array([3, 0, 4, 2, 9])
    recs = arrivals_to_records(eig, ranges, depths)
    for rec, m in zip(recs, found):
        rec["n_found"] = int(m)
    assert arrivals_json_lines(eig, ranges, depths, found) == [json.dumps(r) for r in recs]
    assert all(json.loads(s)["arrivals"] == r["arrivals"] for s, r in zip(arrivals_json_lines(eig, ranges, depths), recs))
    for rec in recs:
        assert [a["delay_s"] for a in rec["arrivals"]] == sorted(a["delay_s"] for a in rec["arrivals"])
    # float32 fields (a float32 run): each value's repr is that of its float32's Python float
    e32 = Eigenrays(**{key: v.astype(np.float32) if v.dtype == np.float64 else v for key, v in f.items()})
    assert arrivals_json_lines(e32, ranges, depths, found) == [json.dumps(dict(r, n_found=int(m)))
                                                              for r, m in zip(arrivals_to_records(e32, ranges, depths), found)]
    none = Eigenrays(**{key: v[:0] for key, v in f.items()})
    assert arrivals_json_lines(none, ranges[:0], depths[:0], found[:0]) == []
    f2 = dict(f, amplitude=np.where(valid, np.nan, 0.0))
    eig2 = Eigenrays(**f2)
    lines = arrivals_json_lines(eig2, ranges, depths)
    assert lines == [json.dumps(r) for r in arrivals_to_records(eig2, ranges, depths)] and "NaN" in "".join(lines)

"""The Bellhop drop-in: .shd/.ray/.arr layouts, the .env options it reads or refuses, `acoustix bellhop`
against `acoustix arrivals`, and arlpy through the bellhop.exe shim (when arlpy is installed)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from acoustix.cli.main import main as cli
from acoustix.errors import AcoustixError
from acoustix.io.bellhop import attenuation_db_per_wavelength, read_env
from acoustix.io.bellhop_out import read_arr_any, read_ray, write_arr_ascii, write_arr_binary, write_ray
from acoustix.io.shd import read_shd, write_shd
from tests.conftest import reference_dir

SMALL_ENV = """'small_iso'
25000.0
1
'CVW'
0 0.0 100.0
  0.0 1500.0 /
100.0 1500.0 /
'A' 0.0
100.0 1600.0 0.0 1.8 0.2 0.0 /
{nsd}
{sd} /
3
20.0 50.0 80.0 /
4
0.05 0.2 /
'{run}'
201
-80.0 80.0 /
1.0 110.0 0.21
"""


def _tl_ref(name):
    path = reference_dir() / "bellhop" / "tl" / name
    if not path.exists():
        pytest.skip(f"Bellhop TL reference not found at {path}")
    return path


def test_shd_reader_decodes_bellhop_files_and_writer_reproduces_them(tmp_path):
    shd = _tl_ref("tl_sdown_C.shd")
    ref = np.load(shd.with_suffix(".npz"))
    f = read_shd(shd)
    np.testing.assert_array_equal(f.pressure[0].real, ref["pressure_real"])
    np.testing.assert_array_equal(f.pressure[0].imag, ref["pressure_imag"])
    np.testing.assert_allclose(f.receiver_ranges_m, ref["receiver_ranges_m"])  # float64 ranges: 10, 20, ... m
    np.testing.assert_allclose(f.receiver_depths_m, ref["receiver_depths_m"])
    assert f.frequency_hz == 1000.0 and f.source_depths_m.tolist() == [20.0] and f.plot_type == "rectilin"
    out = tmp_path / "x.shd"
    write_shd(out, f.title, f.frequency_hz, f.source_depths_m, f.receiver_depths_m, f.receiver_ranges_m, f.pressure)
    assert out.read_bytes() == shd.read_bytes()


def test_shd_multi_source_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    p = (rng.normal(size=(2, 3, 5)) + 1j * rng.normal(size=(2, 3, 5))).astype(np.complex64)
    write_shd(tmp_path / "m.shd", "t", 50.0, [10.0, 20.0], [1.0, 2.0, 3.0], np.linspace(0, 4000, 5), p)
    f = read_shd(tmp_path / "m.shd")
    np.testing.assert_array_equal(f.pressure, p)
    np.testing.assert_allclose(f.receiver_ranges_m, np.linspace(0, 4000, 5))
    with pytest.raises(AcoustixError, match="shape"):
        write_shd(tmp_path / "bad.shd", "t", 50.0, [10.0], [1.0, 2.0, 3.0], [1.0], p)


def test_ray_and_arr_round_trips(tmp_path):
    rays = [(-10.0, [0.0, 50.0, 100.0], [20.0, 28.8, 37.6], 0, 0), (5.0, [0.0, 100.0], [20.0, 11.2], 1, 2)]
    write_ray(tmp_path / "a.ray", "t", 1000.0, 1, rays, 0.0, 100.0)
    back = read_ray(tmp_path / "a.ray")
    assert [(r["launch_angle_deg"], r["n_top"], r["n_bottom"]) for r in back] == [(-10.0, 0, 0), (5.0, 1, 2)]
    np.testing.assert_allclose(back[0]["depth_m"], [20.0, 28.8, 37.6])
    arr = dict(delay_s=0.123456789, amplitude=1e-3, phase_rad=np.pi / 2, launch_angle_deg=-3.0, arrival_angle_deg=3.0,
               n_surface=1, n_bottom=2)
    per_source = [[dict(arrivals=[arr]), dict(arrivals=[])], [dict(arrivals=[]), dict(arrivals=[arr, arr])]]
    for writer, name in ((write_arr_ascii, "a.arr"), (write_arr_binary, "b.arr")):
        writer(tmp_path / name, 1000.0, [10.0, 30.0], [5.0], [100.0, 200.0], per_source)
        got = read_arr_any(tmp_path / name)
        assert got["source_depths_m"] == [10.0, 30.0] and got["receiver_ranges_m"] == [100.0, 200.0]
        assert [len(r["arrivals"]) for s in got["sources"] for r in s] == [1, 0, 0, 2]
        a = got["sources"][1][1]["arrivals"][1]
        tol = 1e-9 if name == "a.arr" else 1e-7  # the binary layout is single precision
        assert abs(a["delay_s"] - 0.123456789) < tol and a["n_bottom"] == 2 and abs(a["phase_rad"] - np.pi / 2) < 1e-6


def test_attenuation_units_agree_on_one_physical_loss():
    c, f = 1600.0, 2000.0
    w = 0.5  # dB per wavelength
    lam = c / f
    delta = w / (2 * np.pi * 20 / np.log(10))  # loss tangent
    same = dict(W=w, M=w / lam, N=w / lam / (20 / np.log(10)), F=w / lam / f * 1000.0, L=delta, Q=1 / (2 * delta))
    for unit, value in same.items():
        assert attenuation_db_per_wavelength(value, unit, c, f) == pytest.approx(w, rel=1e-9), unit


def _write(tmp_path, name, text, **files):
    p = tmp_path / f"{name}.env"
    p.write_text(text)
    for ext, body in files.items():
        (tmp_path / f"{name}.{ext}").write_text(body)
    return p


def test_env_options_read_and_refused(tmp_path):
    base = SMALL_ENV.format(nsd=2, sd="30.0 60.0", run="C")
    case = read_env(_write(tmp_path, "ok", base.replace("'CVW'", "'SVWT'")))
    assert case.source_depths_m.tolist() == [30.0, 60.0] and case.run_type == "C" and case.environment.ssp.kind == "spline"
    from acoustix.environment.absorption import thorp_db_per_km

    assert float(case.environment.absorption_db_per_km) == pytest.approx(float(thorp_db_per_km(25000.0)))
    case = read_env(_write(tmp_path, "ib", base.replace("'C'", "'IB'")))
    assert (case.coherence, case.beam) == ("incoherent", "gaussian")
    sbp = "3\n-90 -10\n0 0\n90 -10\n"
    case = read_env(_write(tmp_path, "sbp", base.replace("'C'", "'C *'"), sbp=sbp))
    np.testing.assert_allclose(case.source_pattern[1], [-10, 0, -10])
    case = read_env(_write(tmp_path, "ati", base.replace("'CVW'", "'CVW *'").replace("'CVW *'", "'CVW *'"),
                           ati="'L'\n2\n0 0\n1 0\n"))
    assert any("altimetry" in n for n in case.notes)
    refusals = {
        "elastic": (base.replace("1600.0 0.0 1.8", "1600.0 400.0 1.8"), "elastic bottom.*cs = 400"),
        "threed": (base.replace("'C'", "'CG RR3'"), "3-D"),
        "line": (base.replace("'C'", "'CG X'"), "point source"),
        "brc": (base.replace("'A' 0.0", "'F' 0.0"), "reflection-coefficient file"),
        "cerveny": (base.replace("'C'", "'CC'"), "beam type 'C'"),
        "francois": (base.replace("'CVW'", "'CVWF'"), "Francois-Garrison"),
        "media": (base.replace("\n1\n'CVW'", "\n2\n'CVW'"), "NMEDIA = 2"),
    }
    for name, (text, msg) in refusals.items():
        with pytest.raises(AcoustixError, match=msg):
            read_env(_write(tmp_path, name, text))
    with pytest.raises(AcoustixError, match="non-flat surface"):
        read_env(_write(tmp_path, "wavy", base.replace("'CVW'", "'CVW *'"), ati="'L'\n2\n0 0\n1 3\n"))


def test_bellhop_arrivals_equal_acoustix_arrivals_for_every_source(tmp_path, capsys):
    env = _write(tmp_path, "two", SMALL_ENV.format(nsd=2, sd="30.0 65.0", run="A"))
    assert cli(["bellhop", str(tmp_path / "two")]) == 0
    got = read_arr_any(tmp_path / "two.arr")
    assert got["source_depths_m"] == [30.0, 65.0]
    assert "FATAL" not in (tmp_path / "two.prt").read_text()
    # `acoustix arrivals` on the single-source file of each depth
    for k, zs in enumerate((30.0, 65.0)):
        one = _write(tmp_path, f"one{k}", SMALL_ENV.format(nsd=1, sd=f"{zs}", run="A"))
        assert cli(["arrivals", str(one), "--json", str(tmp_path / f"one{k}.json")]) == 0
        ref = json.loads((tmp_path / f"one{k}.json").read_text())["receivers"]
        mine = got["sources"][k]
        assert len(ref) == len(mine) == 12
        for a, b in zip(ref, mine):
            assert (a["depth_m"], a["range_m"]) == pytest.approx((b["depth_m"], b["range_m"]))
            assert len(a["arrivals"]) == len(b["arrivals"]) > 0
            for x, y in zip(a["arrivals"], b["arrivals"]):
                assert abs(x["delay_s"] - y["delay_s"]) < 1e-9
                assert (x["n_surface"], x["n_bottom"]) == (y["n_surface"], y["n_bottom"])
                assert x["amplitude"] == pytest.approx(y["amplitude"], rel=1e-6)
    del env


def _toolbox_read_arr_binary(path):
    """An independent reader of a binary 2-D .arr, from the toolbox's documented layout (the fields of
    ``WriteArrivalsBinary`` / ``read_arrivals_bin.m``): it skips the 4-byte record markers at fixed
    offsets instead of following record lengths. Returns (freq, sz, rz, rr, [[(n, [8 floats])...]])."""
    b = Path(path).read_bytes()
    pos = 4
    assert b[pos:pos + 4] == b"'2D'"
    pos += 4 + 8
    freq = np.frombuffer(b, np.float32, 1, pos)[0]
    pos += 4 + 8

    def vec(dt):
        nonlocal pos
        n = int(np.frombuffer(b, np.int32, 1, pos)[0])
        v = np.frombuffer(b, dt, n, pos + 4)
        pos += 4 + n * np.dtype(dt).itemsize + 8
        return v

    sz, rz, rr = vec(np.float32), vec(np.float32), vec(np.float64)
    sources = []
    for _ in sz:
        pos += 4 + 8  # the largest arrival count of this source
        recs = []
        for _ in range(rz.size * rr.size):
            n = int(np.frombuffer(b, np.int32, 1, pos)[0])
            pos += 4 + 8
            arr = []
            for _ in range(n):
                arr.append(np.frombuffer(b, np.float32, 8, pos))
                pos += 32 + 8
            recs.append(arr)
        sources.append(recs)
    assert pos - 4 == len(b)  # nothing left over (the last record has no next marker)
    return float(freq), sz, rz, rr, sources


def test_binary_arr_reads_with_an_independent_reader_as_the_ascii_one(tmp_path):
    _write(tmp_path, "asc", SMALL_ENV.format(nsd=2, sd="30.0 65.0", run="A"))
    _write(tmp_path, "bin", SMALL_ENV.format(nsd=2, sd="30.0 65.0", run="a"))
    assert cli(["bellhop", str(tmp_path / "asc")]) == 0 and cli(["bellhop", str(tmp_path / "bin")]) == 0
    ref = read_arr_any(tmp_path / "asc.arr")
    freq, sz, rz, rr, sources = _toolbox_read_arr_binary(tmp_path / "bin.arr")
    assert freq == 25000.0 and list(sz) == [30.0, 65.0] and list(rz) == [20.0, 50.0, 80.0]
    np.testing.assert_allclose(rr, ref["receiver_ranges_m"], rtol=1e-12)  # float64 ranges
    for src_ref, src in zip(ref["sources"], sources):
        for rec, arr in zip(src_ref, src):
            assert len(arr) == len(rec["arrivals"]) > 0
            for a, v in zip(rec["arrivals"], arr):
                amp, phase_deg, d_re, d_im, src_deg, rcv_deg, n_top, n_bot = (float(x) for x in v)
                assert amp == pytest.approx(a["amplitude"], rel=1e-6) and d_im == 0.0
                assert d_re == pytest.approx(a["delay_s"], rel=1e-6)
                assert phase_deg == pytest.approx(np.degrees(a["phase_rad"]), abs=1e-4)
                assert (src_deg, rcv_deg) == pytest.approx((a["launch_angle_deg"], a["arrival_angle_deg"]), abs=1e-4)
                assert (n_top, n_bot) == (a["n_surface"], a["n_bottom"])  # bounce counts as reals
    # and the module's own reader agrees
    own = read_arr_any(tmp_path / "bin.arr")
    assert [len(r["arrivals"]) for s in own["sources"] for r in s] == [len(r["arrivals"]) for s in ref["sources"] for r in s]


def test_irregular_grid_arrivals_are_the_rectilinear_ones_at_each_pair(tmp_path):
    """RunType 'A   I' / 'a   I': receiver i at (depth i, range i); the .arr holds one block per pair."""
    three = SMALL_ENV.replace("4\n0.05 0.2 /", "3\n0.05 0.2 /")  # ranges 50, 125, 200 m
    _write(tmp_path, "rect", three.format(nsd=1, sd="65.0", run="A"))
    _write(tmp_path, "irr", three.format(nsd=1, sd="65.0", run="AG RI"))
    _write(tmp_path, "irrb", three.format(nsd=1, sd="65.0", run="aG RI"))
    for name in ("rect", "irr", "irrb"):
        assert cli(["bellhop", str(tmp_path / name)]) == 0, (tmp_path / f"{name}.prt").read_text()
    rect = read_arr_any(tmp_path / "rect.arr")
    assert rect["irregular"] is False and len(rect["sources"][0]) == 9
    for name in ("irr", "irrb"):
        irr = read_arr_any(tmp_path / f"{name}.arr")  # the grid kind is found from the file's length
        assert irr["irregular"] is True and len(irr["sources"][0]) == 3
        for i, rec in enumerate(irr["sources"][0]):
            ref = rect["sources"][0][4 * i]  # depth i x range i of the 3 x 3 grid
            assert (rec["depth_m"], rec["range_m"]) == pytest.approx((ref["depth_m"], ref["range_m"]))
            assert len(rec["arrivals"]) == len(ref["arrivals"]) > 0
            for x, y in zip(rec["arrivals"], ref["arrivals"]):
                assert abs(x["delay_s"] - y["delay_s"]) < (1e-9 if name == "irr" else 1e-7)
                assert (x["n_surface"], x["n_bottom"]) == (y["n_surface"], y["n_bottom"])
    # asked for the wrong grid kind, the reader says so instead of misreading the blocks
    with pytest.raises(AcoustixError, match="irregular|rectilinear"):
        read_arr_any(tmp_path / "irr.arr", irregular=False)


def test_bellhop_errors_go_to_the_prt(tmp_path):
    _write(tmp_path, "bad", SMALL_ENV.format(nsd=1, sd="30.0", run="A").replace("'CVW'", "'CVWB'"))
    assert cli(["bellhop", str(tmp_path / "bad")]) == 2
    assert "*** FATAL ERROR ***" in (tmp_path / "bad.prt").read_text()


def test_install_shim_writes_an_executable(tmp_path):
    assert cli(["bellhop", "--install-shim", str(tmp_path / "bin")]) == 0
    exe = tmp_path / "bin" / "bellhop.exe"
    assert exe.exists() and os.access(exe, os.X_OK) and "acoustix.cli.main bellhop" in exe.read_text()


def test_bare_call_and_install_shim_do_not_start_jax(tmp_path):
    """``bellhop.exe`` without arguments (arlpy's probe before every model run) and ``--install-shim``
    answer without importing JAX: the probe is the usage error, exit 2."""
    import subprocess
    import sys

    code = ("import sys; from acoustix.cli.main import main\n"
            "code = main(sys.argv[1:])\n"
            "print('CODE', code, 'JAX', 'jax' in sys.modules)")
    for argv, want in ((["bellhop"], "CODE 2 JAX False"), (["bellhop", "--install-shim", str(tmp_path / "bin")], "CODE 0 JAX False")):
        res = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=120)
        assert res.stdout.strip().splitlines()[-1] == want, (argv, res.stdout, res.stderr)
    assert (tmp_path / "bin" / "bellhop.exe").exists()


def test_arlpy_runs_acoustix_through_the_shim(tmp_path, monkeypatch):
    pm = pytest.importorskip("arlpy.uwapm", reason="arlpy is not installed (pip install 'acoustix[arlpy]')")
    cli(["bellhop", "--install-shim", str(tmp_path / "bin")])
    monkeypatch.setenv("PATH", f"{tmp_path / 'bin'}:{os.environ['PATH']}")
    monkeypatch.setenv("ACOUSTIX_BELLHOP_QUIET", "1")
    assert shutil.which("bellhop.exe") and "bellhop" in pm.models()
    env = pm.create_env2d(rx_range=np.array([500.0, 1000.0]), rx_depth=np.array([10.0, 20.0]), nbeams=401, min_angle=-60, max_angle=60)
    arr = pm.compute_arrivals(env)
    assert len(arr) > 0 and set(arr.rx_range_ndx) == {0, 1} and np.all(arr.time_of_arrival > 0.3)
    direct = arr[(arr.surface_bounces == 0) & (arr.bottom_bounces == 0) & (arr.rx_range_ndx == 0) & (arr.rx_depth_ndx == 0)]
    assert float(direct.time_of_arrival.min()) == pytest.approx(np.hypot(500.0, 5.0) / 1500.0, abs=1e-6)
    assert len(pm.compute_eigenrays(env, rx_depth_ndx=0, rx_range_ndx=0)) > 0
    assert len(pm.compute_rays(env)) > 0
    tl = pm.compute_transmission_loss(env)
    assert tl.shape == (2, 2) and np.all(np.isfinite(np.abs(tl.values))) and np.all(np.abs(tl.values) > 0)

"""The benchmark harness: timing, Bellhop figures, matching against Bellhop, the module protocol."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from acoustix.experiments import bench

ROOT = Path(__file__).resolve().parents[2]

TIMINGS = {
    "bellhop_fortran_O1": {"runs": [{"run": "case_a", "what": "case A", "wall_s_median": 0.5},
                                    {"run": "case_b", "what": "case B", "wall_s_median": 2.0}]},
    "bellhop_fortran_O3": {"runs": [{"run": "case_a", "what": "case A", "wall_s_median": 0.25}]},
    "bellhopcxx": {"runs": [
        {"run": "case_a", "what": "case A", "threads": "2 (default)", "wall_s_median": 0.3, "internal_ms": {"run": 12.5}},
        {"run": "case_a", "what": "case A", "threads": "1 (-1)", "wall_s_median": 0.4, "internal_ms": {"run": 20.0}},
        {"run": "case_a", "what": "case A, DEFAULT -mem (4 GiB arrivals buffer)", "threads": "2 (default)", "wall_s_median": 9.9},
    ]},
}


def test_bellhop_timings_are_read_per_tool_and_thread_count(tmp_path):
    path = tmp_path / "timings.json"
    path.write_text(json.dumps(TIMINGS))
    got = bench.bellhop_timings(("case_a", "case_b"), path)
    # the 4 GiB-buffer entry of the C++ port measures allocation and must not replace the real one
    assert got["case_a"] == {"what": "case A", "fortran_O1_s": 0.5, "fortran_O3_s": 0.25, "bellhopcxx_2_threads_s": 0.3,
                             "bellhopcxx_compute_ms": 12.5, "bellhopcxx_1_thread_s": 0.4}
    assert got["case_b"] == {"what": "case B", "fortran_O1_s": 2.0}
    with pytest.raises(KeyError, match="case_c"):
        bench.bellhop_timings(("case_c",), path)
    assert bench.bellhop_timings(("case_a",), tmp_path / "absent.json") is None


def test_reference_dir_follows_the_environment_override(monkeypatch, tmp_path):
    monkeypatch.setenv("ACOUSTIX_REFERENCE_DIR", str(tmp_path))
    assert bench.reference_dir() == tmp_path
    monkeypatch.delenv("ACOUSTIX_REFERENCE_DIR")
    assert bench.reference_dir() == ROOT.parent / "shared" / "reference"


def test_time_cold_warm_separates_the_first_call():
    calls = []

    def fn():
        calls.append(1)
        time.sleep(0.2 if len(calls) == 1 else 0.01)  # the first call "compiles"
        return len(calls)

    cpu = []
    cold, warm, out = bench.time_cold_warm(fn, n_warm=4, cpu_s=cpu)
    assert out == 5 and len(warm) == 4
    assert cold >= 0.2 and all(0.01 <= w < 0.2 for w in warm)
    assert len(cpu) == 4 and all(0 <= c < 0.01 for c in cpu)  # sleeping uses wall time, not CPU


def test_time_cold_warm_drops_the_previous_output_first():
    alive = []

    class Out:
        def __init__(self):
            alive.append(1)
            self.peak = len(alive)

        def __del__(self):
            alive.pop()

    _, _, out = bench.time_cold_warm(Out, n_warm=3)
    assert out.peak == 1  # no call ran while the previous output was still held


def test_peak_rss_grows_with_a_large_allocation():
    import numpy as np

    before = bench.peak_rss_mib()
    block = np.ones(64 * 1024 * 1024 // 8)  # 64 MiB, touched
    assert bench.peak_rss_mib() >= before + 50 and block.sum() > 0


def test_bellhop_delay_errors_use_the_strongest_arrival_of_each_signature():
    import numpy as np

    receivers = [
        {"arrivals": [
            {"delay_s": 0.1000001, "amp_abs": 0.9, "src_angle_deg": -10.0, "n_top_bounces": 0, "n_bot_bounces": 0},
            {"delay_s": 0.1010000, "amp_abs": 0.1, "src_angle_deg": -10.2, "n_top_bounces": 0, "n_bot_bounces": 0},  # weak duplicate
            {"delay_s": 0.1200003, "amp_abs": 0.5, "src_angle_deg": -30.0, "n_top_bounces": 1, "n_bot_bounces": 0},
        ]},
    ]
    delay = np.array([[0.1, 0.12, 0.13, np.nan]])
    n_s = np.array([[0, 1, 1, 0]])
    n_b = np.array([[0, 0, 1, 0]])
    launch = np.array([[-10.0, -30.0, 40.0, 0.0]])  # path 3 (S-B, launched down) is not in Bellhop's list
    got = bench.bellhop_delay_errors(receivers, delay, n_s, n_b, launch)
    assert got["paths_compared"] == 2 and got["paths_missing_in_bellhop"] == 1
    assert got["max_abs_delay_error_us"] == pytest.approx(0.3, abs=1e-6)
    assert got["median_abs_delay_error_us"] == pytest.approx(0.2, abs=1e-6)


TINY = '''
"""A tiny benchmark module following the protocol."""
import time
from acoustix.experiments import bench

def setup():
    return {"n": 0}

def run(state):
    state["n"] += 1
    time.sleep(0.05 if state["n"] == 1 else 0.001)
    return state["n"]

def broken_setup():
    raise RuntimeError("no such engine")

def finish(records, out_dir):
    p = out_dir / "tiny.csv"
    p.write_text("case,cold_s\\n" + "".join(f"{r['case']},{r.get('cold_s', '')}\\n" for r in records))
    return [p]

CASES = [
    bench.Case("ok", "sleeps", setup, run, accuracy=lambda s, out: {"calls": out}, ray_steps=lambda s, out: 1000,
               bellhop=("case_a",), params={"n": 1}, n_warm=3),
    bench.Case("broken", "fails in setup", broken_setup, run),
]

if __name__ == "__main__":
    raise SystemExit(bench.main(CASES, __file__, finish=finish))
'''


def test_module_protocol_runs_each_case_in_a_subprocess_and_collects(tmp_path, monkeypatch):
    ref = tmp_path / "reference" / "bellhop"
    ref.mkdir(parents=True)
    (ref / "timings.json").write_text(json.dumps(TIMINGS))
    module = tmp_path / "bench_tiny.py"
    module.write_text(TINY)
    out = tmp_path / "results"
    env = {"ACOUSTIX_REFERENCE_DIR": str(tmp_path / "reference"), "JAX_PLATFORMS": "cpu"}
    r = subprocess.run([sys.executable, str(module), "--out", str(out)], capture_output=True, text=True, timeout=120,
                       env={**__import__("os").environ, **env})
    assert r.returncode == 1, r.stderr  # one case failed: recorded, and the exit status says so
    printed = json.loads(r.stdout)
    doc = json.loads((out / "bench_tiny.json").read_text())
    assert printed == doc and doc["files"] == ["tiny.csv"]
    ok, broken = doc["benchmarks"]
    assert ok["case"] == "ok" and ok["n_warm"] == 3 and len(ok["warm_s"]) == 3
    assert ok["cold_s"] >= 0.05 > max(ok["warm_s"])
    assert ok["accuracy"] == {"calls": 4} and ok["params"] == {"n": 1}
    assert ok["ray_steps_per_s"] == pytest.approx(1000 / ok["warm_s_median"])
    assert ok["bellhop"]["case_a"]["fortran_O1_s"] == 0.5
    assert ok["peak_rss_mib"] >= ok["setup_peak_rss_mib"] > 0 and ok["jax_backend"] == "cpu"
    assert "RuntimeError: no such engine" in broken["error"]
    assert (out / "tiny.csv").read_text().startswith("case,cold_s\nok,")

    monkeypatch.setenv("ACOUSTIX_REFERENCE_DIR", str(tmp_path / "reference"))
    merged = bench.collect(out)
    assert [b["case"] for b in merged["benchmarks"]] == ["ok", "broken"]
    assert json.loads((out / "bench.json").read_text()) == merged
    table = (out / "bench.md").read_text()
    assert "| bench_tiny | ok |" in table and "error: exit 1" in table


@pytest.mark.parametrize("module", sorted((ROOT / "experiments").glob("bench_*.py")), ids=lambda p: p.name)
def test_every_benchmark_module_follows_the_protocol(module):
    r = subprocess.run([sys.executable, str(module), "--list"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines and all(": " in line for line in lines), r.stdout

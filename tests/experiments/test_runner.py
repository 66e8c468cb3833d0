"""The chunked runner: sweep results, atomic chunks, resume after SIGKILL and Ctrl-C."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from acoustix.errors import AcoustixError
from acoustix.experiments.config import load_config
from acoustix.experiments.runner import run_experiment
from acoustix.rays.image import image_arrivals
from tests.experiments.slow import default_sigint, slow_chunks_env

SWEEP_TOML = """
name = "sweep-test"
[receivers]
ranges_m = {start = 50.0, stop = 200.0, step = 10.0}
depths_m = {start = 10.0, stop = 90.0, step = 20.0}
[run]
chunk_size = 16
[output]
figures = false
[sweep]
"source.depth_m" = [30.0, 65.0]
environment.sound_speed_m_s = [1480.0, 1500.0, 1520.0]
"""


def _config(tmp_path: Path, text: str = SWEEP_TOML) -> Path:
    p = tmp_path / "sweep.toml"
    p.write_text(text)
    return p


def _read_csv(path: Path):
    lines = path.read_text().splitlines()
    return lines[0].split(","), [line.split(",") for line in lines[1:]]


def test_sweep_results_match_direct_evaluation(tmp_path):
    cfg = load_config(_config(tmp_path))
    res = run_experiment(cfg, out=tmp_path / "run", progress=False, log=lambda m: None)
    n_rec = 16 * 5
    assert res.chunks_total == 6 * 5  # 6 points x ceil(80 / 16) chunks
    header, rows = _read_csv(res.run_dir / "results.csv")
    assert header[:3] == ["point", "source.depth_m", "environment.sound_speed_m_s"]
    assert len(rows) == 6 * n_rec * 5  # points x receivers x paths, no duplicates
    col = {name: i for i, name in enumerate(header)}
    rng, dep = cfg.receivers.positions()
    for row in rows[:: 97]:
        zs, c = float(row[col["source.depth_m"]]), float(row[col["environment.sound_speed_m_s"]])
        i, k = int(row[col["receiver"]]), int(row[col["path"]])
        direct = image_arrivals(zs, rng[i], dep[i], 100.0, c, max_bounces=2)
        expected = np.sort(np.asarray(direct.delay_s))[k]
        assert float(row[col["delay_s"]]) == pytest.approx(float(expected), rel=1e-12)
    # the sweep order is the Cartesian product in the order the keys were written
    points = [(r[0], r[1], r[2]) for r in rows[:: n_rec * 5]]
    assert points == [(str(i), zs, c) for i, (zs, c) in enumerate(
        [(zs, c) for zs in ("30.0", "65.0") for c in ("1480.0", "1500.0", "1520.0")])]
    summary = json.loads((res.run_dir / "summary.json").read_text())
    assert summary["n_points"] == 6 and summary["sweep"]["source.depth_m"] == [30.0, 65.0]
    # the job's headline keys stand at the top level too (not its per-point list, nor over the runner's own keys)
    lifted = {k for k in summary["result"] if k not in ("points", "name", "description", "job", "config_hash", "sweep", "n_points")}
    assert all(summary[k] == summary["result"][k] for k in lifted) and "points" not in summary


def test_rerun_with_out_resumes_and_other_config_is_refused(tmp_path):
    cfg = load_config(_config(tmp_path))
    first = run_experiment(cfg, out=tmp_path / "run", progress=False, log=lambda m: None)
    again = run_experiment(cfg, out=tmp_path / "run", progress=False, log=lambda m: None)
    assert again.chunks_computed == 0 and again.chunks_resumed == first.chunks_total
    other = load_config(_config(tmp_path, SWEEP_TOML.replace("30.0, 65.0", "30.0, 60.0")))
    with pytest.raises(AcoustixError, match="different config"):
        run_experiment(other, out=tmp_path / "run", progress=False, log=lambda m: None)


def _start(config: Path, out: Path, cwd: Path, sleep_s: str) -> subprocess.Popen:
    env = dict(os.environ, JAX_PLATFORMS="cpu", **slow_chunks_env(sleep_s))
    args = [sys.executable, "-m", "acoustix.cli.main", "run", str(config), "--no-progress"]
    if out is not None:
        args += ["--out", str(out)]
    return subprocess.Popen(args, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint)


def _wait_for_chunks(chunks: Path, at_least: int, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    t0 = time.time()
    while time.time() - t0 < timeout:
        if chunks.is_dir() and len(list(chunks.glob("*.npz"))) >= at_least:
            return
        if proc.poll() is not None:
            raise AssertionError(f"run ended before it could be interrupted: {proc.communicate()}")
        time.sleep(0.02)
    raise AssertionError("no chunk appeared in time")


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The uninterrupted run of the same config in a fresh process: the bytes every resumed run must
    reproduce (one run for both interruptions; nothing in results.csv or summary.json names a path)."""
    where = tmp_path_factory.mktemp("reference")
    proc = _start(_config(where), where / "reference", where, "0")
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    return where / "reference"


@pytest.mark.parametrize("how", ["sigkill", "sigint"])
def test_killed_run_resumes_to_identical_results(tmp_path, how, reference):
    config = _config(tmp_path)

    # Without --out: the same command again must find the unfinished run and resume it.
    proc = _start(config, None, tmp_path, "0.15")
    runs = tmp_path / "runs"
    t0 = time.time()
    while not list(runs.glob("sweep-test-*/chunks/*.npz")):
        assert time.time() - t0 < 120 and proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    run_dir = next(runs.glob("sweep-test-*"))
    _wait_for_chunks(run_dir / "chunks", 3, proc)
    if how == "sigkill":
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    else:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err
        assert "run the same command again to resume" in err and "Traceback" not in err
    before = {p.name: p.stat().st_mtime_ns for p in (run_dir / "chunks").glob("*.npz")}
    assert 3 <= len(before) < 30, "the kill must land mid-way"
    assert not (run_dir / "results.csv").exists()

    proc = _start(config, None, tmp_path, "0")
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert f"resuming {run_dir.relative_to(tmp_path)}" in err
    assert f"({30 - len(before)} computed, {len(before)} resumed)" in out
    after = {p.name: p.stat().st_mtime_ns for p in (run_dir / "chunks").glob("*.npz")}
    assert len(after) == 30
    assert all(after[name] == t for name, t in before.items()), "finished chunks were recomputed"
    assert list(runs.glob("sweep-test-*")) == [run_dir]  # no second folder
    assert (run_dir / "results.csv").read_bytes() == (reference / "results.csv").read_bytes()
    ref_summary = json.loads((reference / "summary.json").read_text())
    assert json.loads((run_dir / "summary.json").read_text()) == ref_summary
    meta = json.loads((run_dir / "run.json").read_text())
    assert meta["status"] == "complete" and meta["chunks_resumed"] == len(before)


def test_stale_temporaries_are_removed_on_resume(tmp_path):
    cfg = load_config(_config(tmp_path))
    run = tmp_path / "run"
    run_experiment(cfg, out=run, progress=False, log=lambda m: None)
    # what a SIGKILL in the middle of a chunk write leaves behind: a temporary, never a partial chunk
    (run / "chunks" / "p0000-c00001.npz").unlink()
    stale = run / "chunks" / ".p0000-c00001.npz.abc.tmp"
    stale.write_bytes(b"partial")
    res = run_experiment(cfg, out=run, progress=False, log=lambda m: None)
    assert not stale.exists()
    assert res.chunks_computed == 1


def test_out_folder_with_foreign_files_is_refused(tmp_path):
    cfg = load_config(_config(tmp_path))
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(AcoustixError, match="holds no acoustix run"):
        run_experiment(cfg, out=tmp_path / "busy", progress=False, log=lambda m: None)

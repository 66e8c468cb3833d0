"""Items 4, 5, 8: resource guards, chunk integrity, run-folder status, lock, temporaries, file modes."""

from __future__ import annotations

import json
import os
import stat

import numpy as np
import pytest

from tests.hostile.conftest import one_line_error

SMALL = 'name = "small"\n[receivers]\nranges_m = [60.0, 90.0, 120.0]\ndepths_m = [20.0, 40.0]\n[run]\nchunk_size = 2\n[output]\nfigures = false\n'


def write(tmp_path, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, needle", [
    ('[receivers]\nranges_m = { start = 1.0, stop = 10000.0, step = 1.0 }\ndepths_m = { start = 1.0, stop = 99.0, num = 1000 }\n'
     '[run]\nchunk_size = 10000000\n', "run.max_memory_gb"),
    ('[arrivals]\nmethod = "rays"\n[rays]\nray_amount = 1000000000\n', "ray"),
    ('[receivers]\nranges_m = { start = 50.0, stop = 200.0, step = 1e-9 }\n', "larger step"),
    ('[environment.ssp]\nkind = "table"\ndepths_m = [0.0, 1e-9, 100.0]\nspeeds_m_s = [1500.0, 1500.0, 1500.0]\n', "lookup grid"),
    ('[sweep]\n"source.depth_m" = [' + ", ".join(f"{10 + i * 0.05:.2f}" for i in range(1000)) + ']\nmax_bounces = ['
     + ", ".join(str(i) for i in range(1, 51)) + ']\nray_amount = [' + ", ".join(str(i) for i in range(2, 12)) + ']\n', "limit"),
])
def test_huge_runs_refused_before_any_work(tmp_path, acx, text, needle):
    cfg = write(tmp_path, text + '[output]\ndir = "out"\n')
    res = acx("run", cfg, cwd=tmp_path)
    one_line_error(res, needle)
    assert not (tmp_path / "out").exists()


def test_limit_is_raisable_and_not_in_hash(tmp_path):
    from acoustix.experiments.config import load_config
    from acoustix.experiments.guards import check_run

    big = ('[receivers]\nranges_m = { start = 1.0, stop = 10000.0, step = 1.0 }\ndepths_m = { start = 1.0, stop = 99.0, num = 1000 }\n'
           '[run]\nchunk_size = 10000000\n')
    cfg = load_config(write(tmp_path, big))
    with pytest.raises(Exception, match="max_memory_gb"):
        check_run(cfg)
    est = check_run(cfg, max_memory_gb=1e4, max_hours=1e3)
    assert est.n_items == 10_000_000
    raised = load_config(write(tmp_path, big + "max_memory_gb = 1e4\n", "b.toml"))
    assert raised.hash() == cfg.hash()


def test_results_past_the_free_disk_are_refused(tmp_path, monkeypatch):
    import shutil
    from collections import namedtuple

    from acoustix.experiments.config import load_config
    from acoustix.experiments.guards import check_run

    cfg = load_config(write(tmp_path, SMALL + f'dir = "{tmp_path / "not" / "made"}"\n'))
    check_run(cfg)  # a few kB: fits
    usage = namedtuple("usage", "total used free")
    seen = []
    monkeypatch.setattr(shutil, "disk_usage", lambda p: seen.append(p) or usage(10**9, 10**9 - 100, 100))
    with pytest.raises(Exception, match=r"would write about .* which has 0\.1 kB free|free; shrink"):
        check_run(cfg)
    assert seen and seen[-1] == tmp_path  # the nearest existing parent of output.dir


def test_csv_in_item_blocks_is_byte_identical(tmp_path, acx):
    """A row-wise table asked for one item at a time writes the bytes of the whole table."""
    import dataclasses

    from acoustix.experiments.jobs import PointResult, get_job
    from acoustix.experiments.runner import _write_csv

    cfg = write(tmp_path, SMALL)
    res = acx("run", cfg, "--out", tmp_path / "run")
    assert res.returncode == 0, res.stderr
    from acoustix.experiments.config import load_config

    c = load_config(cfg)
    job = get_job("arrivals")
    assert job.table_by_items
    d = np.load(tmp_path / "run" / "chunks" / "p0000-c00000.npz")
    arrays = {k: np.concatenate([np.load(tmp_path / "run" / "chunks" / f"p0000-c0000{i}.npz")[k] for i in range(3)]) for k in d.files
              if not k.startswith("_")}
    pts = [PointResult({}, c, arrays)]
    _write_csv(tmp_path / "blocks.csv", pts, job, block_items=1)
    _write_csv(tmp_path / "whole.csv", pts, dataclasses.replace(job, table_by_items=False))
    whole = (tmp_path / "whole.csv").read_bytes()
    assert whole == (tmp_path / "blocks.csv").read_bytes() == (tmp_path / "run" / "results.csv").read_bytes()
    assert whole.count(b"\n") > 6  # several eigenrays per receiver
    assert not (tmp_path / "run" / ".assembled").exists()  # the memory-mapped copy is removed after the run


def test_chunk_size_past_the_items_is_one_chunk(tmp_path, acx):
    cfg = write(tmp_path, SMALL.replace("chunk_size = 2", "chunk_size = 1000000000"))
    res = acx("run", cfg, "--out", tmp_path / "run")
    assert res.returncode == 0, res.stderr
    assert "1 chunk(s)" in res.stdout


def _run(acx, tmp_path, cfg):
    res = acx("run", cfg, "--out", tmp_path / "run")
    assert res.returncode == 0, res.stderr
    return res


def test_damaged_chunks_are_recomputed_with_a_warning(tmp_path, acx):
    cfg = write(tmp_path, SMALL)
    _run(acx, tmp_path, cfg)
    run = tmp_path / "run"
    good = (run / "results.csv").read_bytes()
    chunks = sorted((run / "chunks").glob("*.npz"))
    assert len(chunks) == 3
    # 1: values changed, still a valid npz (checksum kept from the original)
    with np.load(chunks[0]) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["delay_s"] = arrays["delay_s"] + 1.0
    np.savez(chunks[0], **arrays)
    # 2: truncated; 3: one bit flipped
    chunks[1].write_bytes(chunks[1].read_bytes()[:100])
    raw = bytearray(chunks[2].read_bytes())
    with np.load(chunks[2]) as f:
        at = bytes(raw).index(f["delay_s"].tobytes())  # uncompressed: the array's bytes are in the file
    raw[at + 3] ^= 0x10
    chunks[2].write_bytes(bytes(raw))
    res = _run(acx, tmp_path, cfg)
    assert res.stderr.count("recomputing it") == 3, res.stderr
    assert "3 computed, 0 resumed" in res.stdout
    assert (run / "results.csv").read_bytes() == good
    assert json.loads((run / "run.json").read_text())["status"] == "complete"


def test_complete_run_stays_complete_and_temporaries_are_cleaned(tmp_path, acx):
    cfg = write(tmp_path, SMALL)
    _run(acx, tmp_path, cfg)
    run = tmp_path / "run"
    (run / ".results.csv.abc123.tmp").write_text("partial")
    (run / "chunks" / ".p0000-c00000.npz.x.tmp").write_text("partial")
    seen = []
    from acoustix.experiments import runner

    orig = runner.atomic_write_json

    def spy(path, obj):
        if path.name == "run.json":
            seen.append(obj["status"])
        orig(path, obj)

    runner.atomic_write_json = spy
    try:
        _run(acx, tmp_path, cfg)
    finally:
        runner.atomic_write_json = orig
    assert seen and set(seen) == {"complete"}, seen
    assert not list(run.glob(".*.tmp")) and not list((run / "chunks").glob(".*.tmp"))


def test_failure_at_run_time_marks_the_folder_failed(tmp_path, acx, monkeypatch):
    def boom(*args, **kw):
        raise ValueError("synthetic failure in compute")

    monkeypatch.setattr("acoustix.experiments.executors.compute_chunk", boom)
    cfg = write(tmp_path, SMALL)
    res = acx("run", cfg, "--out", tmp_path / "run")
    assert res.returncode != 0 and "Traceback" not in res.stderr
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["status"] == "failed" and "synthetic failure" in meta["error"]


def test_second_run_into_a_locked_folder_is_refused(tmp_path, acx):
    from acoustix.experiments.chunks import lock_run_dir

    cfg = write(tmp_path, SMALL)
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"config_hash": __import__("acoustix.experiments.config", fromlist=["x"]).load_config(cfg).hash(),
                                              "status": "running"}))
    import subprocess
    import sys

    # another process holds the lock
    holder = subprocess.Popen([sys.executable, "-c", "import fcntl, os, sys, time; fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT);"
                               "fcntl.flock(fd, fcntl.LOCK_EX); os.write(fd, b'4242'); print('locked', flush=True); time.sleep(60)",
                               str(run / ".lock")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        res = acx("run", cfg, "--out", run)
        one_line_error(res, "another acoustix run", "4242")
    finally:
        holder.kill()
        holder.wait()
    with lock_run_dir(run):
        pass


def test_files_take_the_umask_mode(tmp_path, acx):
    old = os.umask(0o022)
    try:
        cfg = write(tmp_path, SMALL)
        _run(acx, tmp_path, cfg)
    finally:
        os.umask(old)
    for name in ("results.csv", "run.json", "summary.json", "config.toml"):
        assert stat.S_IMODE((tmp_path / "run" / name).stat().st_mode) == 0o644, name


def test_results_csv_is_streamed(tmp_path, acx, monkeypatch):
    """No single string holding the whole CSV: the writer is fed in row blocks."""
    import csv as _csv

    from acoustix.experiments import runner

    sizes = []
    real = _csv.writer

    class Spy:
        def __init__(self, f, **kw):
            self.w = real(f, **kw)

        def writerow(self, row):
            self.w.writerow(row)

        def writerows(self, rows):
            rows = list(rows)
            sizes.append(len(rows))
            self.w.writerows(rows)

    orig = runner._write_csv
    monkeypatch.setattr(runner.csv, "writer", Spy)
    monkeypatch.setattr(runner, "_write_csv", lambda path, points, job, block_rows=65536: orig(path, points, job, block_rows=4))
    _run(acx, tmp_path, write(tmp_path, SMALL))
    assert sizes and max(sizes) <= 4
    rows = (tmp_path / "run" / "results.csv").read_text().splitlines()
    assert len(rows) - 1 == sum(sizes)

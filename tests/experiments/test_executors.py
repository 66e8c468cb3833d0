"""Distributed runs on a 2-worker Dask LocalCluster over loopback (free ports only).

Truth: the in-process run of the same config (itself checked against the image method in
test_runner.py); a Dask run must give the same bytes, survive a killed worker (its chunks recomputed
elsewhere, nothing lost or written twice), and resume after the client is killed with SIGKILL.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

distributed = pytest.importorskip("distributed")

from acoustix.errors import AcoustixError  # noqa: E402
from acoustix.experiments.config import load_config  # noqa: E402
from acoustix.experiments.executors import DaskExecutor, _bind  # noqa: E402
from acoustix.experiments.runner import run_experiment  # noqa: E402
from tests.experiments.slow import default_sigint, slow_chunks_env  # noqa: E402

TOML = """
name = "dask-test"
[receivers]
ranges_m = {start = 50.0, stop = 200.0, step = 10.0}
depths_m = {start = 10.0, stop = 90.0, step = 20.0}
[run]
chunk_size = 10
[output]
figures = false
[sweep]
"source.depth_m" = [30.0, 65.0]
"""
N_CHUNKS = 2 * 8  # 2 points x ceil(80 receivers / 10)
TASK_SLEEP_S = "0.3"  # per chunk on the workers, so kills land while tasks are in flight


def _quiet(msg):
    pass


@pytest.fixture(scope="module")
def config_path(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("cfg") / "dask.toml"
    p.write_text(TOML)
    return p


@pytest.fixture(scope="module")
def reference(config_path, tmp_path_factory) -> Path:
    """The in-process run: the bytes every distributed run must reproduce."""
    out = tmp_path_factory.mktemp("ref") / "run"
    run_experiment(load_config(config_path), out=out, progress=False, log=_quiet)
    return out


@pytest.fixture(scope="module")
def cluster():
    import logging

    # Worker processes (and any a nanny restarts) inherit this environment when they are spawned, so
    # the test-only start-up hook slows their chunks.
    saved = {k: os.environ.get(k) for k in slow_chunks_env(TASK_SLEEP_S)}
    os.environ.update(slow_chunks_env(TASK_SLEEP_S))
    cl = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", scheduler_port=0,
        dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}, silence_logs=logging.ERROR,
    )
    try:
        yield cl
    finally:
        cl.close(timeout=30)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _same_results(run: Path, reference: Path) -> None:
    assert (run / "results.csv").read_bytes() == (reference / "results.csv").read_bytes()
    assert (run / "summary.json").read_bytes() == (reference / "summary.json").read_bytes()
    assert len(list((run / "chunks").glob("*.npz"))) == N_CHUNKS


def test_dask_run_equals_in_process_run(tmp_path, config_path, reference, cluster):
    with DaskExecutor(scheduler=cluster.scheduler_address, connect_timeout_s=30) as ex:
        res = run_experiment(load_config(config_path), out=tmp_path / "run", progress=False, log=_quiet, executor=ex)
    assert res.chunks_computed == N_CHUNKS and res.chunks_resumed == 0
    workers = set(res.computed_by.values())
    assert len(res.computed_by) == N_CHUNKS and "in-process" not in workers
    assert len(workers) == 2, f"both workers should have taken chunks, got {workers}"
    _same_results(res.run_dir, reference)


def test_cli_scheduler_flag_submits_to_an_existing_cluster(tmp_path, config_path, reference, cluster, cli):
    r = cli("run", str(config_path), "--scheduler", cluster.scheduler_address, "--out", str(tmp_path / "run"),
            "--no-progress", cwd=tmp_path, timeout=120)
    assert r.returncode == 0, r.stderr
    assert f"({N_CHUNKS} computed, 0 resumed)" in r.stdout and "dask: scheduler tcp://127.0.0.1:" in r.stderr
    _same_results(tmp_path / "run", reference)


def test_worker_killed_mid_run_has_its_chunks_recomputed(tmp_path, config_path, reference, cluster):
    cfg = load_config(config_path)
    chunks = tmp_path / "run" / "chunks"
    with distributed.Client(cluster.scheduler_address, timeout=30) as watcher:
        watcher.wait_for_workers(2, timeout=60)
        pids = watcher.run(os.getpid)
        victim, victim_pid = sorted(pids.items())[0]
        killed: dict = {}

        def kill_mid_run():
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not killed:
                in_flight = watcher.processing(workers=[victim]).get(victim, ())
                if len(list(chunks.glob("*.npz"))) >= 2 and in_flight:
                    os.kill(victim_pid, signal.SIGKILL)
                    killed["keys"] = set(in_flight)
                time.sleep(0.01)

        t = threading.Thread(target=kill_mid_run, daemon=True)
        t.start()
        with DaskExecutor(scheduler=cluster.scheduler_address) as ex:
            res = run_experiment(cfg, out=tmp_path / "run", progress=False, log=_quiet, executor=ex)
        t.join(timeout=5)
    assert killed, "the worker was not killed while it held a chunk"
    # every chunk was written exactly once in this session, none lost ...
    assert res.chunks_computed == N_CHUNKS and len(res.computed_by) == N_CHUNKS
    # ... and what the victim held when it died came back from another worker
    stems = {key.split("-", 2)[2] for key in killed["keys"]}
    assert any(res.computed_by[s] != victim for s in stems), (killed, res.computed_by)
    _same_results(res.run_dir, reference)


def _descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (Linux /proc)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            if c not in out:
                out.add(c)
                todo.append(c)
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to find the cluster's processes")
@pytest.mark.parametrize("how", ["sigkill", "ctrl-c"])
def test_client_killed_then_rerun_resumes_identically(tmp_path, config_path, reference, cluster, how):
    out = tmp_path / "run"
    args = [sys.executable, "-m", "acoustix.cli.main", "run", str(config_path), "--workers", "2", "--out", str(out), "--no-progress"]
    env = dict(os.environ, JAX_PLATFORMS="cpu", **slow_chunks_env(TASK_SLEEP_S))
    # its own session, so Ctrl-C can be sent as a terminal does: SIGINT to the whole process group
    proc = subprocess.Popen(args, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=default_sigint)
    try:
        deadline = time.monotonic() + 120
        while len(list((out / "chunks").glob("*.npz"))) < 3:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no chunk appeared in time"
            time.sleep(0.02)
        cluster_procs = _descendants(proc.pid)
        if how == "sigkill":
            proc.send_signal(signal.SIGKILL)
            proc.communicate(timeout=30)
        else:
            os.killpg(proc.pid, signal.SIGINT)
            _, err = proc.communicate(timeout=60)
            assert proc.returncode == 130, err
            # the workers leave Ctrl-C to the client: one message, no worker tracebacks
            assert "run the same command again to resume" in err and "Traceback" not in err, err
    finally:
        if proc.poll() is None:
            proc.kill()
    # The workers exit on their own (SIGKILL: they notice that their parent is gone).
    deadline = time.monotonic() + 30
    while any(_alive(p) for p in cluster_procs) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [p for p in cluster_procs if _alive(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left, f"worker processes outlived the killed client: {left}"

    before = {p.name: p.stat().st_mtime_ns for p in (out / "chunks").glob("*.npz")}
    assert 3 <= len(before) < N_CHUNKS, "the kill must land mid-way"
    assert not (out / "results.csv").exists()
    # The rerun (on the running test cluster, to skip a second cluster start) resumes the folder.
    with DaskExecutor(scheduler=cluster.scheduler_address) as ex:
        res = run_experiment(load_config(config_path), out=out, progress=False, log=_quiet, executor=ex)
    assert (res.chunks_resumed, res.chunks_computed) == (len(before), N_CHUNKS - len(before))
    after = {p.name: p.stat().st_mtime_ns for p in (out / "chunks").glob("*.npz")}
    assert all(after[name] == t for name, t in before.items()), "finished chunks were recomputed"
    _same_results(out, reference)


def test_bad_executor_arguments_are_clear_errors(tmp_path, config_path, capsys):
    from acoustix.cli.main import main

    with pytest.raises(AcoustixError, match="workers"):
        DaskExecutor(workers=0)
    with pytest.raises(AcoustixError, match="not both"):
        DaskExecutor(workers=2, scheduler="tcp://127.0.0.1:1")
    # a scheduler nobody listens on: a free port, closed again
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ex = DaskExecutor(scheduler=f"127.0.0.1:{port}", connect_timeout_s=1)
    with pytest.raises(AcoustixError, match=f"--scheduler tcp://127.0.0.1:{port}: cannot connect"):
        run_experiment(load_config(config_path), out=tmp_path / "run", progress=False, log=_quiet, executor=ex)
    ex.close()
    assert main(["run", str(config_path), "--dashboard", ":0"]) == 2
    assert "acoustix: error: --dashboard applies to the local cluster of --workers N only" in capsys.readouterr().err
    assert main(["run", str(config_path), "--scheduler", "tcp://127.0.0.1:1", "--host", "0.0.0.0"]) == 2
    assert "acoustix: error: --host applies to the local cluster" in capsys.readouterr().err


def test_bind_keeps_local_cluster_endpoints_on_the_given_host():
    assert _bind(":8787", "127.0.0.1") == "127.0.0.1:8787"
    assert _bind("8787", "127.0.0.1") == "127.0.0.1:8787"
    assert _bind("0.0.0.0:8787", "127.0.0.1") == "0.0.0.0:8787"


def test_local_cluster_listens_on_loopback_only():
    psutil = pytest.importorskip("psutil")
    with DaskExecutor(workers=1, dashboard=":0") as ex:
        client = ex.start()
        assert client.scheduler.address.startswith("tcp://127.0.0.1:")
        assert "127.0.0.1" in client.dashboard_link
        me = psutil.Process()
        procs = [me, *me.children(recursive=True)]  # scheduler + nanny here, the worker in a child
        listening = []
        for p in procs:
            try:
                conns = p.net_connections(kind="inet") if hasattr(p, "net_connections") else p.connections(kind="inet")
            except psutil.Error:
                continue
            listening += [c.laddr for c in conns if c.status == psutil.CONN_LISTEN]
        ports = {a.port for a in listening}
        assert int(client.scheduler.address.rsplit(":", 1)[1]) in ports
        assert listening and all(a.ip == "127.0.0.1" for a in listening), listening


def test_interrupted_sync_traceback_is_dropped_and_nothing_else():
    """The one traceback distributed's utils.sync makes tornado log when Ctrl-C lands at the wrong moment
    (a NameError in its ``cancel`` callback) is filtered out of the client's log; other errors are not."""
    import logging

    from acoustix.experiments.executors import _InterruptedSyncFilter

    def record_of(filename, name):
        scope: dict = {}
        exec(compile(f"def {name}():\n    return future\n", filename, "exec"), scope)
        try:
            scope[name]()
        except NameError:
            info = sys.exc_info()
        return logging.LogRecord("tornado.application", logging.ERROR, __file__, 1, "Exception in callback", None, info)

    f = _InterruptedSyncFilter()
    assert not f.filter(record_of("/site-packages/distributed/utils.py", "cancel"))
    assert f.filter(record_of("/site-packages/distributed/utils.py", "other"))
    assert f.filter(record_of("/site-packages/tornado/ioloop.py", "cancel"))
    assert f.filter(logging.LogRecord("tornado.application", logging.ERROR, __file__, 1, "plain", None, None))

"""Where the runner's chunks are computed: in this process, or as tasks on a Dask cluster.

The runner decides *what* is computed (the chunks whose files are missing) and owns every file
write; an executor only decides *where* each chunk is computed and hands the arrays back in
completion order. Both executors call the same :func:`compute_chunk`, and the runner saves each
result with the same atomic writer under the same chunk name, so a run may be started in-process,
killed, and resumed on a cluster (or the other way round), and the assembled results are the same
bytes: a job's ``compute`` is a pure function of (config at the point, item indices), so its output
does not depend on the process that ran it (a job that draws random numbers derives its key from
the config and the indices, never from process state).

Dask (``dask.distributed``) is the engine for more than one process or machine: with ``workers=N``
a :class:`distributed.LocalCluster` of N single-threaded worker processes is started, bound to
127.0.0.1 (scheduler, workers and their HTTP endpoints; the dashboard is off unless an address is
given, and a bare port binds to the same host); with ``scheduler="tcp://HOST:PORT"`` the tasks go to
an existing cluster whose workers can import the same acoustix version. Each chunk is one task; a
worker that dies has its tasks rescheduled by the scheduler on the others (Dask's
``distributed.scheduler.allowed-failures`` bounds how often), and a result is written by the
client only once, when its future completes, so nothing is lost or written twice.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Iterator, Protocol

import numpy as np

from acoustix.errors import AcoustixError

@dataclass(frozen=True)
class ChunkTask:
    """One unit of work: chunk ``chunk`` of sweep point ``point``.

    Attributes:
        point: sweep point index.
        chunk: chunk index within the point.
        indices: the chunk's real item indices [n_real] (n_real <= chunk size).
    """

    point: int
    chunk: int
    indices: np.ndarray


def compute_chunk(job_name: str, point_cfg: Any, indices: np.ndarray, chunk_size: int) -> dict[str, np.ndarray]:
    """Compute one chunk; the same code runs in-process and on a Dask worker, at the precision its
    process's entry point set (the runner in-process, :func:`_dask_task` on a worker).

    The indices are padded to ``chunk_size`` by repeating the last one, so every chunk of a point
    has one compiled shape; the padding rows are dropped again.

    Returns: the job's arrays, each [n_real, ...].
    """
    from acoustix.experiments.jobs import get_job

    n = len(indices)
    padded = np.concatenate([indices, np.full(chunk_size - n, indices[-1])]) if n < chunk_size else indices
    arrays = get_job(job_name).compute(point_cfg, padded)
    return {k: np.asarray(v)[:n] for k, v in arrays.items()}


def _dask_task(job_name: str, precision: str, point_cfg: Any, indices: np.ndarray, chunk_size: int):
    """:func:`compute_chunk` on a Dask worker (the worker's entry point: a worker process starts with
    JAX's defaults, so it takes the run's precision first); also returns the worker's address."""
    from distributed import get_worker

    from acoustix.precision import set_precision

    set_precision(precision)
    return compute_chunk(job_name, point_cfg, indices, chunk_size), get_worker().address


class Executor(Protocol):
    """Computes chunk tasks somewhere and yields ``(task, arrays, where)`` as each one finishes."""

    def run(self, job_name: str, precision: str, chunk_size: int, tasks: list[ChunkTask],
            point_cfgs: list[Any], key_prefix: str) -> Iterator[tuple[ChunkTask, dict[str, np.ndarray], str]]: ...

    def describe(self) -> dict: ...


class InProcessExecutor:
    """The default: chunks computed one after another, in plan order, in this process."""

    def run(self, job_name, precision, chunk_size, tasks, point_cfgs, key_prefix):
        for task in tasks:
            yield task, compute_chunk(job_name, point_cfgs[task.point], task.indices, chunk_size), "in-process"

    def describe(self) -> dict:
        return {"kind": "in-process"}

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


_MAX_LOCAL_WORKERS = max(64, 4 * (os.cpu_count() or 1))


def _is_loopback(host: str) -> bool:
    return host in ("localhost", "::1") or host.startswith("127.")


def _check_host(host: str) -> None:
    import ipaddress

    if host == "localhost":
        return
    try:
        ipaddress.ip_address(host)
    except ValueError:
        import re

        if not re.fullmatch(r"[A-Za-z0-9]([A-Za-z0-9.-]{0,252})", host or ""):
            raise AcoustixError(f"--host: expected an IP address or host name to bind to, got {host!r}") from None


def _check_address(address: str, tls: bool) -> None:
    """``tcp://HOST:PORT`` (or ``tls://`` with --tls-*), checked before anything connects."""
    import re

    m = re.fullmatch(r"(tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9][A-Za-z0-9.-]*):(\d{1,5})", address)
    if not m or not 1 <= int(m.group(3)) <= 65535:
        raise AcoustixError(f"--scheduler: expected tcp://HOST:PORT (port 1..65535), got {address!r}")
    if m.group(1) == "tls" and not tls:
        raise AcoustixError(f"--scheduler {address}: a tls:// scheduler needs --tls-ca-file, --tls-cert and --tls-key")


def _check_tls(tls):
    if tls is None or not any(tls):
        return None
    if not all(tls):
        raise AcoustixError("--tls-ca-file, --tls-cert and --tls-key go together: give all three")
    from pathlib import Path

    for flag, f in zip(("--tls-ca-file", "--tls-cert", "--tls-key"), tls):
        if not Path(f).is_file():
            raise AcoustixError(f"{flag} {f}: no such file")
    return tuple(str(f) for f in tls)


def _bind(address: str, host: str) -> str:
    """``"8787"`` or ``":8787"`` -> ``"HOST:8787"``; an address with a host is kept as given."""
    address = str(address)
    if ":" not in address:
        address = ":" + address
    return host + address if address.startswith(":") else address


class DaskExecutor:
    """Chunks as tasks on a ``dask.distributed`` cluster: a new LocalCluster or an existing scheduler.

    Args:
        workers: start a LocalCluster of this many worker processes (one thread each: a chunk is
            one jit-compiled batched call, which already uses the process's cores).
        scheduler: address of an existing scheduler (``tcp://HOST:PORT``); exclusive with workers.
        host: interface the LocalCluster binds to (default loopback only).
        dashboard: dashboard address for the LocalCluster (``":8787"`` binds to ``host``); None
            disables it (the scheduler's bare HTTP endpoint then takes a free port on ``host``).
        connect_timeout_s: how long to wait for the scheduler and for a first worker.

    The cluster is started (or connected to) on the first :meth:`run` with work to do, so a run
    that only resumes saved chunks starts nothing. :meth:`close` closes what this object opened.
    """

    def __init__(self, *, workers: int | None = None, scheduler: str | None = None, host: str = "127.0.0.1",
                 dashboard: str | None = None, connect_timeout_s: float = 30.0, log=lambda msg: None,
                 tls: tuple[str, str, str] | None = None):
        if (workers is None) == (scheduler is None):
            raise AcoustixError("give either a number of workers or a scheduler address, not both")
        if workers is not None and not 1 <= workers <= _MAX_LOCAL_WORKERS:
            raise AcoustixError(f"--workers: expected a whole number in 1..{_MAX_LOCAL_WORKERS}, got {workers}")
        if scheduler is not None and "://" not in scheduler:
            scheduler = f"{'tls' if tls else 'tcp'}://{scheduler}"
        if scheduler is not None:
            _check_address(scheduler, tls is not None)
        _check_host(host)
        self.tls = _check_tls(tls)
        if workers is not None and not _is_loopback(host) and self.tls is None:
            import logging

            logging.getLogger(__name__).warning(f"dask: warning: the local cluster listens on {host}: anyone who can reach it can submit tasks, i.e. run "
                "code as you (Dask tasks are pickled functions); give --tls-ca-file/--tls-cert/--tls-key to require TLS")
        self.workers, self.scheduler, self.host = workers, scheduler, host
        self.dashboard = None if dashboard is None else _bind(dashboard, host)
        self.connect_timeout_s = connect_timeout_s
        self.log = log
        self.client = None
        self.cluster = None

    # -- lifecycle -------------------------------------------------------------------------------
    def start(self):
        """Start the LocalCluster or connect to the scheduler (once); returns the Client."""
        if self.client is not None:
            return self.client
        import logging

        _quiet_interrupted_sync()

        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise AcoustixError("--workers/--scheduler need dask.distributed, which is not installed: "
                                "pip install 'acoustix[dask]'") from None
        security = self._security()
        extra = {} if security is None else {"security": security, "protocol": "tls://"}
        if self.workers is not None:
            self.cluster = LocalCluster(
                n_workers=self.workers, threads_per_worker=1, processes=True, host=self.host, scheduler_port=0,
                dashboard_address=self.dashboard,
                # the scheduler's HTTP endpoint (health, metrics) exists even without a dashboard:
                # keep it on the bind host and a free port rather than 8787 on every interface
                scheduler_kwargs=None if self.dashboard else {"dashboard_address": f"{self.host}:0"},
                silence_logs=logging.ERROR,
                preload=["acoustix.experiments._dask_worker"],  # workers leave Ctrl-C to the client
                **extra,
            )
            self.client = Client(self.cluster, timeout=self.connect_timeout_s, **({"security": security} if security else {}))
            link = f", dashboard {self.client.dashboard_link}" if self.dashboard else ""
            self.log(f"dask: LocalCluster {self.cluster.scheduler_address} with {self.workers} worker(s){link}")
        else:
            try:
                self.client = Client(self.scheduler, timeout=self.connect_timeout_s, **({"security": security} if security else {}))
            except (OSError, TimeoutError, ValueError, TypeError) as exc:
                raise AcoustixError(f"--scheduler {self.scheduler}: cannot connect ({exc})") from None
            try:
                self.client.wait_for_workers(1, timeout=self.connect_timeout_s)
            except TimeoutError:
                self.close()
                raise AcoustixError(f"--scheduler {self.scheduler}: no worker joined within {self.connect_timeout_s:g} s") from None
            self._check_worker_versions()
            self.log(f"dask: scheduler {self.scheduler} with {len(self.client.scheduler_info()['workers'])} worker(s)")
        return self.client

    def _security(self):
        """``distributed.security.Security`` requiring TLS from the --tls-* files, or None."""
        if self.tls is None:
            return None
        from distributed.security import Security

        ca, cert, key = self.tls
        return Security(tls_ca_file=ca, tls_client_cert=cert, tls_client_key=key, tls_scheduler_cert=cert, tls_scheduler_key=key,
                        tls_worker_cert=cert, tls_worker_key=key, require_encryption=True)

    def _check_worker_versions(self) -> None:
        import acoustix

        versions = self.client.run(_acoustix_version)
        wrong = {w: v for w, v in versions.items() if v != acoustix.__version__}
        if wrong:
            self.close()
            raise AcoustixError(
                f"--scheduler {self.scheduler}: workers run another acoustix than this one ({acoustix.__version__}): "
                + ", ".join(f"{w}: {v}" for w, v in sorted(wrong.items()))
            )

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- work ------------------------------------------------------------------------------------
    def run(self, job_name, precision, chunk_size, tasks, point_cfgs, key_prefix):
        if not tasks:
            return
        client = self.start()  # first: says how to install Dask when it is missing
        from distributed import as_completed
        from distributed.scheduler import KilledWorker

        by_key = {}
        futures = []
        for task in tasks:
            # Named keys: readable in the dashboard, and unique per (config, point, chunk).
            key = f"{key_prefix}-p{task.point:04d}-c{task.chunk:05d}"
            fut = client.submit(_dask_task, job_name, precision, point_cfgs[task.point], task.indices, chunk_size, key=key)
            by_key[key] = task
            futures.append(fut)
        try:
            for fut in as_completed(futures):
                try:
                    arrays, where = fut.result()  # re-raises the task's own exception, with its traceback
                except KilledWorker as exc:
                    raise AcoustixError(
                        f"chunk {fut.key}: the workers computing it died too often ({exc}); "
                        "out of memory? the saved chunks are kept, run again to resume"
                    ) from None
                fut.release()
                yield by_key[fut.key], arrays, where
        finally:
            # Ctrl-C, an error, or the runner stopping early: drop whatever is still queued.
            pending = [f for f in futures if not f.done()]
            if pending and self.client is not None:
                self.client.cancel(pending)

    def describe(self) -> dict:
        info: dict = {"kind": "dask"}
        if self.workers is not None:
            info.update(cluster="LocalCluster", workers=self.workers, host=self.host)
        else:
            info.update(scheduler=self.scheduler)
        if self.client is not None:
            info["scheduler_address"] = self.client.scheduler.address
        return info


class _InterruptedSyncFilter:
    """Drops the traceback distributed's ``utils.sync`` makes tornado log when Ctrl-C interrupts a blocking
    client call at the wrong moment (its ``cancel`` callback reads a ``future`` not yet assigned: a
    NameError inside distributed, seen once in a CI run). The run's own one-line Ctrl-C message stays."""

    def filter(self, record) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if not isinstance(exc, NameError):
            return True
        tb = exc.__traceback__
        while tb is not None and tb.tb_next is not None:
            tb = tb.tb_next
        code = tb.tb_frame.f_code if tb is not None else None
        return not (code is not None and code.co_name == "cancel" and code.co_filename.replace("\\", "/").endswith("distributed/utils.py"))


_SYNC_FILTER = _InterruptedSyncFilter()


def _quiet_interrupted_sync() -> None:
    import logging

    log = logging.getLogger("tornado.application")
    if _SYNC_FILTER not in log.filters:
        log.addFilter(_SYNC_FILTER)


def _acoustix_version() -> str:
    import acoustix

    return acoustix.__version__

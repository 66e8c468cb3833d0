"""Chunk files that prove their own integrity, and the run folder's lock.

A chunk file is an ``.npz`` of the job's arrays plus two entries: ``__config_hash__`` (the run's
config hash) and ``__checksum__``, a SHA-256 over the config hash and every array's name, dtype,
shape and bytes. :func:`load_chunk` returns the arrays only when the file opens, belongs to this
config and its checksum matches; anything else (truncated, bit-flipped, values edited into a still
valid ``.npz``, a chunk of another config, a file from before checksums) is reported as the reason
it is unusable, so the runner recomputes it with a warning instead of trusting it or failing on
every rerun.

:func:`lock_run_dir` takes an exclusive ``fcntl`` lock on ``<run>/.lock`` for as long as a run
writes into the folder, so a second run into the same folder stops at once with a clear message
instead of computing the same chunks twice.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from pathlib import Path

import numpy as np

from acoustix.errors import AcoustixError

__all__ = ["chunk_checksum", "save_chunk", "load_chunk", "lock_run_dir"]

_HASH_KEY = "__config_hash__"
_SUM_KEY = "__checksum__"


def chunk_checksum(arrays: dict[str, np.ndarray], cfg_hash: str) -> str:
    """SHA-256 (hex) of the config hash and the arrays (sorted by name: name, dtype, shape, bytes)."""
    h = hashlib.sha256(cfg_hash.encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"\0{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_chunk(path: Path, arrays: dict[str, np.ndarray], cfg_hash: str) -> None:
    """Write one chunk atomically, with the config hash and the checksum."""
    from acoustix.experiments.io import atomic_save_npz

    arrays = {k: np.asarray(v) for k, v in arrays.items() if k not in (_HASH_KEY, _SUM_KEY)}
    atomic_save_npz(path, {**arrays, _HASH_KEY: np.asarray(cfg_hash), _SUM_KEY: np.asarray(chunk_checksum(arrays, cfg_hash))})


def load_chunk(path: Path, cfg_hash: str) -> tuple[dict[str, np.ndarray] | None, str | None]:
    """(arrays, None) for a sound chunk of this config; (None, reason) otherwise (reason None when
    the file simply does not exist yet)."""
    if not Path(path).exists():
        return None, None
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except Exception as exc:  # BadZipFile, zlib.error, ValueError, OSError, EOFError: unreadable either way
        return None, f"unreadable ({type(exc).__name__}: {exc})"
    stored_hash = str(arrays.pop(_HASH_KEY, ""))
    stored_sum = str(arrays.pop(_SUM_KEY, ""))
    if stored_hash != cfg_hash:
        return None, f"belongs to another config (hash {stored_hash or 'none'})"
    if not stored_sum:
        return None, "has no checksum (written by an older acoustix)"
    if chunk_checksum(arrays, cfg_hash) != stored_sum:
        return None, "checksum mismatch (its contents were changed or damaged)"
    return arrays, None


@contextlib.contextmanager
def lock_run_dir(run_dir: Path):
    """Hold an exclusive lock on ``run_dir`` (``<run>/.lock``) for the block; refuse if another
    process holds it."""
    import fcntl

    path = Path(run_dir) / ".lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            other = os.pread(fd, 64, 0).decode(errors="replace").strip() or "another process"
            raise AcoustixError(f"{run_dir}: another acoustix run (pid {other}) is writing into this folder; wait for it to "
                                "finish, or start a separate run with --fresh") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        os.close(fd)  # closing releases the lock

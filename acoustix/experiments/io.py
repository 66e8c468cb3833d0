"""Atomic file writes: write a temporary file in the same folder, fsync, then rename over the target.

A reader (or a resumed run) therefore sees either the old file or the complete new one, never a
partial write, even if the process is killed with SIGKILL mid-write.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np


def atomic_write_bytes(path: Path, data: bytes) -> None:
    with atomic_writer(path, binary=True) as f:
        f.write(data)


@contextlib.contextmanager
def atomic_writer(path: Path, *, binary: bool = False):
    """A file handle (text, or bytes with ``binary``) whose contents replace ``path`` atomically when
    the block ends without an error (temporary file in the same folder, fsync, rename); on an error
    the temporary is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with (os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8", newline="")) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        _apply_umask(tmp)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _apply_umask(path) -> None:
    """``mkstemp`` creates 0600 files; give the result the mode an ordinary ``open`` would (0666 & ~umask)."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, 0o666 & ~mask)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: Path, obj) -> None:
    atomic_write_text(path, dumps_strict(obj, indent=2) + "\n")


def strict_jsonable(obj):
    """``obj`` with every non-finite float (NaN, +-Infinity, also inside NumPy values) replaced by
    None, so it serialises as strict JSON (``null``): the documented choice for every JSON file
    acoustix writes (RFC 8259 has no NaN/Infinity tokens, and most parsers reject them)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_jsonable(v) for v in obj]
    if isinstance(obj, (np.generic, np.ndarray)):
        return strict_jsonable(obj.tolist())
    return obj


def dumps_strict(obj, **kw) -> str:
    """``json.dumps`` that never writes NaN/Infinity (see :func:`strict_jsonable`)."""
    return json.dumps(strict_jsonable(obj), allow_nan=False, default=json_default, **kw)


def atomic_save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def remove_stale_temporaries(folder: Path) -> int:
    """Delete temporaries left by a killed writer; returns how many."""
    n = 0
    for tmp in Path(folder).glob(".*.tmp"):
        tmp.unlink(missing_ok=True)
        n += 1
    return n


def json_default(o):
    """``json.dumps`` default for NumPy scalars and arrays and paths."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")

"""Slow chunks for tests that interrupt runs (the hook is ``slow_chunks/sitecustomize.py``)."""

from __future__ import annotations

import os
from pathlib import Path

SLEEP_ENV = "ACOUSTIX_TEST_CHUNK_SLEEP_S"
HOOK_DIR = Path(__file__).resolve().parent / "slow_chunks"


def slow_chunks_env(seconds: float | str) -> dict[str, str]:
    """Environment variables that make every chunk of a Python process started with them (and of its
    Dask workers) sleep ``seconds`` after computing."""
    path = os.pathsep.join(p for p in (str(HOOK_DIR), os.environ.get("PYTHONPATH", "")) if p)
    return {"PYTHONPATH": path, SLEEP_ENV: str(seconds)}


def default_sigint() -> None:
    """``preexec_fn`` for a child the test will Ctrl-C: SIGINT back to its default disposition. A
    test run started in the background by a non-interactive shell inherits SIGINT *ignored*, and
    Python then installs no KeyboardInterrupt handler, so the child would never see the Ctrl-C."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)

"""Feedback for long stages: anything that runs longer than ~2 s says what it is doing, on stderr.

:func:`stage` wraps one step of a command. A step that ends within ``after_s`` prints nothing. One
that takes longer prints ``acoustix: <what> ...`` when ``after_s`` has passed; on a terminal the line
then counts the seconds and is replaced by ``acoustix: <what>: 12.3 s`` at the end; otherwise (a log,
CI) the start line and the end line are printed once each. ``ACOUSTIX_PROGRESS=0`` silences it;
``ACOUSTIX_PROGRESS=1`` prints every stage's line even when it is quick.

Stage wall times can be recorded into a dict (``record=``), which is how ``run.json`` lists them.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from contextlib import contextmanager

__all__ = ["stage", "AFTER_S"]

AFTER_S = 2.0
_ENV = "ACOUSTIX_PROGRESS"
_lock = threading.Lock()


def _mode() -> str:
    v = os.environ.get(_ENV, "").strip().lower()
    if v in ("0", "off", "no", "false"):
        return "off"
    if v in ("1", "all", "yes", "true"):
        return "all"
    return "auto"


@contextmanager
def stage(what: str, *, record: dict | None = None, key: str | None = None, after_s: float = AFTER_S, stream=None):
    """Run the ``with`` body as one announced stage.

    Args:
        what: what the stage does, e.g. "tracing 2048 rays to 3116 receivers".
        record: if given, ``record[key]`` gets the stage's wall time in seconds.
        key: the name in ``record`` (default: ``what``).
        after_s: stages shorter than this print nothing.
        stream: where the lines go (default ``sys.stderr``).
    """
    out = stream or sys.stderr
    mode = _mode()
    tty = bool(getattr(out, "isatty", lambda: False)())
    t0 = time.perf_counter()
    done = threading.Event()
    shown = threading.Event()

    def write(text: str) -> None:
        with _lock:
            try:
                out.write(text)
                out.flush()
            except (OSError, ValueError):  # a closed stream must not break the computation
                pass

    def watch() -> None:
        if not shown.is_set():
            if done.wait(after_s):
                return
            shown.set()
            if not tty:
                write(f"acoustix: {what} ...\n")
                return
        elif not tty:
            return
        while True:
            write(f"\r\033[Kacoustix: {what} ... {time.perf_counter() - t0:.0f} s")
            if done.wait(0.5):
                return

    watcher = None
    if mode == "all":  # announced at once, however quick
        shown.set()
        if not tty:
            write(f"acoustix: {what} ...\n")
    if mode != "off":
        watcher = threading.Thread(target=watch, daemon=True, name="acoustix-progress")
        watcher.start()
    try:
        yield
    finally:
        elapsed = time.perf_counter() - t0
        done.set()
        if watcher is not None:
            watcher.join()
        if record is not None:
            record[key or what] = elapsed
        if shown.is_set():
            write((f"\r\033[K" if tty else "") + f"acoustix: {what}: {elapsed:.1f} s\n")

"""The persistent compilation cache: compile each program once per machine, not once per process.

JAX compiles every jitted program again in each new process unless its persistent compilation cache
is configured. The ``acoustix`` command line turns it on before it runs a command; a library user turns
it on with one call::

    import acoustix
    acoustix.enable_compilation_cache()          # ~/.cache/acoustix/jax (or $ACOUSTIX_CACHE_DIR)

Where the cache lives, in order:

1. the ``path`` argument of :func:`enable_compilation_cache`;
2. ``$ACOUSTIX_CACHE_DIR``; the value ``off`` (or ``0``, ``none``, ``false``, ``no``) disables the cache;
3. ``$JAX_COMPILATION_CACHE_DIR``, if the user set JAX's own variable;
4. the user's cache directory: ``$XDG_CACHE_HOME/acoustix/jax`` (``~/.cache/acoustix/jax``) on Linux,
   ``~/Library/Caches/acoustix/jax`` on macOS, ``%LOCALAPPDATA%\\acoustix\\jax`` on Windows.

Entries are keyed by the program, the JAX/jaxlib version, the backend and the compiler flags, so a
stale entry is never used; deleting the folder is always safe. JAX warns that a cache folder others can
write to lets them run code as you: keep it private (it is created with mode 0700).

Nothing here imports JAX unless JAX is already imported: before that, the settings go into the
``JAX_*`` environment variables that JAX reads when it is first imported (they are inherited by worker
processes, e.g. a local Dask cluster, too).
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

__all__ = ["CACHE_DIR_ENV", "MIN_COMPILE_ENV", "DISABLE_VALUES", "MIN_COMPILE_TIME_S", "cache_dir", "default_cache_dir",
           "enable_compilation_cache", "disable_compilation_cache"]

CACHE_DIR_ENV = "ACOUSTIX_CACHE_DIR"
MIN_COMPILE_ENV = "ACOUSTIX_CACHE_MIN_COMPILE_S"
DISABLE_VALUES = frozenset({"off", "0", "none", "false", "no"})
# Programs that compile faster than this are not written. JAX's own default (1 s) suits slow network
# file systems; on a local disk even the small programs of eager operations (host-side setup: step
# budgets, tables) load several times faster than XLA:CPU compiles them: 120 distinct small programs
# took 14.3 s compiled and 2.5 s loaded (same machine, load 21). A run adds a few KB per program.
MIN_COMPILE_TIME_S = 0.0

_JAX_DIR = "jax_compilation_cache_dir"
_JAX_MIN_TIME = "jax_persistent_cache_min_compile_time_secs"
_JAX_MIN_SIZE = "jax_persistent_cache_min_entry_size_bytes"


def default_cache_dir() -> Path:
    """The per-user cache folder for acoustix's compiled programs (not created here)."""
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        xdg = os.environ.get("XDG_CACHE_HOME", "")
        # the XDG spec: a relative XDG_CACHE_HOME is invalid and must be ignored
        base = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".cache"
    return base / "acoustix" / "jax"


def cache_dir() -> Path | None:
    """The folder the cache uses by default: ``$ACOUSTIX_CACHE_DIR`` if set (None when it says
    ``off``), else ``$JAX_COMPILATION_CACHE_DIR``, else :func:`default_cache_dir`."""
    value = os.environ.get(CACHE_DIR_ENV, "").strip()
    if value.lower() in DISABLE_VALUES:
        return None
    value = value or os.environ.get(_JAX_DIR.upper(), "").strip()
    if value:
        return Path(value).expanduser().absolute()
    return default_cache_dir()


def enable_compilation_cache(path: str | os.PathLike | None = None, *,
                             min_compile_time_s: float | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache for this process (and processes it starts).

    Args:
        path: the cache folder; default :func:`cache_dir` (``$ACOUSTIX_CACHE_DIR`` or the user's
            cache directory). With ``$ACOUSTIX_CACHE_DIR=off`` and no ``path`` the cache stays off.
        min_compile_time_s: programs compiling faster than this (seconds) are not written; default
            ``$ACOUSTIX_CACHE_MIN_COMPILE_S``, else :data:`MIN_COMPILE_TIME_S` (0: every program).

    Returns:
        The folder in use, or None when the cache is disabled or the folder cannot be created (then a
        warning says why; nothing else changes).

    Call it before the first compilation: programs compiled earlier in the process are not written
    back. Calling it again with another folder moves the cache.
    """
    folder = Path(path).expanduser().absolute() if path is not None else cache_dir()
    if folder is None:
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    except OSError as exc:
        warnings.warn(f"acoustix: compilation cache disabled: cannot create {folder} ({exc.strerror or exc}); "
                      f"set {CACHE_DIR_ENV} to a writable folder, or to 'off'", RuntimeWarning, stacklevel=2)
        return None
    if min_compile_time_s is None:
        text = os.environ.get(MIN_COMPILE_ENV, "").strip()
        try:
            min_compile_time_s = float(text) if text else MIN_COMPILE_TIME_S
        except ValueError:
            from acoustix.errors import AcoustixError

            raise AcoustixError(f"${MIN_COMPILE_ENV}: expected seconds (a number), got {text!r}") from None
    settings = {_JAX_DIR: str(folder), _JAX_MIN_TIME: float(min_compile_time_s), _JAX_MIN_SIZE: 0}
    if "jax" in sys.modules:
        _update_jax(settings)
    for key, value in settings.items():  # read by JAX at import, here and in child processes
        os.environ[key.upper()] = str(value)
    return folder


def disable_compilation_cache() -> None:
    """Turn the persistent cache off for this process (programs already loaded stay loaded)."""
    os.environ.pop(_JAX_DIR.upper(), None)
    if "jax" in sys.modules:
        _update_jax({_JAX_DIR: None})


def _update_jax(settings: dict) -> None:
    import jax
    from jax.experimental.compilation_cache import compilation_cache as cc

    if settings.get(_JAX_DIR) != jax.config.jax_compilation_cache_dir:
        cc.reset_cache()  # JAX opens its cache once; forget the old folder so the new one is used
    for key, value in settings.items():
        jax.config.update(key, value)

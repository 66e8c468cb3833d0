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

JAX's cache saves the XLA compile, but every new process still traces the Python function to a jaxpr
and lowers it to StableHLO (and hashes that) before it can look the executable up: for the ray tracer
that is a large part of a warm process's overhead. :func:`persistent_jit` is ``jax.jit`` that keeps
the compiled executable under its own key in ``<cache folder>/programs/`` (the acoustix code, the
JAX version, the machine, the function, its argument shapes/dtypes and its static arguments), so a
later process loads it and calls it without tracing, lowering or hashing anything.
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

__all__ = ["CACHE_DIR_ENV", "MIN_COMPILE_ENV", "DISABLE_VALUES", "MIN_COMPILE_TIME_S", "FAST_COMPILE_FLAG", "cache_dir",
           "default_cache_dir", "enable_compilation_cache", "disable_compilation_cache", "persistent_jit", "programs_dir",
           "request_fast_cpu_compiles"]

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
    back. Calling it again with another folder moves the cache. It also asks XLA:CPU for its
    faster-compiling emitters (:func:`request_fast_cpu_compiles`), cache or not.
    """
    request_fast_cpu_compiles()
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


# XLA:CPU's older (LLVM IR) fusion emitters compile acoustix's programs much faster than its MLIR fusion
# emitters, with the same results: the thesis arrivals' tracer program 3.6-4.0 s -> 2.6 s, its entry
# program 1.6 -> 1.1 s (byte-identical output); its run time within a few per cent (Munk's fine fan
# 0.60 -> 0.69 s, the thesis fan unchanged). Known to jaxlib 0.10 and 0.12; an XLA_FLAGS flag that a
# jaxlib does not know stops the process, so older ones are left alone.
FAST_COMPILE_FLAG = "--xla_cpu_use_fusion_emitters"
_FAST_COMPILE_MIN_JAXLIB = (0, 10)


def request_fast_cpu_compiles() -> bool:
    """Ask XLA:CPU for its faster-compiling fusion emitters (``--xla_cpu_use_fusion_emitters=false`` in
    ``$XLA_FLAGS``; results unchanged, programs compile about 30 % faster). Called by
    :func:`enable_compilation_cache`. Changes nothing, and returns False, when ``$XLA_FLAGS`` already
    names that flag (the user's choice wins), when JAX has already started its backend (XLA reads the
    flags once), or when the installed jaxlib is older than 0.10 (it may not know the flag)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if FAST_COMPILE_FLAG in flags or _backend_started() or _jaxlib_version() < _FAST_COMPILE_MIN_JAXLIB:
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {FAST_COMPILE_FLAG}=false".strip()
    return True


def _backend_started() -> bool:
    if "jax" not in sys.modules:
        return False
    from acoustix.parallel import _backend_started as started

    return started()


def _jaxlib_version() -> tuple[int, ...]:
    from importlib import metadata

    try:
        text = metadata.version("jaxlib")
    except metadata.PackageNotFoundError:
        return (0,)
    parts = []
    for piece in text.split(".")[:2]:
        digits = "".join(ch for ch in piece if ch.isdigit())
        parts.append(int(digits) if digits else 0)
    return tuple(parts)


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


# ---------------------------------------------------------------------------------------------
# persistent_jit: executables under acoustix's own key, loaded without tracing or lowering

_FORMAT = "2"  # bump when the key or file layout changes (2: the devices a program runs on are stored)
_SUFFIX = ".xla"


def programs_dir() -> Path | None:
    """Where :func:`persistent_jit` keeps compiled programs: ``programs/`` in the compilation cache
    folder in use (None while the compilation cache is off, and then nothing is stored)."""
    if "jax" not in sys.modules:
        return None
    import jax

    folder = jax.config.jax_compilation_cache_dir
    return Path(folder) / "programs" if folder else None


_CODE_HASH: list[str] = []


def _code_fingerprint() -> str:
    """A hash of the acoustix sources (every .py file of the package), computed once per process: a
    stored program is used only by the code that produced it, released or not (~15 ms)."""
    if not _CODE_HASH:
        import hashlib

        root = Path(__file__).resolve().parent
        h = hashlib.sha256()
        for path in sorted(root.rglob("*.py")):
            h.update(path.relative_to(root).as_posix().encode())
            h.update(path.read_bytes())
        _CODE_HASH.append(h.hexdigest())
    return _CODE_HASH[0]


def _source_hash(fun) -> str:
    """A hash of the file that defines ``fun`` (for functions outside acoustix; acoustix's own code is
    covered by :func:`_code_fingerprint`), or of its bytecode when there is no file."""
    import hashlib
    import inspect

    try:
        return hashlib.sha256(Path(inspect.getsourcefile(fun) or "").read_bytes()).hexdigest()
    except (OSError, TypeError):
        code = getattr(fun, "__code__", None)
        return hashlib.sha256(repr((code.co_code, code.co_consts, code.co_names)).encode() if code else b"").hexdigest()


def _machine() -> str:
    """The CPU model and feature flags (an executable holds machine code for this CPU), once per process."""
    if not _MACHINE:
        import platform

        text = platform.machine() + platform.processor()
        try:
            with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
                text += next((line for line in f if line.startswith(("flags", "Features"))), "")
        except OSError:
            pass
        _MACHINE.append(text)
    return _MACHINE[0]


_MACHINE: list[str] = []


def persistent_jit(fun=None, *, static_argnames: tuple[str, ...] | str = (), compiler_options: dict | None = None):
    """``jax.jit(fun, static_argnames=...)`` whose compiled programs persist across processes.

    Called from host code (no argument is a tracer) with the compilation cache on
    (:func:`enable_compilation_cache`), the program for these argument shapes, dtypes and static
    values is compiled once and its executable written to :func:`programs_dir`; a later process
    reads it back and calls it, skipping the Python tracing, the lowering to StableHLO and JAX's
    cache lookup. The results are those of ``jax.jit(fun)`` (the same program, compiled once).
    Called inside a trace (``jit``, ``grad``, ``vmap``), with the cache off, or for a program whose
    executable cannot be serialized, it is plain ``jax.jit``. The jitted function's own methods
    (``lower``, ``trace``, ``_cache_size``, ...) are available on the result.

    The key: the acoustix sources (a hash of the package's files), the acoustix, JAX and jaxlib
    versions, the backend, its platform version, device kind and count, the CPU's feature flags,
    ``$XLA_FLAGS``, ``jax_enable_x64`` and the default matmul precision, the function's module and
    name and the contents of the file defining it, the argument tree (with its static fields), every
    argument leaf's shape, dtype and weak type, and the static arguments' ``repr``. So a function
    whose code lives outside acoustix and outside its own file (a helper module you edit) can be
    served a stale program: use plain ``jax.jit`` for such code, or clear the folder. A static value or tree whose ``repr`` is elided
    (``...``) or holds a memory address is not stored (its ``repr`` would not identify it). An
    unreadable or corrupt file gives a RuntimeWarning, is removed, and the program is compiled again.
    A file holds pickled tree structures and machine code: as with JAX's own cache, a folder others
    can write lets them run code as you; keep it private (it is created with mode 0700).

    ``compiler_options``: XLA options of this program's compile (``jax.jit``'s ``compiler_options``,
    part of the key), e.g. ``{"xla_backend_optimization_level": 0}`` for a program that runs briefly
    but compiles long.

    Usable as a decorator: ``@persistent_jit`` or ``@partial(persistent_jit, static_argnames=("n",))``.
    """
    if fun is None:
        return lambda f: persistent_jit(f, static_argnames=static_argnames, compiler_options=compiler_options)
    return _PersistentJit(fun, (static_argnames,) if isinstance(static_argnames, str) else tuple(static_argnames), compiler_options)


class _PersistentJit:
    def __init__(self, fun, static_argnames: tuple[str, ...], compiler_options: dict | None = None):
        import functools
        import inspect

        import jax

        self._options = dict(compiler_options or {})
        self._jitted = jax.jit(fun, static_argnames=static_argnames)  # inlined in the stored program's jit (no options there)
        self._top = jax.jit(fun, static_argnames=static_argnames, compiler_options=self._options) if self._options else self._jitted
        self._static = frozenset(static_argnames)
        self._signature = inspect.signature(fun)
        self._name = f"{fun.__module__}.{fun.__qualname__}"
        self._source = _source_hash(fun)
        self._programs: dict[str, tuple] = {}  # key -> (compiled call over the leaves, output tree), this process
        self._plain: set[str] = set()  # keys that are not stored: plain jit
        functools.update_wrapper(self, fun)

    def __getattr__(self, name):  # lower, trace, eval_shape, ...
        return getattr(self._jitted, name)

    def _cache_size(self) -> int:
        """Programs compiled or loaded in this process (stored ones plus plain-jit ones)."""
        return len(self._programs) + self._jitted._cache_size()

    def __call__(self, *args, **kwargs):
        program = self._program(args, kwargs)
        if program is None:
            return self._top(*args, **kwargs)
        import jax

        call, out_tree, leaves = program
        return jax.tree_util.tree_unflatten(out_tree, call(*leaves))

    def compile(self, *args, **kwargs):
        """The program for these arguments (arrays, or ``jax.ShapeDtypeStruct`` for their shapes),
        compiled or loaded now: ``jitted.lower(*args, **kwargs).compile()``, stored like a call. The
        result is called with the dynamic arguments (static ones left out), like JAX's ``Compiled``."""
        program = self._program(args, kwargs)
        if program is None:
            return self._jitted.lower(*args, **kwargs).compile(compiler_options=self._options or None)
        import jax

        call, out_tree, _ = program

        def run(*a, **k):
            return jax.tree_util.tree_unflatten(out_tree, call(*self._dynamic(a, k, static_given=False)[0]))

        return run

    def _dynamic(self, args, kwargs, static_given: bool = True):
        """(argument leaves, their tree, the static arguments) of a call, in one canonical form."""
        import jax

        if static_given:
            bound = self._signature.bind(*args, **kwargs)
        else:  # a Compiled-style call: the dynamic arguments only
            bound = self._signature.bind_partial(*args, **kwargs)
        bound.apply_defaults()
        static = {k: v for k, v in bound.arguments.items() if k in self._static}
        pos, kw = [], {}
        for name, value in bound.arguments.items():
            kind = self._signature.parameters[name].kind
            if name in self._static:
                continue
            if kind is kind.VAR_POSITIONAL:
                pos.extend(value)
            elif kind is kind.VAR_KEYWORD:
                kw.update(value)
            elif kind is kind.KEYWORD_ONLY:
                kw[name] = value
            else:
                pos.append(value)
        leaves, tree = jax.tree_util.tree_flatten((tuple(pos), kw))
        return leaves, tree, static

    def _program(self, args, kwargs):
        """(call over the argument leaves, output tree, the leaves) from this process, the folder or a
        compile; None where plain jit is used (cache off, traced arguments, arguments on several devices,
        not storable)."""
        folder = programs_dir()
        if folder is None:
            return None
        import jax

        leaves, tree, static = self._dynamic(args, kwargs)
        if any(isinstance(x, jax.core.Tracer) for x in leaves):
            return None
        if any(len(getattr(getattr(x, "sharding", None), "device_set", ())) > 1 for x in leaves):
            return None  # an argument spread over devices: a stored program is compiled for one (plain jit)
        key = self._key(tree, leaves, static)
        if key is None or key in self._plain:
            return None
        program = self._programs.get(key)
        if program is None:
            program = self._load_or_compile(folder, key, tree, leaves, static)
            if program is None:
                self._plain.add(key)
                return None
            self._programs[key] = program
        return program[0], program[1], leaves

    def _key(self, tree, leaves, static) -> str | None:
        import hashlib

        import jax
        import jaxlib
        import numpy as np

        from acoustix._version import __version__

        texts = [str(tree), repr(sorted(static.items())), repr(sorted(self._options.items()))]
        if any("..." in t or " at 0x" in t for t in texts):
            return None
        avals = []
        for x in leaves:
            aval = x if isinstance(x, jax.ShapeDtypeStruct) else jax.typeof(x)
            avals.append(f"{aval.shape}:{np.dtype(aval.dtype).str}:{getattr(aval, 'weak_type', False)}")
        device = jax.local_devices()[0]
        parts = [_FORMAT, __version__, _code_fingerprint(), jax.__version__, jaxlib.__version__, _machine(),
                 device.platform, device.client.platform_version, device.device_kind, str(jax.local_device_count()),
                 os.environ.get("XLA_FLAGS", ""), str(jax.config.jax_enable_x64), str(jax.config.jax_default_matmul_precision),
                 self._name, self._source, *texts, *avals]
        return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:40]

    def _plain_leaves(self, tree, static):
        """The plain-jit function over argument leaves, returning the result's leaves."""
        import jax

        def call(*xs):
            pos, kw = jax.tree_util.tree_unflatten(tree, xs)
            return jax.tree_util.tree_leaves(self._jitted(*pos, **kw, **static))

        return call

    def _load_or_compile(self, folder: Path, key: str, tree, leaves, static):
        """(compiled call over the argument leaves, output tree) for ``key``: loaded from its file, or
        compiled now (and stored); None if the executable cannot be serialized."""
        import pickle
        import zlib

        import jax
        from jax.experimental import serialize_executable as se

        path = folder / f"{self.__name__}-{key}{_SUFFIX}"
        if path.is_file():
            try:
                data = path.read_bytes()
                if not data.startswith(_MAGIC):
                    raise ValueError("not an acoustix stored program")
                in_tree, out_tree, compiled_in, compiled_out, payload, device_ids = pickle.loads(zlib.decompress(data[len(_MAGIC):]))
                if in_tree != tree:
                    raise ValueError("its argument tree differs from the call's")
                # on the devices it was compiled for: by default an executable is loaded onto every local
                # device, and a one-device program then asks for one shard of each argument per device
                by_id = {d.id: d for d in jax.local_devices()}
                devices = [by_id[i] for i in device_ids]
                loaded = se.deserialize_and_load(payload, compiled_in, compiled_out, execution_devices=devices)
                return _Checked(loaded, path, self._plain_leaves(tree, static)), out_tree
            except Exception as exc:  # noqa: BLE001 - a damaged or foreign file: warn, remove, compile again
                warnings.warn(f"acoustix: stored program {path} is unreadable ({type(exc).__name__}: {exc}); "
                              "removing it and compiling the program again", RuntimeWarning, stacklevel=3)
                _replace(path)
        trees = []

        def flat(*xs):  # the program over the argument leaves, returning the result's leaves
            pos, kw = jax.tree_util.tree_unflatten(tree, xs)
            out_leaves, out_tree = jax.tree_util.tree_flatten(self._jitted(*pos, **kw, **static))
            trees.append(out_tree)
            return out_leaves

        # Named by the key, so JAX's own cache holds this module only if this key was compiled before;
        # an executable loaded from JAX's cache serializes incompletely (see _compile_fresh).
        flat.__name__ = flat.__qualname__ = f"{self.__name__}_{key[:16]}"
        try:
            lowered = jax.jit(flat).lower(*leaves)
            marker = path.with_name(path.name + _FRESH)
            if marker.exists():  # its file was damaged: JAX's cache may hold the module, compile without it
                compiled = _compile_fresh(lowered, self._options)
                marker.unlink(missing_ok=True)
            else:
                compiled = lowered.compile(compiler_options=self._options or None)
            payload, compiled_in, compiled_out = se.serialize(compiled)
            shardings = jax.tree_util.tree_leaves((compiled.input_shardings, compiled.output_shardings))
            device_ids = sorted({d.id for sh in shardings for d in sh.device_set}) or [jax.local_devices()[0].id]
            data = _MAGIC + zlib.compress(pickle.dumps((tree, trees[-1], compiled_in, compiled_out, payload, device_ids)), 1)
        except Exception:  # noqa: BLE001 - not serializable (e.g. captured constants, host callbacks): plain jit
            return None
        try:
            folder.mkdir(parents=True, exist_ok=True, mode=0o700)
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            tmp.write_bytes(data)
            os.replace(tmp, path)  # atomic: a concurrent reader sees the whole file or none
        except OSError as exc:
            warnings.warn(f"acoustix: cannot store the compiled program in {folder} ({exc.strerror or exc}); "
                          "later processes will compile it again", RuntimeWarning, stacklevel=3)
        return compiled, trees[-1]


_FRESH = ".fresh"


def _replace(path: Path) -> None:
    """Remove a stored program that cannot be used, and mark it to be compiled without JAX's cache."""
    path.unlink(missing_ok=True)
    try:
        path.with_name(path.name + _FRESH).touch()
    except OSError:
        pass


def _compile_fresh(lowered, options=None):
    """``lowered.compile()`` by XLA itself, never loaded from JAX's cache: an XLA:CPU executable that
    was loaded from JAX's cache serializes incompletely (a later load fails with "Function ...
    not found"), so what is stored must come from a real compile. JAX's cache is off meanwhile for
    the whole process (JAX has no per-compile switch); this runs only after a stored file was
    damaged."""
    import jax
    from jax.experimental.compilation_cache import compilation_cache as cc

    if not jax.config.jax_enable_compilation_cache:
        return lowered.compile(compiler_options=options or None)
    cc.reset_cache()  # JAX decides once per process whether its cache is used: ask it again, with the cache off
    jax.config.update("jax_enable_compilation_cache", False)
    try:
        return lowered.compile(compiler_options=options or None)
    finally:
        jax.config.update("jax_enable_compilation_cache", True)
        cc.reset_cache()


class _Checked:
    """A loaded executable whose first call is checked: if it fails, the file is removed (with a
    warning) and the call is made by plain jit instead, from then on."""

    def __init__(self, compiled, path: Path, plain):
        self._compiled, self._path, self._plain, self._ok = compiled, path, plain, False

    def __call__(self, *leaves):
        if self._ok:
            return self._compiled(*leaves)
        try:
            out = self._compiled(*leaves)
        except Exception as exc:  # noqa: BLE001 - a stored executable that does not run: recompute
            warnings.warn(f"acoustix: stored program {self._path} failed to run ({type(exc).__name__}: {exc}); "
                          "removing it and compiling the program again", RuntimeWarning, stacklevel=3)
            _replace(self._path)
            self._compiled, self._ok = self._plain, True
            return self._plain(*leaves)
        self._ok = True
        return out


_MAGIC = b"acoustix-program-" + _FORMAT.encode() + b"\n"

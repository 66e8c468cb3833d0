"""Shared fixtures: where the Bellhop reference data lives, a CLI runner, and the suite's compilation
cache."""

from __future__ import annotations

import gzip
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_TEST_CACHE_ENV = "ACOUSTIX_TEST_CACHE_DIR"
# ACOUSTIX_TEST_XLA_OPT=N compiles the suite's programs with XLA's LLVM backend at -ON (0..3; unset:
# XLA's default): the suite compiles many tracer programs and runs each briefly, and at -O0 a tracer
# program compiles about 40 % faster and runs about 3.5x slower.
_TEST_XLA_OPT_ENV = "ACOUSTIX_TEST_XLA_OPT"
_XLA_OPT_FLAG = "--xla_backend_optimization_level"
# at level 0, LLVM's expensive passes off as well (the same kind of switch: code generation only, no
# change to the HLO or to the float semantics): programs compile about 15 % faster again (the eigenray
# gradient test's jacfwd program 2.8 -> 2.3 s), test_exact_arcs + test_models 36.3 -> 33.9 s CPU
_XLA_CHEAP_LLVM_FLAG = "--xla_llvm_disable_expensive_passes"
_OWNED_CACHE = "_acoustix_owned_cache_dir"


def pytest_configure(config):
    """One persistent compilation cache for the whole run, shared by the pytest process, its xdist
    workers (they inherit the environment: the controller configures first) and every CLI
    subprocess: a program compiled by one is loaded by the others. It is a fresh temporary folder per
    run, so CI always starts from an empty cache, unless ``$ACOUSTIX_TEST_CACHE_DIR`` names a folder
    to keep between local runs."""
    from acoustix.cache import CACHE_DIR_ENV, enable_compilation_cache

    if not hasattr(config, "workerinput"):  # the controller (or a run without xdist) picks the folder
        folder = os.environ.get(_TEST_CACHE_ENV, "").strip()
        if not folder:
            folder = tempfile.mkdtemp(prefix="acoustix-test-jax-cache-")
            setattr(config, _OWNED_CACHE, folder)
        os.environ[CACHE_DIR_ENV] = str(Path(folder).absolute())
        # stage lines ("acoustix: tracing ... ") appear only when a stage passes 2 s, which depends on
        # the machine's load: off for the suite, so output checks are deterministic; the tests of the
        # feedback itself set ACOUSTIX_PROGRESS explicitly
        os.environ.setdefault("ACOUSTIX_PROGRESS", "0")
        _xla_opt_level(os.environ.get(_TEST_XLA_OPT_ENV, "").strip())
    enable_compilation_cache(os.environ[CACHE_DIR_ENV])


def _xla_opt_level(value: str) -> None:
    """Add ``--xla_backend_optimization_level=value`` to ``$XLA_FLAGS`` (inherited by the xdist workers
    and the CLI subprocesses; read when JAX starts its backend, which has not happened yet here). An
    explicit level already in ``$XLA_FLAGS`` wins."""
    if not value:
        return
    if value not in ("0", "1", "2", "3"):
        raise pytest.UsageError(f"${_TEST_XLA_OPT_ENV}: expected an XLA backend optimisation level 0..3, got {value!r}")
    flags = os.environ.get("XLA_FLAGS", "")
    if _XLA_OPT_FLAG not in flags:
        flags = f"{flags} {_XLA_OPT_FLAG}={value}".strip()
        if value == "0" and _XLA_CHEAP_LLVM_FLAG not in flags:
            flags = f"{flags} {_XLA_CHEAP_LLVM_FLAG}=true"
        os.environ["XLA_FLAGS"] = flags


# The costliest test files, their tests' summed seconds in a `make test` run (two workers sharing a
# loaded machine: the order is what counts; junit durations of f6dd44c, less what s8 took out): under
# pytest-xdist (`--dist loadfile`) they are handed out first, so no worker starts a long file while the
# other runs out of work. Files not listed follow in collection order. A stale entry only costs
# balance, never a test.
HEAVY_FILES = {
    "tests/rays/test_arrivals.py": 93,
    "tests/hdl/test_blocks.py": 81,
    "tests/experiments/test_executors.py": 70,
    "tests/cli/test_localise.py": 58,
    "tests/rays/test_eigenrays.py": 54,
    "tests/experiments/test_runner.py": 42,
    "tests/tl/test_field.py": 40,
    "tests/io/test_bellhop_dropin.py": 31,
    "tests/parallel/test_devices.py": 25,
    "tests/experiments/test_localise_job.py": 25,
    "tests/hdl/test_top.py": 24,
    "tests/hdl/test_gate_level.py": 24,
    "tests/rays/test_exact_arcs.py": 22,
    "tests/cli/test_localise_estimate.py": 20,
    "tests/cli/test_signals_cli.py": 20,
    "tests/cli/test_arrivals_rays.py": 19,
    "tests/localisation/test_joint.py": 19,
    "tests/cli/test_main.py": 19,
    "tests/rays/test_trace.py": 18,
    "tests/localisation/test_joint_refracting.py": 17,
    "tests/experiments/test_tl_job.py": 17,
    "tests/hdl/test_synthesis.py": 16,
    "tests/hdl/test_end_to_end.py": 16,
    "tests/localisation/test_exhaustive.py": 15,
    "tests/navigation/test_navigation.py": 14,
    "tests/experiments/test_config.py": 12,
    "tests/hostile/test_localise_gate.py": 12,
    "tests/localisation/test_models.py": 11,
    "tests/localisation/test_layered.py": 11,
    "tests/navigation/test_waveform.py": 10,
}


def pytest_collection_modifyitems(session, config, items):
    """Under pytest-xdist: the files of :data:`HEAVY_FILES` first, the heaviest first (a stable sort:
    the tests of a file keep their order). Every worker sorts alike, so the collections still agree;
    a run without xdist keeps pytest's order."""
    if not hasattr(config, "workerinput"):
        return
    rank = {path: -cost for path, cost in HEAVY_FILES.items()}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::", 1)[0], 0))


def pytest_xdist_setupnodes(config, specs):
    """xdist's ``--dist loadfile`` hands out files by test count unless told to keep the collection's
    order (``--no-loadscope-reorder``): keep it, so :func:`pytest_collection_modifyitems`'s order holds."""
    config.option.loadscopereorder = False


def pytest_unconfigure(config):
    folder = getattr(config, _OWNED_CACHE, None)
    if folder:
        shutil.rmtree(folder, ignore_errors=True)


def reference_dir() -> Path:
    """``../shared/reference`` beside the checkout (override with ACOUSTIX_REFERENCE_DIR)."""
    return Path(os.environ.get("ACOUSTIX_REFERENCE_DIR", ROOT.parent / "shared" / "reference"))


def load_reference(name: str) -> dict:
    path = reference_dir() / "bellhop" / name
    if not path.exists():
        pytest.skip(f"Bellhop reference data not found at {path} (set ACOUSTIX_REFERENCE_DIR)")
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as f:
        return json.load(f)


def run_cli(*args: str, cwd: Path | None = None, env: dict | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``acoustix ARGS`` in a fresh interpreter (as a user would), capturing its output."""
    full_env = dict(os.environ, **(env or {}))
    full_env.setdefault("JAX_PLATFORMS", "cpu")
    return subprocess.run(
        [sys.executable, "-m", "acoustix.cli.main", *args],
        cwd=cwd, env=full_env, capture_output=True, text=True, timeout=timeout,
    )


def run_cli_here(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``acoustix ARGS`` in this process (``acoustix.cli.main.main``), its exit code, stdout and
    stderr captured as :func:`run_cli` returns them: for the checks of bad input (exit code 2, one line
    naming the key), where a fresh interpreter adds only its start (importing JAX: about 1 s of CPU a
    run). What only a whole process shows (output at import or exit, warnings, which pytest collects
    in-process) is not seen here: each such check keeps one case through :func:`run_cli`. The process's
    precision (``jax_enable_x64``) and working folder are restored afterwards."""
    import contextlib
    import io
    import logging

    import jax

    from acoustix.cli.main import configure_logging, main

    out, err = io.StringIO(), io.StringIO()
    configure_logging()  # the command's logger writes to the captured stderr too
    handlers = [h for h in logging.getLogger("acoustix").handlers if isinstance(h, logging.StreamHandler)]
    # swapped without Handler.setStream, which flushes the old stream first: the handler may still hold
    # the capture stream of an earlier test that called main in-process, closed since
    streams = [h.stream for h in handlers]
    for h in handlers:
        h.stream = err
    x64, here = jax.config.jax_enable_x64, os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(args))
            except SystemExit as exc:  # argparse's usage errors
                code = exc.code if isinstance(exc.code, int) else 1
    finally:
        os.chdir(here)
        jax.config.update("jax_enable_x64", x64)
        for h, stream in zip(handlers, streams):
            h.stream = stream
    return subprocess.CompletedProcess(["acoustix", *args], code, out.getvalue(), err.getvalue())


@pytest.fixture
def cli():
    return run_cli


@pytest.fixture
def cli_here():
    return run_cli_here

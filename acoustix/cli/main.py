"""``acoustix`` entry point.

argparse (standard library) rather than typer/click: no extra dependency, and each subcommand is a
module exposing ``add_parser(subparsers)``, so later subcommands (arrivals, rays, sequence, analyse,
localise) slot in by adding their module name to ``COMMANDS``. A command module imports only the
standard library at its top and builds its parser without importing JAX or the jobs; JAX is imported
inside the command functions, so ``acoustix --help`` and ``--version`` answer at once.

Before a command runs, JAX's persistent compilation cache is turned on
(:func:`acoustix.cache.enable_compilation_cache`: ``$ACOUSTIX_CACHE_DIR``, default
``~/.cache/acoustix/jax``; ``ACOUSTIX_CACHE_DIR=off`` disables it), so a program compiled by one
``acoustix`` process is loaded, not compiled, by the next.

User errors (:class:`~acoustix.errors.AcoustixError`) print one ``acoustix: error: ...`` line and exit
2, with no traceback; Ctrl-C exits 130.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
import time

# when this process reached the CLI (a few tens of ms after it started): `acoustix demo` times itself from here
START_S = time.perf_counter()

COMMANDS = ("demo", "run", "validate", "arrivals", "rays", "tl", "bellhop", "sequence", "analyse", "localise")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``acoustix`` parser; with ``command`` (one of :data:`COMMANDS`), only that command's
    sub-parser is built (the other command modules are not imported: ~0.07 s of a warm run). The
    parse of a command line that names ``command`` first is the same either way."""
    import acoustix

    parser = argparse.ArgumentParser(
        prog="acoustix",
        description="Differentiable underwater acoustics: ray tracing, multipath signals, single-beacon localisation.",
    )
    parser.add_argument("--version", action="version", version=f"acoustix {acoustix.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    for name in COMMANDS if command is None else (command,):
        importlib.import_module(f"acoustix.cli.{name}").add_parser(sub)
    return parser


class _Format(logging.Formatter):
    """Diagnostics on stderr: progress notes plain, warnings and worse as ``acoustix: warning: ...``."""

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        return text if record.levelno < logging.WARNING else f"acoustix: {record.levelname.lower()}: {text}"


def configure_logging() -> None:
    """The command's diagnostics (the ``acoustix`` loggers) to stderr, INFO and up; a command's own
    output stays on stdout (``print``)."""
    log = logging.getLogger("acoustix")
    if not log.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(_Format("%(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        log.propagate = False


def main(argv: list[str] | None = None) -> int:
    from acoustix.errors import AcoustixError

    configure_logging()
    given = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(given[0] if given and given[0] in COMMANDS else None)
    args = parser.parse_args(given)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from acoustix.cache import enable_compilation_cache

    enable_compilation_cache()
    try:
        # every command but `sequence` computes with JAX (importing it takes 1-3 s), unless its parser's
        # ``needs_jax(args)`` default says this call does not
        if args.command != "sequence" and getattr(args, "needs_jax", lambda a: True)(args):
            from acoustix.progress import stage

            with stage("starting JAX"):
                import jax  # noqa: F401
        return int(args.func(args) or 0)
    except AcoustixError as exc:
        print(f"acoustix: error: {exc}", file=sys.stderr)
        return 130 if exc.__class__.__name__ == "RunInterrupted" else 2
    except KeyboardInterrupt:
        print("acoustix: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # output paths: a missing folder, a file as a folder, read-only, disk full
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"acoustix: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print("acoustix: error: out of memory (lower run.chunk_size or the number of receivers)", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug, not bad input: one line unless ACOUSTIX_TRACEBACK=1
        import os

        if os.environ.get("ACOUSTIX_TRACEBACK"):
            raise
        print(f"acoustix: internal error: {type(exc).__name__}: {exc} (set ACOUSTIX_TRACEBACK=1 for the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

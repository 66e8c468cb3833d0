"""``acoustix`` entry point.

argparse (standard library) rather than typer/click: no extra dependency, and each subcommand is a
module exposing ``add_parser(subparsers)``, so later subcommands (arrivals, rays, sequence, analyse,
localise) slot in by adding their module name to ``COMMANDS``. Heavy imports (JAX) happen inside
the command functions, so ``acoustix --help`` is instant.

User errors (:class:`~acoustix.errors.AcoustixError`) print one ``acoustix: error: ...`` line and exit
2, with no traceback; Ctrl-C exits 130.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = ("demo", "run", "validate", "arrivals", "rays", "sequence", "analyse", "localise")


def build_parser() -> argparse.ArgumentParser:
    import acoustix

    parser = argparse.ArgumentParser(
        prog="acoustix",
        description="Differentiable underwater acoustics: ray tracing, multipath signals, single-beacon localisation.",
    )
    parser.add_argument("--version", action="version", version=f"acoustix {acoustix.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    for name in COMMANDS:
        importlib.import_module(f"acoustix.cli.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from acoustix.errors import AcoustixError

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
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

"""The ``acoustix`` command line. Each subcommand is a module with ``add_parser(subparsers)``;
:func:`acoustix.cli.main.main` is the entry point."""

__all__ = ["main"]

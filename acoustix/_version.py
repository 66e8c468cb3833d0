"""The package version: the one place it is written (pyproject.toml reads it from here), so
``acoustix --version`` needs no package-metadata scan."""

__version__ = "0.1.0"

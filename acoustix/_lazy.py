"""Lazy package exports: a package's public names are imported on first use, so importing the
package stays cheap (``import acoustix`` and ``from acoustix.signals import codes`` load no JAX)."""

from __future__ import annotations

import sys
from importlib import import_module
from typing import Callable

__all__ = ["lazy_exports"]


def lazy_exports(package: str, names: dict[str, str], submodules: tuple[str, ...] = ()) -> tuple[Callable, Callable]:
    """The module ``__getattr__`` and ``__dir__`` of ``package`` (PEP 562).

    Args:
        package: the package's ``__name__``.
        names: public name -> the module that defines it (imported on first access).
        submodules: sub-modules reachable as attributes (``acoustix.signals``).
    """

    def __getattr__(name: str):
        if name in names:
            value = getattr(import_module(names[name]), name)
            vars(sys.modules[package])[name] = value  # later look-ups skip this function
            return value
        if name in submodules:
            return import_module(f"{package}.{name}")
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(set(vars(sys.modules[package])) | set(names) | set(submodules))

    return __getattr__, __dir__

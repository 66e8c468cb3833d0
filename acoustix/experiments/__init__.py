"""Experiments: configs (TOML -> validated dataclasses), the assembly layer that turns them into core
objects (:mod:`~acoustix.experiments.build`), jobs, and the chunked, resumable runner.

The names below are imported on first use (the config layer is ~0.07 s of imports that a Bellhop
``.env``'s ``acoustix arrivals`` does not need)."""

from acoustix._lazy import lazy_exports

_LAZY = {"Config": "acoustix.experiments.config", "default_config": "acoustix.experiments.config",
         "load_config": "acoustix.experiments.config"}

__all__ = ["Config", "default_config", "load_config"]

__getattr__, __dir__ = lazy_exports(__name__, _LAZY, ("config", "build"))

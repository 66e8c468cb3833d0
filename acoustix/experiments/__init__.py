"""Experiments: configs (TOML -> validated dataclasses), the assembly layer that turns them into core
objects (:mod:`~acoustix.experiments.build`), jobs, and the chunked, resumable runner."""

from acoustix.experiments.config import Config, default_config, load_config

__all__ = ["Config", "default_config", "load_config"]

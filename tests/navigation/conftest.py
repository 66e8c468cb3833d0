"""These tests compare against closed forms at float64 precision. Other test files (run earlier in the
same pytest-xdist worker) may switch JAX to float32, so x64 is set per module and per test, not at
import time."""

import jax
import pytest


@pytest.fixture(scope="module", autouse=True)
def x64_module():
    jax.config.update("jax_enable_x64", True)


@pytest.fixture(autouse=True)
def x64(x64_module):
    jax.config.update("jax_enable_x64", True)

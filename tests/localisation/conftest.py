"""These tests compare against closed forms at float64 precision. ``jax.enable_x64`` is a context
(scoped, restored on exit), so the module and its module-scoped fixtures run in float64 whatever other
test files in the same worker set globally, and nothing set here leaks out."""

import jax
import pytest


@pytest.fixture(scope="module", autouse=True)
def x64():
    with jax.enable_x64(True):
        yield

"""The TL tests compare against Bellhop and finite differences at float64 precision (the gradient
test's central difference resolves nothing finer than float32 rounding). ``jax.enable_x64`` is a
context, so every test here runs in float64 whatever a test file run before it in the same worker
set globally (an in-process run at ``run.precision = "float32"`` leaves x64 off), and nothing leaks out."""

import jax
import pytest


@pytest.fixture(scope="module", autouse=True)
def x64():
    with jax.enable_x64(True):
        yield

"""Precision is the program's choice (acoustix.precision); a pytree built at one precision runs at the
other. Truth: the image method's closed form, direct path sqrt(r^2 + (z - zs)^2) / c."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from acoustix.errors import AcoustixError
from acoustix.localisation import ImageDelayModel
from acoustix.precision import cast_tree, current_precision, set_precision


def direct_delay_s(r=140.0, z=25.0, zs=65.0, c=1500.0):
    return math.hypot(r, z - zs) / c


def model():
    return ImageDelayModel(source_depth_m=jnp.asarray(65.0, float), water_depth_m=jnp.asarray(100.0, float),
                           sound_speed_m_s=jnp.asarray(1500.0, float))


@pytest.fixture(autouse=True)
def restore():
    old = jax.config.jax_enable_x64
    yield
    jax.config.update("jax_enable_x64", old)


def test_set_precision_sets_the_flag_and_rejects_others():
    set_precision("float64")
    assert current_precision() == "float64" and jnp.zeros(1).dtype == jnp.float64
    set_precision("float32")
    assert current_precision() == "float32" and jnp.zeros(1).dtype == jnp.float32
    with pytest.raises(AcoustixError, match="float32, float64"):
        set_precision("double")


def test_float64_pytree_runs_under_float32():
    set_precision("float64")
    m = model()
    assert m.sound_speed_m_s.dtype == jnp.float64
    set_precision("float32")
    with pytest.warns(UserWarning, match="truncated"):
        d, _ = jax.jit(lambda mm: mm(140.0, 25.0))(m)  # leaves are truncated on the way in
    assert d.dtype == jnp.float32
    assert abs(float(jnp.min(d)) - direct_delay_s()) < 1e-6
    # or convert it explicitly: no warning, no mixed precision
    m32 = cast_tree(m)
    assert m32.sound_speed_m_s.dtype == jnp.float32 and m32.max_bounces == m.max_bounces
    d, _ = m32(140.0, 25.0)
    assert d.dtype == jnp.float32 and abs(float(jnp.min(d)) - direct_delay_s()) < 1e-6


def test_float32_pytree_runs_under_float64():
    set_precision("float32")
    m = model()
    assert m.sound_speed_m_s.dtype == jnp.float32
    set_precision("float64")
    d, _ = m(140.0, 25.0)
    # 1500.0 and 65.0 are exact in float32, so promoted to float64 the result is float64-accurate
    assert abs(float(jnp.min(d)) - direct_delay_s()) < 1e-12
    m64 = cast_tree(m, "float64")
    assert m64.water_depth_m.dtype == jnp.float64


def test_cast_to_float64_needs_x64():
    set_precision("float32")
    with pytest.raises(AcoustixError, match="x64"):
        cast_tree(model(), "float64")
    tree = {"i": np.arange(3), "b": np.ones(2, bool), "z": jnp.ones(2, jnp.complex64)}
    out = cast_tree(tree, "float32")
    assert out["i"].dtype == np.arange(3).dtype and out["b"].dtype == bool and out["z"].dtype == jnp.complex64

"""Floating-point precision, chosen once by the program that runs.

JAX's precision is process-wide (``jax_enable_x64``), and arrays take the precision in force when they
are made. So it is set once, by an entry point, before anything is built: every ``acoustix`` CLI
command (from ``run.precision`` of its config, float64 for a Bellhop file), the experiment runner and
each Dask worker task (``run.precision``). No library function changes it. A user of the Python API
sets it themselves, at the top of their program::

    import jax
    jax.config.update("jax_enable_x64", True)   # or: acoustix.set_precision("float64")

A pytree built under one precision still works under the other: float64 leaves are truncated to
float32 when x64 is off (JAX warns once), float32 leaves are promoted where they meet float64. Use
:func:`cast_tree` to convert one explicitly (no warnings, no mixed precision).
"""

from __future__ import annotations

PRECISIONS = ("float32", "float64")

__all__ = ["PRECISIONS", "as_float_array", "cast_tree", "current_precision", "set_precision"]


def set_precision(precision: str) -> None:
    """Set JAX's precision for the whole process: ``"float64"`` or ``"float32"``. For entry points
    (a CLI command, the runner, a worker), before any array is built."""
    if precision not in PRECISIONS:
        from acoustix.errors import AcoustixError

        raise AcoustixError(f"precision: expected one of {', '.join(PRECISIONS)}, got {precision!r}")
    import jax

    jax.config.update("jax_enable_x64", precision == "float64")


def as_float_array(value):
    """``value`` as a float array of the current precision. A host value (number, list, NumPy array) is
    converted on the host and put on the device by ``device_put``: ``jnp.asarray`` of one is a compiled
    conversion program of its own (traced, and looked up in the compilation cache, in every process).
    A JAX array or a tracer goes through ``jnp.asarray`` (differentiable, usable inside ``jit``)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    dt = jnp.result_type(float)
    if isinstance(value, jax.Array):
        return jnp.asarray(value, dtype=dt)
    return jax.device_put(np.asarray(value, dtype=dt))


def current_precision() -> str:
    """``"float64"`` when JAX's x64 mode is on, else ``"float32"``."""
    import jax

    return "float64" if jax.config.jax_enable_x64 else "float32"


def cast_tree(tree, precision: str | None = None):
    """``tree`` with every floating (and complex) array leaf cast to ``precision`` (default: the one in
    force); integer, boolean and static leaves are untouched. Casting to float64 needs x64 on."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    precision = precision or current_precision()
    if precision not in PRECISIONS:
        from acoustix.errors import AcoustixError

        raise AcoustixError(f"precision: expected one of {', '.join(PRECISIONS)}, got {precision!r}")
    if precision == "float64" and not jax.config.jax_enable_x64:
        from acoustix.errors import AcoustixError

        raise AcoustixError("precision: float64 arrays need JAX's x64 mode (set_precision('float64') first)")
    real = np.float64 if precision == "float64" else np.float32
    cplx = np.complex128 if precision == "float64" else np.complex64

    def cast(leaf):
        dt = getattr(leaf, "dtype", None)
        if dt is None:
            return leaf
        if jnp.issubdtype(dt, jnp.complexfloating):
            return jnp.asarray(leaf, cplx)
        if jnp.issubdtype(dt, jnp.floating):
            return jnp.asarray(leaf, real)
        return leaf

    return jax.tree_util.tree_map(cast, tree)

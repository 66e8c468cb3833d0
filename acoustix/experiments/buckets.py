"""Shape buckets: pad the sizes a case brings (rays, receiver columns, step budgets) up to a few fixed
sizes, so that a new case of similar size reuses the programs compiled (and cached on disk) for an
earlier one instead of compiling its own.

JAX compiles one program per input shape and per static argument. A ``.env`` with 3 receiver ranges
and one with 4, or fans of 1001 and 1201 rays, would each compile the tracer afresh (tens of seconds
on a CPU). Here each size is rounded up to the next of two values per octave (8, 12, 16, 24, 32, 48,
64, ...: at most 50 % padding, two programs per doubling), and the padding is chosen so that it
changes no result:

* **rays**: the fan is extended with copies of its last ray. A pair of identical rays brackets no
  depth, so no eigenray comes from the padding; the tracer already pads its ray chunks the same way,
  so a fan padded to whole chunks costs no extra steps.
* **receiver columns** (the ranges at which the fan is sampled): extra ranges below the nearest
  receiver, at which no receiver sits; a sample costs no tracer step (dense output).
* **step budgets**: the tracer's loops stop when every ray is done, so a larger static budget only
  reserves memory.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["bucket", "pad_fan", "pad_ranges", "bucket_steps", "bucketed_arrivals_kwargs"]


def bucket(n: int, *, minimum: int = 8, per_octave: int = 2) -> int:
    """The smallest bucket size >= ``n``: ``minimum`` for small ``n``, else the next of ``per_octave``
    geometric steps per doubling (2 per octave: 8, 12, 16, 24, 32, 48, 64, 96, 128, ...)."""
    n = int(n)
    k = 0
    while True:
        if per_octave == 2:  # exactly a power of two, or 1.5 times one: 8, 12, 16, 24, ...
            size = minimum * 2 ** (k // 2) * (3 if k % 2 else 2) // 2
        else:
            size = int(math.ceil(minimum * 2.0 ** (k / per_octave) - 1e-9))
        if size >= n:
            return max(size, 1)
        k += 1


def pad_fan(launch_angles_rad, *, ray_chunk: int | None = 256) -> np.ndarray:
    """Extend a fan [n] to a bucket size with copies of its last ray (see the module docstring).

    With ``ray_chunk`` the size is a whole number of chunks (the tracer's unit), bucketed in chunks.
    Returns: launch angles [n_padded] (the first ``n`` are the input).
    """
    fan = np.asarray(launch_angles_rad)
    n = fan.shape[0]
    if ray_chunk and n > ray_chunk:
        size = ray_chunk * bucket(-(-n // ray_chunk), minimum=1)
    else:
        size = bucket(n)
    return np.concatenate([fan, np.repeat(fan[-1:], size - n)])


def pad_ranges(ranges_m) -> np.ndarray:
    """The distinct receiver ranges [J] (m, > 0), extended to a bucket size with ranges below the
    smallest (no receiver sits there). Returns: increasing sample ranges [J_padded] containing every
    input range."""
    r = np.unique(np.asarray(ranges_m, dtype=float))
    extra = bucket(r.size) - r.size
    if extra == 0:
        return r
    below = r[0] * np.arange(1, extra + 1) / (extra + 1)
    return np.concatenate([below, r])


def bucket_steps(n_steps: int) -> int:
    """A static step budget rounded up to a bucket (4 per octave: at most 19 % more)."""
    return bucket(int(n_steps), minimum=16, per_octave=4)


def bucketed_arrivals_kwargs(kwargs: dict, receiver_ranges_m) -> dict:
    """Keyword arguments of :func:`acoustix.rays.arrivals.receiver_arrivals` / ``grid_arrivals``
    (e.g. ``TracerSettings.arrivals_kwargs()``) with the fan, the step budget and the sample ranges
    (every receiver range, ``sample_ranges_m`` if given) padded to bucket sizes."""
    import jax.numpy as jnp

    out = dict(kwargs)
    fan = np.asarray(out["launch_angles_rad"])
    out["launch_angles_rad"] = jnp.asarray(pad_fan(fan, ray_chunk=out.get("ray_chunk", 256)), dtype=jnp.asarray(out["launch_angles_rad"]).dtype)
    out["n_steps"] = bucket_steps(out["n_steps"])
    ranges = out.get("sample_ranges_m")
    out["sample_ranges_m"] = pad_ranges(np.asarray(receiver_ranges_m if ranges is None else ranges, dtype=float))
    return out

"""Spread independent work over the local JAX devices (both CPU cores, or every GPU).

XLA runs one traced loop on one core. To use more cores on a CPU, JAX must be started with several
host devices (``--xla_force_host_platform_device_count=N`` in ``XLA_FLAGS``), which has to happen
before JAX initialises its backend: :func:`request_host_devices` does that for the command line and
the benchmarks. :func:`map_over_devices` then runs ``lax.map`` over a leading batch axis (the tracer's
ray chunks) with the axis split evenly over the devices through ``shard_map``: each device maps over
its own share, with no communication. With one device it is plain ``lax.map``, so code written
against it runs everywhere and a single-device run is the reference its results are tested against.
"""

from __future__ import annotations

import os
import re

import jax
import numpy as np

_FLAG = "--xla_force_host_platform_device_count"


def request_host_devices(n: int | None = None) -> int | None:
    """Ask XLA for ``n`` CPU devices (default: the number of CPUs this process may use).

    Must run before JAX initialises its backend (before the first computation); later it changes
    nothing. An explicit count already in ``XLA_FLAGS`` wins. Returns the count now requested, or
    None if the request came too late or was already made by the user.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if re.search(_FLAG + r"=\d+", flags):
        return None
    if _backend_started():
        return None
    if n is None:
        n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    n = max(1, int(n))
    os.environ["XLA_FLAGS"] = f"{flags} {_FLAG}={n}".strip()
    return n


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge

        return bool(getattr(xla_bridge, "_backends", {}))
    except Exception:  # pragma: no cover - private API moved: assume started, request nothing
        return True


def _shard_map():
    sm = getattr(jax, "shard_map", None)
    if sm is None:  # JAX < 0.7
        from jax.experimental.shard_map import shard_map as sm
    return sm


def map_over_devices(fn, xs, n_devices: int | None = None):
    """``jax.lax.map(fn, xs)`` with the leading axis of ``xs`` split over ``n_devices`` devices.

    Args:
        fn: maps one slice (the pytree ``xs`` without its leading axis) to a pytree.
        xs: pytree of arrays with a common leading axis ``n``; ``n`` must be a multiple of the
            device count (pad it: the callers pad their batches anyway).
        n_devices: devices to use (default: all local devices). 1 gives plain ``lax.map``.

    Returns:
        The stacked results, as ``lax.map`` returns them. Works inside ``jit``; ``fn`` may close over
        other values (they are replicated to every device).
    """
    n = jax.tree_util.tree_leaves(xs)[0].shape[0]
    n_dev = jax.local_device_count() if n_devices is None else int(n_devices)
    n_dev = max(1, min(n_dev, jax.local_device_count(), n))
    if n_dev == 1:
        return jax.lax.map(fn, xs)
    if n % n_dev:
        raise ValueError(f"map_over_devices: the batch of {n} does not split over {n_dev} devices; pad it to a multiple")
    from jax.sharding import Mesh, PartitionSpec

    mesh = Mesh(np.array(jax.local_devices()[:n_dev]), ("batch",))
    spec = PartitionSpec("batch")
    local = lambda xs_: jax.lax.map(fn, xs_)  # noqa: E731
    sm = _shard_map()
    try:
        mapped = sm(local, mesh=mesh, in_specs=(spec,), out_specs=spec, check_vma=False)
    except TypeError:  # older JAX spells the check flag check_rep
        mapped = sm(local, mesh=mesh, in_specs=(spec,), out_specs=spec, check_rep=False)
    return mapped(xs)


def replicated(x, n_devices: int):
    """``x`` (a pytree, inside ``jit``) gathered whole onto each of the first ``n_devices`` local devices,
    e.g. the stacked results of :func:`map_over_devices` before work along their split axis: XLA
    partitions such work as the results are split, and a running sum along the split axis (a cumsum)
    becomes a window as long as the axis on each device (the thesis fan's bracket lists: 0.7 ms on one
    device, 300 ms split over two). With one device ``x`` is returned as it is."""
    n_dev = max(1, min(int(n_devices), jax.local_device_count()))
    if n_dev == 1:
        return x
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    mesh = Mesh(np.array(jax.local_devices()[:n_dev]), ("batch",))
    return jax.lax.with_sharding_constraint(x, NamedSharding(mesh, PartitionSpec()))


def devices_for(n_items: int, n_devices: int | None = None) -> int:
    """How many devices :func:`map_over_devices` would use for ``n_items`` (for padding)."""
    n_dev = jax.local_device_count() if n_devices is None else int(n_devices)
    return max(1, min(n_dev, jax.local_device_count(), max(1, n_items)))

"""acoustix.cache.persistent_jit: a later process loads the compiled program instead of tracing and
compiling it; results are jax.jit's; a damaged file is replaced; traced calls stay plain jit."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from acoustix import cache

# A program in its own file (its module and file contents are part of the key). TRACES counts how
# often the Python body runs: only when JAX traces it.
_PROGRAM = r'''
import json, sys
from functools import partial
import acoustix
acoustix.enable_compilation_cache(sys.argv[1], min_compile_time_s=0)
import jax, jax.numpy as jnp, numpy as np
from acoustix.cache import persistent_jit, programs_dir

TRACES = []

@partial(persistent_jit, static_argnames=("n",))
def f(tree, scale, *, n):
    TRACES.append(1)
    x = tree["x"]
    y = jax.lax.fori_loop(0, n, lambda i, v: jnp.sin(v) * scale + tree["y"][i % 3], x)
    return {"y": y, "s": jnp.sum(y * y)}

tree = {"x": jnp.linspace(0.0, 1.0, 11), "y": jnp.asarray([0.1, -0.2, 0.3])}
out = f(tree, 1.25, n=7)
again = f(tree, 1.25, n=7)  # the same process: no new trace, no new program
traces = len(TRACES)
plain = jax.jit(f.__wrapped__, static_argnames=("n",))(tree, 1.25, n=7)
print(json.dumps({"y": np.asarray(out["y"]).tolist(), "s": float(out["s"]), "again": float(again["s"]),
                  "plain": np.asarray(plain["y"]).tolist(), "traces": traces,
                  "files": sorted(p.name for p in programs_dir().iterdir())}))
'''


def _run(script: Path, folder: Path, **extra_env: str) -> tuple[dict, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_COMPILATION_CACHE", "ACOUSTIX_CACHE"))}
    env["JAX_PLATFORMS"] = "cpu"
    env.update(extra_env)
    res = subprocess.run([sys.executable, str(script), str(folder)], capture_output=True, text=True, env=env, timeout=240)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1]), res.stderr


def test_later_processes_load_the_program_without_tracing_and_a_damaged_file_is_replaced(tmp_path):
    script = tmp_path / "program.py"
    script.write_text(_PROGRAM)
    folder = tmp_path / "cache"
    first, _ = _run(script, folder)
    assert first["traces"] == 1  # traced once
    assert first["y"] == first["plain"]  # the stored program computes what jax.jit computes
    assert first["again"] == first["s"]
    assert len(first["files"]) == 1 and first["files"][0].startswith("f-") and first["files"][0].endswith(".xla")
    second, _ = _run(script, folder)
    assert second["traces"] == 0  # loaded: the Python function never ran
    assert second["y"] == first["y"] and second["files"] == first["files"]

    stored = folder / "programs" / first["files"][0]
    stored.write_bytes(stored.read_bytes()[:200] + b"damaged")
    third, err = _run(script, folder)
    assert "is unreadable" in err and "compiling the program again" in err
    assert third["traces"] == 1 and third["y"] == first["y"] and third["files"] == first["files"]
    fourth, err = _run(script, folder)
    assert fourth["traces"] == 0 and "unreadable" not in err  # the file was written again, whole

    script.write_text(_PROGRAM.replace("* scale +", "* scale * 1.0 +"))  # its file changed: a new key
    fifth, _ = _run(script, folder)
    assert fifth["traces"] == 1 and len(fifth["files"]) == 2
    assert np.allclose(fifth["y"], first["y"], rtol=0, atol=1e-6)


def test_a_one_device_program_of_a_process_with_several_devices_loads_onto_its_device(tmp_path):
    """A process started with two host devices (acoustix.parallel.request_host_devices) stores a program
    that runs on one of them: a later such process loads it onto that device, not onto every device (which
    asked for one shard of each argument per device, failed, and compiled it again every other run)."""
    script = tmp_path / "program.py"
    script.write_text(_PROGRAM)
    folder = tmp_path / "cache"
    two = {"XLA_FLAGS": (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()}
    first, _ = _run(script, folder, **two)
    second, err = _run(script, folder, **two)
    assert "failed to run" not in err and "compiling the program again" not in err
    assert second["traces"] == 0 and second["y"] == first["y"] and second["files"] == first["files"]


def _g(x, w, *, k):
    return jnp.sum(jnp.tanh(x * w) ** k)


def test_traced_calls_and_a_disabled_cache_are_plain_jit(tmp_path):
    g = cache.persistent_jit(_g, static_argnames="k")
    x, w = jnp.linspace(-1.0, 1.0, 5), jnp.asarray(0.7)
    ref = jax.jit(_g, static_argnames="k")
    cache.enable_compilation_cache(tmp_path / "c", min_compile_time_s=0)
    try:
        assert np.array_equal(g(x, w, k=3), ref(x, w, k=3))
        assert [p.suffix for p in (tmp_path / "c" / "programs").iterdir()] == [".xla"]
        # inside grad / vmap / jit the arguments are tracers: the jitted function itself is used
        assert np.allclose(jax.grad(lambda v: g(x, v, k=3))(w), jax.grad(lambda v: ref(x, v, k=3))(w), rtol=1e-6)
        assert np.allclose(jax.vmap(lambda v: g(x, v, k=2))(jnp.stack([w, 2 * w])),
                           jax.vmap(lambda v: ref(x, v, k=2))(jnp.stack([w, 2 * w])), rtol=1e-6)
        assert len(list((tmp_path / "c" / "programs").iterdir())) == 1
        assert g._cache_size() >= 1 and g.__name__ == "_g" and g.lower(x, w, k=3) is not None
        # ahead of time, from shapes: the same stored program, called with the dynamic arguments
        c = g.compile(jax.ShapeDtypeStruct(x.shape, x.dtype), jax.ShapeDtypeStruct((), w.dtype, weak_type=True), k=3)
        assert np.array_equal(c(x, w), ref(x, w, k=3))
    finally:
        cache.enable_compilation_cache(os.environ.get(cache.CACHE_DIR_ENV) or None)
    cache.disable_compilation_cache()
    try:
        assert cache.programs_dir() is None
        assert np.array_equal(g(x, w, k=4), ref(x, w, k=4))
        assert len(list((tmp_path / "c" / "programs").iterdir())) == 1  # stored nothing
    finally:
        cache.enable_compilation_cache(os.environ.get(cache.CACHE_DIR_ENV) or None)


def test_a_static_value_without_an_identifying_repr_is_not_stored(tmp_path):
    class Opaque:  # default repr holds a memory address
        def __hash__(self):
            return 1

        def __eq__(self, other):
            return isinstance(other, Opaque)

    def h(x, *, o):
        return x + 1.0

    hp = cache.persistent_jit(h, static_argnames="o")
    cache.enable_compilation_cache(tmp_path / "c", min_compile_time_s=0)
    try:
        assert float(hp(jnp.asarray(1.0), o=Opaque())) == 2.0
        assert not (tmp_path / "c" / "programs").exists()
    finally:
        cache.enable_compilation_cache(os.environ.get(cache.CACHE_DIR_ENV) or None)


def test_compiler_options_are_applied_and_keyed(tmp_path):
    """``compiler_options``: the program compiled with them (XLA's own value for the option), stored
    under its own key beside the default one, and the same results; plain jit (a disabled cache)
    uses them too."""
    fast = cache.persistent_jit(_g, static_argnames="k", compiler_options={"xla_backend_optimization_level": 0})
    plain = cache.persistent_jit(_g, static_argnames="k")
    x, w = jnp.linspace(-1.0, 1.0, 5), jnp.asarray(0.7)
    cache.enable_compilation_cache(tmp_path / "c", min_compile_time_s=0)
    try:
        assert np.allclose(fast(x, w, k=3), plain(x, w, k=3), rtol=1e-6)
        assert len(list((tmp_path / "c" / "programs").iterdir())) == 2
        with pytest.raises(Exception, match="no_such_option"):
            cache.persistent_jit(_g, static_argnames="k", compiler_options={"xla_no_such_option": 1})(x, w, k=2)
    finally:
        cache.enable_compilation_cache(os.environ.get(cache.CACHE_DIR_ENV) or None)
    cache.disable_compilation_cache()
    try:
        assert np.allclose(fast(x, w, k=2), plain(x, w, k=2), rtol=1e-6)
    finally:
        cache.enable_compilation_cache(os.environ.get(cache.CACHE_DIR_ENV) or None)

"""The persistent compilation cache (acoustix.cache): where it lives, and that a second process loads
what the first compiled instead of compiling it again."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from acoustix import cache

# A fresh interpreter: turn the cache on (every program written), compile one program, report the
# cache events JAX recorded and the entries on disk.
_CHILD = r"""
import json, sys
import acoustix
folder = acoustix.enable_compilation_cache(sys.argv[1], min_compile_time_s=0)
import jax, jax.numpy as jnp
from jax._src import monitoring
events = {}
monitoring.register_event_listener(lambda name, **kw: events.__setitem__(name, events.get(name, 0) + 1))
f = jax.jit(lambda x: jnp.cumsum(jnp.sin(x) ** 2) @ jnp.cos(x))
y = float(f(jnp.linspace(0.0, 1.0, 37)))
print(json.dumps({"folder": str(folder), "y": y, "hits": events.get("/jax/compilation_cache/cache_hits", 0),
                  "misses": events.get("/jax/compilation_cache/cache_misses", 0)}))
"""


def _child(folder: Path, **env) -> dict:
    full = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    full.update(JAX_PLATFORMS="cpu", **env)
    res = subprocess.run([sys.executable, "-c", _CHILD, str(folder)], capture_output=True, text=True, env=full, timeout=240)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_second_process_loads_the_program_the_first_compiled(tmp_path):
    folder = tmp_path / "jax-cache"
    first = _child(folder)
    assert first["folder"] == str(folder)
    assert first["hits"] == 0 and first["misses"] >= 1
    entries = sorted(p.name for p in folder.iterdir())
    assert entries, "the first process wrote nothing"
    second = _child(folder)
    assert second["hits"] >= 1 and second["misses"] == 0
    assert second["y"] == first["y"]
    assert sorted(p.name for p in folder.iterdir()) == entries  # nothing compiled again


def test_where_the_cache_lives(monkeypatch, tmp_path):
    for var in ("ACOUSTIX_CACHE_DIR", "JAX_COMPILATION_CACHE_DIR", "XDG_CACHE_HOME"):
        monkeypatch.delenv(var, raising=False)
    if sys.platform.startswith("linux"):
        monkeypatch.setenv("HOME", str(tmp_path / "home"))
        assert cache.cache_dir() == tmp_path / "home" / ".cache" / "acoustix" / "jax"
        monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
        assert cache.cache_dir() == tmp_path / "xdg" / "acoustix" / "jax"
        monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")  # the XDG spec: relative paths are invalid
        assert cache.cache_dir() == tmp_path / "home" / ".cache" / "acoustix" / "jax"
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax-own"))
    assert cache.cache_dir() == tmp_path / "jax-own"
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("ACOUSTIX_CACHE_DIR", "rel/cache")
    assert cache.cache_dir() == tmp_path / "rel" / "cache"  # made absolute: worker processes may run elsewhere
    for off in ("off", "OFF", "0", "none", "false", "no"):
        monkeypatch.setenv("ACOUSTIX_CACHE_DIR", off)
        assert cache.cache_dir() is None
        assert cache.enable_compilation_cache() is None


def test_unwritable_folder_warns_and_stays_off(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.warns(RuntimeWarning, match="compilation cache disabled: cannot create"):
        assert cache.enable_compilation_cache(blocker / "jax") is None


def test_bad_min_compile_time_names_the_variable(monkeypatch, tmp_path):
    from acoustix.errors import AcoustixError

    monkeypatch.setenv("ACOUSTIX_CACHE_MIN_COMPILE_S", "soon")
    with pytest.raises(AcoustixError, match=r"ACOUSTIX_CACHE_MIN_COMPILE_S: expected seconds"):
        cache.enable_compilation_cache(tmp_path / "c")


def _cli_cache_setting(env: dict) -> str:
    """What the CLI hands JAX, from a process that never imports JAX (``sequence`` does not need it)."""
    code = ("import os, sys; from acoustix.cli.main import main; main(['sequence', 'mls', '--taps', '3,1']); "
            "print('JAX' if 'jax' in sys.modules else 'no JAX', os.environ.get('JAX_COMPILATION_CACHE_DIR', 'unset'))")
    full = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "ACOUSTIX_CACHE"))}
    full.update(env)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=full, timeout=120)
    assert res.returncode == 0, res.stderr
    return res.stdout.strip().splitlines()[-1]


def test_cli_turns_the_cache_on_by_default_and_off_on_request(tmp_path):
    home = tmp_path / "home"
    assert _cli_cache_setting({"HOME": str(home), "XDG_CACHE_HOME": ""}) == f"no JAX {home / '.cache' / 'acoustix' / 'jax'}"
    assert (home / ".cache" / "acoustix" / "jax").is_dir()
    assert _cli_cache_setting({"ACOUSTIX_CACHE_DIR": str(tmp_path / "mine")}) == f"no JAX {tmp_path / 'mine'}"
    assert _cli_cache_setting({"ACOUSTIX_CACHE_DIR": "off", "HOME": str(home)}) == "no JAX unset"


_FLAGS_CHILD = r"""
import json, os
from acoustix import cache
first = cache.request_fast_cpu_compiles()
flags = os.environ.get("XLA_FLAGS", "")
import jax.numpy as jnp
float(jnp.ones(3).sum())  # the backend starts with the flags asked for
after = cache.request_fast_cpu_compiles()
print(json.dumps({"first": first, "flags": flags, "after": after}))
"""


@pytest.mark.parametrize("user_flags", ["", "--xla_cpu_use_fusion_emitters=true"])
def test_fast_compile_flag_is_asked_for_unless_the_user_chose(user_flags):
    """Before JAX starts, the faster-compiling emitters are asked for in $XLA_FLAGS (and the backend
    starts with them); a value the user gave wins; once the backend runs nothing is changed."""
    if cache._jaxlib_version() < cache._FAST_COMPILE_MIN_JAXLIB:
        pytest.skip("jaxlib older than 0.10: the flag is never asked for")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(JAX_PLATFORMS="cpu", **({"XLA_FLAGS": user_flags} if user_flags else {}))
    res = subprocess.run([sys.executable, "-c", _FLAGS_CHILD], capture_output=True, text=True, env=env, timeout=240)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["first"] is (not user_flags)
    assert out["flags"].split() == ([user_flags] if user_flags else [f"{cache.FAST_COMPILE_FLAG}=false"])
    assert out["after"] is False

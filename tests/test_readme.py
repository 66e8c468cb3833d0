"""The README's Python API example runs as written (a fresh interpreter, as a user would)."""

from __future__ import annotations

import re
import subprocess
import sys

from tests.conftest import ROOT


def python_api_example() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1, "expected one python block in the README's Python API section"
    return blocks[0]


def test_python_api_example_runs():
    code = python_api_example()
    assert len(code.strip().splitlines()) <= 16
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=900,
                         env={"JAX_PLATFORMS": "cpu", "PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)})
    assert res.returncode == 0, res.stderr
    m = re.match(r"fix \((\S+) m, (\S+) m\), CRLB std (\S+) m in range", res.stdout)
    assert m, res.stdout
    r, z, std = (float(v) for v in m.groups())
    assert abs(r - 140.0) < 0.05 and abs(z - 25.0) < 0.05 and 0 < std < 0.01


def test_import_acoustix_is_cheap():
    """``import acoustix`` loads no JAX; a public name loads it on first use."""
    code = "import sys, acoustix; assert 'jax' not in sys.modules, 'jax'; acoustix.Environment; assert 'jax' in sys.modules"
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                         env={"JAX_PLATFORMS": "cpu", "PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)})
    assert res.returncode == 0, res.stderr


def test_every_public_name_resolves():
    import acoustix

    missing = [name for name in acoustix.__all__ if getattr(acoustix, name, None) is None]
    assert not missing, missing
    assert callable(acoustix.localise) and acoustix.Environment.__name__ == "Environment"

"""The layering, read from the source with ``ast``: the pure core never reaches up into the
experiment layer or the CLI, never sees a ``Config``, and never flips JAX's precision."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "acoustix"
# The pure core: everything a user composes; configs, jobs and commands sit above it.
CORE = ("environment", "rays", "signals", "localisation", "navigation", "tl")
CORE_MODULES = ("errors.py", "precision.py", "parallel.py")
UPPER = ("acoustix.experiments", "acoustix.cli")


def core_files() -> list[Path]:
    files = [p for name in CORE if (PKG / name).is_dir() for p in sorted((PKG / name).rglob("*.py"))]
    return files + [PKG / m for m in CORE_MODULES if (PKG / m).exists()]


def imported_modules(tree: ast.AST) -> list[tuple[int, str]]:
    """Every module an ``import`` / ``from ... import`` names (relative imports resolved as acoustix.*)."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level:
                mod = "acoustix." + mod  # (the package uses absolute imports; be conservative)
            out += [(node.lineno, mod)] + [(node.lineno, f"{mod}.{a.name}") for a in node.names]
    return out


def test_there_is_a_core_to_check():
    names = {p.relative_to(PKG).parts[0] for p in core_files()}
    assert {"environment", "rays", "signals", "localisation"} <= names


@pytest.mark.parametrize("path", core_files(), ids=lambda p: str(p.relative_to(PKG)))
def test_core_never_imports_experiments_or_cli(path):
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    bad = [(line, mod) for line, mod in imported_modules(tree) if any(mod == u or mod.startswith(u + ".") for u in UPPER)]
    assert not bad, f"{path.relative_to(PKG)} imports the layer above it: {bad}"


@pytest.mark.parametrize("path", core_files(), ids=lambda p: str(p.relative_to(PKG)))
def test_core_never_reads_a_config(path):
    """No ``Config`` name, no ``cfg`` parameter, no ``*_from_config`` function in the core."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and node.id.endswith("Config"):
            bad.append((node.lineno, node.id))
        elif isinstance(node, ast.Attribute) and node.attr.endswith("Config"):
            bad.append((node.lineno, node.attr))
        elif isinstance(node, ast.arg) and node.arg in ("cfg", "config"):
            bad.append((node.lineno, f"parameter {node.arg}"))
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and "from_config" in node.name:
            bad.append((node.lineno, f"def {node.name}"))
    assert not bad, f"{path.relative_to(PKG)} reads a config: {bad}"


def _flips_precision(tree: ast.AST) -> list[int]:
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "update":
            if node.args and isinstance(node.args[0], ast.Constant) and node.args[0].value == "jax_enable_x64":
                lines.append(node.lineno)
    return lines


def test_only_the_precision_module_sets_jax_precision():
    """Entry points call :func:`acoustix.precision.set_precision`; no other module of the package
    flips ``jax_enable_x64``."""
    bad = {}
    for path in sorted(PKG.rglob("*.py")):
        if path == PKG / "precision.py":
            continue
        lines = _flips_precision(ast.parse(path.read_text(encoding="utf-8"), filename=str(path)))
        if lines:
            bad[str(path.relative_to(PKG))] = lines
    assert not bad, f"jax_enable_x64 set outside acoustix/precision.py: {bad}"


def test_every_package_declares_its_public_names():
    missing = []
    for init in sorted(PKG.rglob("__init__.py")):
        tree = ast.parse(init.read_text(encoding="utf-8"))
        names = {t.id for node in ast.walk(tree) if isinstance(node, ast.Assign) for t in node.targets if isinstance(t, ast.Name)}
        if "__all__" not in names:
            missing.append(str(init.relative_to(PKG)))
    assert not missing, f"packages without __all__: {missing}"


def test_every_public_name_of_every_package_resolves():
    """A name is the package's attribute or one of its modules (``from package import *`` imports those)."""
    import importlib
    import importlib.util

    missing = []
    for init in sorted(PKG.rglob("__init__.py")):
        name = ".".join(("acoustix", *init.parent.relative_to(PKG).parts))
        mod = importlib.import_module(name)
        missing += [f"{name}.{n}" for n in mod.__all__ if getattr(mod, n, None) is None and importlib.util.find_spec(f"{name}.{n}") is None]
    assert not missing, f"names in __all__ that do not resolve: {missing}"


def test_numpy_only_signal_modules_load_no_jax():
    """The HDL tests and ``acoustix sequence`` use codes/hardware/modulation without JAX."""
    import subprocess
    import sys

    code = ("import sys; from acoustix.signals import codes, hardware, modulation; import acoustix.signals as s; s.make_code; "
            "assert 'jax' not in sys.modules; s.pick_peaks; assert 'jax' in sys.modules")
    res = subprocess.run([sys.executable, "-c", code], cwd=PKG.parent, capture_output=True, text=True, timeout=120,
                         env={"JAX_PLATFORMS": "cpu", "PATH": "/usr/bin:/bin", "PYTHONPATH": str(PKG.parent)})
    assert res.returncode == 0, res.stderr


def test_no_namedtuple_results():
    """Results and settings are frozen dataclasses (results registered as pytrees), never NamedTuples."""
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef) and any(getattr(b, "id", getattr(b, "attr", None)) == "NamedTuple" for b in node.bases):
                bad.append(f"{path.relative_to(PKG)}:{node.lineno} {node.name}")
    assert not bad, f"NamedTuple classes: {bad}"


def test_checker_sees_a_violation(tmp_path):
    """The checks above would fail on a module that breaks the rules (they are not vacuous)."""
    src = "from acoustix.experiments.config import Config\nimport jax\n\ndef f(cfg):\n    jax.config.update('jax_enable_x64', True)\n"
    tree = ast.parse(src)
    assert any(m.startswith("acoustix.experiments") for _, m in imported_modules(tree))
    assert _flips_precision(tree) == [5]

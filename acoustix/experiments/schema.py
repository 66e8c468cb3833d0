"""A small typed-schema layer: frozen dataclasses <-> TOML tables, with validation.

Each config section is a frozen dataclass whose fields carry :func:`setting` metadata (unit, doc,
bounds, choices). :func:`from_mapping` turns a parsed TOML table into the dataclass, rejecting
unknown keys, wrong types, missing required values and out-of-range numbers with a
:class:`~acoustix.errors.ConfigError` that names the file, the dotted key path and what was
expected. :func:`to_mapping` and :func:`dumps_toml` go the other way (resolved configs are written
to run folders and printed by ``acoustix validate``). :func:`reference_rows` lists every key for the
README's config reference.

Supported field types: ``bool``, ``int``, ``float``, ``str``, ``typing.Literal[...]``, nested
dataclasses, ``tuple[float, ...]``/``tuple[int, ...]``, ``tuple[tuple[float, ...], ...]``, ``X | None``
and :class:`Axis` (a list of numbers or a ``{start, stop, step}`` / ``{start, stop, num}`` table).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Callable, Literal, Union, get_args, get_origin, get_type_hints

import numpy as np

from acoustix.errors import ConfigError

_MISSING = dataclasses.MISSING
# Most values one receiver axis may expand to (an axis step of 1e-9 m is refused before it is allocated).
MAX_AXIS_VALUES = 1_000_000


def setting(
    default: Any = _MISSING,
    *,
    doc: str,
    unit: str = "",
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: Callable[[], typing.Iterable[str]] | None = None,
    default_factory: Callable[[], Any] | None = None,
    sweepable: bool = True,
):
    """A dataclass field with the metadata the loader and the README reference need."""
    meta = dict(doc=doc, unit=unit, ge=ge, gt=gt, le=le, lt=lt, choices=choices, sweepable=sweepable)
    if default_factory is not None:
        return field(default_factory=default_factory, metadata=meta)
    if default is _MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Axis:
    """A 1-D set of coordinates: explicit ``values`` (TOML list) or a ``{start, stop, step}`` table.

    The ``{start, stop, step}`` form includes ``stop`` when it lies on the step grid (to 1e-9 of a
    step), like the thesis's "from 50 to 200 m with a 2 m step"; ``{start, stop, num}`` is
    ``numpy.linspace``.
    """

    values: tuple[float, ...]
    spec: dict | None = None  # the table it was written as, kept so it is written back the same way

    def to_numpy(self) -> np.ndarray:
        return np.asarray(self.values, dtype=float)

    def __len__(self) -> int:
        return len(self.values)


def _parse_axis(value: Any, where: str, file: str | None) -> Axis:
    if isinstance(value, Axis):
        return value
    if isinstance(value, (list, tuple)):
        nums = [_number(v, f"{where}[{i}]", file) for i, v in enumerate(value)]
        if not nums:
            raise ConfigError("expected at least one value, got an empty list", file=file, key=where)
        return Axis(tuple(nums))
    if isinstance(value, dict):
        keys = set(value)
        if keys == {"start", "stop", "step"}:
            start, stop, step = (_number(value[k], f"{where}.{k}", file) for k in ("start", "stop", "step"))
            if step <= 0:
                raise ConfigError(f"expected step > 0, got {step}", file=file, key=f"{where}.step")
            if stop < start:
                raise ConfigError(f"expected stop >= start, got start={start}, stop={stop}", file=file, key=where)
            span = (stop - start) / step
            if not math.isfinite(span) or span + 1 > MAX_AXIS_VALUES:
                raise ConfigError(f"{{start = {start:g}, stop = {stop:g}, step = {step:g}}} would make "
                                  f"{span + 1:.3g} values, more than the {MAX_AXIS_VALUES:,} one axis may hold; use a larger step",
                                  file=file, key=f"{where}.step")
            n = int(math.floor(span + 1e-9)) + 1
            vals = start + step * np.arange(n)
            return Axis(tuple(float(v) for v in vals), dict(value))
        if keys == {"start", "stop", "num"}:
            start, stop = (_number(value[k], f"{where}.{k}", file) for k in ("start", "stop"))
            num = value["num"]
            if not isinstance(num, int) or isinstance(num, bool) or num < 1:
                raise ConfigError(f"expected an integer >= 1, got {num!r}", file=file, key=f"{where}.num")
            if num > MAX_AXIS_VALUES:
                raise ConfigError(f"expected at most {MAX_AXIS_VALUES:,} values on one axis, got {num:,}", file=file, key=f"{where}.num")
            return Axis(tuple(float(v) for v in np.linspace(start, stop, num)), dict(value))
        if keys and keys < {"start", "stop", "step", "num"}:
            missing = sorted({"start", "stop", "step" if "num" not in keys else "num"} - keys)
            raise ConfigError(
                f"missing required value(s) {', '.join(missing)}: expected {{start, stop, step}} or {{start, stop, num}}",
                file=file,
                key=f"{where}.{missing[0]}" if missing else where,
            )
        raise ConfigError(
            f"expected a list of numbers or a table {{start, stop, step}} or {{start, stop, num}}, "
            f"got keys {sorted(keys)}",
            file=file,
            key=where,
        )
    raise ConfigError(f"expected a list of numbers or a {{start, stop, step}} table, got {_show(value)}", file=file, key=where)


def _show(value: Any) -> str:
    kind = {bool: "boolean", int: "integer", float: "number", str: "string", list: "array", dict: "table"}
    name = kind.get(type(value), type(value).__name__)
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{name} {text}"


def _number(value: Any, where: str, file: str | None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"expected a number, got {_show(value)}", file=file, key=where)
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"expected a finite number, got {value}", file=file, key=where)
    return v


def _check_bounds(v: float, meta: dict, where: str, file: str | None) -> None:
    for name, op, text in (
        ("ge", lambda a, b: a >= b, ">="),
        ("gt", lambda a, b: a > b, ">"),
        ("le", lambda a, b: a <= b, "<="),
        ("lt", lambda a, b: a < b, "<"),
    ):
        bound = meta.get(name)
        if bound is not None and not op(v, bound):
            unit = f" {meta['unit']}" if meta.get("unit") else ""
            raise ConfigError(f"expected a value {text} {bound}{unit}, got {v:g}", file=file, key=where)


def _is_optional(tp) -> tuple[bool, Any]:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(get_args(tp)) == 2:
            return True, args[0]
    return False, tp


def _convert(value: Any, tp: Any, meta: dict, where: str, file: str | None) -> Any:
    optional, tp = _is_optional(tp)
    if value is None and optional:
        return None
    origin = get_origin(tp)
    if tp is Axis:
        axis = _parse_axis(value, where, file)
        for i, v in enumerate(axis.values):
            _check_bounds(v, meta, f"{where}[{i}]", file)
        return axis
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, dict):
            raise ConfigError(f"expected a table, got {_show(value)}", file=file, key=where)
        return from_mapping(tp, value, file=file, prefix=where)
    if origin is Literal:
        allowed = get_args(tp)
        if value not in allowed:
            raise ConfigError(f"expected one of {', '.join(map(repr, allowed))}, got {_show(value)}", file=file, key=where)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"expected true or false, got {_show(value)}", file=file, key=where)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"expected an integer, got {_show(value)}", file=file, key=where)
        _check_bounds(value, meta, where, file)
        return value
    if tp is float:
        v = _number(value, where, file)
        _check_bounds(v, meta, where, file)
        return v
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"expected a string, got {_show(value)}", file=file, key=where)
        choices = meta.get("choices")
        if choices is not None:
            allowed = sorted(choices())
            if value not in allowed:
                raise ConfigError(f"expected one of {', '.join(map(repr, allowed))}, got {value!r}", file=file, key=where)
        return value
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"expected an array, got {_show(value)}", file=file, key=where)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], meta, f"{where}[{i}]", file) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"expected an array of {len(args)} values, got {len(value)}", file=file, key=where)
        return tuple(_convert(v, a, meta, f"{where}[{i}]", file) for i, (v, a) in enumerate(zip(value, args)))
    raise TypeError(f"schema type {tp!r} at {where} is not supported")  # a bug in a schema, not user input


def _hints(cls) -> dict[str, Any]:
    return get_type_hints(cls, globalns=vars(typing) | vars(__import__(cls.__module__, fromlist=["_"])))


def from_mapping(cls, data: dict, *, file: str | None = None, prefix: str = ""):
    """Build dataclass ``cls`` from a TOML table, validating every key (see module docstring)."""
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    if hasattr(cls, "_preprocess"):
        data = cls._preprocess(data, file, prefix)
    unknown = [k for k in data if k not in fields]
    if unknown:
        key = unknown[0]
        close = difflib.get_close_matches(key, list(fields), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(
            f"unknown key{hint}; expected one of: {', '.join(fields)}",
            file=file,
            key=f"{prefix}.{key}" if prefix else key,
        )
    kwargs = {}
    for name, f in fields.items():
        where = f"{prefix}.{name}" if prefix else name
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], dict(f.metadata), where, file)
        elif f.default is _MISSING and f.default_factory is _MISSING:
            tp = _is_optional(hints[name])[1]
            if dataclasses.is_dataclass(tp):
                kwargs[name] = from_mapping(tp, {}, file=file, prefix=where)
            else:
                raise ConfigError("missing required value", file=file, key=where)
    return cls(**kwargs)


def to_mapping(obj) -> dict:
    """The inverse of :func:`from_mapping`: a dict of plain TOML-able values (None is dropped)."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if v is None:
            continue
        out[f.name] = _plain(v)
    return out


def _plain(v):
    if hasattr(v, "to_toml"):
        return v.to_toml()
    if dataclasses.is_dataclass(v) and not isinstance(v, Axis):
        return to_mapping(v)
    if isinstance(v, Axis):
        return dict(v.spec) if v.spec is not None else list(v.values)
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    return v


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def _toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else _toml_value(k)


def dumps_toml(mapping: dict, *, _table: str = "") -> str:
    """Write a nested dict as TOML (scalars and arrays first, then sub-tables)."""
    lines = []
    subtables = []
    for k, v in mapping.items():
        if isinstance(v, dict) and not _is_inline(v):
            subtables.append((k, v))
        else:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    text = ""
    if _table and (lines or not subtables):
        text += f"[{_table}]\n"
    text += "".join(line + "\n" for line in lines)
    for k, v in subtables:
        name = f"{_table}.{_toml_key(k)}" if _table else _toml_key(k)
        text += ("\n" if text else "") + dumps_toml(v, _table=name)
    return text


def _is_inline(d: dict) -> bool:
    # {start, stop, step} axes stay inline, as users write them
    return set(d) in ({"start", "stop", "step"}, {"start", "stop", "num"})


def reference_rows(cls, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """(key path, unit, default, doc) for every leaf key of ``cls``, for the README reference."""
    rows = []
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        where = f"{prefix}.{f.name}" if prefix else f.name
        tp = _is_optional(hints[f.name])[1]
        if dataclasses.is_dataclass(tp) and isinstance(tp, type) and tp is not Axis and not hasattr(tp, "to_toml"):
            rows += reference_rows(tp, where)
            continue
        if f.default is not _MISSING:
            default = _plain(f.default)
        elif f.default_factory is not _MISSING:
            default = _plain(f.default_factory())
        else:
            default = "(required)"
        if default is None:
            shown = ""
        elif default == "(required)":
            shown = default
        else:
            shown = _toml_value(default)
        rows.append((where, f.metadata.get("unit", ""), shown, f.metadata.get("doc", "")))
    return rows


def leaf_paths(cls, prefix: str = "") -> dict[str, tuple[Any, dict]]:
    """Every sweepable scalar leaf: dotted path -> (type, metadata)."""
    out = {}
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        where = f"{prefix}.{f.name}" if prefix else f.name
        tp = _is_optional(hints[f.name])[1]
        if not f.metadata.get("sweepable", True):
            continue
        if dataclasses.is_dataclass(tp) and isinstance(tp, type) and tp is not Axis:
            out.update(leaf_paths(tp, where))
        elif tp in (int, float, str, bool) or get_origin(tp) is Literal:
            out[where] = (tp, dict(f.metadata))
    return out


def replace_path(obj, path: str, value):
    """``dataclasses.replace`` along a dotted path: replace_path(cfg, "source.depth_m", 30.0)."""
    head, _, rest = path.partition(".")
    if not rest:
        return dataclasses.replace(obj, **{head: value})
    return dataclasses.replace(obj, **{head: replace_path(getattr(obj, head), rest, value)})

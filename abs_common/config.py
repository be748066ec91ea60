"""YAML configuration loaded once into frozen, typed dataclasses.

A config class is a frozen dataclass; each field's type says what the YAML
may hold, and ``spec(...)`` in its metadata adds bounds and a description.
Supported types: ``bool``, ``int``, ``float``, ``str``, ``Literal[...]``,
``X | None``, unions of those, ``tuple[T, ...]``, ``dict[str, T]`` and
nested config dataclasses.

Every mistake (YAML syntax, duplicate key, unknown key, wrong type, value
out of range) raises ``ConfigError`` with one line naming the file, the key
path and what was expected; the CLI prints it and exits with code 2.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, Callable, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

import yaml

from .errors import ConfigError

T = TypeVar("T")


def spec(
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    doc: str = "",
    min_len: int | None = None,
    max_len: int | None = None,
) -> dict[str, Any]:
    """Field metadata: numeric bounds (``ge``, ``gt``, ``le``, ``lt``), length bounds, a description."""
    return {"ge": ge, "gt": gt, "le": le, "lt": lt, "doc": doc, "min_len": min_len, "max_len": max_len}


def field(default: Any = dataclasses.MISSING, *, default_factory: Any = dataclasses.MISSING, **kw: Any) -> Any:
    """``dataclasses.field`` with ``spec`` metadata."""
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=spec(**kw))
    return dataclasses.field(default=default, metadata=spec(**kw))


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate mapping keys."""


def _construct_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    loader.flatten_mapping(node)
    out: dict[Any, Any] = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in out:
            mark = key_node.start_mark
            raise ConfigError(f"line {mark.line + 1}: duplicate key {key!r}")
        out[key] = loader.construct_object(value_node, deep=deep)
    return out


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file; errors become one-line ``ConfigError``s naming the file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, expected a YAML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read: {exc}") from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - SafeLoader subclass
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        raise ConfigError(f"{p}: YAML syntax error: {where}{exc.problem}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: YAML error: {str(exc).splitlines()[0]}") from None
    except RecursionError:
        raise ConfigError(f"{p}: nested too deeply to be a configuration") from None


def _describe(tp: Any) -> str:
    origin = get_origin(tp)
    if tp is bool:
        return "true or false"
    if tp is int:
        return "an integer"
    if tp is float:
        return "a number"
    if tp is str:
        return "a string"
    if tp is type(None):
        return "null"
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if origin in (Union, types.UnionType):
        return " or ".join(_describe(a) for a in get_args(tp))
    if origin in (tuple, list):
        return f"a list of {_describe(get_args(tp)[0])}"
    if origin is dict:
        return f"a mapping of {_describe(get_args(tp)[1])}"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return str(tp)


class _Fail(Exception):
    def __init__(self, path: str, message: str) -> None:
        super().__init__(message)
        self.path = path
        self.message = message


def _bounds_text(meta: dict[str, Any]) -> str:
    parts = []
    for key, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if meta.get(key) is not None:
            parts.append(f"{sym} {meta[key]:g}")
    return " and ".join(parts)


def _check_bounds(value: Any, meta: dict[str, Any], path: str, tp: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        if isinstance(value, tuple):
            n = len(value)
            if meta.get("min_len") is not None and n < meta["min_len"]:
                raise _Fail(path, f"expected at least {meta['min_len']} entries, got {n}")
            if meta.get("max_len") is not None and n > meta["max_len"]:
                raise _Fail(path, f"expected at most {meta['max_len']} entries, got {n}")
            for i, v in enumerate(value):
                _check_bounds(v, {**meta, "min_len": None, "max_len": None}, f"{path}[{i}]", tp)
        return
    ok = True
    if meta.get("gt") is not None and not value > meta["gt"]:
        ok = False
    if meta.get("ge") is not None and not value >= meta["ge"]:
        ok = False
    if meta.get("lt") is not None and not value < meta["lt"]:
        ok = False
    if meta.get("le") is not None and not value <= meta["le"]:
        ok = False
    if not ok:
        raise _Fail(path, f"expected a value {_bounds_text(meta)}, got {value!r}")


# the scalar types of a config: what each accepts (a YAML bool is no number) and its name in an error
_SCALARS: dict[Any, tuple[Callable[[Any], bool], str]] = {
    type(None): (lambda v: v is None, "null"),
    bool: (lambda v: isinstance(v, bool), "true or false"),
    int: (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    float: (lambda v: isinstance(v, (int, float)) and not isinstance(v, bool), "a number"),
    str: (lambda v: isinstance(v, str), "a string"),
}


def _convert(tp: Any, value: Any, path: str) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        errors = []
        for option in get_args(tp):
            try:
                return _convert(option, value, path)
            except _Fail as exc:
                errors.append(exc)
        raise _Fail(path, f"expected {_describe(tp)}, got {value!r}")
    if tp in _SCALARS:
        accepts, what = _SCALARS[tp]
        if not accepts(value):
            raise _Fail(path, f"expected {what}, got {value!r}")
        if tp is float:
            value = float(value)
            if not math.isfinite(value):
                raise _Fail(path, f"expected a finite number, got {value!r}")
        return value
    if origin is Literal:
        if value in get_args(tp) and type(value) in {type(a) for a in get_args(tp)}:
            return value
        raise _Fail(path, f"expected {_describe(tp)}, got {value!r}")
    if origin in (tuple, list):
        args = get_args(tp)
        if not isinstance(value, list):
            raise _Fail(path, f"expected {_describe(tp)}, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis or len(args) == 1:
            return tuple(_convert(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise _Fail(path, f"expected a list of {len(args)} entries, got {len(value)}")
        return tuple(_convert(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict:
        ktp, vtp = get_args(tp)
        if not isinstance(value, dict):
            raise _Fail(path, f"expected a mapping, got {value!r}")
        return {
            _convert(ktp, k, f"{path}.{k}"): _convert(vtp, v, f"{path}.{k}") for k, v in value.items()
        }
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, path)
    raise TypeError(f"unsupported config type {tp!r} at {path}")  # a bug, not a user error


def _build(cls: type[T], data: Any, path: str) -> T:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise _Fail(path or "(top level)", f"expected a mapping, got {data!r}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if k not in fields]
    if unknown:
        key = unknown[0]
        where = f"{path}.{key}" if path else str(key)
        raise _Fail(where, f"unknown key (expected one of: {', '.join(fields)})")
    kwargs = {}
    for name, f in fields.items():
        where = f"{path}.{name}" if path else name
        if name in data:
            value = _convert(hints[name], data[name], where)
            _check_bounds(value, dict(f.metadata) if f.metadata else {}, where, hints[name])
            kwargs[name] = value
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise _Fail(where, f"missing (expected {_describe(hints[name])})")
    try:
        obj = cls(**kwargs)
    except (ValueError, ConfigError) as exc:  # __post_init__ cross-field checks
        msg = str(exc)
        head, sep, rest = msg.partition(": ")
        if sep and head in fields:  # "field: problem" -> report at the field's path
            raise _Fail(f"{path}.{head}" if path else head, rest) from None
        raise _Fail(path or "(top level)", msg) from None
    return obj


def build(cls: type[T], data: Any, source: str = "<config>") -> T:
    """Build ``cls`` from parsed YAML ``data``; ``source`` names the file in errors."""
    try:
        return _build(cls, data, "")
    except _Fail as exc:
        raise ConfigError(f"{source}: {exc.path}: {exc.message}") from None
    except RecursionError:
        raise ConfigError(f"{source}: nested too deeply to be a configuration") from None


def load(cls: type[T], path: str | Path) -> T:
    """Read and validate ``path`` into a ``cls`` instance."""
    return build(cls, read_yaml(path), str(path))


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` merged in, mappings recursively (inputs unchanged)."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def override(obj: T, changes: dict[str, Any], source: str = "override") -> T:
    """``obj`` (a config object) with ``changes`` merged in (mappings recursively), built and
    validated again: the one way a loaded config is changed (command-line flags, a replay's
    clock). Errors name ``source``."""
    return build(type(obj), deep_merge(to_dict(obj), changes), source)


def to_dict(obj: Any) -> Any:
    """Plain data (for JSON reports and for writing a config back)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def describe_fields(cls: type) -> list[tuple[str, str, str]]:
    """(key path, expected, doc) rows of a config class, for documentation."""
    rows = []
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        meta = dict(f.metadata) if f.metadata else {}
        if dataclasses.is_dataclass(tp):
            rows.extend((f"{f.name}.{k}", e, d) for k, e, d in describe_fields(tp))
            continue
        expected = _describe(tp)
        b = _bounds_text(meta)
        rows.append((f.name, expected + (f", {b}" if b else ""), meta.get("doc", "")))
    return rows


__all__ = ["ConfigError", "build", "deep_merge", "describe_fields", "field", "load", "override", "read_yaml", "spec", "to_dict"]
_ = typing  # keep the import for get_type_hints on string annotations

"""One typed loader for the project's frozen-dataclass configs: ``to_dict`` and ``from_dict``.

Every config that is written to or read from JSON/YAML (robot profiles, the RL environment and PPO
configs, policy metadata, perturbations, scenarios) goes through these two functions, so that the
checks are the same everywhere: unknown keys name the valid ones, a wrongly typed value names its key
path and the file it came from, ``__post_init__`` validation errors get the same prefix.

Why not pydantic or cattrs: neither is a dependency of this project (nor installed in its venv), the
configs are plain frozen dataclasses validated in ``__post_init__`` and need nothing but structural
(de)serialisation, and the whole job is the ~150 lines below, driven by the type hints.

Supported field types: ``bool``, ``int``, ``float`` (an int is accepted and converted; a bool is
never a number), ``str``, ``None``, ``Literal[...]``, ``X | None`` and other unions (tried in order),
``tuple[X, ...]`` and ``tuple[X, Y]``, ``list[X]``, ``dict[K, V]``, ``NamedTuple`` classes (as lists),
nested dataclasses (as mappings, partial allowed), and ``object``/``Any`` (passed through).

``to_dict`` writes plain JSON types (tuples as lists, dataclasses as dicts, NamedTuples as lists), the
same form ``dataclasses.asdict`` + ``json.dumps`` gives, so files written before this module load.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal, TypeVar, Union

__all__ = ["ConfigError", "from_dict", "to_dict"]

T = TypeVar("T")


class ConfigError(ValueError):
    """A config mapping that does not fit its dataclass: the message names the file and the key path."""


def to_dict(cfg: object) -> dict:
    """Plain-JSON form of a dataclass instance (nested dataclasses -> dicts, tuples -> lists)."""
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        raise TypeError(f"to_dict needs a dataclass instance, got {type(cfg).__name__}")
    return _plain(cfg)


def _plain(x: object) -> object:
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: _plain(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, tuple | list):  # NamedTuples included
        return [_plain(v) for v in x]
    if isinstance(x, Mapping):
        return {k: _plain(v) for k, v in x.items()}
    return x


def from_dict(cls: type[T], data: object, where: str = "config", base: T | None = None) -> T:
    """An instance of the dataclass ``cls`` from a mapping (e.g. parsed JSON/YAML).

    Args:
        cls: a dataclass.
        data: mapping of field names; missing fields come from ``base`` (if given) or the defaults.
            A nested dataclass field may itself be partial (its missing fields come from the
            corresponding field of ``base``, or from its own defaults), or already an instance.
        where: the source named in error messages (a file name).
        base: instance whose values fill the fields missing from ``data``.

    Raises:
        ConfigError (a ValueError): unknown key (the message lists the valid ones), a value of the wrong
            type (names the key path), a missing required field, or ``cls``'s own validation.
    """
    return _load_dataclass(cls, data, where, "", base)


def _fail(where: str, path: str, msg: str) -> ConfigError:
    return ConfigError(f"{where}: {path or '<top>'}: {msg}")


def _load_dataclass(cls: type, data: object, where: str, path: str, base: object | None) -> object:
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        kind = type(data).__name__
        raise _fail(where, path, f"expected a mapping (JSON object) of {cls.__name__} fields, got {kind}")
    flds = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(flds), key=str)
    if unknown:
        raise _fail(where, path, f"unknown {cls.__name__} keys {unknown}; valid keys: {', '.join(sorted(flds))}")
    hints = _hints(cls)
    kwargs = {}
    for name, f in flds.items():
        key_path = f"{path}.{name}" if path else name
        sub_base = getattr(base, name) if base is not None else None
        if name in data:
            kwargs[name] = _load(hints[name], data[name], where, key_path, sub_base)
        elif base is not None:
            kwargs[name] = sub_base
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise _fail(where, key_path, f"missing required {cls.__name__} field")
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as e:
        raise _fail(where, path, f"invalid {cls.__name__}: {e}") from e


_HINTS: dict[type, dict[str, object]] = {}


def _hints(cls: type) -> dict[str, object]:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _type_name(tp: object) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _load(tp: object, value: object, where: str, path: str, base: object | None = None) -> object:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any or tp is object:
        return value
    if tp is type(None) or tp is None:
        if value is None:
            return None
        raise _fail(where, path, f"expected null, got {type(value).__name__} {value!r}")
    if origin is Union or origin is types.UnionType:
        if value is None and type(None) in args:
            return None
        alts = [a for a in args if a is not type(None)]
        if len(alts) == 1:  # ``X | None``: X's own error is the informative one
            return _load(alts[0], value, where, path, base)
        for alt in alts:
            try:
                return _load(alt, value, where, path, base)
            except ConfigError:
                continue
        raise _fail(where, path, f"expected {_type_name(tp)}, got {type(value).__name__} {value!r}")
    if origin is Literal:
        if value in args and type(value) in {type(a) for a in args}:
            return value
        raise _fail(where, path, f"expected one of {list(args)}, got {value!r}")
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise _fail(where, path, f"expected a bool, got {type(value).__name__} {value!r}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise _fail(where, path, f"expected an int, got {type(value).__name__} {value!r}")
    if tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise _fail(where, path, f"expected a float, got {type(value).__name__} {value!r}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise _fail(where, path, f"expected a string, got {type(value).__name__} {value!r}")
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _load_dataclass(tp, value, where, path, base)
    if isinstance(tp, type) and issubclass(tp, tuple) and hasattr(tp, "_fields"):  # NamedTuple
        if isinstance(value, Mapping):
            value = [value[k] for k in tp._fields if k in value]
        if not isinstance(value, list | tuple) or len(value) != len(tp._fields):
            raise _fail(where, path, f"expected {len(tp._fields)} values {list(tp._fields)}, got {value!r}")
        hints = typing.get_type_hints(tp)
        return tp(*(_load(hints[k], v, where, f"{path}[{i}]") for i, (k, v) in enumerate(zip(tp._fields, value))))
    if origin in (tuple, list) or tp in (tuple, list):
        if not isinstance(value, list | tuple):
            raise _fail(where, path, f"expected a list, got {type(value).__name__} {value!r}")
        if not args:
            items = list(value)
        elif origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            if len(value) != len(args):
                raise _fail(where, path, f"expected {len(args)} values, got {len(value)}: {value!r}")
            items = [_load(a, v, where, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value))]
        else:
            items = [_load(args[0], v, where, f"{path}[{i}]") for i, v in enumerate(value)]
        return list(items) if origin is list or tp is list else tuple(items)
    if origin is dict or tp is dict or origin is Mapping:
        if not isinstance(value, Mapping):
            raise _fail(where, path, f"expected a mapping, got {type(value).__name__} {value!r}")
        if not args:
            return dict(value)
        kt, vt = args
        return {_load(kt, k, where, f"{path}.<key>"): _load(vt, v, where, f"{path}.{k}") for k, v in value.items()}
    raise _fail(where, path, f"unsupported field type {_type_name(tp)}")

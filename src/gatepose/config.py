"""Configuration files: one YAML reader and one loader of frozen config dataclasses.

:func:`read_yaml_mapping` reads a YAML file that must hold a mapping, with errors that
name the file; :func:`load_config` builds a (frozen, possibly nested) dataclass from
such a file plus dotted overrides (``{"detector.conf": 0.3}``), rejecting unknown fields
with the file and field named. Defaults live once, in the dataclasses.
"""

from __future__ import annotations

import dataclasses
import os
import typing
from pathlib import Path
from typing import Any, TypeVar

from gatepose.errors import ConfigError, GateposeError

__all__ = ["read_yaml_mapping", "load_config", "config_to_dict", "dump_config"]

T = TypeVar("T")


def read_yaml_mapping(path: str | os.PathLike, what: str = "config file",
                      error: type[GateposeError] = ConfigError, allow_empty: bool = True) -> dict:
    """The YAML mapping in ``path`` (an empty file is ``{}`` if ``allow_empty``); ``error``
    naming the file when it is missing, not YAML (with the line) or not a mapping."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: {what} not found")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        raise error(f"{path}: {where}invalid YAML ({getattr(e, 'problem', None) or e})") from None
    if data is None and allow_empty:
        return {}
    if not isinstance(data, dict):
        raise error(f"{path}: a {what} must be a mapping at the top level, got {type(data).__name__}")
    return data


def _nested(overrides: dict[str, Any]) -> dict:
    """``{"a.b": 1, "c": 2}`` -> ``{"a": {"b": 1}, "c": 2}``."""
    out: dict = {}
    for key, value in overrides.items():
        node = out
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {key}: {p} is a value, not a section")
        node[leaf] = value
    return out


def _check_override(cls: type, key: str) -> None:
    """Every part of a dotted override but the last names a nested config dataclass."""
    *parents, _ = key.split(".")
    for p in parents:
        hints = typing.get_type_hints(cls) if dataclasses.is_dataclass(cls) else {}
        if not dataclasses.is_dataclass(hints.get(p)):
            raise ConfigError(f"override {key}: {p} is not a section of {cls.__name__}")
        cls = hints[p]


def _merge(base: dict, extra: dict) -> dict:
    out = dict(base)
    for k, v in extra.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _type_ok(value: Any, hint: Any) -> bool:
    """Whether a YAML value fits a field's annotation (scalars, ``X | None``, tuples); other
    annotations are left to the dataclass."""
    if hint is Any:
        return True
    args = typing.get_args(hint)
    if type(hint).__name__ == "UnionType" or typing.get_origin(hint) is typing.Union:
        return any(_type_ok(value, a) for a in args)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if typing.get_origin(hint) is tuple or hint is tuple:
        return isinstance(value, (list, tuple))
    return True


def _build(cls: type[T], raw: dict, where: str) -> T:
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {', '.join(unknown)} of {cls.__name__} "
                          f"(known: {', '.join(sorted(fields))})")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in raw.items():
        sub = hints.get(name)
        if dataclasses.is_dataclass(sub) and isinstance(value, dict):
            value = _build(sub, value, f"{where}: {name}")
        elif sub is not None and not dataclasses.is_dataclass(sub) and not _type_ok(value, sub):
            raise ConfigError(f"{where}: {name} must be {_type_name(sub)}, got {value!r}")
        if isinstance(value, list) and (sub is tuple or typing.get_origin(sub) is tuple):
            value = tuple(value)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where}: {e}") from None


def _type_name(hint: Any) -> str:
    return getattr(hint, "__name__", None) or str(hint).replace("NoneType", "None")


def load_config(cls: type[T], path: str | os.PathLike | None = None, **overrides: Any) -> T:
    """``cls`` from the YAML file ``path`` (None: the defaults) with ``overrides`` on top.

    Nested dataclass fields are YAML sections; overrides name them with dots, passed as
    ``load_config(PipelineConfig, "p.yaml", **{"detector.conf": 0.3})``. Unknown fields and
    values the dataclass refuses raise ConfigError naming the file and field.
    """
    for key in overrides:
        _check_override(cls, key)
    raw = read_yaml_mapping(path) if path is not None else {}
    where = str(path) if path is not None else cls.__name__
    return _build(cls, _merge(raw, _nested(overrides)), where)


def config_to_dict(config: Any) -> dict:
    """A config dataclass as plain YAML-able data (nested sections as mappings, tuples as lists);
    ``load_config(type(config), file of this)`` gives ``config`` back."""
    def plain(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v) if f.init}
        if isinstance(v, (tuple, list)):
            return [plain(x) for x in v]
        return v

    return plain(config)


def dump_config(config: Any, path: str | os.PathLike) -> Path:
    """Write ``config`` as YAML to ``path`` (atomic), readable by :func:`load_config`."""
    import yaml

    from gatepose.atomic import atomic_write_bytes

    text = yaml.safe_dump(config_to_dict(config), sort_keys=False)
    return Path(atomic_write_bytes(path, text.encode("utf-8")))

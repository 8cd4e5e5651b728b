"""Typed, frozen views of ``params.yaml``.

Each pipeline stage reads one section of ``params.yaml`` into a frozen dataclass. The
conversion is strict: an unknown key raises :class:`~pipeline.errors.ConfigError` naming the
key's full path (``params.yaml: logs.flush_intervall_s: unknown key; expected one of ...``), and
a value of the wrong type names the path, the expected type and the actual value. Nothing here
reads files behind a stage's back: stages pass the path they were given.

Supported field types: ``bool``, ``int``, ``float`` (an int is accepted), ``str``, ``Literal``,
``X | None``, ``tuple[X, ...]``, ``list[X]``, ``dict[str, X]`` and nested frozen dataclasses.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar

import yaml

from pipeline.errors import ConfigError

__all__ = ["PROFILES", "SECTIONS", "check_choices", "from_mapping", "load_params", "load_profile", "load_section", "load_sized",
           "sizes_for"]

T = TypeVar("T")


PROFILES = ("quick", "standard", "paper")

#: The sections of params.yaml. Each one's frozen dataclass lives beside the package that uses it
#: and names its section in a ``SECTION`` class attribute (``LogsParams.SECTION == "logs"``);
#: :func:`load_section` takes the class, so this module imports none of them (tests/test_config.py
#: checks that every name here has exactly one such class, and that its defaults are params.yaml's).
SECTIONS: tuple[str, ...] = ("logs", "generate", "record", "rig", "ingest", "reconstruct", "split", "tune",
                             "train", "identify", "validate", "design", "deploy")


#: Top-level scalar keys (not sections).
SCALARS = {"profile": PROFILES}


def sizes_for(sizes: dict[str, T], profile: str, where: str) -> T:
    """The sizes of ``profile`` from a section's ``sizes`` mapping."""
    if profile not in sizes:
        raise ConfigError(f"{where}.sizes: no entry for profile {profile!r}; expected keys {list(PROFILES)}")
    return sizes[profile]


def load_profile(path: str | Path) -> str:
    """The ``profile`` key of params.yaml (default ``standard``)."""
    data = load_params(path)
    return data.get("profile", "standard")


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _convert(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in (a for a in args if a is not type(None)):
            try:
                return _convert(arg, value, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(f"{where}: expected {_type_name(tp)}, got {value!r}")
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{where}: expected one of {list(args)}, got {value!r}")
        return value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        return from_mapping(tp, value, where)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            if len(args) != len(value):
                raise ConfigError(f"{where}: expected {len(args)} items, got {len(value)}")
            items = [_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value))]
        else:
            item_tp = args[0] if args else Any
            items = [_convert(item_tp, v, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        key_tp, val_tp = args if args else (Any, Any)
        return {
            _convert(key_tp, k, f"{where}"): _convert(val_tp, v, f"{where}.{k}")
            for k, v in value.items()
        }
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    raise TypeError(f"{where}: unsupported config field type {tp!r}")  # a bug, not bad input


def from_mapping(cls: type[T], data: dict[str, Any], where: str) -> T:
    """Build the frozen dataclass ``cls`` from ``data``; ``where`` prefixes error paths."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise ConfigError(
            f"{where}.{unknown[0]}: unknown key; expected one of {sorted(fields)}"
        )
    kwargs = {name: _convert(hints[name], data[name], f"{where}.{name}") for name in data}
    missing = [
        n
        for n, f in fields.items()
        if n not in kwargs
        and f.default is dataclasses.MISSING
        and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ConfigError(f"{where}.{missing[0]}: required key is missing")
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{where.split(':')[0]}: {exc}") from None


def load_params(path: str | Path) -> dict[str, Any]:
    """Read ``params.yaml`` and check that it is a mapping of known sections."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of sections, got {type(data).__name__}")
    known = [*SECTIONS, *SCALARS]
    unknown = [k for k in data if k not in known]
    if unknown:
        raise ConfigError(f"{path}: {unknown[0]}: unknown section; expected one of {sorted(known)}")
    for key, allowed in SCALARS.items():
        if key in data and data[key] not in allowed:
            raise ConfigError(f"{path}: {key}: expected one of {list(allowed)}, got {data[key]!r}")
    return data


def _section_name(cls: type) -> str:
    name = getattr(cls, "SECTION", None)
    if name not in SECTIONS:
        raise TypeError(f"{cls!r}: expected a params dataclass with SECTION in {SECTIONS}, got {name!r}")  # a bug
    return name


def load_section(path: str | Path, cls: type[T]) -> T:
    """Read the section ``cls.SECTION`` of the params file at ``path`` into the dataclass ``cls``."""
    name = _section_name(cls)
    data = load_params(path)
    section = data.get(name) or {}
    if not isinstance(section, dict):
        raise ConfigError(f"{path}: {name}: expected a mapping, got {section!r}")
    return from_mapping(cls, section, f"{path}: {name}")


def load_sized(path: str | Path, cls: type[T]) -> tuple[T, Any]:
    """The section of ``cls`` and, from its ``sizes`` mapping, the sizes of the file's profile."""
    params = load_section(path, cls)
    return params, sizes_for(params.sizes, load_profile(path), f"{path}: {_section_name(cls)}")  # type: ignore[attr-defined]


def check_choices(obj: Any, section: str) -> None:
    """Raise :class:`ConfigError` for a ``Literal`` field of the dataclass ``obj`` holding another
    value (a section built in code gets the check :func:`from_mapping` does); call it from
    ``__post_init__``. Message: ``<section>.<field>: expected one of [...], got <value>``."""
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        tp, value = hints[f.name], getattr(obj, f.name)
        options = typing.get_args(tp)
        if typing.get_origin(tp) in (typing.Union, types.UnionType):
            if value is None and type(None) in options:
                continue
            options = tuple(a for o in options if typing.get_origin(o) is Literal for a in typing.get_args(o))
        elif typing.get_origin(tp) is not Literal:
            continue
        if options and value not in options:
            raise ConfigError(f"{section}.{f.name}: expected one of {list(options)}, got {value!r}")

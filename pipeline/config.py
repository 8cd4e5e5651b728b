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

__all__ = ["LogsParams", "GenerateParams", "GenerateSizes", "RecordParams", "RecordSizes", "RigParams",
           "PROFILES", "SECTIONS", "from_mapping", "load_params", "load_profile", "load_section", "sizes_for"]

T = TypeVar("T")


@dataclasses.dataclass(frozen=True)
class LogsParams:
    """How rigtwin writes MCAP logs (``params.yaml`` section ``logs``)."""

    compression: Literal["zstd", "lz4", "none"] = "zstd"
    chunk_size: int = 1024 * 1024
    flush_interval_s: float = 1.0
    fsync_interval_s: float | None = None

    def __post_init__(self) -> None:
        if self.chunk_size < 1024:
            raise ConfigError(f"logs.chunk_size: expected >= 1024 bytes, got {self.chunk_size}")
        if not self.flush_interval_s > 0:
            raise ConfigError(f"logs.flush_interval_s: expected > 0, got {self.flush_interval_s}")
        if self.fsync_interval_s is not None and not self.fsync_interval_s > 0:
            raise ConfigError(
                f"logs.fsync_interval_s: expected > 0 or null, got {self.fsync_interval_s}"
            )


PROFILES = ("quick", "standard", "paper")


@dataclasses.dataclass(frozen=True)
class GenerateSizes:
    logs: int
    duration_s: float


@dataclasses.dataclass(frozen=True)
class GenerateParams:
    """The gray-box data generator (``generate`` stage; seed paper 000, submodule A1)."""

    #: built-in design names or design YAML paths; seed 000's experiments 1-3 by default
    designs: tuple[str, ...] = ("interactions", "elevation", "azimuth")
    seed: int = 100
    noise_std_deg: tuple[float, float] = (0.3, 0.6)  # white noise on the measured (psi, phi)
    counts_per_rev: int = 4096  # the encoder resolution written with generated samples
    sizes: dict[str, GenerateSizes] = dataclasses.field(default_factory=lambda: {
        "quick": GenerateSizes(1, 120.0), "standard": GenerateSizes(3, 600.0), "paper": GenerateSizes(10, 1200.0)})


@dataclasses.dataclass(frozen=True)
class RecordSizes:
    duration_s: dict[str, float]  # experiment name -> seconds of rig time per segment


@dataclasses.dataclass(frozen=True)
class RecordParams:
    """The three experiments on the virtual rig (``record`` stage; seed paper 000, A2/A3)."""

    experiments: tuple[str, ...] = ("interactions", "elevation", "azimuth")
    seed: int = 0
    sizes: dict[str, RecordSizes] = dataclasses.field(default_factory=lambda: {
        "quick": RecordSizes({"interactions": 120.0, "elevation": 60.0, "azimuth": 30.0}),
        "standard": RecordSizes({"interactions": 600.0, "elevation": 300.0, "azimuth": 120.0}),
        "paper": RecordSizes({"interactions": 1200.0, "elevation": 600.0, "azimuth": 240.0})})


@dataclasses.dataclass(frozen=True)
class RigParams:
    """The virtual rig (``rig`` section): ``truth`` is a truth-parameter YAML, null = the default."""

    truth: str | None = None


#: The sections of params.yaml and the dataclass each is read into. Later stages add theirs.
SECTIONS: dict[str, type] = {
    "logs": LogsParams,
    "generate": GenerateParams,
    "record": RecordParams,
    "rig": RigParams,
}
#: Sections whose dataclass lives with the code that uses it (imported on first use, so that
#: config.py stays importable from those modules).
LAZY_SECTIONS: dict[str, str] = {
    "ingest": "pipeline.datasets.ingest:IngestParams",
    "reconstruct": "pipeline.estimation.ekf:ReconstructParams",
    "split": "pipeline.datasets.split:SplitParams",
    "train": "pipeline.training.params:TrainParams",
    "tune": "pipeline.tuning.search:TuneParams",
    "validate": "pipeline.validation.params:ValidateParams",
}


def section_class(name: str) -> type:
    """The dataclass of params section ``name``."""
    if name in SECTIONS:
        return SECTIONS[name]
    if name in LAZY_SECTIONS:
        import importlib

        module, attr = LAZY_SECTIONS[name].split(":")
        return getattr(importlib.import_module(module), attr)
    raise KeyError(name)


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
    known = [*SECTIONS, *LAZY_SECTIONS, *SCALARS]
    unknown = [k for k in data if k not in known]
    if unknown:
        raise ConfigError(f"{path}: {unknown[0]}: unknown section; expected one of {sorted(known)}")
    for key, allowed in SCALARS.items():
        if key in data and data[key] not in allowed:
            raise ConfigError(f"{path}: {key}: expected one of {list(allowed)}, got {data[key]!r}")
    return data


def load_section(path: str | Path, name: str) -> Any:
    """Read section ``name`` of the params file at ``path`` into its dataclass."""
    data = load_params(path)
    section = data.get(name) or {}
    if not isinstance(section, dict):
        raise ConfigError(f"{path}: {name}: expected a mapping, got {section!r}")
    return from_mapping(section_class(name), section, f"{path}: {name}")

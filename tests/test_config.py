"""Typed, frozen params sections: unknown keys and wrong types name their path."""

from __future__ import annotations

import dataclasses

import pytest

from pipeline.config import LogsParams, from_mapping, load_section
from pipeline.errors import ConfigError, RigtwinError


def test_defaults_and_frozen(tmp_path):
    p = tmp_path / "params.yaml"
    p.write_text("logs:\n  compression: lz4\n  flush_interval_s: 2\n")
    logs = load_section(p, "logs")
    assert logs == LogsParams(compression="lz4", flush_interval_s=2.0)
    assert isinstance(logs.flush_interval_s, float)
    with pytest.raises(dataclasses.FrozenInstanceError):
        logs.chunk_size = 1  # type: ignore[misc]


@pytest.mark.parametrize(
    "text, pattern",
    [
        ("logs:\n  flush_intervall_s: 1\n", r"params.yaml: logs\.flush_intervall_s: unknown key; expected one of \["),
        ("logs:\n  compression: gzip\n", r"logs\.compression: expected one of \['zstd', 'lz4', 'none'\], got 'gzip'"),
        ("logs:\n  chunk_size: big\n", r"logs\.chunk_size: expected an integer, got 'big'"),
        ("logs:\n  chunk_size: true\n", r"logs\.chunk_size: expected an integer, got True"),
        ("logs:\n  chunk_size: 10\n", r"logs\.chunk_size: expected >= 1024 bytes, got 10"),
        ("logz: {}\n", r"logz: unknown section"),
        ("- a\n", r"expected a mapping of sections, got list"),
        ("logs: [\n", r"not valid YAML"),
    ],
)
def test_bad_params_name_the_key(tmp_path, text, pattern):
    p = tmp_path / "params.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=pattern) as exc:
        load_section(p, "logs")
    assert isinstance(exc.value, RigtwinError) and isinstance(exc.value, ValueError)


@dataclasses.dataclass(frozen=True)
class Inner:
    x: float = 0.0


@dataclasses.dataclass(frozen=True)
class Outer:
    inner: Inner = Inner()
    names: tuple[str, ...] = ()


def test_nested_paths():
    assert from_mapping(Outer, {"inner": {"x": 1}, "names": ["a"]}, "p") == Outer(Inner(1.0), ("a",))
    with pytest.raises(ConfigError, match=r"p\.inner\.y: unknown key"):
        from_mapping(Outer, {"inner": {"y": 1}}, "p")
    with pytest.raises(ConfigError, match=r"p\.names\[1\]: expected a string, got 3"):
        from_mapping(Outer, {"names": ["a", 3]}, "p")


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_section(tmp_path / "nope.yaml", "logs")


def test_code_defaults_equal_params_yaml():
    """One source of defaults: where params.yaml holds a key, the section's dataclass default is the
    same value (a section built in code behaves as the pipeline does)."""
    from pathlib import Path

    import yaml

    from pipeline.config import LAZY_SECTIONS, SECTIONS, section_class

    params = yaml.safe_load((Path(__file__).resolve().parents[1] / "params.yaml").read_text())

    def plain(v):
        if dataclasses.is_dataclass(v):
            return plain(dataclasses.asdict(v))
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        return v

    drift = []
    for name in [*SECTIONS, *LAZY_SECTIONS]:
        for f in dataclasses.fields(section_class(name)):
            if name not in params or f.name not in params[name]:
                continue
            if f.default is not dataclasses.MISSING:
                default = f.default
            elif f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            else:
                continue
            if plain(default) != plain(params[name][f.name]):
                drift.append(f"{name}.{f.name}: code {plain(default)!r}, params.yaml {params[name][f.name]!r}")
    assert not drift, "code defaults differ from params.yaml:\n" + "\n".join(drift)

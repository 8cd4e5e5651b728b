"""Typed, frozen params sections: unknown keys and wrong types name their path."""

from __future__ import annotations

import dataclasses

import pytest

from pipeline.config import SECTIONS, from_mapping, load_section, load_sized
from pipeline.logs.params import LogsParams
from pipeline.errors import ConfigError, RigtwinError


def test_defaults_and_frozen(tmp_path):
    p = tmp_path / "params.yaml"
    p.write_text("logs:\n  compression: lz4\n  flush_interval_s: 2\n")
    logs = load_section(p, LogsParams)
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
        load_section(p, LogsParams)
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
        load_section(tmp_path / "nope.yaml", LogsParams)


def _section_classes() -> dict[str, type]:
    """Every params dataclass of the package (a class with a ``SECTION``), by section name."""
    import ast
    import importlib
    from pathlib import Path

    found: dict[str, list[type]] = {}
    root = Path(__file__).resolve().parents[1]
    for path in sorted((root / "pipeline").rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        if "SECTION: ClassVar" not in text:
            continue
        module = importlib.import_module(".".join(path.relative_to(root).with_suffix("").parts))
        for node in ast.parse(text).body:
            if isinstance(node, ast.ClassDef) and hasattr(getattr(module, node.name), "SECTION"):
                cls = getattr(module, node.name)
                found.setdefault(cls.SECTION, []).append(cls)
    assert all(len(v) == 1 for v in found.values()), f"sections with two classes: {found}"
    return {k: v[0] for k, v in found.items()}


def test_every_section_has_one_dataclass():
    assert sorted(_section_classes()) == sorted(SECTIONS)


def test_load_sized_resolves_the_profile(tmp_path):
    from pipeline.experiments.params import GenerateParams, GenerateSizes

    p = tmp_path / "params.yaml"
    p.write_text("profile: quick\ngenerate:\n  sizes:\n    quick: {logs: 2, duration_s: 5}\n")
    params, sizes = load_sized(p, GenerateParams)
    assert sizes == GenerateSizes(2, 5.0) and params.seed == GenerateParams().seed
    p.write_text("profile: paper\ngenerate:\n  sizes:\n    quick: {logs: 2, duration_s: 5}\n")
    with pytest.raises(ConfigError, match=r"generate\.sizes: no entry for profile 'paper'"):
        load_sized(p, GenerateParams)


def test_the_family_choices_are_the_model_registry():
    import typing

    from pipeline.models import FAMILIES
    from pipeline.training.params import TrainParams

    assert sorted(typing.get_args(typing.get_type_hints(TrainParams)["family"])) == sorted(FAMILIES)


def test_code_defaults_equal_params_yaml():
    """One source of defaults: where params.yaml holds a key, the section's dataclass default is the
    same value (a section built in code behaves as the pipeline does)."""
    from pathlib import Path

    import yaml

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
    for name, cls in _section_classes().items():
        for f in dataclasses.fields(cls):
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

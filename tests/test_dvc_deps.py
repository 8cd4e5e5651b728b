"""DVC deps that cannot drift, and one direction of imports.

* Every stage of dvc.yaml lists deps that cover every package file its code can load
  (:func:`pipeline.codedeps.code_files` of the stage's module), so ``dvc status`` sees an edit of
  any of them (e.g. ``population_kernel.c`` for ``tune``).
* The package is layered: a module imports only from its own layer or the layers below (the
  table below); nothing outside ``pipeline/stages`` imports a stage, and only the CLI and the
  stages sit at the top.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest
import yaml

from pipeline.codedeps import ROOT, code_files, compact, uncovered

DVC = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]


def _module(cmd: str) -> str:
    m = re.search(r"python -m (pipeline\.stages\.\w+)", cmd)
    assert m, f"dvc.yaml: a stage command that is not `python -m pipeline.stages.<name>`: {cmd!r}"
    return m.group(1)


@pytest.mark.parametrize("stage", sorted(DVC))
def test_stage_deps_cover_its_code(stage):
    files = code_files(_module(DVC[stage]["cmd"]))
    missing = uncovered(files, DVC[stage].get("deps", []))
    assert not missing, (f"dvc.yaml: stages.{stage}.deps does not cover {missing}; the lines it needs "
                         f"(python -m pipeline.codedeps {_module(DVC[stage]['cmd'])}):\n"
                         + "\n".join(f"      - {d}" for d in compact(files)))


def test_code_files_follows_lazy_imports_and_package_data():
    files = code_files("pipeline.tuning.search")
    assert "pipeline/training/native.py" in files  # imported inside a function of population.py
    assert "pipeline/training/population_kernel.c" in files  # the C source beside native.py
    assert "pipeline/__init__.py" in files and "pipeline/training/__init__.py" in files
    assert "pipeline/stages/tune.py" not in files
    design = code_files("pipeline.experiments.designs")
    assert any(f.startswith("pipeline/experiments/designs/") and f.endswith(".yaml") for f in design)
    assert uncovered(["pipeline/a/b.py", "pipeline/c.py"], ["pipeline/a", "pipeline/c.py"]) == []
    assert uncovered(["pipeline/ab/x.py"], ["pipeline/a"]) == ["pipeline/ab/x.py"]  # a prefix is not a folder
    # the record stage runs the virtual rig in a subprocess (pipeline.rig.process.__runs__): its code is a dep
    record = code_files("pipeline.stages.record")
    assert "pipeline/rig/virtual.py" in record and "pipeline/experiments/controller.py" in record


#: The layers, bottom first: a module may import its own layer and those below.
LAYERS = [
    {"errors", "atomic", "codedeps", "machine"},
    {"signals", "config", "cbuild", "caseparams"},
    {"logs", "plants"},
    {"rig", "experiments", "datasets", "estimation"},
    {"models", "training"},
    {"validation", "tuning", "identification", "control"},
    {"deploy"},
    {"reports", "sysid", "flight"},
    {"stages", "cli", "profile", "__main__"},
]
RANK = {name: i for i, layer in enumerate(LAYERS) for name in layer}


def _top(path: Path) -> str:
    rel = path.relative_to(ROOT / "pipeline")
    return rel.parts[0].removesuffix(".py") if len(rel.parts) > 1 or rel.name != "__init__.py" else "__init__"


def _pipeline_imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names] if node.module == "pipeline" \
                else [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            parts = name.split(".")
            if parts[0] == "pipeline" and len(parts) > 1:
                yield node.lineno, parts[1]


def test_update_rewrites_only_the_package_deps(tmp_path):
    from pipeline.codedeps import update_dvc_yaml

    text = (ROOT / "dvc.yaml").read_text()
    assert "      - pipeline/stages/tune.py\n" in text
    stale = tmp_path / "dvc.yaml"
    stale.write_text(text.replace("      - pipeline/stages/tune.py\n", "", 1))
    assert update_dvc_yaml(stale) == ["tune"]
    assert stale.read_text() == text  # comments, params, data deps and outs as they were
    assert update_dvc_yaml(stale) == []


def test_every_package_has_a_layer():
    tops = {_top(p) for p in (ROOT / "pipeline").rglob("*.py")} - {"__init__"}
    assert tops <= set(RANK), f"packages without a layer in this test: {sorted(tops - set(RANK))}"


def test_imports_go_down_the_layers_only():
    bad = []
    for path in sorted((ROOT / "pipeline").rglob("*.py")):
        me = _top(path)
        if me == "__init__":
            continue
        for line, target in _pipeline_imports(path):
            if target in RANK and RANK[target] > RANK[me]:
                bad.append(f"{path.relative_to(ROOT)}:{line}: {me} (layer {RANK[me]}) imports {target} "
                           f"(layer {RANK[target]})")
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_nothing_outside_the_stages_imports_a_stage():
    bad = []
    for folder in ("pipeline", "benchmarks"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if "stages" in path.relative_to(ROOT).parts:
                continue
            for line, target in _pipeline_imports(path):
                if target == "stages":
                    bad.append(f"{path.relative_to(ROOT)}:{line}")
    assert not bad, "imports of pipeline.stages outside it:\n" + "\n".join(bad)

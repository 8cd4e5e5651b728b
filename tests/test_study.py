"""The validation study (``make study``): its definition file, the summary, the driver end to end.

* ``studies/ce150.yaml`` (committed) loads: three truths, three seeds, perturbations the truth
  accepts; every kind of bad study file is one ConfigError naming the file and the field.
* :func:`summarise` computes mean/min/max over seeds, per experiment, and refuses a partial study.
* The driver on the smallest sizes: two truths x two seeds through the real stages (record on the
  virtual rig with each truth, ..., validate), in process; ``study.json`` has CONTRACTS' keys,
  each truth's rig really is the perturbed one, and a second run resumes (runs nothing) while a
  changed study file starts afresh.
* The report's study part: the table, and "Stale" once the params change.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from helpers import tiny_params

from pipeline.errors import ConfigError
from pipeline.plants.base import load_params
from pipeline.plants.ce150 import CE150TruthParams
from pipeline.validation.study import Study, StudyTruth, load_study, perturbed_truth, summarise

REPO = Path(__file__).resolve().parents[1]


def test_the_committed_study_loads():
    st = load_study(REPO / "studies" / "ce150.yaml")
    assert [t.name for t in st.truths] == ["default", "parametric", "unmodelled"]
    assert st.seeds == (0, 1, 2) and len(st.cells) == 9
    default, parametric, unmodelled = (perturbed_truth(t) for t in st.truths)
    assert default == CE150TruthParams()
    assert parametric.I == pytest.approx(1.2 * CE150TruthParams().I)
    assert parametric.B_psi == pytest.approx(0.8 * CE150TruthParams().B_psi)
    assert unmodelled.coulomb_psi == pytest.approx(2 * CE150TruthParams().coulomb_psi)
    assert unmodelled.a1 == CE150TruthParams().a1  # what is not named keeps its default


def test_set_replaces_and_an_int_field_scales_to_an_int():
    t = perturbed_truth(StudyTruth("x", scale={"counts_per_rev_psi": 0.5}, set={"delay_samples": 2}))
    assert t.delay_samples == 2 and t.counts_per_rev_psi == 2048 and isinstance(t.counts_per_rev_psi, int)


@pytest.mark.parametrize("text, message", [
    ("seeds: [0]\ntruths: {a: {}}\nfoo: 1\n", "foo: unknown key"),
    ("seeds: []\ntruths: {a: {}}\n", "seeds: expected a non-empty list"),
    ("seeds: [0, 0]\ntruths: {a: {}}\n", "seeds: expected a non-empty list of distinct"),
    ("seeds: [-1]\ntruths: {a: {}}\n", "seeds: expected"),
    ("seeds: [0]\ntruths: {}\n", "truths: expected a non-empty mapping"),
    ("seeds: [0]\ntruths: {Bad-Name: {}}\n", "truths: expected a truth name"),
    ("seeds: [0]\ntruths: {a: {scale: {nosuch: 2}}}\n", "truths.a.scale.nosuch: unknown truth field"),
    ("seeds: [0]\ntruths: {a: {scale: {a1: 0}}}\n", "truths.a.scale.a1: expected a finite factor > 0, got 0"),
    ("seeds: [0]\ntruths: {a: {scale: {a1: .nan}}}\n", "truths.a.scale.a1: expected a finite factor > 0, got nan"),
    ("seeds: [0]\ntruths: {a: {scale: {a1: 2}, set: {a1: 1}}}\n", "truths.a: a1: expected a field in scale or in set"),
    ("seeds: [0]\ntruths: {a: {colour: red}}\n", "truths.a.colour: unknown key"),
    ("seeds: [0]\ntruths: {a: {set: {a1: fast}}}\n", "truths.a: "),
    ("seeds: [0]\ntruths: {a: {scale: {coulomb_psi: 3}}}\n", "stiction_psi: expected >= coulomb_psi"),
    ("seeds: [0]\ntruths: {a: {}}\nexecutor: ray\n", "executor: expected one of ['inprocess', 'dask'], got 'ray'"),
    ("seeds: [0]\ntruths: {a: {}}\nworkers: 0\n", "workers: expected an integer in [1, 256], got 0"),
    ("[1, 2]\n", "expected a mapping"),
    ("seeds: [0\n", "not valid YAML"),
])
def test_a_bad_study_file_is_one_error_naming_file_and_field(tmp_path, text, message):
    path = tmp_path / "study.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_study(path)
    assert str(exc.value).startswith(f"{path}: ") and message in str(exc.value)
    assert "\n" not in str(exc.value)


def test_a_missing_study_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match="no such study file"):
        load_study(tmp_path / "none.yaml")


def _validation(gray: float, black: float, exp_black: float) -> dict:
    return {"ratio_gray_to_black": {"psi": gray / black, "phi": 2.0},
            "ratio_gray_datasheet_to_black": {"psi": 10.0, "phi": 20.0},
            "mse": {"black_box": {"psi": black, "phi": 1.0}, "gray_box": {"psi": gray, "phi": 2.0}},
            "by_experiment": {"interactions": {"black_box": {"psi": exp_black, "phi": 1.0},
                                               "gray_box": {"psi": 1.0, "phi": 2.0}},
                              "azimuth": {"black_box": {"psi": None, "phi": 1.0},
                                          "gray_box": {"psi": None, "phi": 4.0}}}}


def test_summarise_spreads_over_seeds_and_refuses_a_partial_study():
    st = Study((StudyTruth("a"), StudyTruth("b")), (0, 1))
    runs = {("a", 0): _validation(9.0, 1.0, 0.5), ("a", 1): _validation(9.0, 3.0, 0.25),
            ("b", 0): _validation(20.0, 1.0, 1.0), ("b", 1): _validation(10.0, 1.0, 1.0)}
    out = summarise(st, runs, {"psi": 8.76, "phi": 1.46})
    a = out["truths"]["a"]
    assert out["seeds"] == 2 and set(out["truths"]) == {"a", "b"}
    assert a["ratio_psi"] == {"mean": 6.0, "min": 3.0, "max": 9.0}
    assert a["by_experiment"]["interactions"]["ratio_psi"] == {"mean": 3.0, "min": 2.0, "max": 4.0}
    assert a["by_experiment"]["azimuth"]["ratio_psi"] is None  # psi locked there
    assert a["by_experiment"]["azimuth"]["ratio_phi"]["mean"] == 4.0
    assert a["worst_seed_reaches_seed_ratios"] is False  # worst psi seed 3.0x < 8.76x
    assert out["truths"]["b"]["worst_seed_reaches_seed_ratios"] is True
    assert out["worst_seed_reaches_seed_ratios"] is False
    del runs[("b", 1)]
    with pytest.raises(ConfigError, match="a partial study is never summarised"):
        summarise(st, runs, {"psi": 8.76, "phi": 1.46})


# ----------------------------------------------------------------------------- the driver, end to end


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, (str(REPO), os.environ.get("PYTHONPATH"))))}
    return subprocess.run([sys.executable, "-m", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=280)


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("study")
    params = tiny_params(20)
    params["train"].update(hidden=[8], window=10, horizon=5, lr_pretrain=0.01)
    params["train"]["sizes"]["quick"] = {"epochs_pretrain": 4, "epochs_finetune": 2}
    params["identify"]["sizes"]["quick"] = {"windows": 40, "max_nfev": 3}
    params["identify"]["starts"] = 1
    (root / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    r = _run("pipeline.stages.generate", "params.yaml", "datasets/generated/logs", cwd=root)
    assert r.returncode == 0, r.stderr
    (root / "study.yaml").write_text("seeds: [0, 7]\nexecutor: inprocess\ntruths:\n  default: {}\n"
                                     "  heavy: {scale: {I: 1.5, a1: 0.5}}\n")
    return root


@pytest.mark.slow
def test_the_study_runs_every_cell_resumes_and_reports(project):
    args = ("pipeline.stages.study", "params.yaml", "study.yaml", "work", "study.json")
    r = _run(*args, cwd=project)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.count("study: run ") == 4 and r.stdout.count("study: data ") == 2
    out = json.loads((project / "study.json").read_text())
    assert out["seeds"] == 2 and set(out["truths"]) == {"default", "heavy"}
    for t in out["truths"].values():
        for axis in ("psi", "phi"):
            s = t[f"ratio_{axis}"]
            assert s["min"] <= s["mean"] <= s["max"] and all(math.isfinite(v) and v > 0 for v in s.values())
        assert set(t["by_experiment"]) <= {"interactions", "elevation", "azimuth"} and t["by_experiment"]
    assert out["split"] == "test" and out["start"] == "filter" and out["profile"] == "quick"
    # each truth's rig ran with its own truth, and each seed trained its own network
    heavy = load_params(CE150TruthParams, project / "work" / "heavy" / "truth.yaml", "truth")
    assert heavy.I == pytest.approx(1.5 * CE150TruthParams().I) and heavy.a1 == pytest.approx(0.5 * CE150TruthParams().a1)
    cell = yaml.safe_load((project / "work" / "heavy" / "seed7" / "params.yaml").read_text())
    assert cell["train"]["seed"] == 7 and cell["rig"]["truth"].endswith("heavy/truth.yaml")
    w0 = (project / "work" / "default" / "seed0" / "models" / "nnss" / "weights.safetensors").read_bytes()
    w7 = (project / "work" / "default" / "seed7" / "models" / "nnss" / "weights.safetensors").read_bytes()
    assert w0 != w7
    rec = {p.name for p in (project / "work" / "default" / "datasets" / "states").iterdir()}
    assert "raw.virtual.interactions.parquet" in rec  # the main pipeline's table names
    # a second run finds every cell done: it trains nothing and writes the same summary
    before = (project / "study.json").read_text()
    again = _run(*args, cwd=project)
    assert again.returncode == 0 and "study: run " not in again.stdout, again.stdout + again.stderr
    assert json.loads((project / "study.json").read_text())["truths"] == json.loads(before)["truths"]

    # the report's part: the table; stale once the params change
    from pipeline.reports.sections import study_part
    from pipeline.reports.sources import Sources

    (project / "reports" / "metrics").mkdir(parents=True)
    (project / "reports" / "metrics" / "study.json").write_text(before)
    html = study_part(Sources(project))
    assert "Spread over truths and seeds" in html and "heavy" in html and "Stale" not in html
    params = yaml.safe_load((project / "params.yaml").read_text())
    params["design"]["mpc"]["horizon"] = 12  # a later stage's setting: the study still stands
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    assert "Stale" not in study_part(Sources(project))
    params["validate"]["stride"] = 2  # a setting of a stage the study ran: stale
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    assert "Stale" in study_part(Sources(project))


def test_the_study_refuses_bad_input_before_running(project, tmp_path):
    (tmp_path / "bad.yaml").write_text("seeds: [0]\ntruths: {a: {scale: {a1: -1}}}\n")
    r = _run("pipeline.stages.study", str(project / "params.yaml"), str(tmp_path / "bad.yaml"), str(tmp_path / "w"),
             str(tmp_path / "s.json"), cwd=project)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stderr.strip() == f"study: error: {tmp_path / 'bad.yaml'}: truths.a.scale.a1: expected a finite factor > 0, got -1"
    assert not (tmp_path / "w").exists() and not (tmp_path / "s.json").exists()

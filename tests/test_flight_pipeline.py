"""The flight case's real DVC pipeline (cases/flight/dvc.yaml) in a temporary git + DVC repo, on the
hover recorder and the PX4 fixture log with the smallest sizes: repro, no-op repro, a partial rerun,
the code deps of every stage, and the make target that runs it."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml
from test_dvc_pipeline import REPO, _env, run
from test_report import CHROMIUM, browser_check, console_messages

from pipeline.codedeps import code_files, compact, uncovered

ULOG = Path(__file__).resolve().parent / "fixtures" / "ulog" / "sample_log_small.ulg"
STAGES = yaml.safe_load((REPO / "cases" / "flight" / "dvc.yaml").read_text())["stages"]


@pytest.mark.parametrize("stage", sorted(STAGES))
def test_each_stage_lists_its_code(stage):
    module = STAGES[stage]["cmd"].split()[2]
    files = code_files(module)
    missing = uncovered(files, STAGES[stage].get("deps", []))
    assert not missing, (f"cases/flight/dvc.yaml: stages.{stage}.deps does not cover {missing} "
                         f"(python -m pipeline.codedeps --update cases/flight/dvc.yaml): {compact(files)}")


def _ran(out: str) -> list[str]:
    return sorted(line.split("'")[1].rpartition(":")[2] for line in out.splitlines() if line.startswith("Running stage"))


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_flight_pipeline_repro_noop_and_partial_rerun(tmp_path):
    if shutil.which("dvc", path=_env()["PATH"]) is None:
        pytest.skip("dvc is not installed in this environment")
    root = tmp_path / "proj"
    (root / "cases" / "flight").mkdir(parents=True)
    shutil.copy(REPO / "cases" / "flight" / "dvc.yaml", root / "cases" / "flight" / "dvc.yaml")
    params = yaml.safe_load((REPO / "cases" / "flight" / "params.yaml").read_text())
    params["profile"] = "quick"
    params["flight"]["px4"]["log"] = str(ULOG)
    params["flight"]["sizes"]["quick"] = {"sources": ["hover", "px4"], "epochs": 3, "seeds": [0]}
    params_file = root / "cases" / "flight" / "params.yaml"
    params_file.write_text(yaml.safe_dump(params, sort_keys=False))
    shutil.copytree(REPO / "pipeline", root / "pipeline", ignore=shutil.ignore_patterns("__pycache__"))
    run("git", "init", "-q", cwd=root)
    run("dvc", "init", "-q", cwd=root)
    run("git", "add", "-A", cwd=root)
    run("git", "commit", "-qm", "init", cwd=root)
    pipe = "cases/flight/dvc.yaml"
    out = run("dvc", "repro", pipe, cwd=root).stdout
    assert _ran(out) == sorted(STAGES), out
    doc = json.loads((root / "reports" / "metrics" / "flight.json").read_text())
    assert {src: sorted(nets) for src, nets in doc.items()} == {"hover": ["N1", "N2"], "px4": ["N1", "N2"]}
    assert doc["px4"]["N2"]["mnn"]["weights"] == 117 and doc["hover"]["N1"]["narx"]["weights"] == 260
    manifest = json.loads((root / "datasets" / "flight" / "px4" / "manifest.json").read_text())
    assert manifest["log"] == ULOG.name and manifest["log_sha256"].startswith("68d1020f")
    page = root / "reports" / "flight.html"
    html = page.read_text()
    assert '<section id="hover"' in html and '<section id="px4"' in html and "seed 001, Table 2" in html
    if CHROMIUM.exists():   # the page in a real browser: no console message, all eight figures decode
        stderr, dom, shot = browser_check(page, root)   # (2 sources x 2 networks x a test and a training record)
        assert console_messages(stderr) == [] and 'data-images="8:0"' in dom and shot.shape[0] > 100
    assert json.loads((root / "models" / "flight_tuned.json").read_text())["enabled"] is False   # not requested
    assert doc["hover"]["N1"]["mnn"]["tuned"] is False
    # nothing changed: nothing runs; the PX4 windows rerun the ingest and what follows, not the recorder
    assert _ran(run("dvc", "repro", pipe, cwd=root).stdout) == []
    params["flight"]["px4"]["window_s"] = 0.5
    params_file.write_text(yaml.safe_dump(params, sort_keys=False))
    assert _ran(run("dvc", "repro", pipe, cwd=root).stdout) == ["flight_ingest", "flight_report", "flight_train",
                                                                "flight_tune", "flight_validate"]
    assert "changed" not in run("dvc", "status", pipe, cwd=root).stdout
    data = json.loads((root / "datasets" / "flight" / "records" / "data.json").read_text())
    assert data["sources"]["px4"]["window_s"] == 0.5


def test_make_repro_case_flight_runs_its_own_pipeline_and_params():
    r = subprocess.run(["make", "-n", "repro", "CASE=flight", "PROFILE=quick"], cwd=REPO, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "pipeline.profile cases/flight/params.yaml quick" in r.stdout
    assert "dvc repro cases/flight/dvc.yaml" in r.stdout

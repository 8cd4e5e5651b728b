"""Stage entry points on bad input: one line naming the file and field, exit 1, no outputs."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from helpers import write_example

REPO = Path(__file__).resolve().parents[1]


def stage(name: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    module = "pipeline.profile" if name == "profile" else f"pipeline.stages.{name}"  # a Make helper, not a stage
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


@pytest.fixture
def work(tmp_path) -> Path:
    shutil.copy(REPO / "params.yaml", tmp_path / "params.yaml")
    return tmp_path


def test_params_typo_names_the_key(work):
    params = yaml.safe_load((work / "params.yaml").read_text())
    params["reconstruct"]["q_stdd"] = params["reconstruct"].pop("q_std")
    (work / "params.yaml").write_text(yaml.safe_dump(params))
    (work / "interim").mkdir()
    r = stage("reconstruct", "params.yaml", "interim", "states", "m.json", cwd=work)
    assert r.returncode == 1
    assert r.stderr.strip() == (
        "reconstruct: error: params.yaml: reconstruct.q_stdd: unknown key; expected one of "
        "['p0_std', 'q_std', 'r_std', 'r_std_rig', 'substeps']")
    assert not (work / "states").exists() and not (work / "m.json").exists()


def test_ingest_of_a_log_without_rig_topics_leaves_no_outputs(work):
    logs = work / "logs"
    logs.mkdir()
    write_example(logs / "odd.mcap", 20)  # a valid MCAP, but not a rig log
    r = stage("ingest", "params.yaml", "interim", "ingest.json", "logs", cwd=work)
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ingest: error: ") and "odd.mcap" in lines[0]
    assert not (work / "interim").exists() and not (work / "ingest.json").exists()
    assert not [p for p in work.iterdir() if p.name.startswith(".interim")]  # no temporary left


def test_ingest_of_no_logs(work):
    (work / "logs").mkdir()
    r = stage("ingest", "params.yaml", "interim", "ingest.json", "logs", cwd=work)
    assert r.returncode == 1 and "no *.mcap logs under logs" in r.stderr


def test_profile_switch_rewrites_only_the_profile_line(work):
    before = (work / "params.yaml").read_text()
    r = stage("profile", "params.yaml", "quick", cwd=work)
    assert r.returncode == 0
    after = (work / "params.yaml").read_text()
    assert after.replace("profile: quick", "profile: standard", 1) == before
    assert stage("profile", "params.yaml", "quick", cwd=work).stdout == ""  # unchanged: silent
    bad = stage("profile", "params.yaml", "huge", cwd=work)
    assert bad.returncode == 2 and "expected one of ['quick', 'standard', 'paper'], got 'huge'" in bad.stderr

"""The benchmarks case's real DVC pipeline (cases/benchmarks/dvc.yaml) in a temporary git + DVC repo,
on the Cascaded Tanks fixture with the smallest sizes: repro, no-op repro, a partial rerun, the
contract of reports/benchmarks.json, and the make target that runs it."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml
from test_dvc_pipeline import REPO, _env, run
from test_report import CHROMIUM, browser_check, console_messages

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "sysid"


@pytest.fixture
def case_repo(tmp_path) -> Path:
    if shutil.which("dvc", path=_env()["PATH"]) is None:
        pytest.skip("dvc is not installed in this environment")
    root = tmp_path / "proj"
    (root / "cases" / "benchmarks").mkdir(parents=True)
    shutil.copy(REPO / "cases" / "benchmarks" / "dvc.yaml", root / "cases" / "benchmarks" / "dvc.yaml")
    params = yaml.safe_load((REPO / "cases" / "benchmarks" / "params.yaml").read_text())
    params["profile"] = "quick"
    b = params["benchmarks"]
    b["data"] = str(FIXTURE)
    b["seeds"] = [0, 1]
    b["val_every"] = 10
    b["setup"]["cascaded_tanks"] = {"n_past": 10, "nx": 2, "hidden": [8], "horizon": 20, "batch_size": 16,
                                    "lr": 0.005, "val_fraction": 0.2}
    b["sizes"]["quick"] = {"benchmarks": ["cascaded_tanks"], "families": ["nnss", "narx"], "iterations": 30}
    (root / "cases" / "benchmarks" / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    shutil.copytree(REPO / "pipeline", root / "pipeline", ignore=shutil.ignore_patterns("__pycache__"))
    # the peers' results are a committed input (benchmarks/sysid_peers.py --json-out); a small one here
    (root / "reports").mkdir()
    (root / "reports" / "benchmarks_peers.json").write_text(json.dumps({"budget_s": 7.0, "cpu": "test", "results": {
        "cascaded_tanks": {"deepsi_subnet": {"rmse": 0.9, "seconds": 7.0},
                           "sysidentpy_frols": {"rmse": 0.7, "seconds": 2.0}}}}))
    run("git", "init", "-q", cwd=root)
    run("dvc", "init", "-q", cwd=root)
    run("git", "add", "-A", cwd=root)
    run("git", "commit", "-qm", "init", cwd=root)
    return root


def _ran(out: str) -> list[str]:
    return sorted(line.split("'")[1].rpartition(":")[2] for line in out.splitlines() if line.startswith("Running stage"))


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_benchmarks_pipeline_repro_noop_and_partial_rerun(case_repo):
    pipe = "cases/benchmarks/dvc.yaml"
    out = run("dvc", "repro", pipe, cwd=case_repo).stdout
    assert _ran(out) == ["sysid_evaluate", "sysid_import", "sysid_report", "sysid_split", "sysid_train"], out
    records = case_repo / "datasets" / "sysid" / "records"
    manifest = json.loads((records / "manifest.json").read_text())
    ct = manifest["benchmarks"]["cascaded_tanks"]
    assert {k: (v["role"], v["samples"], v["n_init"]) for k, v in ct["records"].items()} == {
        "train": ("train", 1024, 0), "cascaded_tanks": ("test", 1024, 50)}
    assert (records / "cascaded_tanks" / "cascaded_tanks.mcap").is_file()
    split = json.loads((case_repo / "datasets" / "sysid" / "split.json").read_text())
    part = split["benchmarks"]["cascaded_tanks"]["train"][0]
    assert part["train"] == [0, 819] and part["val"] == [809, 1024]   # validation from the training record's end
    for family in ("nnss", "narx"):
        for seed in (0, 1):
            folder = case_repo / "models" / "sysid" / "cascaded_tanks" / family / f"seed{seed}"
            assert {p.name for p in folder.iterdir()} == {"config.json", "weights.safetensors", "fit.json"}
    doc = json.loads((case_repo / "reports" / "benchmarks.json").read_text())
    assert set(doc) == {"cascaded_tanks"}
    entry = doc["cascaded_tanks"]
    assert entry["unit"] == "V" and entry["n_init"] == 50 and entry["peers_run"] == {"budget_s": 7.0, "cpu": "test"}
    assert entry["peers"]["sysidentpy_frols"] == {"rmse": 0.7, "seconds": 2.0}
    assert set(entry["ours"]) == {"nnss", "narx"} and entry["published"]["sota"] == 0.191
    for fam in entry["ours"].values():
        assert [s["seed"] for s in fam["seeds"]] == [0, 1] and fam["mean"] > 0 and fam["std"] >= 0
        assert fam["mean"] == pytest.approx(sum(s["rmse"] for s in fam["seeds"]) / 2)
    # nothing changed: nothing runs; a training setting reruns training and evaluation only
    assert _ran(run("dvc", "repro", pipe, cwd=case_repo).stdout) == []
    params_file = case_repo / "cases" / "benchmarks" / "params.yaml"
    params = yaml.safe_load(params_file.read_text())
    params["benchmarks"]["val_every"] = 15
    params_file.write_text(yaml.safe_dump(params, sort_keys=False))
    assert _ran(run("dvc", "repro", pipe, cwd=case_repo).stdout) == ["sysid_evaluate", "sysid_report", "sysid_train"]
    assert "changed" not in run("dvc", "status", pipe, cwd=case_repo).stdout
    # the evaluation is its own module: a change there never retrains (and an unchanged document
    # leaves the report alone)
    with open(case_repo / "pipeline" / "sysid" / "evaluate.py", "a") as fh:
        fh.write("\n# an edit\n")
    assert _ran(run("dvc", "repro", pipe, cwd=case_repo).stdout) == ["sysid_evaluate"]
    page = case_repo / "reports" / "benchmarks.html"
    html = page.read_text()
    assert '<section id="cascaded_tanks"' in html and "state of the art" in html and "Worden" in html
    assert "rigtwin nnss" in html and "GRU (best neural baseline)" in html   # GRU 0.396 V: the best published one
    assert "peer: sysidentpy_frols" in html and "7 s budget" in html
    if CHROMIUM.exists():   # the page in a real browser: no console message, every image decodes
        stderr, dom, shot = browser_check(page, case_repo)
        assert console_messages(stderr) == [] and 'data-images="1:0"' in dom and shot.shape[0] > 100


def test_a_missing_data_folder_stops_the_import_in_one_line_and_writes_nothing(tmp_path):
    params = yaml.safe_load((REPO / "cases" / "benchmarks" / "params.yaml").read_text())
    params["profile"] = "quick"
    params["benchmarks"]["data"] = str(tmp_path / "nothing")
    p = tmp_path / "params.yaml"
    p.write_text(yaml.safe_dump(params))
    r = subprocess.run(["python", "-m", "pipeline.stages.sysid_import", str(p), str(tmp_path / "out")], cwd=REPO,
                       env=_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    lines = [line for line in r.stderr.splitlines() if "error" in line]
    assert len(lines) == 1 and "dataBenchmark.mat not found under" in lines[0] and "nothing" in lines[0]
    assert not (tmp_path / "out").exists()


def test_make_repro_case_benchmarks_runs_its_own_pipeline_and_params():
    r = subprocess.run(["make", "-n", "repro", "CASE=benchmarks", "PROFILE=quick"], cwd=REPO, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "pipeline.profile cases/benchmarks/params.yaml quick" in r.stdout
    assert "dvc repro cases/benchmarks/dvc.yaml" in r.stdout
    default = subprocess.run(["make", "-n", "repro"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert default.returncode == 0 and "dvc repro\n" in default.stdout.replace("dvc repro \n", "dvc repro\n")

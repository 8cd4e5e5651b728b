"""The real dvc.yaml in a temporary git + DVC repo: repro, no-op repro, a broken log."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import tiny_params

REPO = Path(__file__).resolve().parents[1]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(DVC_NO_ANALYTICS="1", GIT_AUTHOR_NAME="t", GIT_AUTHOR_EMAIL="t@t", GIT_COMMITTER_NAME="t",
               GIT_COMMITTER_EMAIL="t@t")
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"  # stages call `python`
    env["PYTHONPATH"] = str(REPO)
    return env


def run(*args: str, cwd: Path, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(list(args), cwd=cwd, env=_env(), capture_output=True, text=True, timeout=300)
    if check and r.returncode != 0:
        raise AssertionError(f"{args} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")
    return r


@pytest.fixture
def dvc_repo(tmp_path) -> Path:
    if shutil.which("dvc", path=_env()["PATH"]) is None:
        pytest.skip("dvc is not installed in this environment")
    root = tmp_path / "proj"
    root.mkdir()
    for name in ("dvc.yaml", "params.yaml", ".dvcignore"):
        shutil.copy(REPO / name, root / name)
    # the real params, with the smallest sizes: the pipeline's method, seconds of data
    import yaml

    params = tiny_params(40)
    params["train"]["sizes"]["quick"] = {"epochs_pretrain": 30, "epochs_finetune": 3}
    params["train"]["lr_pretrain"] = 0.01
    params["train"]["hidden"] = [16]
    params["train"]["window"] = 10
    params["train"]["horizon"] = 5  # the multi-step fine-tuning needs horizon < window
    params["train"]["init"] = "params"  # the 16-unit net below; the tuned start is tested in test_tuning.py
    params["tune"]["sizes"]["quick"] = {"networks": 8, "epoch_scale": 0.005}
    params["tune"]["stride"] = 10
    params["tune"]["window"] = 10
    params["identify"]["starts"] = 1  # one start of the estimated-start-state fit on 100 windows
    params["identify"]["sizes"]["quick"] = {"windows": 100, "max_nfev": 8}
    params["design"]["grid"] = [-0.2, 0.0, 0.2]  # three operating points, a few seconds of closed loop
    params["design"]["evaluate"]["sizes"]["quick"] = {"duration_s": 2}
    params["design"]["evaluate"]["settle_s"] = 0.5  # half a second of lift-off before the scored seconds
    params["design"]["evaluate"]["liftoff_s"] = 0.25
    params["design"]["mpc"]["max_iter"] = 5  # a few iterations are enough to test the plumbing
    params["design"]["evaluate"]["perturbed_scale"] = {}  # no perturbed rig column: 5 sim-rig runs fewer a repro
    params["design"]["evaluate"]["realtime"] = []  # no real-time runs (make repro has them; test_hostloop: speed 1)
    params["design"]["evaluate"]["deployed"] = ["lqi"]  # one controller deployed (test_deploy: all three)
    params["deploy"]["steps"] = 2000  # the fewest closed-loop test-vector samples the bundle takes
    (root / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    shutil.copytree(REPO / "pipeline", root / "pipeline", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(REPO / "studies", root / "studies", ignore=shutil.ignore_patterns("runs", "work"))
    (root / "reports" / "metrics").mkdir(parents=True)  # make study's committed result: a dep of the report
    shutil.copy(REPO / "reports" / "metrics" / "study.json", root / "reports" / "metrics" / "study.json")
    (root / "datasets" / "raw").mkdir(parents=True)
    run("git", "init", "-q", cwd=root)
    run("dvc", "init", "-q", cwd=root)
    shutil.copy(REPO / ".dvc" / "config", root / ".dvc" / "config")  # the project's remote and settings
    run("git", "add", "-A", cwd=root)
    run("git", "commit", "-qm", "init", cwd=root)
    return root


def _metrics(root: Path, name: str) -> dict:
    return json.loads((root / "reports" / "metrics" / f"{name}.json").read_text())


@pytest.mark.slow
@pytest.mark.timeout(900)  # a whole pipeline, a no-op rerun and an experiment: ~5 min on a busy 2-core VM (over 10 min once with two training jobs beside the suite)
def test_pipeline_repro_noop_partial_rerun_metrics_and_remote(dvc_repo, tmp_path):
    run("dvc", "repro", cwd=dvc_repo)
    gen = sorted(p.name for p in (dvc_repo / "datasets" / "generated" / "logs").iterdir())
    assert gen == ["gen_azimuth_000.mcap", "gen_elevation_000.mcap", "gen_interactions_000.mcap"]
    virtual = sorted(p.name for p in (dvc_repo / "datasets" / "raw" / "virtual").iterdir())
    assert virtual == ["azimuth.mcap", "elevation.mcap", "interactions.mcap"]
    logs = _metrics(dvc_repo, "logs")
    assert logs["logs"]["virtual/interactions.mcap"]["indexed"] is True
    counts = {name: {c["topic"]: c["messages"] for c in info["channels"]} for name, info in logs["logs"].items()}
    assert counts["virtual/interactions.mcap"]["/rig/sample"] == 120  # 6 s at Ts = 0.05 s
    assert counts["virtual/elevation.mcap"]["/rig/sample"] == 80
    assert counts["virtual/azimuth.mcap"]["/rig/sample"] == 4 * 40  # four lock angles
    assert logs["problems"] == {}
    ingest = _metrics(dvc_repo, "ingest")
    assert ingest["generated.logs.gen_interactions_000"]["samples"] == 800
    assert ingest["generated.logs.gen_azimuth_000"]["samples"] == 4 * 800  # four lock angles
    assert set(ingest["raw.virtual.interactions"]) >= {"samples", "gaps", "interpolated", "dropped"}
    rec = _metrics(dvc_repo, "reconstruct")
    assert set(rec["rmse"]["smoother"]) == {"omega_m", "psi", "dpsi", "omega_t", "dphi", "phi"}
    assert rec["nis_expected"] == 2.0 and rec["samples_per_s"] > 0
    for src in ("generated", "rig"):
        for split in ("train", "val", "test"):
            assert (dvc_repo / "datasets" / src / f"{split}.parquet").is_file()
    manifest = json.loads((dvc_repo / "datasets" / "manifest.json").read_text())
    assert set(manifest["splits"]) == {"generated", "rig"}
    train = _metrics(dvc_repo, "train")
    assert {"family", "epochs_pretrain", "epochs_finetune", "stopped_early", "val_loss"} <= set(train)
    assert train["family"] == "nnss" and train["epochs_pretrain"] >= 1
    # pretraining on generated CE 150 data cuts the validation loss at least 3x in 30 short epochs
    assert train["pretrain"]["best_val_loss"] < train["pretrain"]["initial_val_loss"] / 3
    tuning = _metrics(dvc_repo, "tuning")
    assert tuning["networks"] == 8 and {"hidden", "activation", "epochs", "dataset", "weights", "score"} <= set(tuning["best"])
    assert (dvc_repo / "models" / "tuned.json").is_file() and (dvc_repo / "reports" / "tuning" / "results.parquet").is_file()
    val = _metrics(dvc_repo, "validation")
    assert val["n_step"] == 10 and val["units"] == "rad^2"
    assert set(val["mse"]) == {"black_box", "gray_box", "gray_box_datasheet", "truth"}
    assert val["gray_box_source"] == "identified"
    ident = _metrics(dvc_repo, "identify")
    assert ident["selected_on"] == "val" and set(ident["parameters"]) >= {"a1", "tau_g", "k_c"}
    assert (dvc_repo / "models" / "graybox" / "graybox.json").is_file()
    assert val["samples"] > 0 and len(val["mse_by_horizon"]["gray_box"]["psi"]) == 10
    design = _metrics(dvc_repo, "design")
    assert set(design) == {"polynomial", "lqi", "mpc"}
    for name, by in design.items():
        assert set(by) == {"black_box", "gray_box"}
        assert all(m["status"] in ("accepted", "refused") and (m["status"] == "accepted") == (m["reason"] is None)
                   for m in by.values()), by
        assert (dvc_repo / "models" / "controllers" / f"{name}.json").is_file()
        assert (dvc_repo / "models" / "controllers" / "graybox" / f"{name}.json").is_file()
    control = _metrics(dvc_repo, "control")
    for name, envs in control.items():  # every design in simulation and on the virtual rig (host in the loop)
        rigs = {"rig", "rig_graybox_design"}                # no perturbed column here (perturbed_scale: {})
        deployed = {"deployed", "deployed_graybox_design"} if name == "lqi" else set()
        assert set(envs) == {"simulation", "simulation_graybox_design"} | rigs | deployed, envs
        for env in deployed:  # its image uploaded and run onboard: the device applied the float32 C's inputs
            m = envs[env]
            assert m["status"] in ("accepted", "refused", "failed"), m
            if m["status"] == "accepted":
                assert m["replay_max_abs"] == 0.0 and m["deadline_misses"] == 0 and len(m["digest"]) == 64, m
                assert (dvc_repo / m["recording"]).is_file()
        for env in rigs:
            m = envs[env]
            assert m["status"] in ("accepted", "refused", "failed"), m
            if m["status"] == "accepted":
                assert m["frames_lost"] == 0
                assert m["timing"] == "lockstep" and m["deadline_misses"] == 0  # lockstep: none by construction
                assert (dvc_repo / m["recording"]).is_file() and m["recording"].startswith("datasets/closed_loop/")
    page = (dvc_repo / "reports" / "index.html").read_text()
    assert 'id="validation"' in page and 'id="tuning"' in page
    assert "Spread over truths and seeds" in page and "Stale" in page  # the project's study, not this repo's params
    assert "designed from" in page
    from pipeline.deploy.bundle import verify_bundle

    deployed = json.loads((dvc_repo / "reports" / "metrics" / "deploy.json").read_text())
    manifest = verify_bundle(dvc_repo / "dist" / "bundle", plant="ce150", ts=0.05)  # every hash checks
    assert deployed["controllers"] == manifest["controllers"] and deployed["controllers"], deployed
    assert deployed["c_max_rel_error"] <= 1e-4 and deployed["onnx_max_rel_error"] <= 1e-5, deployed
    info = json.loads(run(sys.executable, "-m", "pipeline.cli", "model", "info", "models/nnss", "--json",
                          cwd=dvc_repo).stdout)
    # 9 -> 16 -> 6: omega_m, sin/cos psi, dpsi, omega_t, dphi, phi, u_m, u_t in (phi seen, train.blind: []); the six
    # states out (psi and phi integrated, their net outputs unused)
    assert info["family"] == "nnss" and info["ts"] == 0.05 and info["parameters"] == 9 * 16 + 16 + 16 * 6 + 6

    # nothing changed: nothing runs
    again = run("dvc", "repro", cwd=dvc_repo)
    assert "Running stage" not in again.stdout, again.stdout
    # dvc metrics show lists the metrics files
    shown = run("dvc", "metrics", "show", "--json", cwd=dvc_repo).stdout
    for name in ("reconstruct", "ingest", "logs", "tuning", "train", "identify", "validation", "design", "control",
                 "deploy"):
        assert f"{name}.json" in shown, name
    plots = run("dvc", "plots", "show", "--json", cwd=dvc_repo).stdout  # the training curves are DVC plots
    assert "pretrain/val_loss.tsv" in plots and "finetune/val_loss.tsv" in plots
    assert "points.csv" in plots and "horizon.csv" in plots
    # push to a directory remote, pull into a fresh clone
    remote = tmp_path / "remote"
    run("dvc", "remote", "modify", "--local", "local", "url", str(remote), cwd=dvc_repo)
    run("git", "add", "-A", cwd=dvc_repo)
    run("git", "commit", "-qm", "pipeline run", cwd=dvc_repo)
    run("dvc", "push", cwd=dvc_repo)
    clone = tmp_path / "clone"
    run("git", "clone", "-q", str(dvc_repo), str(clone), cwd=tmp_path)
    run("dvc", "remote", "modify", "--local", "local", "url", str(remote), cwd=clone)
    run("dvc", "pull", cwd=clone)
    a = (dvc_repo / "datasets" / "rig" / "test.parquet").read_bytes()
    assert (clone / "datasets" / "rig" / "test.parquet").read_bytes() == a
    status = run("dvc", "status", cwd=clone).stdout
    assert "up to date" in status.lower() or "changed" not in status, status

    # the README's comparison workflow: an experiment with a smaller network, then compare. It is also
    # the partial rerun: a training parameter changes, so the training and every stage below it rerun,
    # nothing above it (the data, the reconstruction, the search, the gray box's identification)
    out = run("dvc", "exp", "run", "-S", "train.hidden=[8]", "-n", "small", cwd=dvc_repo).stdout
    ran = sorted(line.split("'")[1] for line in out.splitlines() if line.startswith("Running stage"))
    assert ran == ["deploy", "design", "evaluate", "report", "train", "validate"], out
    diff = run("dvc", "metrics", "diff", "--json", cwd=dvc_repo).stdout  # the experiment vs HEAD
    assert "validation.json" in diff and "train.json" in diff
    assert '"small"' in run("dvc", "exp", "show", "--json", cwd=dvc_repo).stdout
    run("dvc", "exp", "branch", "small", "small-net", cwd=dvc_repo)
    run(sys.executable, "-m", "pipeline.cli", "report", "--compare", "HEAD", "small-net", cwd=dvc_repo)
    page = (dvc_repo / "reports" / "compare.html").read_text()
    assert "small-net" in page and "train.hidden" in page


@pytest.mark.slow
def test_broken_log_is_reported_or_stops_the_stage(dvc_repo):
    run("dvc", "repro", "inventory", cwd=dvc_repo)
    raw = dvc_repo / "datasets" / "raw"
    data = (raw / "virtual" / "interactions.mcap").read_bytes()
    (raw / "cut.mcap").write_bytes(data[: len(data) // 2])
    run("dvc", "repro", "inventory", cwd=dvc_repo)
    metrics = _metrics(dvc_repo, "logs")
    assert "cut.mcap" in metrics["problems"] and "truncated at byte" in metrics["problems"]["cut.mcap"][0]
    # a file that is not MCAP at all stops the stage with a one-line error naming it
    (raw / "junk.mcap").write_bytes(b"not an mcap file")
    r = run("dvc", "repro", "inventory", cwd=dvc_repo, check=False)
    assert r.returncode != 0
    assert "junk.mcap: not an MCAP file" in r.stdout + r.stderr

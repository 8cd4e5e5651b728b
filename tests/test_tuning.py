"""The hyperparameter search: the space (seed 000 Table 1), scoring, the population's n-step
predictor, and the tune stage — in-process, on a real Dask cluster, killed and resumed."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import polars as pl
import pytest
import torch
import yaml
from helpers import write_splits

from pipeline.errors import ConfigError
from pipeline.stages import tune as tune_stage
from pipeline.tuning.runner import CHUNK_MODULE
from pipeline.tuning.search import nstep_errors, pareto_mask, plan_chunks, score_table
from pipeline.tuning.space import SearchSpace, n_weights

REPO = Path(__file__).resolve().parents[1]


def _space() -> dict:
    return yaml.safe_load((REPO / "params.yaml").read_text())["tune"]["space"]


# --- the space ---------------------------------------------------------------------------------

def test_space_is_table_1_and_sampling_is_seeded() -> None:
    """params.yaml holds seed 000's Table 1 exactly; samples respect it, widths descend, and the
    same seed gives the same configurations."""
    sp = SearchSpace.from_mapping(_space())
    assert sp.layers == {1: ((36, 200),), 2: ((36, 128), (12, 48)), 3: ((36, 100), (22, 96), (10, 32))}
    assert sp.activations == ("sigmoid", "tanh") and sp.epochs == (250, 900, 50)
    assert sp.datasets == {"interactions": ("interactions",), "separate": ("elevation", "azimuth")}
    a, b = sp.sample(500, 3), sp.sample(500, 3)
    assert a == b and a != sp.sample(500, 4)
    for c in a:
        ranges = sp.layers[c["layers"]]
        assert len(c["hidden"]) == c["layers"]
        assert all(lo <= w <= hi for w, (lo, hi) in zip(c["hidden"], ranges))
        assert all(w2 <= w1 for w1, w2 in zip(c["hidden"], c["hidden"][1:]))
        assert c["epochs"] in range(250, 901, 50) and c["activation"] in ("sigmoid", "tanh")
    assert {c["layers"] for c in a} == {1, 2, 3} and {c["dataset"] for c in a} == {"interactions", "separate"}
    # the seed's best network: 8 inputs (trig layer), 132 sigmoid neurons, 5 outputs = 1,853 weights
    assert n_weights(8, [132], 5) == 8 * 132 + 132 + 132 * 5 + 5 == 1853


@pytest.mark.parametrize("edit,message", [
    (lambda s: s["layers"].__setitem__(1, [[200, 36]]), r"tune\.space\.layers\.1\[0\]: expected 1 <= min <= max, got min=200, max=36"),
    (lambda s: s.__setitem__("activations", ["sigmoid", "relu"]), r"tune\.space\.activations: unknown activation 'relu'; expected one of \['sigmoid', 'tanh'\]"),
    (lambda s: s["layers"].__setitem__(2, [[36, 128]]), r"tune\.space\.layers\.2: expected 2 \[min, max\] ranges"),
    (lambda s: s.__setitem__("epochs", {"min": 250, "max": 900, "step": 40}), r"tune\.space\.epochs: .*step >= 1 dividing max - min"),
    (lambda s: s.__setitem__("widths", 3), r"tune\.space\.widths: unknown key"),
])
def test_malformed_space_names_the_key(tmp_path, edit, message) -> None:
    space = _space()
    edit(space)
    with pytest.raises(ConfigError, match=message):
        SearchSpace.from_mapping(space)
    # and through the stage: one line, exit 1, nothing written
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["tune"]["space"] = space
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    r = subprocess.run([sys.executable, "-m", "pipeline.stages.tune", "params.yaml", "splits", "out", "tuned.json",
                        "m.json", "chunks"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "tune: error:" in r.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path / "tuned.json").exists()


def test_chunks_group_by_what_a_population_shares() -> None:
    configs = SearchSpace.from_mapping(_space()).sample(200, 0)
    chunks = plan_chunks(configs, 16, 0)
    assert sorted(c["config_id"] for ch in chunks for c in ch.items) == list(range(200))
    for ch in chunks:
        assert len({(c["layers"], c["activation"], c["dataset"]) for c in ch.items}) == 1
        widths = [tuple(c["hidden"]) for c in ch.items]
        assert widths == sorted(widths) and len(ch.items) <= 16
    assert plan_chunks(configs, 16, 0) == chunks


# --- scoring -----------------------------------------------------------------------------------

def test_score_by_hand() -> None:
    """Errors 1e-3, 1e-2, 1e-1 -> normalised log error 0, 0.5, 1; weights 100, 200, 500 ->
    complexity 0, 0.25, 1; score = 0.9 e + 0.1 c (docs/tuning.md)."""
    df = pl.DataFrame({"error": [1e-3, 1e-2, 1e-1], "weights": [100, 200, 500]})
    out = score_table(df)
    np.testing.assert_allclose(out["error_norm"], [0.0, 0.5, 1.0], atol=1e-12)
    np.testing.assert_allclose(out["complexity_norm"], [0.0, 0.25, 1.0], atol=1e-12)
    np.testing.assert_allclose(out["score"], [0.0, 0.45 + 0.025, 1.0], atol=1e-12)
    inf = score_table(pl.DataFrame({"error": [1e-3, float("inf")], "weights": [1, 2]}))
    assert inf["score"].to_list() == pytest.approx([0.0, 1.0])  # a diverged network scores worst


def test_pareto_mask_by_hand() -> None:
    assert pareto_mask([100, 200, 300, 150], [0.5, 0.2, 0.3, 0.6]) == [True, True, False, False]


def test_population_nstep_predictor_equals_the_model_simulation() -> None:
    """The population's n-step errors == NNSSModel.simulate of each extracted network."""
    from pipeline.models import NNSSModel
    from pipeline.training.population import Population
    from pipeline.tuning.search import TuningData

    torch.manual_seed(0)
    template = NNSSModel(ts=0.05, hidden=[6], normalisation={
        "inputs": {"mean": [0.1] * 8, "std": [2.0] * 8}, "outputs": {"mean": [0.0] * 5, "std": [0.5] * 5}})
    pop = Population(8, [[6], [4], [5]], 5, "sigmoid", seeds=[1, 2, 3])
    rng = np.random.default_rng(0)
    W, n = 7, 4
    data = TuningData(0.05, n, {}, x0=rng.normal(size=(W, 6)).astype(np.float32),
                      u=rng.uniform(-1, 1, size=(W, n, 2)).astype(np.float32),
                      y_val=rng.normal(size=(W, 2)).astype(np.float32))
    err = nstep_errors(pop, template, data, n, rows=3)  # 3 rows at a time: the row blocks must agree
    for i in range(3):
        m = NNSSModel(ts=0.05, hidden=list(pop.widths[i]), normalisation=template.config()["normalisation"])
        lin = [mod for mod in m.net if isinstance(mod, torch.nn.Linear)]
        with torch.no_grad():
            for l, layer in enumerate(lin):
                w, b = pop.layer(l, i)
                layer.weight.copy_(w)
                layer.bias.copy_(b)
            x = m.simulate(torch.from_numpy(data.x0), torch.from_numpy(data.u))[:, -1]  # (W, 6)
        expect = ((m.observe(x).numpy() - data.y_val) ** 2).mean(axis=0)
        np.testing.assert_allclose(err[i], expect, rtol=1e-5)


# --- the stage ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def splits(tmp_path_factory) -> Path:
    return write_splits(tmp_path_factory.mktemp("splits"), n=240, runs=2)


def _params(root: Path, **tune) -> Path:
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["profile"] = "quick"
    params["tune"] |= {"chunk_size": 4, "stride": 20} | tune
    # 16 networks, 2 epochs each (epoch_scale so that 250-900 epochs -> 1-4 ... here: 2 for all)
    params["tune"]["sizes"]["quick"] = {"networks": 16, "epoch_scale": 2 / 575}
    params["tune"]["space"]["epochs"] = {"min": 575, "max": 575, "step": 50}
    path = root / "params.yaml"
    path.write_text(yaml.safe_dump(params, sort_keys=False))
    return path


def _tune(root: Path, splits: Path, *extra: str) -> int:
    return tune_stage.main([str(_params(root)), str(splits), str(root / "tuning"), str(root / "tuned.json"),
                            str(root / "tuning.json"), str(root / "chunks"), *extra])


@pytest.fixture(scope="module")
def reference(tmp_path_factory, splits) -> tuple[Path, pl.DataFrame]:
    root = tmp_path_factory.mktemp("ref")
    assert _tune(root, splits) == 0
    return root, pl.read_parquet(root / "tuning" / "results.parquet")


def test_tiny_search_in_process(reference) -> None:
    root, df = reference
    assert df.height == 16 and df["config_id"].to_list() == list(range(16))
    for col in ("layers", "hidden", "activation", "epochs", "dataset", "weights", "mse_psi", "mse_phi", "error",
                "score", "epochs_trained", "seconds", "pruned", "pareto"):
        assert col in df.columns
    assert set(df["epochs_trained"].to_list()) <= {1, 2}  # 2 epochs; halving may stop some after 1
    metrics = json.loads((root / "tuning.json").read_text())
    assert metrics["networks"] == 16 and metrics["seconds"] > 0
    # the kernel that ran: its name, target ISA and (auto) the measured figures that chose it
    choice = metrics["kernel_choice"]
    assert choice["name"] == metrics["kernel"] and choice["requested"] == "auto"
    if metrics["kernel"] == "native":
        assert "floats per vector" in choice["isa"] and choice["native_ms"] > 0 and choice["torch_ms"] > 0
    assert metrics["ms_per_network_epoch"] > 0
    best = metrics["best"]
    row = df.filter(pl.col("config_id") == best["config_id"]).row(0, named=True)
    assert not row["pruned"] and row["score"] == df.filter(~pl.col("pruned"))["score"].min()
    for k in ("hidden", "activation", "epochs", "dataset", "weights", "score"):
        assert best[k] == row[k]
    # tuned.json: the chosen structure and weights, loadable as a model
    from pipeline.models.io import model_from_json
    tuned = json.loads((root / "tuned.json").read_text())
    model = model_from_json(tuned, "tuned.json")
    assert list(model.hidden) == best["hidden"] and model.activation == best["activation"]
    assert model.parameter_counts()["trainable"] == best["weights"]
    expected = {"interactions": ["interactions"], "separate": ["elevation", "azimuth"]}[best["dataset"]]
    assert tuned["experiments"] == expected
    for name in ("pareto.png", "error_vs_width.png", "points.csv"):
        assert (root / "tuning" / name).stat().st_size > 0
    # missing splits: one clear error, the previous outputs stay
    assert _tune(root, root / "nonexistent") == 1
    assert pl.read_parquet(root / "tuning" / "results.parquet").equals(df)


def test_retrained_weights_reproduce_the_search_error(reference, splits) -> None:
    """The chosen network is retrained alone with its chunk's data order: its n-step error equals
    the one the search measured in the population (float32 rounding apart)."""
    from pipeline.datasets.dataset import Dataset
    from pipeline.models.io import model_from_json
    from pipeline.tuning.search import build_tuning_data

    root, df = reference
    tuned = json.loads((root / "tuned.json").read_text())
    best = json.loads((root / "tuning.json").read_text())["best"]
    model = model_from_json(tuned)
    data = build_tuning_data(Dataset.read_parquet(splits / "generated" / "train.parquet"),
                             Dataset.read_parquet(splits / "generated" / "val.parquet"),
                             {"interactions": ["interactions"]}, 10, 20)
    with torch.no_grad():
        x = model.simulate(torch.from_numpy(data.x0), torch.from_numpy(data.u))[:, -1]
    err = ((model.observe(x).numpy() - data.y_val) ** 2).mean(axis=0)
    assert err.sum() == pytest.approx(best["error"], rel=1e-3)


def test_same_search_on_a_dask_cluster(reference, splits, dask_cluster, tmp_path) -> None:
    _, ref = reference
    params = _params(tmp_path, executor="dask", scheduler=dask_cluster)
    rc = tune_stage.main([str(params), str(splits), str(tmp_path / "tuning"), str(tmp_path / "tuned.json"),
                          str(tmp_path / "tuning.json"), str(tmp_path / "chunks")])
    assert rc == 0
    df = pl.read_parquet(tmp_path / "tuning" / "results.parquet")
    assert df.drop("seconds").equals(ref.drop("seconds"))


def test_kill_and_resume_gives_the_same_table(reference, splits, tmp_path) -> None:
    _, ref = reference
    params = _params(tmp_path, chunk_size=1)  # 16 chunks: room to kill between them
    cmd = [sys.executable, "-m", "pipeline.stages.tune", str(params), str(splits), str(tmp_path / "tuning"),
           str(tmp_path / "tuned.json"), str(tmp_path / "tuning.json"), str(tmp_path / "chunks")]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    try:
        while len(list((tmp_path / "chunks").glob("chunk_*.parquet"))) < 3:
            assert proc.poll() is None, "the search finished before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    kept = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "chunks").glob("chunk_*.parquet")}
    assert 3 <= len(kept) < 16 and not (tmp_path / "tuning").exists()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"({len(kept)} already done)" in r.stdout
    # no terminal: progress is logged, one line per chunk, with the best (provisional) score so far
    assert re.search(r"tune: 16/16 networks \(100%\), best score 0\.\d+, ETA 0:00:00", r.stderr), r.stderr
    for name, mtime in kept.items():  # finished chunks were not redone
        assert (tmp_path / "chunks" / name).stat().st_mtime_ns == mtime
    df = pl.read_parquet(tmp_path / "tuning" / "results.parquet")
    assert df["config_id"].to_list() == ref["config_id"].to_list()
    # the uninterrupted run of the same search is identical to the resumed one
    again = tmp_path / "again"
    again.mkdir()
    rc = tune_stage.main([str(params), str(splits), str(again / "tuning"), str(again / "tuned.json"),
                          str(again / "tuning.json"), str(again / "chunks")])
    assert rc == 0
    assert pl.read_parquet(again / "tuning" / "results.parquet").drop("seconds").equals(df.drop("seconds"))


def test_changed_chunk_code_starts_afresh(splits, tmp_path, monkeypatch, capsys) -> None:
    """The fingerprint hashes the code a chunk runs: kept chunks of other code are not resumed."""
    assert _tune(tmp_path, splits) == 0
    metrics = json.loads((tmp_path / "tuning.json").read_text())
    n = metrics["chunks"]
    assert metrics["chunks_resumed"] == 0 and n >= 4  # 16 networks in chunks of <= 4
    capsys.readouterr()
    assert _tune(tmp_path, splits) == 0  # same code: every chunk resumed
    assert f"({n} already done)" in capsys.readouterr().out
    assert json.loads((tmp_path / "tuning.json").read_text())["chunks_resumed"] == n
    # the same package with one edited line in the chunk function's module (a copy: the checkout stays as it is)
    import shutil

    from pipeline import codedeps

    copy = tmp_path / "copy"
    shutil.copytree(REPO / "pipeline", copy / "pipeline", ignore=shutil.ignore_patterns("__pycache__"))
    search = copy / "pipeline" / "tuning" / "search.py"
    search.write_text(search.read_text() + "# another trainer\n")
    monkeypatch.setattr(codedeps, "ROOT", copy)
    assert _tune(tmp_path, splits) == 0
    captured = capsys.readouterr()
    assert "holds another search's chunks; starting afresh" in captured.err and "(0 already done)" in captured.out


def test_train_starts_from_the_tuned_network(reference, splits, tmp_path) -> None:
    from pipeline.models import load_model
    from pipeline.stages import train as train_stage

    root, _ = reference
    tuned = json.loads((root / "tuned.json").read_text())
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["profile"] = "quick"
    params["train"] |= {"window": 20, "batch_size": 32, "init": "tuned"}
    params["train"]["sizes"]["quick"] = {"epochs_pretrain": 2, "epochs_finetune": 1}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    rc = train_stage.main([str(tmp_path / "params.yaml"), str(splits), str(tmp_path / "m"), str(tmp_path / "t.json"),
                           str(tmp_path / "live"), "--tuned", str(root / "tuned.json")])
    assert rc == 0
    metrics = json.loads((tmp_path / "t.json").read_text())
    assert metrics["init"] == "tuned" and metrics["structure"]["hidden"] == tuned["structure"]["hidden"]
    assert list(load_model(tmp_path / "m").hidden) == tuned["structure"]["hidden"]


def test_the_search_fingerprint_hashes_the_code_a_chunk_runs() -> None:
    """The chunk function's code (pipeline.codedeps) includes the population, the compiled kernel's
    C source and the auto choice, and the tune stage's DVC deps cover it (tests/test_dvc_deps.py
    checks every stage)."""
    from pipeline.codedeps import code_files, uncovered

    files = code_files(CHUNK_MODULE)
    for f in ("pipeline/training/population.py", "pipeline/training/native.py", "pipeline/training/kernel_choice.py",
              "pipeline/training/population_kernel.c", "pipeline/validation/nstep.py", "pipeline/tuning/search.py"):
        assert f in files
    root = Path(__file__).resolve().parents[1]
    deps = yaml.safe_load((root / "dvc.yaml").read_text())["stages"]["tune"]["deps"]
    assert uncovered(files, deps) == []

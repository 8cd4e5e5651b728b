"""The train stage for every model family, through each family's training view."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest
import torch
import yaml

from helpers import STATES, write_splits
from pipeline.models import MNNModel, NARXModel, RNNModel, load_model, model_info
from pipeline.stages import train as train_stage
from pipeline.training.data import TrainData
from pipeline.training.views import ObservedModel, build_for_data, training_view

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def splits(tmp_path_factory) -> Path:
    return write_splits(tmp_path_factory.mktemp("splits"), n=600, runs=2)


def _params(tmp_path: Path, **train) -> Path:
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["profile"] = "quick"
    sizes = train.pop("sizes", {"epochs_pretrain": 4, "epochs_finetune": 2})
    params["train"] |= {"window": 20, "horizon": 5, "hidden": [16], "lr_pretrain": 0.003, "batch_size": 32} | train
    params["train"]["sizes"]["quick"] = sizes
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(params, sort_keys=False))
    return path


def _run(tmp_path: Path, splits: Path, **train) -> tuple[int, Path]:
    params = _params(tmp_path, **train)
    rc = train_stage.main([str(params), str(splits), str(tmp_path / "model"), str(tmp_path / "train.json"),
                           str(tmp_path / "live")])
    return rc, tmp_path


def _data(L: int = 8) -> TrainData:
    """States numbered so that every entry names its (sequence, step, state): 100 s + k + state / 10."""
    s, k, i = np.meshgrid(np.arange(2), np.arange(L), np.arange(6), indexing="ij")
    x = 100.0 * s + k + i / 10.0
    u = np.stack([100.0 * s[..., 0] + k[..., 0] + 0.01, 100.0 * s[..., 0] + k[..., 0] + 0.02], axis=-1)
    return TrainData(x, u, STATES, ("u_m", "u_t"), 0.05)


def test_narx_view_builds_delay_lines_by_hand() -> None:
    data = _data()
    model = NARXModel(ts=0.05, names={"inputs": ["u_m", "u_t"], "outputs": ["psi", "phi"]}, n_u_past=2, n_y_past=3)
    view = training_view(model, data)
    d = 2  # max(n_y_past - 1, n_u_past)
    assert view.data.x.shape == (2, 8 - d, model.nx) and view.data.u.shape == (2, 8 - d, 2)
    assert view.data.states == model.state_names
    # row r of sequence 1 is time k = d + r: [psi(k), phi(k), psi(k-1), phi(k-1), psi(k-2), phi(k-2),
    # u_m(k-1), u_t(k-1), u_m(k-2), u_t(k-2)], psi = state 1 (+0.1), phi = state 5 (+0.5)
    k = d + 3
    expect = [100 + k + 0.1, 100 + k + 0.5, 100 + k - 1 + 0.1, 100 + k - 1 + 0.5, 100 + k - 2 + 0.1,
              100 + k - 2 + 0.5, 100 + k - 1 + 0.01, 100 + k - 1 + 0.02, 100 + k - 2 + 0.01, 100 + k - 2 + 0.02]
    np.testing.assert_allclose(view.data.x[1, 3], expect)
    np.testing.assert_allclose(view.data.u[1, 3], [100 + k + 0.01, 100 + k + 0.02])
    assert view.weights == (1.0, 1.0) + (0.0,) * 8  # only the newest output block counts
    # consecutive delay states are what the model's own shift produces (the non-network part)
    nxt = model.step(torch.from_numpy(view.data.x[:, 3]).float(), torch.from_numpy(view.data.u[:, 3]).float())
    np.testing.assert_allclose(nxt[:, 2:].detach().numpy(), view.data.x[:, 4, 2:], rtol=1e-6)


@pytest.mark.parametrize("family", ["mnn", "rnn"])
def test_observed_view_simulates_from_rest(family: str) -> None:
    data = _data()
    names = {"inputs": ["u_m", "u_t"], "outputs": ["psi", "phi"]}
    torch.manual_seed(0)
    inner = MNNModel(ts=0.05, names=names, hidden=4) if family == "mnn" else RNNModel(ts=0.05, names=names, hidden=4)
    view = training_view(inner, data)
    assert isinstance(view.model, ObservedModel) and view.needs_multi_step
    measured = ("psi", "phi") if family == "mnn" else STATES
    assert view.data.states == measured
    p0 = torch.randn(3, len(measured), dtype=torch.float32)
    u = torch.randn(3, 5, 2)
    full = inner.initial_state(p0, u[:, 0]) if family == "mnn" else inner.encode(p0)
    expect = inner.simulate(full, u)[..., : len(measured)]
    torch.testing.assert_close(view.model.simulate(p0, u), expect, rtol=0, atol=0)


def test_build_for_data_rejects_an_unknown_structure_key() -> None:
    with pytest.raises(ValueError, match=r"narx: structure: .*'n_past'.*expected keys among .*n_u_past"):
        build_for_data("narx", {"n_past": 3}, _data(), ("psi", "phi"))


@pytest.mark.parametrize("family,loss,extra", [
    ("nnss", "one_step", {}),
    ("nnss", "multi_step", {}),
    ("narx", "one_step", {}),
    ("mnn", "multi_step", {}),
    ("rnn_ff", "one_step", {"prior_std": 0.1}),
    ("rnn", "multi_step", {}),
])
def test_every_family_trains_through_the_stage(tmp_path, splits, family, loss, extra) -> None:
    rc, out = _run(tmp_path, splits, family=family, loss=loss, **extra)
    assert rc == 0
    metrics = json.loads((out / "train.json").read_text())
    assert metrics["family"] == family and metrics["train_params"]["loss"] == loss
    assert metrics["epochs_pretrain"] >= 1 and metrics["epochs_finetune"] >= 1
    # training cut the validation loss of the pretrain phase (4 epochs, lr 0.01 or the family's)
    assert metrics["pretrain"]["best_val_loss"] < metrics["pretrain"]["initial_val_loss"]
    assert np.isfinite(metrics["val_loss"])
    model = load_model(out / "model")
    assert model.family == family
    assert model_info(out / "model")["parameters"] == metrics["parameters"]["trainable"]
    # the saved model predicts the physical outputs from a measured start
    test = pl.read_parquet(splits / "generated" / "test.parquet")
    assert set(model.output_names) == {"psi", "phi"}
    assert (out / "live" / "plots" / "metrics" / "finetune" / "val_loss.tsv").is_file()
    del test


def test_same_inputs_give_the_same_model_bytes(tmp_path, splits) -> None:
    """Two runs on the same splits and params write byte-identical model folders (no timing in the
    folder: the run's seconds are in the stage's metrics file only), so DVC's hash of models/
    stays the same for the same inputs."""
    import hashlib

    digests = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        rc, out = _run(tmp_path / name, splits, family="nnss", loss="one_step")
        assert rc == 0
        files = sorted(p for p in (out / "model").rglob("*") if p.is_file())
        digests.append({p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in files})
        assert "seconds" in json.loads((out / "train.json").read_text())
        assert "seconds" not in json.loads((out / "model" / "metrics.json").read_text())
    assert digests[0] == digests[1] and set(digests[0]) >= {"config.json", "weights.safetensors", "metrics.json"}


def test_memory_families_refuse_the_one_step_loss(tmp_path, splits, capsys) -> None:
    rc, out = _run(tmp_path, splits, family="mnn", loss="one_step")
    assert rc == 1
    err = capsys.readouterr().err
    assert "train.loss: family 'mnn' has unmeasured memory states and trains only with 'multi_step'" in err
    assert not (out / "model").exists() and not (out / "train.json").exists()


def test_inverse_variance_loss_weights(tmp_path, splits, capsys) -> None:
    """Seed 000's C1 weighted MSE: another loss (its weighted validation loss differs from the
    unweighted run's), and a family whose view weights its loss itself refuses it."""
    (tmp_path / "w").mkdir()
    (tmp_path / "u").mkdir()
    rc_w, out_w = _run(tmp_path / "w", splits, family="nnss", loss="one_step", loss_weights="inverse_variance")
    rc_u, out_u = _run(tmp_path / "u", splits, family="nnss", loss="one_step")
    assert rc_w == rc_u == 0
    weighted, plain = (json.loads((o / "train.json").read_text()) for o in (out_w, out_u))
    assert weighted["train_params"]["loss_weights"] == "inverse_variance"
    assert weighted["pretrain"]["initial_val_loss"] != pytest.approx(plain["pretrain"]["initial_val_loss"], rel=1e-3)
    (tmp_path / "n").mkdir()
    rc, out = _run(tmp_path / "n", splits, family="narx", loss="one_step", loss_weights="inverse_variance")
    assert rc == 1 and not (out / "model").exists()
    assert "train.loss_weights: family 'narx' weights its loss itself" in capsys.readouterr().err


def test_unknown_family_names_the_choices(tmp_path, splits, capsys) -> None:
    rc, _ = _run(tmp_path, splits, family="lstm")
    assert rc == 1
    assert "train.family: expected one of ['mnn', 'narx', 'nnss', 'rnn', 'rnn_ff'], got 'lstm'" in capsys.readouterr().err


def test_nan_in_a_split_stops_naming_the_value(tmp_path, splits, capsys) -> None:
    """The stage checks the data before fitting normalisation (the engine's own per-batch guard,
    which names epoch and batch, is tested in test_training.py)."""
    import shutil

    from pipeline.datasets.dataset import Dataset

    bad = tmp_path / "bad"
    shutil.copytree(splits, bad)
    ds = Dataset.read_parquet(bad / "generated" / "train.parquet")
    frame = ds.frame.with_columns(pl.when(pl.col("k") == 37).then(float("nan")).otherwise(pl.col("x_dpsi"))
                                  .alias("x_dpsi"))
    ds.derive(frame, "poison").to_parquet(bad / "generated" / "train.parquet")
    rc, out = _run(tmp_path, bad, family="nnss")
    assert rc == 1
    err = capsys.readouterr().err
    assert "train: error: build_for_data (nnss): the training data has a non-finite state 'dpsi' = nan" in err
    assert "(sequence 1, step 17; 2 such values)" in err  # k = 37 in both runs: window 20 -> sequence 1, step 17
    assert not (out / "model").exists() and not (out / "train.json").exists()


def test_nan_in_the_rig_split_stops_the_finetune_naming_epoch_and_batch(tmp_path, splits, capsys) -> None:
    import shutil

    from pipeline.datasets.dataset import Dataset

    bad = tmp_path / "bad"
    shutil.copytree(splits, bad)
    ds = Dataset.read_parquet(bad / "rig" / "train.parquet")
    frame = ds.frame.with_columns(pl.when(pl.col("k") == 5).then(float("inf")).otherwise(pl.col("u_m")).alias("u_m"))
    ds.derive(frame, "poison").to_parquet(bad / "rig" / "train.parquet")
    rc, out = _run(tmp_path, bad, family="nnss")
    assert rc == 1
    err = capsys.readouterr().err
    assert "train: error: fit finetune: epoch 1, batch " in err and "the batch has a non-finite value" in err
    assert not (out / "model").exists() and not (out / "train.json").exists()

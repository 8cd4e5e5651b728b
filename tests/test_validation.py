"""The n-step-ahead predictor (seed 000, section 3.4) and the validate stage."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest
import torch
import yaml

from helpers import STATES, write_splits
from pipeline.datasets.dataset import Dataset
from pipeline.estimation.synthetic import nominal_run
from pipeline.models import NARXModel, NNSSModel, save_model
from pipeline.stages import validate as validate_stage
from pipeline.validation import (NStepWindows, ValidationError, history_needed, mse_by_horizon, predict_gray_box,
                                 predict_model)

REPO = Path(__file__).resolve().parents[1]


def _dataset(noise: bool = True, n: int = 300, seed: int = 0) -> Dataset:
    run = nominal_run(n, seed) if noise else nominal_run(n, seed, noise_std_deg=(0.0, 0.0), counts_per_rev=None)
    return Dataset.from_frame(run.frame("a"), run.ts, inputs=("u_m", "u_t"), outputs=("psi", "phi"))


def test_windows_by_hand() -> None:
    ds = _dataset(n=40)
    w = NStepWindows.from_dataset(ds, 5, stride=3, history=2)
    f = ds.frame
    k0 = 2 + 3 * 4  # window 4: starts at row 12, k0 = 12 + history
    np.testing.assert_allclose(w.x0[4], [f[f"x_{s}"][k0] for s in STATES])
    np.testing.assert_allclose(w.u[4, :, 0], f["u_m"][k0:k0 + 5].to_numpy())
    np.testing.assert_allclose(w.y[4, :, 1], f["phi"][k0 + 1:k0 + 6].to_numpy())
    np.testing.assert_allclose(w.past_y[4, :, 0], f["psi"][k0 - 2:k0 + 1].to_numpy())
    np.testing.assert_allclose(w.u_prev[4], [f["u_m"][k0 - 1], f["u_t"][k0 - 1]])
    assert len(w) == (40 - 8) // 3 + 1
    with pytest.raises(ValidationError, match="no contiguous piece of 46 samples"):
        NStepWindows.from_dataset(ds, 43, history=2)


def test_one_step_predictor_equals_the_one_step_model() -> None:
    torch.manual_seed(0)
    model = NNSSModel(ts=0.05, hidden=[8])
    w = NStepWindows.from_dataset(_dataset(), 1)
    pred = predict_model(model, w)  # (W, 1, 2)
    with torch.no_grad():
        x1 = model.step(torch.from_numpy(w.x0).float(), torch.from_numpy(w.u[:, 0]).float())
    np.testing.assert_allclose(pred[:, 0], model.observe(x1).double().numpy(), rtol=0, atol=0)


def test_a_model_with_an_input_delay_is_fed_the_inputs_logged_before_its_start() -> None:
    torch.manual_seed(0)
    model = NNSSModel(ts=0.05, hidden=[8])
    model.input_delay = 2
    w = NStepWindows.from_dataset(_dataset(), 3, history=2)
    pred = predict_model(model, w, input_delay=2)
    with torch.no_grad():  # step 0 takes u(k0 - 2), step 2 takes u(k0)
        x = torch.from_numpy(w.x0).float()
        for u in (w.past_u[:, 0], w.past_u[:, 1], w.u[:, 0]):
            x = model.step(x, torch.from_numpy(np.ascontiguousarray(u)).float())
    np.testing.assert_allclose(pred[:, 2], model.observe(x).double().numpy(), rtol=0, atol=1e-7)
    assert np.abs(pred - predict_model(model, w)).max() > 1e-6  # the delay changes the prediction
    with pytest.raises(ValidationError, match="a history of at least 2 samples, got 1"):
        predict_model(model, NStepWindows.from_dataset(_dataset(), 3, history=1), input_delay=2)


def test_narx_predictor_uses_the_history() -> None:
    torch.manual_seed(0)
    model = NARXModel(ts=0.05, names={"inputs": ["u_m", "u_t"], "outputs": ["psi", "phi"]})
    h = history_needed(model)
    assert h == 3  # y(k0-3..k0): n_y_past = 4 outputs; u(k0-3..k0-1) covers n_u_past = 2
    w = NStepWindows.from_dataset(_dataset(), 1, history=h)
    pred = predict_model(model, w)
    with torch.no_grad():
        x0 = model.delay_state(torch.from_numpy(w.past_y).float(), torch.from_numpy(w.past_u).float())
        y1 = model.observe(model.step(x0, torch.from_numpy(w.u[:, 0]).float()))
    np.testing.assert_allclose(pred[:, 0], y1.double().numpy(), rtol=0, atol=0)
    with pytest.raises(ValidationError, match="the model needs 3"):
        predict_model(model, NStepWindows.from_dataset(_dataset(), 1, history=1))


def test_gray_box_on_noise_free_nominal_data_is_exact() -> None:
    """The data come from the nominal model itself, noise-free: its n-step error is ~0."""
    w = NStepWindows.from_dataset(_dataset(noise=False), 10, stride=7)
    mse = mse_by_horizon(predict_gray_box(w), w)
    assert mse.shape == (10, 2) and float(mse.max()) < 1e-20


def test_mse_by_horizon_by_hand_and_non_finite() -> None:
    w = NStepWindows.from_dataset(_dataset(n=30), 2)
    pred = w.y.copy()
    pred[:, 1, 0] += 0.1  # horizon 2, psi off by 0.1 rad everywhere
    np.testing.assert_allclose(mse_by_horizon(pred, w), [[0, 0], [0.01, 0]], atol=1e-15)
    pred[3, 0, 1] = np.nan
    with pytest.raises(ValidationError, match="not finite in 1 of"):
        mse_by_horizon(pred, w)


def test_validate_stage_writes_the_contract(tmp_path) -> None:
    splits = write_splits(tmp_path / "splits", n=200, runs=2)
    torch.manual_seed(0)
    ds = Dataset.read_parquet(splits / "rig" / "train.parquet")
    model = NNSSModel(ts=ds.ts, hidden=[8])
    save_model(model, tmp_path / "model")
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    rc = validate_stage.main([str(tmp_path / "params.yaml"), str(splits), str(tmp_path / "model"),
                              str(tmp_path / "validation.json"), str(tmp_path / "out")])
    assert rc == 0
    m = json.loads((tmp_path / "validation.json").read_text())
    assert m["n_step"] == 10 and m["units"] == "rad^2" and m["samples"] > 0 and m["family"] == "nnss"
    for model_name in ("black_box", "gray_box", "truth"):
        assert set(m["mse"][model_name]) == {"psi", "phi"}
        assert len(m["mse_by_horizon"][model_name]["psi"]) == 10
        assert m["mse_by_horizon"][model_name]["phi"][-1] == m["mse"][model_name]["phi"]
    assert m["seed_table_2"]["gray_box"] == {"psi": 0.097460, "phi": 0.121542}
    traces = pl.read_parquet(tmp_path / "out" / "traces.parquet")
    assert {"t", "psi", "phi", "psi_black_box", "phi_gray_box", "psi_truth"} <= set(traces.columns)
    assert pl.read_csv(tmp_path / "out" / "horizon.csv")["horizon"].to_list() == list(range(1, 11))
    # no model: one line naming the folder, nothing written
    rc = validate_stage.main([str(tmp_path / "params.yaml"), str(splits), str(tmp_path / "nope"),
                              str(tmp_path / "v2.json"), str(tmp_path / "out2")])
    assert rc == 1 and not (tmp_path / "v2.json").exists() and not (tmp_path / "out2").exists()


def test_a_locked_axis_is_held_by_every_predictor() -> None:
    """Elevation locked (the azimuth experiment): every predictor keeps psi at its start value."""
    ds = _dataset(n=60)
    ds = ds.derive(ds.frame.with_columns(pl.lit(True).alias("psi_locked"), pl.lit(False).alias("phi_locked")), "lock")
    w = NStepWindows.from_dataset(ds, 5)
    assert w.locked[:, 0].all() and not w.locked[:, 1].any()
    torch.manual_seed(0)
    for pred in (predict_gray_box(w), predict_model(NNSSModel(ts=0.05, hidden=[4]), w)):
        np.testing.assert_allclose(pred[:, :, 0], np.repeat(w.x0[:, 1:2], 5, axis=1), atol=1e-7)
        assert np.abs(pred[:, -1, 1] - w.x0[:, 5]).max() > 0  # phi is free

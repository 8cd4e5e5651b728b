"""The flight case (pipeline/flight): seed 001's networks, their training and scores, the PX4 log's grid,
the params, the log catalog, and the whole chain of stages on the hover recorder and the PX4 fixture."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from pipeline.errors import ConfigError
from pipeline.flight import fit as F
from pipeline.flight.catalog import LOGS, FlightDataError, locate_log
from pipeline.flight.params import FlightParams, load_flight_params
from pipeline.flight.px4 import excitation, flight_windows, px4_channels
from pipeline.logs.ulog import import_ulog

REPO = Path(__file__).resolve().parents[1]
ULOG = REPO / "tests" / "fixtures" / "ulog" / "sample_log_small.ulg"
NARX = {"n_u_past": 2, "n_y_past": 4, "hidden": [20], "activation": "sigmoid"}
MNN = {"hidden": 10, "n_out_memory": 2, "activation": "sigmoid"}
NAMES = {"inputs": ["d_beta"], "outputs": ["q", "theta"]}
TS = 1 / 26


def _plant(u: np.ndarray, noise: float = 0.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A pitch-like second-order plant: q' = -2 q + 3 u, theta' = q (Euler at 26 Hz)."""
    q = th = 0.0
    ys = []
    for uk in u:
        ys.append((q, th))
        q, th = q + TS * (-2 * q + 3 * uk), th + TS * q
    y = np.array(ys) + np.random.default_rng(seed).normal(0.0, noise, (len(u), 2))
    return u.reshape(-1, 1).astype(float), y


def _records(n: int = 60) -> tuple[list, list]:
    t = np.arange(n) * TS
    steps = [_plant(np.where(t >= 0.5, a, 0.0)) for a in (0.05, -0.05)]
    doublet = np.where((t >= 0.5) & (t < 1.0), 0.05, 0.0) - np.where((t >= 1.0) & (t < 1.5), 0.05, 0.0)
    return steps, [_plant(doublet)]


@pytest.mark.parametrize("family, structure", [("narx", NARX), ("mnn", MNN), ("narx", NARX | {"increment": True}),
                                               ("mnn", MNN | {"increment": True})])
def test_the_training_paths_free_run_is_the_familys_step(family, structure):
    train, _ = _records()
    model = F.build_network(family, structure, NAMES, TS, train).double()
    torch.manual_seed(3)
    with torch.no_grad():                       # away from the initial weights, so every term matters
        for p in model.parameters():
            p.add_(0.3 * torch.randn_like(p))
    (u, y), = F._tensors(train)
    slow = model.norm_outputs(F._run(model, u, y, 3, False))
    fast = F._free_run(model, u, y, 3)
    assert slow.shape == fast.shape == (2, len(train[0][0]) - 4, 2)
    assert torch.allclose(slow, fast, atol=1e-12, rtol=1e-12)  # rtol: the increment forms drift far


@pytest.mark.parametrize("family, structure, lr", [("narx", NARX | {"increment": True}, 0.01),
                                                   ("mnn", MNN | {"increment": True}, 0.03)])
def test_training_by_the_hand_written_gradient_is_training_by_autograd(family, structure, lr, monkeypatch):
    """fit_network's simulation mode takes its gradient from pipeline.flight.bptt; the same training
    with autograd through the family's step (bptt switched off) ends on the same weights, to rounding."""
    train, _ = _records()
    s = F.FitSettings(epochs=25, lr=lr, lr_final=lr / 10, seed=5, weight_decay=0.1 if family == "mnn" else 0.0)
    weights = {}
    for path in ("bptt", "autograd"):
        if path == "autograd":
            monkeypatch.setattr(F.bptt, "supports", lambda model: False)
        model = F.build_network(family, structure, NAMES, TS, train)
        res = F.fit_network(model, train, s, k0=3)
        weights[path] = (torch.cat([p.detach().flatten() for p in model.parameters()]), res.final_loss)
    start = torch.cat([p.detach().flatten().double() for p in F.build_network(family, structure, NAMES, TS,
                                                                                  train).parameters()])
    assert not torch.allclose(weights["bptt"][0], start, atol=1e-3)                # it did train
    assert torch.allclose(weights["bptt"][0], weights["autograd"][0], rtol=1e-8, atol=1e-10)
    assert weights["bptt"][1] == pytest.approx(weights["autograd"][1], rel=1e-8)


@pytest.mark.parametrize("family, structure", [("narx", NARX), ("mnn", MNN)])
def test_the_increment_form_adds_an_identity_path_and_no_weight(family, structure, tmp_path):
    """``increment: true`` (docs/models.md): the network gives the step of the normalised outputs. With
    its last layer's weights and biases at zero the increment form predicts y(k+1) = y(k) (a hold)
    and the seed's form the normalisation's centre; the weight count is the same; the option
    survives save and load, a config without it is the seed's form, and a non-boolean is refused."""
    from pipeline.models.base import ModelError
    from pipeline.models.io import load_model, save_model

    train, _ = _records()
    nets = {inc: F.build_network(family, structure | ({"increment": True} if inc else {}), NAMES, TS, train).double()
            for inc in (False, True)}
    assert F.weight_count(nets[True]) == F.weight_count(nets[False]) == (260 if family == "narx" else 117)
    (u, y), = F._tensors(train)
    for m in nets.values():
        with torch.no_grad():
            last = m.net[-1] if family == "narx" else m.out
            last.weight.zero_(), last.bias.zero_()
            if family == "mnn":
                m.out_mem.weight.zero_()
    k = 30                                                  # after the steps: y(k) away from the centre
    x0 = nets[True].delay_state(y[:, : k + 1], u[:, :k]) if family == "narx" else nets[True].initial_state(y[:, k], u[:, k])
    hold = nets[True].observe(nets[True].step(x0, u[:, k]))
    centre = nets[False].observe(nets[False].step(x0, u[:, k]))
    torch.testing.assert_close(hold, y[:, k], rtol=0, atol=1e-12)
    torch.testing.assert_close(centre, nets[False].norm_outputs.inverse(torch.zeros_like(hold)), rtol=0, atol=1e-12)
    assert not torch.allclose(hold, centre)
    save_model(nets[True].float(), tmp_path / "inc")
    assert load_model(tmp_path / "inc").increment is True and "increment" not in nets[False].structure()
    with pytest.raises(ModelError, match="increment: expected true or false, got 'yes'"):
        F.build_network(family, structure | {"increment": "yes"}, NAMES, TS, train)


def test_weight_counts_and_the_normalised_range_are_the_seeds():
    train, _ = _records()
    narx = F.build_network("narx", NARX, NAMES, TS, train)
    mnn = F.build_network("mnn", MNN, NAMES, TS, train)
    assert F.weight_count(narx) == 260          # seed 001 Table 2: 11-20-2 Narendra network
    assert F.weight_count(mnn) == 117           # seed 001 Table 2: 3-10-2 MNN, 2 output memory neurons
    y = torch.as_tensor(np.concatenate([r[1] for r in train]), dtype=torch.float32)
    z = narx.norm_outputs(y)
    assert torch.allclose(z.min(0).values, torch.full((2,), -0.8), atol=1e-5)   # seed 001 §3.1: +-0.8
    assert torch.allclose(z.max(0).values, torch.full((2,), 0.8), atol=1e-5)
    assert F.start_index([("narx", NARX), ("mnn", MNN)]) == 3
    assert F.start_index([("mnn", MNN)]) == 0
    with pytest.raises(F.FlightFitError, match="family: expected one of"):
        F.build_network("gru", {}, NAMES, TS, train)


@pytest.mark.parametrize("family, structure, lr", [("narx", NARX, 0.01), ("mnn", MNN, 0.03)])
def test_training_fits_the_plant_and_is_deterministic(family, structure, lr):
    train, test = _records()
    s = F.FitSettings(epochs=150, lr=lr, seed=1)
    fits = []
    for _ in range(2):
        model = F.build_network(family, structure, NAMES, TS, train)
        before = F.scores(model, train, 3)["nrmse"]
        res = F.fit_network(model, train, s, k0=3)
        fits.append([p.detach().clone() for p in model.parameters()])
    assert res.epochs == 150 and not res.diverged and res.best_epoch == 150 and res.best_val_nrmse is None
    after = F.scores(model, train, 3)["nrmse"]
    assert np.mean(after) < 0.5 * np.mean(before)
    assert all(torch.equal(a, b) for a, b in zip(*fits))
    sc = F.scores(model, test, 3)
    assert np.allclose(sc["fit_percent"], 100 * (1 - np.array(sc["nrmse"])))   # the two measures, one relation


def test_the_learning_rate_decays_to_lr_final_and_stays_put_without_it():
    train, _ = _records()
    weights = {}
    for lr_final in (None, 0.01, 0.001):
        model = F.build_network("narx", NARX, NAMES, TS, train)
        F.fit_network(model, train, F.FitSettings(epochs=30, lr=0.01, lr_final=lr_final, seed=1), k0=3)
        weights[lr_final] = [p.detach().clone() for p in model.parameters()]
    # a cosine from lr to lr is the constant rate, to the last bit; a decay to lr / 10 takes other steps
    assert all(torch.equal(a, b) for a, b in zip(weights[None], weights[0.01]))
    assert not all(torch.equal(a, b) for a, b in zip(weights[None], weights[0.001]))
    with pytest.raises(F.FlightFitError, match=r"FitSettings.lr_final: expected None or a number in \(0, lr = 0.01\], "
                                               r"got 0.1"):
        F.FitSettings(lr=0.01, lr_final=0.1)


def test_validation_records_pick_the_weights_and_series_parallel_trains_one_step():
    train, test = _records()
    model = F.build_network("mnn", MNN, NAMES, TS, train)
    res = F.fit_network(model, train, F.FitSettings(epochs=40, lr=0.03, val_every=10), k0=3, val=test)
    assert [h["epoch"] for h in res.history] == [0, 10, 20, 30, 40]        # the initial weights are checked too
    best = min(res.history, key=lambda h: h["val_nrmse"])
    assert res.best_epoch == best["epoch"] and res.best_val_nrmse == pytest.approx(best["val_nrmse"])
    assert np.mean(F.scores(model, test, 3)["nrmse"]) == pytest.approx(best["val_nrmse"], rel=1e-6)
    sp = F.build_network("narx", NARX, NAMES, TS, train)
    before = F.scores(sp, train, 3, "one_step")["nrmse"]
    F.fit_network(sp, train, F.FitSettings(epochs=100, lr=0.01, mode="series_parallel"), k0=3)
    assert np.mean(F.scores(sp, train, 3, "one_step")["nrmse"]) < 0.5 * np.mean(before)


def test_weight_decay_shrinks_the_weights_and_zero_is_plain_adam():
    train, _ = _records()
    norms, fits = {}, {}
    for wd in (0.0, 0.5):
        model = F.build_network("mnn", MNN, NAMES, TS, train)
        F.fit_network(model, train, F.FitSettings(epochs=60, lr=0.03, seed=2, weight_decay=wd), k0=3)
        norms[wd] = float(torch.cat([p.detach().flatten() for p in model.parameters()]).norm())
        fits[wd] = np.mean(F.scores(model, train, 3)["nrmse"])
    assert norms[0.5] < 0.9 * norms[0.0]
    assert np.isfinite(fits[0.5]) and fits[0.5] < 1.0           # still a fit, not the weights decayed to nothing
    with pytest.raises(F.FlightFitError, match=r"FitSettings.weight_decay: expected a finite number >= 0, got -0.1"):
        F.FitSettings(weight_decay=-0.1)


def test_restarts_keep_the_best_of_independent_trainings():
    train, test = _records()
    s = F.FitSettings(epochs=20, lr=0.01, seed=4)
    single = {}
    for j in range(3):                                          # each restart alone, from its own seed
        m = F.build_network("narx", NARX, NAMES, TS, train)
        F.fit_network(m, train, F.FitSettings(epochs=20, lr=0.01, seed=F.restart_seed(4, j)), k0=3)
        single[j] = ([p.detach().clone() for p in m.parameters()], float(np.mean(F.scores(m, train, 3)["nrmse"])))
    assert [F.restart_seed(4, j) for j in range(3)] == [4, 1004, 2004]
    one = F.build_network("narx", NARX, NAMES, TS, train)
    res1 = F.fit_network(one, train, s, k0=3)                   # restarts=1 is the plain training of seed 4
    assert all(torch.equal(a, b) for a, b in zip(one.parameters(), single[0][0]))
    assert res1.restarts == [] and res1.chosen_restart == 0
    model = F.build_network("narx", NARX, NAMES, TS, train)
    res = F.fit_network(model, train, F.FitSettings(epochs=20, lr=0.01, seed=4, restarts=3), k0=3)
    # without validation records: the lowest free-run error on the training records, those very weights
    best = min(range(3), key=lambda j: single[j][1])
    assert len({round(v[1], 12) for v in single.values()}) == 3       # the restarts differ, so the choice can fail
    assert res.chosen_restart == best
    assert all(torch.equal(a, b) for a, b in zip(model.parameters(), single[best][0]))
    assert [r["seed"] for r in res.restarts] == [4, 1004, 2004]
    assert [r["criterion"] for r in res.restarts] == pytest.approx([single[j][1] for j in range(3)], rel=1e-9)
    assert res.seconds == pytest.approx(sum(r["seconds"] for r in res.restarts))
    # with validation records: the lowest validation error picks the restart
    vm = F.build_network("mnn", MNN, NAMES, TS, train)
    vres = F.fit_network(vm, train, F.FitSettings(epochs=20, lr=0.03, val_every=5, restarts=2), k0=3, val=test)
    crit = [r["criterion"] for r in vres.restarts]
    assert vres.chosen_restart == int(np.argmin(crit)) and vres.best_val_nrmse == pytest.approx(min(crit))
    assert np.mean(F.scores(vm, test, 3)["nrmse"]) == pytest.approx(min(crit), rel=1e-6)
    with pytest.raises(F.FlightFitError, match=r"FitSettings.restarts: expected an integer >= 1, got 0"):
        F.FitSettings(restarts=0)


def test_the_linear_start_trains_from_the_linear_model_and_validation_can_keep_it():
    train, test = _records()
    structure = NARX | {"increment": True}
    start = F.build_network("narx", structure, NAMES, TS, train)
    F.fit_network(start, train, F.FitSettings(epochs=1, lr=1e-12, start="linear", start_horizon=5), k0=3)
    lin = start.state_dict()
    # the start is the linear model: the plant is linear, so it free-runs the unseen doublet nearly exactly
    assert min(F.scores(start, test, 3)["fit_percent"]) > 95
    assert start.net[2].weight[:, 2:].abs().max() < 1e-11        # the other units feed nothing (one tiny step)
    trained = F.build_network("narx", structure, NAMES, TS, train)
    alone = F.fit_network(trained, train, F.FitSettings(epochs=30, lr=0.01, start="linear", start_horizon=5, seed=3),
                          k0=3)
    assert alone.best_epoch == 30 and not torch.equal(trained.net[2].weight, lin["net.2.weight"])
    # the restarts share the linear units and keep their own seeded other units, so they train apart
    pair = F.build_network("narx", structure, NAMES, TS, train)
    res = F.fit_network(pair, train, F.FitSettings(epochs=30, lr=0.01, start="linear", start_horizon=5, seed=3,
                                                   restarts=2), k0=3)
    assert res.restarts[0]["final_loss"] != pytest.approx(res.restarts[1]["final_loss"], rel=1e-4)
    # restart 0 is seed 3's own training (not to the bit: scipy's Levenberg-Marquardt can differ in the last
    # digits with the memory layout of its arrays; pipeline/flight/linear.py)
    assert res.restarts[0]["final_loss"] == pytest.approx(alone.final_loss, rel=1e-6)
    # with validation records, a training that only makes the start worse (a far too large rate) keeps the start
    kept = F.build_network("narx", structure, NAMES, TS, train)
    res = F.fit_network(kept, train, F.FitSettings(epochs=20, lr=1.0, start="linear", start_horizon=5, seed=3,
                                                   val_every=5), k0=3, val=test)
    assert res.best_epoch == 0 and [h["epoch"] for h in res.history] == [0, 5, 10, 15, 20]
    assert res.history[0]["val_nrmse"] < min(h["val_nrmse"] for h in res.history[1:])
    assert all(torch.allclose(kept.state_dict()[k], lin[k], atol=1e-12) for k in lin if k.startswith("net.2"))
    mnn = F.build_network("mnn", MNN, NAMES, TS, train)
    with pytest.raises(F.FlightFitError, match=r"linear start \(mnn\): expected a Narendra \(narx\) network, "
                                               r"got family 'mnn'"):
        F.fit_network(mnn, train, F.FitSettings(epochs=1, start="linear"), k0=3)
    with pytest.raises(F.FlightFitError, match=r"FitSettings.start: expected 'random' or 'linear', got 'zero'"):
        F.FitSettings(start="zero")
    with pytest.raises(F.FlightFitError, match=r"FitSettings.start_horizon: expected None or an integer >= 1, got 0"):
        F.FitSettings(start_horizon=0)


def test_the_horizon_trains_on_windows_of_the_records_and_keeps_the_restart_by_the_whole_records():
    u, y = np.arange(20.0).reshape(-1, 1), np.arange(40.0).reshape(-1, 2)
    wins = F.horizon_windows([(u, y), (u[:9], y[:9])], horizon=5, stride=3, k0=3)
    # span k0 + 1 + horizon = 9: starts 0, 3, 6, 9 in the first record (12 + 9 > 20); the second is one span
    assert [(int(w[0][0, 0]), len(w[0])) for w in wins] == [(0, 9), (3, 9), (6, 9), (9, 9), (0, 9)]
    assert all(np.array_equal(wy, y[int(wu[0, 0]):int(wu[0, 0]) + 9]) for wu, wy in wins[:4])
    assert len(F.horizon_windows([(u, y)], horizon=5, stride=1, k0=3)) == 12
    train, _ = _records()
    # a horizon as long as the records: the plain training, to the bit
    whole = F.build_network("narx", NARX, NAMES, TS, train)
    F.fit_network(whole, train, F.FitSettings(epochs=15, lr=0.01, seed=2), k0=3)
    long = F.build_network("narx", NARX, NAMES, TS, train)
    F.fit_network(long, train, F.FitSettings(epochs=15, lr=0.01, seed=2, horizon=len(train[0][0]) - 4), k0=3)
    assert all(torch.equal(a, b) for a, b in zip(whole.parameters(), long.parameters()))
    # a shorter horizon trains on the windows: other weights, and its restart kept by the whole records' free run
    for family, structure, lr in (("narx", NARX, 0.01), ("mnn", MNN, 0.03)):
        plain = F.build_network(family, structure, NAMES, TS, train)
        F.fit_network(plain, train, F.FitSettings(epochs=15, lr=lr, seed=2, restarts=2), k0=3)
        short = F.build_network(family, structure, NAMES, TS, train)
        res = F.fit_network(short, train, F.FitSettings(epochs=15, lr=lr, seed=2, horizon=10, horizon_stride=4,
                                                        restarts=2), k0=3)
        assert not all(torch.equal(a, b) for a, b in zip(plain.parameters(), short.parameters()))
        crit = [r["criterion"] for r in res.restarts]
        assert np.mean(F.scores(short, train, 3)["nrmse"]) == pytest.approx(min(crit), rel=1e-9)
    with pytest.raises(F.FlightFitError, match=r"FitSettings.horizon: expected None or an integer >= 1, got 0"):
        F.FitSettings(horizon=0)
    with pytest.raises(F.FlightFitError, match=r"FitSettings.horizon: expected None with mode 'series_parallel'"):
        F.FitSettings(horizon=10, mode="series_parallel")
    with pytest.raises(F.FlightFitError, match=r"FitSettings.horizon_stride: expected an integer >= 1, got 0"):
        F.FitSettings(horizon=10, horizon_stride=0)
    with pytest.raises(F.FlightFitError, match=r"horizon_windows: stride: expected an integer >= 1, got 0"):
        F.horizon_windows([(u, y)], horizon=5, stride=0, k0=3)


def test_the_case_trains_in_spawned_workers_with_one_blas_thread(monkeypatch):
    from pipeline.flight import case
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "7")
    out, n = case._map(os.getenv, ["OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"], 2)
    assert n == 2 and out == ["1", "1", "1"]
    assert os.environ["OPENBLAS_NUM_THREADS"] == "7"                  # the parent's own setting is restored


def test_a_diverging_fit_keeps_finite_weights_and_says_so():
    train, _ = _records()
    model = F.build_network("narx", NARX, NAMES, TS, train)
    res = F.fit_network(model, train, F.FitSettings(epochs=5, lr=1e300), k0=3)   # one step overflows the weights
    assert res.diverged and res.epochs == 2 and res.best_epoch == 1
    assert all(torch.isfinite(p).all() for p in model.parameters())
    assert np.isfinite(F.scores(model, train, 3)["nrmse"]).all()
    # restarts train together: each diverging one keeps its own last finite weights
    model = F.build_network("narx", NARX, NAMES, TS, train)
    res = F.fit_network(model, train, F.FitSettings(epochs=5, lr=1e300, restarts=2), k0=3)
    assert res.diverged and [r["diverged"] for r in res.restarts] == [True, True]
    assert all(torch.isfinite(p).all() for p in model.parameters())


def test_bad_records_and_settings_are_one_line_errors():
    train, _ = _records()
    model = F.build_network("narx", NARX, NAMES, TS, train)
    with pytest.raises(F.FlightFitError, match=r"record 0: expected more than 4 samples, got 3"):
        F.fit_network(model, [(train[0][0][:3], train[0][1][:3])], F.FitSettings(epochs=1), k0=3)
    with pytest.raises(F.FlightFitError, match=r"record 0: expected u \(N, 1\) and y \(N, 2\)"):
        F.fit_network(model, [(train[0][0], train[0][1][:, :1])], F.FitSettings(epochs=1), k0=3)
    bad = train[0][1].copy()
    bad[5, 0] = np.nan
    with pytest.raises(F.FlightFitError, match="NaN or inf"):
        F.fit_network(model, [(train[0][0], bad)], F.FitSettings(epochs=1), k0=3)
    with pytest.raises(F.FlightFitError, match=r"FitSettings.epochs: expected an integer >= 1, got 0"):
        F.FitSettings(epochs=0)
    with pytest.raises(F.FlightFitError, match="FitSettings.mode"):
        F.FitSettings(mode="teacher")


# -- params and the log catalog ----------------------------------------------------------------

def test_the_case_params_file_holds_the_defaults_and_refuses_unknown_keys(tmp_path):
    params, sizes = load_flight_params(REPO / "cases" / "flight" / "params.yaml")
    assert params == FlightParams()
    assert sizes.epochs == 1000 and sizes.sources == ("hover", "px4")   # seed 001 Table 1: 1000 epochs
    assert params.families["narx"].lr == 0.01 and params.families["mnn"].lr == 0.03
    bad = tmp_path / "p.yaml"
    bad.write_text(yaml.safe_dump({"flight": {"px4": {"window": 2}}}))
    with pytest.raises(ConfigError, match=r"p.yaml: flight.px4.window: unknown key"):
        load_flight_params(bad)
    bad.write_text(yaml.safe_dump({"flight": {"px4": {"fractions": [0.5, 0.5, 0.0]}}}))
    with pytest.raises(ConfigError, match=r"flight.px4.fractions: expected train, val, test fractions"):
        load_flight_params(bad)
    bad.write_text(yaml.safe_dump({"flight": {"families": {"narx": {"lr": 0.01, "structure": {}, "restarts": 0}}}}))
    with pytest.raises(ConfigError, match=r"flight.families.narx.restarts: expected an int >= 1, got 0"):
        load_flight_params(bad)
    bad.write_text(yaml.safe_dump({"flight": {"mode": "series_parallel"}}))   # the defaults' horizons need a free run
    with pytest.raises(ConfigError, match=r"flight.families.narx.horizon: expected null with mode 'series_parallel'"):
        load_flight_params(bad)
    bad.write_text(yaml.safe_dump({"flight": {"families": {"mnn": {"lr": 0.03, "structure": {}, "horizon": 0}}}}))
    with pytest.raises(ConfigError, match=r"flight.families.mnn.horizon: expected null or an int >= 1, got 0"):
        load_flight_params(bad)
    bad.write_text(yaml.safe_dump({"flight": {"families": {"mnn": {"lr": 0.03, "structure": {}, "start": "linear"}}}}))
    with pytest.raises(ConfigError, match=r"flight.families.mnn.start: expected 'random' \(the linear start is the "
                                          r"Narendra network's\), got 'linear'"):
        load_flight_params(bad)
    bad.write_text(yaml.safe_dump({"flight": {"families": {"narx": {"lr": 0.01, "structure": {}, "start": "lin"}}}}))
    with pytest.raises(ConfigError, match=r"flight.families.narx.start: expected 'random' or 'linear', got 'lin'"):
        load_flight_params(bad)
    bad.write_text(yaml.safe_dump({"flight": {"families": {"narx": {"lr": 0.01, "structure": {},
                                                                    "start_horizon": 0}}}}))
    with pytest.raises(ConfigError, match=r"flight.families.narx.start_horizon: expected null or an int >= 1, got 0"):
        load_flight_params(bad)
    bad.write_text(yaml.safe_dump({"flight": {"lr_decay": 2}}))
    with pytest.raises(ConfigError, match=r"flight.lr_decay: expected null or a number in \(0, 1\], got 2"):
        load_flight_params(bad)
    bad.write_text(yaml.safe_dump({"flight": {}, "benchmarks": {}}))
    with pytest.raises(ConfigError, match=r"p.yaml: benchmarks: unknown key; expected profile and flight"):
        load_flight_params(bad)


def test_the_log_is_found_and_verified(tmp_path, monkeypatch):
    monkeypatch.delenv("RIGTWIN_DATA", raising=False)
    with pytest.raises(FlightDataError, match="RIGTWIN_DATA is not set"):
        locate_log(None, None)
    monkeypatch.setenv("RIGTWIN_DATA", str(tmp_path))
    with pytest.raises(FlightDataError, match=r"ulog/sample_log_small.ulg: file not found"):
        locate_log(None, None)
    (tmp_path / "ulog").mkdir()
    shutil.copy(ULOG, tmp_path / "ulog" / ULOG.name)
    path, digest = locate_log(None, None)
    assert digest == LOGS[ULOG.name].sha256 and path.stat().st_size == LOGS[ULOG.name].size
    other = tmp_path / "sample_log_small.ulg"
    other.write_bytes(ULOG.read_bytes()[:-1])
    with pytest.raises(FlightDataError, match=f"sha256: expected {LOGS[ULOG.name].sha256}, got "):
        locate_log(str(other), None)
    unknown = tmp_path / "mine.ulg"
    unknown.write_bytes(b"x")
    with pytest.raises(FlightDataError, match="expected flight.px4.sha256 for a log the catalog does not know"):
        locate_log(str(unknown), None)


# -- the PX4 log on one grid --------------------------------------------------------------------

@pytest.fixture(scope="module")
def px4_mcap(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("px4") / "log.mcap"
    import_ulog(ULOG, out, topics=["actuator_controls_0", "vehicle_angular_velocity", "vehicle_attitude",
                                   "vehicle_land_detected"])
    return out


def test_the_px4_channels_on_one_grid(px4_mcap):
    from pyulog import ULog

    flight = px4_channels(px4_mcap, 50.0)
    assert set(flight.channels) == {"roll_cmd", "pitch_cmd", "p", "q", "phi", "theta"}
    assert np.allclose(np.diff(flight.t), 0.02)
    assert flight.topics["commands"].startswith("/px4/actuator_controls_0")
    # one bin by hand: the mean of the logged pitch commands within +-10 ms of the grid point
    log = ULog(str(ULOG), ["actuator_controls_0"])
    ac = log.get_dataset("actuator_controls_0").data
    t_ns = ac["timestamp"].astype(np.int64) * 1000
    k = 100
    t_k = int(round(flight.span_s[0] * 1e9)) + k * 20_000_000
    sel = (t_ns >= t_k - 10_000_000) & (t_ns < t_k + 10_000_000)
    assert sel.sum() >= 3
    assert flight.channels["pitch_cmd"][k] == pytest.approx(ac["control[1]"][sel].mean(), abs=1e-9)
    # the land detector says ~1.15 s off the ground (22.674 s to 23.822 s after boot)
    assert 1.0 < flight.in_air.sum() * 0.02 < 1.3
    windows = flight_windows(flight, 1.0)
    assert [w["start"] for w in windows] == list(range(0, 50 * len(windows), 50))
    assert {w["state"] for w in windows} >= {"ground", "mixed"}
    ex = excitation(flight)
    assert ex["p"]["std"] < 0.01              # rates at the gyro's noise level: the vehicle barely moves


def test_a_log_without_the_channels_is_a_one_line_error(tmp_path):
    out = tmp_path / "log.mcap"
    import_ulog(ULOG, out, topics=["actuator_controls_0", "vehicle_attitude"])
    with pytest.raises(FlightDataError, match=r"topics: expected one of \['/px4/vehicle_angular_velocity', "
                                       r"'/px4/sensor_combined'\] for the body rates"):
        px4_channels(out)


# -- the chain of stages -----------------------------------------------------------------------

def _run_stages() -> None:
    """generate -> import -> ingest -> tune -> train -> validate with ``p.yaml`` in the working directory."""
    from pipeline.stages import flight_generate, flight_import, flight_ingest, flight_train, flight_tune, \
        flight_validate

    for mod, args in ((flight_generate, ["hover"]), (flight_import, ["px4"]),
                      (flight_ingest, ["hover", "px4", "records"]), (flight_tune, ["records", "tuned.json"]),
                      (flight_train, ["records", "models", "--tuned", "tuned.json"]),
                      (flight_validate, ["records", "models", "flight.json", "pred.npz"])):
        assert mod.main(["p.yaml", *args]) == 0


def test_the_stages_from_recorder_and_log_to_the_report(tmp_path, monkeypatch):
    from pipeline.stages import flight_report

    monkeypatch.chdir(tmp_path)
    params = yaml.safe_load((REPO / "cases" / "flight" / "params.yaml").read_text())
    params["profile"] = "quick"
    params["flight"]["px4"]["log"] = str(ULOG)
    params["flight"]["sizes"]["quick"] = {"sources": ["hover", "px4"], "epochs": 3, "seeds": [0, 1]}
    Path("p.yaml").write_text(yaml.safe_dump(params))
    _run_stages()
    assert flight_report.main(["flight.json", "pred.npz", "records/data.json", "flight.html"]) == 0
    doc = json.loads(Path("flight.json").read_text())
    assert set(doc) == {"hover", "px4"}
    for src in doc:
        assert set(doc[src]) == {"N1", "N2"}
        for net, fams in doc[src].items():
            assert set(fams) == {"narx", "mnn", "arx"}          # arx: the linear baseline, no seeds
            for fam, v in fams.items():
                assert {"weights", "train_error", "test_error", "fit_percent", "nrmse", "seconds"} <= set(v)
                assert v["weights"] == {"narx": 260, "mnn": 117, "arx": 22}[fam]
                assert [s["seed"] for s in v["seeds"]] == ([] if fam == "arx" else [0, 1])
                outs = ["q", "theta"] if net == "N1" else ["p", "phi"]
                assert list(v["fit_percent"]) == outs and list(v["one_step"]["fit_percent"]) == outs
    data = json.loads(Path("records/data.json").read_text())
    hover = data["sources"]["hover"]["networks"]
    assert sorted(r["record"] for r in hover["N1"]["records"]) == ["lon_doublet", "lon_doublet_3", "lon_step_m5",
                                                                    "lon_step_p5"]
    assert [r["role"] for r in hover["N2"]["records"] if r["record"] == "lat_doublet"] == ["test"]
    assert [r["role"] for r in hover["N2"]["records"] if r["record"] == "lat_doublet_3"] == ["val"]   # the default
    from pipeline.flight.case import load_records
    seen, _ = load_records("records", ("train", "val"))          # what training and tuning load
    assert all(set(roles) <= {"train", "val"} for nets in seen.values() for roles in nets.values())
    assert all("test" in roles for nets in load_records("records")[0].values() for roles in nets.values())
    roles = [w["role"] for w in data["sources"]["px4"]["windows"]]
    assert roles == sorted(roles, key=["train", "val", "test"].index)      # time order, never shuffled
    page = Path("flight.html").read_text()
    # per source and network the first test record (the seed's Figures 1-4) and the first training record
    assert "seed 001, Table 2" in page and page.count("<img") == 8 and "predicted training response" in page
    assert "best of 3 restarts" in page                    # the Narendra network's restarts (params.yaml)
    assert page.count("linear start, 10-step fit") == 4    # the Narendra network's start, per source and network
    # the lateral network's training never beats its start on the 3 % doublet (docs/flight.md): the row says so
    assert doc["hover"]["N2"]["narx"]["seeds"][0]["best_epoch"] == 0
    assert "the validation check kept the start on every seed" in page
    assert page.count("linear ARX (baseline: the Narendra regressors, least squares)") == 4   # a row per network
    with np.load("pred.npz") as z:
        train0 = (z["hover/N1/train/0/u"], z["hover/N1/train/0/measured"], z["hover/N1/train/0/narx/seed0"])
        arx0 = z["hover/N1/train/0/arx"]                   # the linear baseline's free run of the same record
    recs = load_records("records", ("train",))[0]["hover"]["N1"]["train"]
    assert train0[1].shape == train0[2].shape == (len(recs[0][1]) - 4, 2)
    assert np.array_equal(train0[0], recs[0][0][4:]) and np.array_equal(train0[1], recs[0][1][4:])
    assert arx0.shape == train0[1].shape and np.isfinite(arx0).all()
    narx = doc["hover"]["N1"]["narx"]
    assert narx["restarts"] == 3 and narx["weight_decay"] == 0.0 and doc["hover"]["N1"]["mnn"]["weight_decay"] == 0.1
    assert all(0 <= s["chosen_restart"] < 3 for s in narx["seeds"])
    # the recorder files are the project's MCAP: the metadata names the plant
    from pipeline.logs.reader import read_log
    meta = dict(read_log("hover/lon_doublet.mcap").metadata)
    assert meta["flight"]["experiment"] == "lon_doublet"


def test_a_changed_recorder_file_stops_the_ingest_in_one_line(tmp_path, monkeypatch, capsys):
    from pipeline.stages import flight_generate, flight_import, flight_ingest

    monkeypatch.chdir(tmp_path)
    Path("p.yaml").write_text(yaml.safe_dump({"profile": "quick", "flight": {}}))
    assert flight_generate.main(["p.yaml", "hover"]) == 0
    assert flight_import.main(["p.yaml", "px4"]) == 0            # quick: hover only; the log is not read
    with open("hover/lon_doublet.mcap", "ab") as f:
        f.write(b"\0")
    assert flight_ingest.main(["p.yaml", "hover", "px4", "records"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "lon_doublet.mcap: sha256: expected" in err[0]
    assert not Path("records").exists()


def test_tuning_on_request_chooses_on_the_validation_records_and_training_uses_it(tmp_path, monkeypatch, capsys):
    from pipeline.stages import flight_generate, flight_ingest, flight_tune

    monkeypatch.chdir(tmp_path)
    params = {"profile": "quick", "flight": {
        "hover": {"val": ["lon_doublet_3", "lat_doublet_3"]},
        "tune": {"enabled": True, "grid": {"narx": {"hidden": [[4], [8]], "lr": [0.01]}, "mnn": {"lr": [0.03, 0.1]}}},
        "sizes": {"quick": {"sources": ["hover"], "epochs": 4, "seeds": [0]}}}}
    Path("p.yaml").write_text(yaml.safe_dump(params))
    _run_stages()
    data = json.loads(Path("records/data.json").read_text())
    assert [r["record"] for r in data["sources"]["hover"]["networks"]["N1"]["records"] if r["role"] == "val"] == [
        "lon_doublet_3"]
    tuned = json.loads(Path("tuned.json").read_text())
    assert tuned["enabled"] and len(tuned["table"]) == 2 * 2 * 2        # 2 networks x (2 narx + 2 mnn points)
    for net in ("N1", "N2"):
        for fam in ("narx", "mnn"):
            rows = [r for r in tuned["table"] if r["net"] == net and r["family"] == fam]
            best = min(rows, key=lambda r: r["val_nrmse"])
            choice = tuned["choices"]["hover"][net][fam]
            assert (choice["structure"], choice["lr"]) == (best["structure"], best["lr"])
    doc = json.loads(Path("flight.json").read_text())
    narx = doc["hover"]["N1"]["narx"]
    assert narx["tuned"] and narx["structure"]["hidden"] == tuned["choices"]["hover"]["N1"]["narx"]["structure"]["hidden"]
    assert narx["weights"] == 11 * narx["structure"]["hidden"][0] + 2 * narx["structure"]["hidden"][0]
    # requested without validation records: one line, nothing written
    params["flight"]["hover"]["val"] = []
    Path("p.yaml").write_text(yaml.safe_dump(params))
    assert flight_generate.main(["p.yaml", "hover2"]) == 0
    # listing validation records left the training and test records' noise as it was: the same files
    with_val, without = (json.loads(Path(d, "manifest.json").read_text())["records"] for d in ("hover", "hover2"))
    assert set(with_val) - set(without) == {"lon_doublet_3", "lat_doublet_3"}
    assert all((with_val[n]["seed"], with_val[n]["sha256"]) == (r["seed"], r["sha256"]) for n, r in without.items())
    assert flight_ingest.main(["p.yaml", "hover2", "px4", "records2"]) == 0
    capsys.readouterr()
    assert flight_tune.main(["p.yaml", "records2", "tuned2.json"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "expected validation records for flight.tune" in err[0]
    assert not Path("tuned2.json").exists()

"""Tests of pipeline.training: losses by hand, the trainer's contract, the population trainer.

The model under training is a small local module implementing the StepModel protocol (the
model package is not imported). The synthetic plant is a stable 2-state linear system
x(k+1) = A x(k) + B u(k) driven by random inputs; its eigenvalues are 0.85 +- 0.087j (|.| < 1).
"""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest
import torch
from torch import nn

from pipeline.errors import ConfigError, RigtwinError
from pipeline.training import (Population, StepModel, TrainConfig, TrainData, TrainingError, fit, fit_population,
                               fit_single, inverse_variance_weights, multi_step_loss, one_step_loss,
                               pretrain_then_finetune, resolve_device, weighted_mse)

A = np.array([[0.9, 0.1], [-0.1, 0.8]])
B = np.array([[0.0], [0.5]])


def unroll(step, x0: torch.Tensor, u_seq: torch.Tensor) -> torch.Tensor:
    """The simulator of a one-step model: x(1..H) (B, H, nx) from x0 (B, nx) and u (B, H, nu)."""
    xs, x = [], x0
    for k in range(u_seq.shape[1]):
        x = step(x, u_seq[:, k])
        xs.append(x)
    return torch.stack(xs, dim=1)


class LinearStep(nn.Module):
    """x_next = x + Linear([x, u]) (a residual linear one-step model) and its simulator."""

    def __init__(self, nx: int = 2, nu: int = 1, dtype: torch.dtype = torch.float64) -> None:
        super().__init__()
        self.lin = nn.Linear(nx + nu, nx, dtype=dtype)

    def step(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return x + self.lin(torch.cat([x, u], dim=-1))  # (B, nx)

    def simulate(self, x0: torch.Tensor, u_seq: torch.Tensor) -> torch.Tensor:
        return unroll(self.step, x0, u_seq)  # (B, H, nx)


def linear_data(sequences: int = 16, length: int = 40, seed: int = 0) -> TrainData:
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1, 1, size=(sequences, length, 1))
    x = np.zeros((sequences, length, 2))
    x[:, 0] = rng.normal(size=(sequences, 2))
    for k in range(length - 1):
        x[:, k + 1] = x[:, k] @ A.T + u[:, k] @ B.T
    return TrainData(x, u, ("x1", "x2"), ("u",), 0.01)


def make_model(seed: int = 1) -> LinearStep:
    torch.manual_seed(seed)
    return LinearStep()


# --- data ---------------------------------------------------------------------------------

def test_train_data_pairs_and_windows_by_hand() -> None:
    x = np.arange(2 * 4 * 1, dtype=float).reshape(2, 4, 1)  # sequence s: 4s, 4s+1, 4s+2, 4s+3
    u = 100 + x
    d = TrainData(x, u)
    xk, uk, xn = d.pairs()
    assert xk.flatten().tolist() == [0, 1, 2, 4, 5, 6]  # never pairs 3 -> 4 (across sequences)
    assert xn.flatten().tolist() == [1, 2, 3, 5, 6, 7]
    assert uk.flatten().tolist() == [100, 101, 102, 104, 105, 106]
    x0, useq, target = d.horizon_windows(2)
    assert x0.flatten().tolist() == [0, 1, 4, 5]
    assert useq[:, :, 0].tolist() == [[100, 101], [101, 102], [104, 105], [105, 106]]
    assert target[:, :, 0].tolist() == [[1, 2], [2, 3], [5, 6], [6, 7]]
    with pytest.raises(TrainingError, match=r"horizon must be in \[1, L-1\] = \[1, 3\], got 4"):
        d.horizon_windows(4)


def _two_runs(n: int = 10):
    """A dataset of two runs of ``n`` rows: ``u = k``, ``x = -k`` (k counting on across the runs)."""
    from pipeline.datasets import Dataset
    frame = pl.DataFrame({"k": list(range(2 * n)), "t": [0.01 * k for k in range(2 * n)],
                          "run": [0] * n + [1] * n, "u": [float(k) for k in range(2 * n)],
                          "x": [float(-k) for k in range(2 * n)]})
    return Dataset.from_frame(frame, 0.01, inputs=["u"], outputs=["x"])


def test_train_data_from_dataset_never_crosses_runs() -> None:
    ds = _two_runs()
    d = TrainData.from_dataset(ds, ["x"], length=4)
    # each run of 10 rows gives 2 non-overlapping sequences of 4 steps (the 2-row tails dropped)
    assert len(d) == 4 and d.states == ("x",) and d.inputs == ("u",) and d.ts == 0.01
    assert d.u[:, 0, 0].tolist() == [0, 4, 10, 14]
    assert np.array_equal(d.x, -d.u)


def test_train_data_with_an_input_delay_pairs_each_state_with_the_input_logged_d_rows_earlier() -> None:
    """train.input_delay = 2: u(k) of a sequence is the logged input of k - 2, never from another run."""
    ds = _two_runs()
    d = TrainData.from_dataset(ds, ["x"], length=4, input_delay=2)
    # windows of 6 rows every 4 rows of a run of 10: rows 0-5 and 4-9 of each run
    assert d.u[:, :, 0].tolist() == [[0, 1, 2, 3], [4, 5, 6, 7], [10, 11, 12, 13], [14, 15, 16, 17]]
    assert np.array_equal(d.x, -(d.u + 2))
    with pytest.raises(TrainingError, match="no piece of 12 steps"):
        TrainData.from_dataset(ds, ["x"], length=10, input_delay=2)


# --- losses --------------------------------------------------------------------------------

def test_weighted_mse_by_hand() -> None:
    pred = torch.tensor([[1.0, 2.0], [3.0, 4.0]])
    target = torch.tensor([[0.0, 0.0], [1.0, 1.0]])
    # errors^2: [[1, 4], [4, 9]] -> mean 4.5; weighted by (1, 0.5): [[1, 2], [4, 4.5]] -> mean 2.875
    assert float(weighted_mse(pred, target)) == pytest.approx(4.5)
    assert float(weighted_mse(pred, target, torch.tensor([1.0, 0.5]))) == pytest.approx(2.875)
    with pytest.raises(TrainingError, match=r"expected weights of shape \(2,\), got \(3,\)"):
        weighted_mse(pred, target, torch.ones(3))
    with pytest.raises(TrainingError, match=r"prediction shape \(2, 2\) != target shape \(2, 1\)"):
        weighted_mse(pred, target[:, :1])


def test_inverse_variance_weights_by_hand() -> None:
    y = torch.tensor([[0.0, 10.0], [2.0, 30.0]])  # population variances 1 and 100
    assert inverse_variance_weights(y).tolist() == pytest.approx([1.0, 0.01])
    with pytest.raises(TrainingError, match=r"output\(s\) \[1\] have variance"):
        inverse_variance_weights(torch.tensor([[0.0, 1.0], [2.0, 1.0]]))


def test_one_and_multi_step_loss_by_hand() -> None:
    class Doubler(nn.Module):  # x_next = 2 x + u
        def step(self, x, u):
            return 2 * x + u

        def simulate(self, x0, u_seq):
            return unroll(self.step, x0, u_seq)

    m = Doubler()
    assert isinstance(m, StepModel)
    x = torch.tensor([[1.0]]); u = torch.tensor([[0.5]]); xn = torch.tensor([[2.0]])
    assert float(one_step_loss(m, x, u, xn)) == pytest.approx(0.25)  # (2.5 - 2)^2
    # simulate from 1 with u = (0, 0): 2, 4 ; targets 2, 2 -> errors 0, 2 -> mean 2
    got = multi_step_loss(m, x, torch.zeros(1, 2, 1), torch.tensor([[[2.0], [2.0]]]))
    assert float(got) == pytest.approx(2.0)
    got_w = multi_step_loss(m, x, torch.zeros(1, 2, 1), torch.tensor([[[2.0], [2.0]]]), torch.tensor([0.5]))
    assert float(got_w) == pytest.approx(1.0)


# --- config --------------------------------------------------------------------------------

def test_config_rejects_bad_values_and_unknown_keys() -> None:
    with pytest.raises(ConfigError, match=r"loss: expected one of \('one_step', 'multi_step'\), got 'two_step'"):
        TrainConfig(loss="two_step")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="patience: expected an int >= 1, got 0"):
        TrainConfig(patience=0)
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['learning_rate'\]"):
        TrainConfig.from_mapping({"learning_rate": 0.1})
    assert TrainConfig.from_mapping({"weights": [1, 2]}).weights == (1.0, 2.0)
    assert issubclass(TrainingError, RigtwinError) and issubclass(TrainingError, RuntimeError)


# --- fit -----------------------------------------------------------------------------------

@pytest.mark.parametrize("loss", ["one_step", "multi_step"])
def test_fit_learns_linear_system(loss: str) -> None:
    """Both losses cut the validation loss of a random linear model by >= 10^4 in 30 epochs (measured:
    ~5e9x one-step, ~2e8x multi-step: the model class contains the plant)."""
    train, val = linear_data(seed=0), linear_data(8, seed=1)
    model = make_model()
    cfg = TrainConfig(epochs=30, lr=0.02, batch_size=64, loss=loss, horizon=5, device="cpu", patience=30,
                      lr_schedule="cosine")  # type: ignore[arg-type]
    res = fit(model, train, val, cfg, progress=False)
    assert res.best_val_loss <= res.initial_val_loss / 1e4, (res.initial_val_loss, res.best_val_loss)
    assert len(res.history["val_loss"]) == res.epochs_run == 30 and not res.stopped_early
    assert res.history["lr"][-1] < cfg.lr  # the cosine schedule ran
    # the learnt residual map is close to A - I, B
    w = model.lin.weight.detach().numpy()
    assert np.abs(w[:, :2] - (A - np.eye(2))).max() < 0.05 and np.abs(w[:, 2:] - B).max() < 0.05


def test_fit_weighted_inverse_variance_and_plateau() -> None:
    res = fit(make_model(), linear_data(), linear_data(8, seed=1),
              TrainConfig(epochs=5, lr=0.02, batch_size=64, weights="inverse_variance", lr_schedule="plateau",
                          grad_clip=1.0, device="auto", threads=1), progress=True)  # no tty here: no bar
    assert res.best_val_loss < res.initial_val_loss
    assert res.device == str(resolve_device("auto"))


def test_progress_lines_without_a_terminal(caplog, monkeypatch) -> None:
    """No tty: a line at most every PROGRESS_EVERY_S seconds (0 here: every epoch, no clock
    involved), the last one says done; with a period no run reaches, only the last epoch's line."""
    from pipeline.training import engine

    cfg = TrainConfig(epochs=4, lr=0.01, batch_size=64, device="cpu", patience=10)
    monkeypatch.setattr(engine, "PROGRESS_EVERY_S", 0.0)
    with caplog.at_level("INFO", logger="pipeline.training.engine"):
        res = fit(make_model(), linear_data(), linear_data(8, seed=1), cfg, prefix="pretrain/")
    lines = [r.getMessage() for r in caplog.records if ": epoch " in r.getMessage()]
    assert [line.split(",")[0] for line in lines] == [f"pretrain/ one_step: epoch {k}/4" for k in range(1, 5)]
    assert all("ETA <= 0:" in line for line in lines[:-1]) and lines[-1].endswith("done")
    assert f"val {res.history['val_loss'][1]:.3e}" in lines[1]
    caplog.clear()
    monkeypatch.setattr(engine, "PROGRESS_EVERY_S", 1e9)
    with caplog.at_level("INFO", logger="pipeline.training.engine"):
        fit(make_model(), linear_data(), linear_data(8, seed=1), cfg)
        fit(make_model(), linear_data(), linear_data(8, seed=1), cfg, progress=False)
    lines = [r.getMessage() for r in caplog.records if ": epoch " in r.getMessage()]
    assert len(lines) == 1 and lines[0].startswith("fit one_step: epoch 4/4") and lines[0].endswith("done")


def test_resolve_device() -> None:
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="'cuda' requested but torch sees no CUDA device"):
            resolve_device("cuda")


def test_fit_same_seed_same_weights() -> None:
    cfg = TrainConfig(epochs=3, lr=0.01, batch_size=32, seed=7, device="cpu")
    states = []
    for _ in range(2):
        m = make_model()
        r = fit(m, linear_data(), linear_data(8, seed=1), cfg, progress=False)
        states.append((r.history, {k: v.clone() for k, v in m.state_dict().items()}))
    for key in ("train_loss", "val_loss", "lr"):
        assert states[0][0][key] == states[1][0][key]
    assert all(torch.equal(states[0][1][k], states[1][1][k]) for k in states[0][1])
    # another seed gives another minibatch order, hence other weights
    m = make_model()
    fit(m, linear_data(), linear_data(8, seed=1), TrainConfig(epochs=3, lr=0.01, batch_size=32, seed=8, device="cpu"),
        progress=False)
    assert not torch.equal(m.lin.weight, states[0][1]["lin.weight"])


def test_early_stopping_restores_best_weights() -> None:
    """Validation data from another system (B negated): the val loss improves for a while, then
    worsens as the model fits the training system; training stops `patience` epochs after the
    best and the best epoch's weights come back."""
    train = linear_data()
    other = linear_data(8, seed=1)
    val = TrainData(other.x, -other.u)  # inputs flipped: other dynamics
    patience = 3
    snapshots: dict[int, dict[str, torch.Tensor]] = {}

    class Recorder:  # a dvclive-like logger that also snapshots the weights after every epoch
        def __init__(self) -> None:
            self.metrics: list[tuple[str, float]] = []
            self.step = 0

        def log_metric(self, name: str, value: float) -> None:
            self.metrics.append((name, value))

        def next_step(self) -> None:
            self.step += 1
            snapshots[self.step] = {k: v.clone() for k, v in model.state_dict().items()}

    model = make_model()
    rec = Recorder()
    res = fit(model, train, val, TrainConfig(epochs=200, lr=0.02, batch_size=64, patience=patience, device="cpu"),
              log=rec, progress=False, prefix="p/")
    hist = res.history["val_loss"]
    assert res.stopped_early and res.epochs_run == res.best_epoch + patience < 200
    assert res.best_val_loss == min(hist) == hist[res.best_epoch - 1]
    assert all(v >= res.best_val_loss for v in hist[res.best_epoch:])  # no improvement after the best
    best = snapshots[res.best_epoch]
    assert all(torch.equal(model.state_dict()[k], best[k]) for k in best)
    assert not torch.equal(snapshots[res.epochs_run]["lin.weight"], best["lin.weight"])
    assert rec.metrics[:3] == [("p/train_loss", res.history["train_loss"][0]), ("p/val_loss", hist[0]),
                               ("p/lr", 0.02)]
    assert rec.step == res.epochs_run


def test_nan_in_training_data_names_epoch_and_batch() -> None:
    train = linear_data()
    x = train.x.copy()
    x[3, 5, 0] = np.nan
    model = make_model()
    before = model.lin.weight.detach().clone()
    with pytest.raises(TrainingError, match=r"fit: epoch 1, batch \d+/\d+: the batch has a non-finite value"):
        fit(model, TrainData(x, train.u), linear_data(8, seed=1), TrainConfig(epochs=3, batch_size=32, device="cpu"),
            progress=False)
    assert torch.isfinite(model.lin.weight).all()
    assert torch.equal(model.lin.weight, before)  # best = initial weights, restored


def test_nan_in_validation_data_raises_before_training() -> None:
    val = linear_data(8, seed=1)
    u = val.u.copy()
    u[0, 0, 0] = np.inf
    with pytest.raises(TrainingError, match="validation data has a non-finite value .* before epoch 1"):
        fit(make_model(), linear_data(), TrainData(val.x, u), TrainConfig(epochs=1, device="cpu"), progress=False)


def test_diverging_loss_raises_naming_the_epoch() -> None:
    model = make_model()
    with pytest.raises(TrainingError, match=r"fit: epoch \d+(: the validation loss diverged|, batch \d+/\d+: the "
                                            r"training loss is)"):
        fit(model, linear_data(), linear_data(8, seed=1),
            TrainConfig(epochs=50, lr=1e4, batch_size=16, loss="multi_step", horizon=30, device="cpu",
                        divergence_factor=1e3, patience=50), progress=False)
    assert all(torch.isfinite(p).all() for p in model.parameters())


def test_pretrain_then_finetune_with_dvclive(tmp_path) -> None:
    dvclive = pytest.importorskip("dvclive")
    model = make_model()
    gen_train, gen_val = linear_data(seed=0), linear_data(8, seed=1)
    rig_train, rig_val = linear_data(8, seed=2), linear_data(4, seed=3)
    with dvclive.Live(str(tmp_path / "live"), save_dvc_exp=False, report=None, dvcyaml=None) as live:
        res = pretrain_then_finetune(model, gen_train, gen_val, rig_train, rig_val,
                                     TrainConfig(epochs=4, lr=0.02, batch_size=64, device="cpu"),
                                     TrainConfig(epochs=2, lr=0.002, batch_size=64, device="cpu"), log=live,
                                     progress=False)
    assert res.pretrain.epochs_run == 4 and res.finetune.epochs_run == 2
    assert res.finetune.initial_val_loss < res.pretrain.initial_val_loss  # fine-tuning starts pretrained
    files = {p.relative_to(tmp_path / "live").as_posix() for p in (tmp_path / "live").rglob("*.tsv")}
    assert {"plots/metrics/pretrain/val_loss.tsv", "plots/metrics/finetune/train_loss.tsv"} <= files


# --- population ----------------------------------------------------------------------------

def _pop_data(n: int = 200, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, 3, generator=g, dtype=torch.float64)
    y = torch.stack([torch.sin(x[:, 0]) + x[:, 1] * x[:, 2], torch.cos(x[:, 1])], 1)
    return x, y


def test_population_forward_equals_extracted_models() -> None:
    pop = Population(3, [[4, 6], [2, 5], [6, 1]], 2, "tanh", dtype=torch.float64)
    x, _ = _pop_data(20)
    out = pop.forward(x)  # (3, 20, 2), shared input
    per_model = pop.forward(x.expand(3, -1, -1))  # the same through the per-model path
    for i in range(3):
        assert torch.allclose(out[i], pop.extract(i)(x), atol=1e-12, rtol=0)
        assert torch.allclose(per_model[i], out[i], atol=1e-12, rtol=0)
    with pytest.raises(ConfigError, match="same number"):
        Population(3, [[4], [4, 4]], 2)


@pytest.mark.parametrize("activation,hidden", [("sigmoid", [[5], [12], [8], [1]]),
                                               ("tanh", [[6, 3], [4, 4], [2, 1], [6, 2]]),
                                               ("sigmoid", [[5, 4, 3], [3, 3, 3]])])
def test_population_equals_one_by_one(activation, hidden) -> None:
    """Batched training == each extracted model trained alone with the plain PyTorch loop
    (nn.Sequential + torch.optim.Adam) on the same data order, its own lr, to 1e-6 in float64
    (measured ~1e-16); padded entries stay exactly 0."""
    n = len(hidden)
    lrs = [0.01, 0.003, 0.03, 0.02][:n]
    pop = Population(3, hidden, 2, activation, seeds=list(range(1, n + 1)), lr=lrs, dtype=torch.float64)
    singles = [pop.extract(i) for i in range(n)]
    x, y = _pop_data(210)  # 210 = 6 full batches of 32 + one of 18
    hist = fit_population(pop, x, y, epochs=3, batch_size=32, seed=7)
    for i, net in enumerate(singles):
        ref = fit_single(net, x, y, epochs=3, lr=lrs[i], batch_size=32, seed=7)
        for a, b in zip(pop.extract(i).parameters(), net.parameters()):
            assert torch.allclose(a, b, atol=1e-6, rtol=0)
        assert [h[i] for h in hist] == pytest.approx(ref, abs=1e-9)
    if pop.mask is not None:
        assert float(pop.flat[pop.mask == 0].abs().max()) == 0.0  # padded weights never moved


def test_population_select_continues_exactly() -> None:
    """Dropping models (successive halving) keeps the survivors' weights and Adam moments: 2
    epochs, select, 2 more == 4 epochs for those models; the padding shrinks to the survivors."""
    x, y = _pop_data(96)
    hidden = [[9], [4], [6]]
    a = Population(3, hidden, 2, "sigmoid", seeds=[1, 2, 3], lr=0.01, dtype=torch.float64)
    b = Population(3, hidden, 2, "sigmoid", seeds=[1, 2, 3], lr=0.01, dtype=torch.float64)
    from pipeline.training.population import batch_orders, with_ones
    xa = with_ones(x)
    ga, gb = batch_orders(5), batch_orders(5)
    for e in range(4):
        a.fit_epoch(xa, y, torch.randperm(96, generator=ga), 32, e + 1)
    for e in range(4):
        if e == 2:
            b.select([2, 1])
            assert b.pad == [6] and b.widths == [(6,), (4,)]
        b.fit_epoch(xa, y, torch.randperm(96, generator=gb), 32, e + 1)
    for j, i in enumerate([2, 1]):
        for p, q in zip(a.extract(i).parameters(), b.extract(j).parameters()):
            assert torch.allclose(p, q, atol=1e-12, rtol=0)


def test_population_per_model_lr_honoured() -> None:
    """Same init; lr 0 leaves a model untouched, and the first Adam step moves each weight by
    about lr (Adam's first step is lr * sign(g))."""
    pop = Population(3, [[4]] * 3, 2, seeds=[0, 0, 0], lr=[0.0, 1e-3, 1e-2], dtype=torch.float64)
    w0 = pop.params[0].clone()
    x, y = _pop_data(32)
    fit_population(pop, x, y, epochs=1, batch_size=32, seed=5)
    step = (pop.params[0] - w0).abs().amax(dim=(1, 2))
    assert step[0] == 0
    assert step[1] == pytest.approx(1e-3, rel=1e-3) and step[2] == pytest.approx(1e-2, rel=1e-3)


def test_population_rejects_bad_lr_and_nan() -> None:
    with pytest.raises(ConfigError, match="lr: expected one float >= 0 or 2 of them"):
        Population(3, [[4], [4]], 2, lr=[0.1, 0.1, 0.1])
    pop = Population(3, [[4], [4]], 2, dtype=torch.float64)
    x, y = _pop_data(16)
    x[0, 0] = math.nan
    with pytest.raises(TrainingError, match="non-finite value"):
        fit_population(pop, x, y, epochs=1)
    x, y = _pop_data(16)
    big = Population(3, [[4], [4]], 2, lr=[1e30, 1e-3])  # float32: model 0's squared error overflows
    with pytest.raises(TrainingError, match=r"population: epoch 1: non-finite training loss for model\(s\) \[0\]"):
        fit_population(big, x, y, epochs=5, batch_size=4)


def test_docs_example_runs() -> None:
    """The python example in docs/training.md runs as written."""
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "docs" / "training.md").read_text()
    code = text.split("```python\n", 1)[1].split("```", 1)[0]
    exec(compile(code, "docs/training.md", "exec"), {})


def test_parameter_prior_pulls_gains_towards_their_start():
    """Seed 002 eq. 9: with a tight prior the physics gains stay at theta_p; without it they move."""
    import torch

    from pipeline.training.data import TrainData
    from pipeline.training.engine import TrainConfig, fit
    from pipeline.training.losses import parameter_prior

    assert float(parameter_prior(torch.tensor([1.0, 3.0]), torch.tensor([1.0, 1.0]), 2.0)) == 0.5  # 1/2 (2/2)^2

    class Scaled(torch.nn.Module):  # x(k+1) = g * x(k) + u(k): a one-gain "physics" model
        def __init__(self):
            super().__init__()
            self.gains = torch.nn.Parameter(torch.ones(1, dtype=torch.float64))

        def step(self, x, u):
            return self.gains * x + u

        def simulate(self, x0, u_seq):
            return unroll(self.step, x0, u_seq)

    rng = np.random.default_rng(0)
    u = rng.normal(size=(20, 30, 1))
    x = np.zeros((20, 30, 1))
    for k in range(29):
        x[:, k + 1] = 0.5 * x[:, k] + u[:, k]  # the data say g = 0.5
    data = TrainData(x, u, ("x",), ("u",), 0.1)
    cfg = dict(epochs=30, lr=0.05, batch_size=64, patience=30, seed=0, device="cpu")
    free, tight = Scaled().double(), Scaled().double()
    fit(free, data, data, TrainConfig(**cfg), progress=False)
    fit(tight, data, data, TrainConfig(**cfg, prior_std=1e-4), progress=False)
    assert abs(float(free.gains.detach()) - 0.5) < 0.05
    assert abs(float(tight.gains.detach()) - 1.0) < 0.05
    with pytest.raises(ConfigError, match="prior_std: the model .* has no physics `gains`"):
        fit(torch.nn.Linear(1, 1), data, data, TrainConfig(**cfg, prior_std=1.0), progress=False)


def test_lock_mask_from_a_dataset_and_in_the_loss() -> None:
    """A flagged (locked) axis masks its angle and velocity; masked elements count as zero error."""
    import polars as pl

    from pipeline.datasets.dataset import Dataset
    n = 12
    f = pl.DataFrame({"run": ["a"] * n, "k": range(n), "t": [0.05 * k for k in range(n)], "u": [0.0] * n,
                      "x_a": [float(k) for k in range(n)], "x_b": [1.0] * n,
                      "a_locked": [k >= 6 for k in range(n)]})
    td = TrainData.from_dataset(Dataset.from_frame(f, 0.05), ["x_a", "x_b"], ["u"], length=4,
                                locks={"a_locked": ("x_a",), "nope_locked": ("x_b",)})
    assert td.mask.shape == (3, 4, 2)
    np.testing.assert_array_equal(td.mask[:, :, 0], [[1, 1, 1, 1], [1, 1, 0, 0], [0, 0, 0, 0]])
    assert (td.mask[:, :, 1] == 1).all()
    np.testing.assert_array_equal(td.pair_mask()[:, 0].numpy(), [1, 1, 1, 1, 0, 0, 0, 0, 0])
    pred, target = torch.zeros(2, 2), torch.tensor([[1.0, 2.0], [3.0, 4.0]])
    assert float(weighted_mse(pred, target, mask=torch.tensor([[1.0, 0.0], [0.0, 1.0]]))) == pytest.approx((1 + 16) / 4)


def test_population_with_a_mask_equals_one_by_one() -> None:
    x, y = _pop_data(96)
    mask = (torch.rand(96, 2, generator=torch.Generator().manual_seed(3)) > 0.3).double()
    pop = Population(3, [[5], [7]], 2, "tanh", seeds=[1, 2], lr=0.01, dtype=torch.float64)
    singles = [pop.extract(i) for i in range(2)]
    fit_population(pop, x, y, epochs=2, batch_size=32, seed=4, mask=mask)
    for i, net in enumerate(singles):
        fit_single(net, x, y, epochs=2, lr=0.01, batch_size=32, seed=4, mask=mask)
        for a, b in zip(pop.extract(i).parameters(), net.parameters()):
            assert torch.allclose(a, b, atol=1e-6, rtol=0)

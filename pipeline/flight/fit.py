"""Train seed 001's networks (Narendra ``narx``, Memory Neuron ``mnn``) on flight records and score them.

Contract
--------
A *record* is ``(u (N, nu), y (N, ny))`` on one sampling grid, physical units. Every record is
predicted from sample ``k0`` on (:func:`start_index`: the Narendra model's delay lines need
``y(k0-n_y_past+1 .. k0)`` and ``u(k0-n_u_past .. k0-1)``); the Memory Neuron Network starts from
rest at ``y(k0), u(k0)`` (:meth:`~pipeline.models.mnn.MNNModel.initial_state`), so both families are
scored on exactly the same samples ``y(k0+1 .. N-1)``.

- :func:`build_network`: a fresh :class:`~pipeline.models.narx.NARXModel` or
  :class:`~pipeline.models.mnn.MNNModel` whose normalisers map the training data's range onto
  ``[-0.8, 0.8]`` (seed 001, section 3.1: "normalized between +-0.8").
- :func:`fit_network`: full-batch training, one gradient step per epoch (an epoch is one pass over
  every training record, seed 001 Table 1), Adam starting at the seed's learning rate (with
  ``lr_final``, decaying to it by a cosine over the epochs; else constant), gradient norm
  clipped; with ``weight_decay`` > 0, AdamW's decoupled decay of every parameter (each step
  multiplies the parameters by ``1 - lr * weight_decay``), a regulariser against fitting the few
  training records too closely. ``mode="simulation"`` (default) minimises the free-run
  (parallel-model) error, the gradient taken through the whole record (back-propagation through time,
  written out by hand in :mod:`pipeline.flight.bptt`; autograd through ``step`` for a model it does
  not support);
  ``mode="series_parallel"`` the one-step error with the measured outputs fed back (the seed's
  training configuration). With ``horizon`` (simulation mode only) the free-run error is taken over
  windows of the training records instead of the whole records (:func:`horizon_windows`: ``horizon``
  predictions from each window's measured past, a window starting every ``horizon_stride`` samples):
  between the one-step error (``horizon`` 1) and the whole record's free run, and more initial
  states than the records' starts (docs/flight.md). The restart kept, and the error reported, are the
  whole records' free run's either way. The loss is the mean squared error in the normalised units.
  ``start="linear"`` (Narendra networks) starts every restart from the linear model of the network's
  regressors fitted on the ``start_horizon``-step error (:func:`pipeline.flight.linear.linear_start`)
  instead of the seeded weights alone. With ``val`` records the weights with the lowest free-run
  validation error are kept (checked on the initial weights, then every ``val_every`` epochs: early
  stopping, the start included); without, the weights after the last epoch: no test record is
  ever seen. Seeded: the same call gives the same weights (the linear start: to scipy's
  Levenberg-Marquardt's last digits, :mod:`pipeline.flight.linear`). A non-finite loss stops training
  with the best (or initial) weights and ``diverged`` set. With ``restarts`` > 1 the network is
  trained that many times, from the initial weights of seeds :func:`restart_seed` (``seed``,
  ``seed + 1000``, ...), and the restart with the lowest validation error is kept — without
  validation records the lowest free-run error on the training records (a multi-start against
  the poor local minima of back-propagation through time). The restarts train together, one loop
  over the epochs (the hand-written gradient computes them in one recurrence), each exactly as it
  would alone; ``seconds`` is the wall time of them all, each restart's record an equal share.
- :func:`predict`: free-run (``"simulation"``) or one-step (``"one_step"``) predictions of
  ``y(k0+1 ..)`` per record; :func:`scores`: per output channel, pooled over the records, the
  RMSE, the normalised RMSE ``RMSE / std(y)`` and the fit percentage
  ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` (the seed's error measure is undefined, so these
  are what rigtwin reports).
- :func:`weight_count`: connection weights without biases by docs/models.md's convention (260
  for the seed's 11-20-2 Narendra network; 117 for its 3-10-2 MNN: connection weights plus memory
  coefficients).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
import torch
from torch import Tensor

from pipeline.errors import RigtwinError
from pipeline.flight import bptt
from pipeline.models.base import DynamicalModel
from pipeline.models.mnn import MNNModel
from pipeline.models.narx import NARXModel

if TYPE_CHECKING:                                   # pipeline.flight.linear imports this module
    from pipeline.flight.linear import LinearStart

__all__ = ["FlightFitError", "FitSettings", "FitResult", "FAMILIES", "narx_lags", "start_index", "build_network",
           "fit_network", "horizon_windows", "restart_seed", "predict", "score_predictions", "scores", "weight_count",
           "Record", "NORM_RANGE"]

_log = logging.getLogger(__name__)

#: ``(u (N, nu), y (N, ny))``.
Record = tuple[np.ndarray, np.ndarray]
#: The networks' families (seed 001, section 2).
FAMILIES = ("narx", "mnn")
#: The normalised range of the training data (seed 001, section 3.1).
NORM_RANGE = 0.8
#: Restart ``j`` of seed ``s`` starts from the initial weights of seed ``s + RESTART_SEED_STRIDE * j``.
RESTART_SEED_STRIDE = 1000
#: Seconds between two progress lines.
PROGRESS_EVERY_S = 10.0


class FlightFitError(RigtwinError, ValueError):
    """Records or settings the flight networks cannot be trained on."""


@dataclass(frozen=True)
class FitSettings:
    """How :func:`fit_network` trains (module docstring)."""

    epochs: int = 1000
    lr: float = 0.01
    mode: Literal["simulation", "series_parallel"] = "simulation"
    grad_clip: float = 10.0
    val_every: int = 10
    seed: int = 0
    threads: int = 1
    lr_final: float | None = None      # cosine decay from lr to lr_final over the epochs; None: constant (the seed's)
    restarts: int = 1                  # trainings from independent initial weights; the best is kept
    weight_decay: float = 0.0          # decoupled weight decay (AdamW) on every parameter; 0: Adam (the seed's)
    horizon: int | None = None         # free-run windows of this many predictions (simulation mode); None: whole records
    horizon_stride: int = 1            # samples between two windows' starts
    start: Literal["random", "linear"] = "random"   # initial weights: seeded random, or the linear start (Narendra)
    start_horizon: int | None = 10     # the linear start's fit: the error this many steps ahead; None: one step

    def __post_init__(self) -> None:
        if self.lr_final is not None and (isinstance(self.lr_final, bool) or not isinstance(self.lr_final, (int, float))
                                          or not (math.isfinite(self.lr_final) and 0 < self.lr_final <= self.lr)):
            raise FlightFitError(f"FitSettings.lr_final: expected None or a number in (0, lr = {self.lr}], "
                                 f"got {self.lr_final!r}")
        for name, low in (("epochs", 1), ("val_every", 1), ("seed", 0), ("threads", 1), ("restarts", 1),
                          ("horizon_stride", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise FlightFitError(f"FitSettings.{name}: expected an integer >= {low}, got {v!r}")
        if isinstance(self.weight_decay, bool) or not isinstance(self.weight_decay, (int, float)) or not (
                math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise FlightFitError(f"FitSettings.weight_decay: expected a finite number >= 0, got {self.weight_decay!r}")
        for name in ("lr", "grad_clip"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise FlightFitError(f"FitSettings.{name}: expected a finite number > 0, got {v!r}")
        if self.start not in ("random", "linear"):
            raise FlightFitError(f"FitSettings.start: expected 'random' or 'linear', got {self.start!r}")
        if self.start_horizon is not None and (isinstance(self.start_horizon, bool) or not isinstance(
                self.start_horizon, int) or self.start_horizon < 1):
            raise FlightFitError(f"FitSettings.start_horizon: expected None or an integer >= 1, got "
                                 f"{self.start_horizon!r}")
        if self.mode not in ("simulation", "series_parallel"):
            raise FlightFitError(f"FitSettings.mode: expected 'simulation' or 'series_parallel', got {self.mode!r}")
        if self.horizon is not None:
            if isinstance(self.horizon, bool) or not isinstance(self.horizon, int) or self.horizon < 1:
                raise FlightFitError(f"FitSettings.horizon: expected None or an integer >= 1, got {self.horizon!r}")
            if self.mode != "simulation":
                raise FlightFitError(f"FitSettings.horizon: expected None with mode {self.mode!r} (a horizon is a "
                                     f"free run's), got {self.horizon!r}")


@dataclass
class FitResult:
    """What :func:`fit_network` did."""

    epochs: int
    seconds: float
    final_loss: float
    best_epoch: int
    best_val_nrmse: float | None = None
    diverged: bool = False
    history: list[dict[str, float | int | None]] = field(default_factory=list)
    restarts: list[dict[str, float | int | bool | None]] = field(default_factory=list)   # one entry per restart (> 1)
    chosen_restart: int = 0


def narx_lags(structure: dict) -> tuple[int, int]:
    """``(n_u_past, n_y_past)`` of a Narendra ``structure``, :class:`~pipeline.models.narx.NARXModel`'s
    defaults (2, 4: seed 001's) where it names none."""
    return int(structure.get("n_u_past", 2)), int(structure.get("n_y_past", 4))


def start_index(structures: Sequence[tuple[str, dict]]) -> int:
    """``k0``: the first predicted-from sample for every ``(family, structure)`` given (module docstring)."""
    k0 = 0
    for family, s in structures:
        if family == "narx":
            n_u, n_y = narx_lags(s)
            k0 = max(k0, n_y - 1, n_u)
    return k0


def horizon_windows(records: Sequence[Record], horizon: int, stride: int, k0: int) -> list[Record]:
    """The training windows of :func:`fit_network`'s ``horizon``: from each record, the spans
    ``[s, s + k0 + 1 + horizon)`` for ``s = 0, stride, 2 stride, ...`` that fit in it, each predicted from its
    own measured past (samples ``s .. s + k0``) for ``horizon`` steps; a record too short for one window is
    kept whole."""
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise FlightFitError(f"horizon_windows: horizon: expected an integer >= 1, got {horizon!r}")
    if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
        raise FlightFitError(f"horizon_windows: stride: expected an integer >= 1, got {stride!r}")
    span = k0 + 1 + horizon
    out: list[Record] = []
    for u, y in records:
        if len(u) <= span:
            out.append((u, y))
            continue
        out.extend((u[s:s + span], y[s:s + span]) for s in range(0, len(u) - span + 1, stride))
    return out


def _check_records(records: Sequence[Record], nu: int, ny: int, k0: int, what: str) -> None:
    if not records:
        raise FlightFitError(f"{what}: expected at least one record, got none")
    for i, (u, y) in enumerate(records):
        if u.ndim != 2 or y.ndim != 2 or u.shape[1] != nu or y.shape[1] != ny or len(u) != len(y):
            raise FlightFitError(f"{what}: record {i}: expected u (N, {nu}) and y (N, {ny}), got "
                                 f"{u.shape} and {y.shape}")
        if len(u) < k0 + 2:
            raise FlightFitError(f"{what}: record {i}: expected more than {k0 + 1} samples, got {len(u)}")
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
            raise FlightFitError(f"{what}: record {i}: expected finite samples, got NaN or inf")


def _range_norm(v: np.ndarray) -> tuple[list[float], list[float]]:
    lo, hi = v.min(axis=0), v.max(axis=0)
    span = np.where(hi - lo > 1e-12, hi - lo, 1.0)
    return ((hi + lo) / 2).tolist(), (span / (2 * NORM_RANGE)).tolist()


def build_network(family: str, structure: dict, names: dict, ts: float, train: Sequence[Record]) -> DynamicalModel:
    """A fresh network of ``family`` normalised on ``train`` (module docstring)."""
    if family not in FAMILIES:
        raise FlightFitError(f"family: expected one of {list(FAMILIES)}, got {family!r}")
    nu, ny = len(names["inputs"]), len(names["outputs"])
    _check_records(train, nu, ny, 0, "training records")
    u = np.concatenate([r[0] for r in train])
    y = np.concatenate([r[1] for r in train])
    (mu, su), (my, sy) = _range_norm(u), _range_norm(y)
    norm = {"inputs": {"mean": mu, "std": su}, "outputs": {"mean": my, "std": sy}}
    cls = NARXModel if family == "narx" else MNNModel
    return cls(ts=ts, names={"inputs": list(names["inputs"]), "outputs": list(names["outputs"])},
               normalisation=norm, **structure)


def weight_count(model: DynamicalModel) -> int:
    """The seed's weight count (module docstring)."""
    counts = model.parameter_counts()
    return int(counts.get("weights_seed_convention", counts["connection_weights"]))


def _tensors(records: Sequence[Record]) -> list[tuple[Tensor, Tensor]]:
    """Records grouped into equal-length batches ``(u (B, N, nu), y (B, N, ny))``, float64."""
    groups: dict[int, list[Record]] = {}
    for u, y in records:
        groups.setdefault(len(u), []).append((u, y))
    return [(torch.as_tensor(np.stack([r[0] for r in g]), dtype=torch.float64),
             torch.as_tensor(np.stack([r[1] for r in g]), dtype=torch.float64)) for _, g in sorted(groups.items())]


def _initial(model: DynamicalModel, u: Tensor, y: Tensor, k: int) -> Tensor:
    if isinstance(model, NARXModel):
        return model.delay_state(y[:, : k + 1], u[:, :k]) if model.n_u_past else model.delay_state(
            y[:, : k + 1], u[:, :0])
    return model.initial_state(y[:, k], u[:, k])


def _run(model: DynamicalModel, u: Tensor, y: Tensor, k0: int, teacher: bool) -> Tensor:
    """Predictions of ``y(k0+1 .. N-1)`` (B, N-k0-1, ny): free run, or with the measured outputs fed back."""
    ny = len(model.output_names)
    if teacher and isinstance(model, NARXModel):
        # series-parallel Narendra: every prediction from measured delay lines -> one batched net call
        B, N = u.shape[0], u.shape[1]
        xs = torch.stack([_initial(model, u, y, k) for k in range(k0, N - 1)], dim=1)       # (B, M, nx)
        us = u[:, k0 : N - 1]
        M = xs.shape[1]
        nxt = model.step(xs.reshape(B * M, -1), us.reshape(B * M, -1))
        return model.observe(nxt).reshape(B, M, ny)
    x = _initial(model, u, y, k0)
    out = []
    for k in range(k0, u.shape[1] - 1):
        if teacher:
            x = torch.cat([y[:, k], x[:, ny:]], dim=1)       # MNN: the measured y(k) at the network input
        x = model.step(x, u[:, k])
        out.append(model.observe(x))
    return torch.stack(out, dim=1)


def _free_run(model: DynamicalModel, u: Tensor, y: Tensor, k0: int) -> Tensor:
    """The free run of ``y(k0+1 ..)`` (B, N-k0-1, ny) in the network's normalised units: the training
    path, :func:`pipeline.flight.bptt.free_run` (the same arithmetic as the family's ``step``, its loop
    compiled or in numpy; tests/test_flight_bptt.py), else ``step`` in a loop."""
    if bptt.supports(model):
        (un, yn), = bptt.normalised(model, [(u, y)])
        return torch.as_tensor(bptt.free_run(model, un, yn, k0), dtype=u.dtype)
    return model.norm_outputs(_run(model, u, y, k0, False))


def _loss(model: DynamicalModel, batches: list[tuple[Tensor, Tensor]], k0: int, teacher: bool) -> Tensor:
    total, count = None, 0
    for u, y in batches:
        pred = model.norm_outputs(_run(model, u, y, k0, teacher))
        err = pred - model.norm_outputs(y[:, k0 + 1 :])
        s = (err**2).sum()
        total = s if total is None else total + s
        count += err.numel()
    return total / count


@dataclass
class _Member:
    """One training of :func:`_fit_members`: its network, optimiser and what it keeps."""

    model: DynamicalModel
    opt: torch.optim.Optimizer
    sched: torch.optim.lr_scheduler.LRScheduler | None
    best_state: dict[str, Tensor]
    prev_state: dict[str, Tensor]
    best_epoch: int = 0
    best_val: float = math.inf
    loss: float = math.nan
    epochs: int = 0
    diverged: bool = False
    history: list[dict[str, float | int | None]] = field(default_factory=list)

    def check(self, epoch: int, loss: float | None, val: Sequence[Record] | None, k0: int) -> None:
        """One history entry for ``epoch``; with ``val`` records its validation error, and these weights
        kept where that error is the lowest yet."""
        entry: dict[str, float | int | None] = {"epoch": epoch, "loss": loss}
        if val:
            v = float(np.mean(scores(self.model, val, k0)["nrmse"]))
            entry["val_nrmse"] = v
            if math.isfinite(v) and v < self.best_val:
                self.best_val, self.best_epoch, self.best_state = v, epoch, _copy_state(self.model)
        self.history.append(entry)


def _member(model: DynamicalModel, s: FitSettings, seed: int, start: LinearStart | None) -> _Member:
    torch.manual_seed(seed)
    net = type(model).from_config(model.config()).double()     # seeded initial weights, same normalisation
    if start is not None:                                        # the linear start over the seeded weights
        start.apply(net)
    opt = (torch.optim.AdamW(net.parameters(), lr=s.lr, weight_decay=s.weight_decay) if s.weight_decay > 0
           else torch.optim.Adam(net.parameters(), lr=s.lr))
    sched = (None if s.lr_final is None else
             torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=s.epochs, eta_min=s.lr_final))
    state = _copy_state(net)
    return _Member(net, opt, sched, state, state)


def _fit_members(model: DynamicalModel, batches: list[tuple[Tensor, Tensor]], s: FitSettings, seeds: Sequence[int],
                 k0: int, val: Sequence[Record] | None, label: str,
                 start: LinearStart | None = None) -> list[_Member]:
    """One training per seed, from that seed's initial weights (with ``start`` written over them), all
    in one loop over the epochs (the hand-written gradient computes them together:
    :func:`pipeline.flight.bptt.backward_members`); each member ends with the weights it keeps."""
    teacher = s.mode == "series_parallel"
    members = [_member(model, s, seed, start) for seed in seeds]
    if val:                      # the initial weights are the first candidate of the validation check
        for m in members:
            m.check(0, None, val, k0)
    # the free run's gradient by the hand-written back-propagation through time (pipeline.flight.bptt),
    # else by autograd, one member after the other
    fast = not teacher and bptt.supports(model)
    normed = bptt.normalised(members[0].model, batches) if fast else []
    active = list(members)
    t0 = last = time.monotonic()
    for epoch in range(1, s.epochs + 1):
        if not active:
            break
        for m in active:
            m.model.train()
            m.opt.zero_grad(set_to_none=True)
        if fast:
            losses: list = bptt.backward_members([m.model for m in active], normed, k0)
        else:
            losses = [_loss(m.model, batches, k0, teacher) for m in active]
        still = []
        for m, loss in zip(active, losses):
            loss_v = loss if fast else float(loss.detach())
            m.epochs = epoch
            if not math.isfinite(loss_v):
                m.diverged = True
                if not val:                # the weights before the step that broke the loss
                    m.best_state, m.best_epoch = m.prev_state, epoch - 1
                _log.warning("%s: non-finite loss at epoch %d; keeping the weights of epoch %d", label, epoch,
                             m.best_epoch)
                continue
            if not val:
                m.prev_state = _copy_state(m.model)
            if not fast:
                loss.backward()
            torch.nn.utils.clip_grad_norm_(m.model.parameters(), s.grad_clip)
            m.opt.step()
            if m.sched is not None:
                m.sched.step()
            m.loss = loss_v
            if not val:
                m.best_epoch = epoch
            if epoch % s.val_every == 0 or epoch == s.epochs:
                m.check(epoch, loss_v, val, k0)
            still.append(m)
        active = still
        now = time.monotonic()
        if now - last >= PROGRESS_EVERY_S and active:
            _log.info("%s: epoch %d/%d, loss %s, ETA %.0f s", label, epoch, s.epochs,
                      " ".join(f"{m.loss:.4g}" for m in active), (now - t0) / epoch * (s.epochs - epoch))
            last = now
    for m in members:
        if val or m.diverged:
            m.model.load_state_dict(m.best_state)
        m.model.eval()
    return members


def _copy_state(model: DynamicalModel) -> dict[str, Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def restart_seed(seed: int, restart: int) -> int:
    """The initial weights' seed of restart ``restart`` of ``seed`` (restart 0 is ``seed`` itself)."""
    return seed + RESTART_SEED_STRIDE * restart


def fit_network(model: DynamicalModel, train: Sequence[Record], settings: FitSettings, *, k0: int,
                val: Sequence[Record] | None = None, label: str = "") -> FitResult:
    """Train ``model`` in place (module docstring); ``model`` comes from :func:`build_network`."""
    s = settings
    label = label or model.family
    nu, ny = model.nu, len(model.output_names)
    _check_records(train, nu, ny, k0, f"{label}: training records")
    if val:
        _check_records(val, nu, ny, k0, f"{label}: validation records")
    old_threads = torch.get_num_threads()
    torch.set_num_threads(s.threads)
    try:
        # the loss's records: the whole training records, or their windows of ``horizon`` predictions; the
        # restart kept is still chosen on the whole records' free run (below), the error the networks are judged by
        batches = _tensors(train if s.horizon is None else horizon_windows(train, s.horizon, s.horizon_stride, k0))
        seeds = [restart_seed(s.seed, j) for j in range(s.restarts)]
        start, t_start = None, time.monotonic()
        if s.start == "linear":                      # one linear model, written into every restart's weights
            from pipeline.flight.linear import linear_start     # (linear imports this module)
            start = linear_start(model, train, k0, s.start_horizon)
        members = _fit_members(model, batches, s, seeds, k0, val, label, start)
        seconds = time.monotonic() - t_start         # all of it: the linear fit, the initial weights, the epochs
        share = seconds / len(members)               # the restarts train together: each an equal share
        tried: list[dict[str, float | int | bool | None]] = []
        crits = []
        for seed, m in zip(seeds, members):
            # what picks the restart: the validation error where there are validation records, else the
            # training records' free-run error (the data the seed's protocol has)
            crit = (m.best_val if val else float(np.mean(scores(m.model, train, k0)["nrmse"])))
            crit = crit if math.isfinite(crit) else math.inf
            crits.append(crit)
            tried.append({"seed": seed, "criterion": crit if math.isfinite(crit) else None,
                          "final_loss": m.loss if math.isfinite(m.loss) else None,
                          "diverged": m.diverged, "seconds": share})
        chosen = int(np.argmin(crits))               # the first of equal criteria
        m = members[chosen]
        model.double()
        model.load_state_dict(m.model.state_dict())
        model.eval()
        res = FitResult(m.epochs, seconds, m.loss, m.best_epoch,
                        m.best_val if val and math.isfinite(m.best_val) else None, m.diverged, m.history)
        if s.restarts > 1:
            res.restarts = tried
            res.chosen_restart = chosen
            _log.info("%s: restart %d of %d kept (%s %.4g)", label, chosen + 1, s.restarts,
                      "validation NRMSE" if val else "training free-run NRMSE", crits[chosen])
        return res
    finally:
        torch.set_num_threads(old_threads)


@torch.no_grad()
def predict(model: DynamicalModel, records: Sequence[Record], k0: int,
            kind: Literal["simulation", "one_step"] = "simulation") -> list[np.ndarray]:
    """``yhat(k0+1 .. N-1)`` (N-k0-1, ny) per record, in physical units (module docstring); the free run
    is :func:`_free_run`, the path training uses."""
    model.eval()
    dtype = next(model.parameters()).dtype
    out = []
    for u, y in records:
        ut = torch.as_tensor(u[None], dtype=dtype)
        yt = torch.as_tensor(y[None], dtype=dtype)
        pred = (_run(model, ut, yt, k0, True) if kind == "one_step"
                else model.norm_outputs.inverse(_free_run(model, ut, yt, k0)))
        out.append(pred[0].double().numpy())
    return out


def score_predictions(records: Sequence[Record], preds: Sequence[np.ndarray], k0: int) -> dict[str, list[float]]:
    """Per output channel over ``records`` pooled, of the predictions ``preds`` (:func:`predict`'s):
    ``rmse``, ``nrmse``, ``fit_percent`` (module docstring)."""
    y = np.concatenate([r[1][k0 + 1 :] for r in records])
    yhat = np.concatenate(preds)
    err = np.linalg.norm(y - yhat, axis=0)
    spread = np.linalg.norm(y - y.mean(axis=0), axis=0)
    rmse = err / math.sqrt(len(y))
    std = y.std(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        nrmse = np.where(std > 0, rmse / std, np.inf)
        fit = np.where(spread > 0, 100.0 * (1.0 - err / spread), -np.inf)
    return {"rmse": rmse.tolist(), "nrmse": nrmse.tolist(), "fit_percent": fit.tolist()}


def scores(model: DynamicalModel, records: Sequence[Record], k0: int,
           kind: Literal["simulation", "one_step"] = "simulation") -> dict[str, list[float]]:
    """:func:`score_predictions` of ``model``'s predictions of ``records``."""
    return score_predictions(records, predict(model, records, k0, kind), k0)

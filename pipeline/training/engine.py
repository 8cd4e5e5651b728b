"""Train one model with Adam: early stopping, fixed seeds, NaN guards, optional dvclive logging.

:func:`fit` trains a model that follows :class:`pipeline.training.losses.StepModel` (a
``torch.nn.Module`` with ``step`` and ``simulate``) on :class:`TrainData` with the loss named in
:class:`TrainConfig` and returns a :class:`FitResult`. The contract:

* **Seeds.** ``torch.manual_seed(seed)`` at the start, and the minibatch shuffles come from an own
  ``torch.Generator`` seeded with ``seed`` — the same call on the same device gives the same
  weights.
* **Early stopping.** After every epoch the validation loss is computed (the same loss as in
  training, weights included); after ``patience`` epochs without a new best the loop stops. The
  model is always left with the weights of the best epoch.
* **Guards.** A batch with a non-finite value, a non-finite loss, or a validation loss above
  ``divergence_factor`` times the initial one raises :class:`TrainingError` naming the epoch (and
  batch); a NaN model is never returned (the best weights are restored first).
* **Threads.** ``threads`` (if given) sets ``torch.set_num_threads`` for the call and restores it
  after (tiny models are fastest with 1 thread: docs/training.md).
* **Logging.** ``log`` may be a ``dvclive.Live`` (anything with ``log_metric`` and
  ``next_step``): per epoch ``<prefix>train_loss``, ``<prefix>val_loss``, ``<prefix>lr``.
  Diagnostics go to :mod:`logging`. Progress (``progress=True``) is for people: a rich bar on a
  terminal; without one, a line at most every :data:`PROGRESS_EVERY_S` seconds (and after the last
  epoch) on the ``pipeline.training.engine`` logger at INFO::

      pretrain/ multi_step: epoch 12/40, train 1.234e-03, val 4.567e-04, best 4.5e-04 (epoch 11), ETA <= 0:01:20

  The ETA is the epochs left at the mean epoch time so far: an upper bound, since early stopping
  may end the phase sooner.

:func:`pretrain_then_finetune` trains on generated data, then goes on from those weights on rig
data (the pretrain -> fine-tune sequence), logging under ``pretrain/`` and ``finetune/``.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import math
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import torch

from pipeline.errors import ConfigError
from pipeline.training.data import TrainData
from pipeline.training.errors import TrainingError
from pipeline.training.losses import inverse_variance_weights, multi_step_loss, one_step_loss, parameter_prior

__all__ = ["TrainConfig", "FitResult", "PretrainFinetuneResult", "fit", "pretrain_then_finetune", "resolve_device"]

_log = logging.getLogger(__name__)

#: Seconds between two progress lines when stderr is not a terminal.
PROGRESS_EVERY_S = 5.0

_LOSSES = ("one_step", "multi_step")
_SCHEDULES = ("none", "cosine", "plateau")
_DEVICES = ("auto", "cpu", "cuda")


@dataclass(frozen=True)
class TrainConfig:
    """How :func:`fit` trains. ``weights``: None (all 1), a tuple of one weight per state, or
    ``"inverse_variance"`` (1 / variance of each state in the training targets)."""

    epochs: int = 100
    lr: float = 1e-3
    batch_size: int = 256
    loss: Literal["one_step", "multi_step"] = "one_step"
    horizon: int = 10                       # steps of the multi-step loss
    weights: tuple[float, ...] | str | None = None
    patience: int = 5                       # epochs without a new best validation loss
    min_delta: float = 0.0                  # a new best must beat the old by more than this
    lr_schedule: Literal["none", "cosine", "plateau"] = "none"
    plateau_factor: float = 0.5             # lr_schedule "plateau": lr *= factor ...
    plateau_patience: int = 2               # ... after this many epochs without improvement
    grad_clip: float | None = None          # max gradient 2-norm; None: no clipping
    weight_decay: float = 0.0
    seed: int = 0
    device: Literal["auto", "cpu", "cuda"] = "auto"
    threads: int | None = None              # torch threads during the call; None: leave as is
    divergence_factor: float = 1e6          # val loss > factor * initial val loss: diverged
    #: seed 002 eq. 9: the physics parameters (a model's ``gains``, e.g. ``rnn_ff``) are pulled
    #: towards their values at the start of training (theta_p: the feedforward-only fit, or 1) with
    #: std ``prior_std`` (Sigma_theta = prior_std^2 I), added to the training loss only — early
    #: stopping and the reported losses stay pure data losses. None: no prior.
    prior_std: float | None = None

    def __post_init__(self) -> None:
        def need(ok: bool, name: str, expected: str) -> None:
            if not ok:
                raise ConfigError(f"train config: {name}: expected {expected}, got {getattr(self, name)!r}")
        need(isinstance(self.epochs, int) and self.epochs >= 1, "epochs", "an int >= 1")
        need(self.prior_std is None or (isinstance(self.prior_std, (int, float)) and self.prior_std > 0),
             "prior_std", "None or a number > 0")
        need(isinstance(self.lr, (int, float)) and self.lr > 0 and math.isfinite(self.lr), "lr", "a float > 0")
        need(isinstance(self.batch_size, int) and self.batch_size >= 1, "batch_size", "an int >= 1")
        need(self.loss in _LOSSES, "loss", f"one of {_LOSSES}")
        need(isinstance(self.horizon, int) and self.horizon >= 1, "horizon", "an int >= 1")
        need(isinstance(self.patience, int) and self.patience >= 1, "patience", "an int >= 1")
        need(self.min_delta >= 0, "min_delta", "a float >= 0")
        need(self.lr_schedule in _SCHEDULES, "lr_schedule", f"one of {_SCHEDULES}")
        need(0 < self.plateau_factor < 1, "plateau_factor", "a float in (0, 1)")
        need(isinstance(self.plateau_patience, int) and self.plateau_patience >= 0, "plateau_patience", "an int >= 0")
        need(self.grad_clip is None or self.grad_clip > 0, "grad_clip", "None or a float > 0")
        need(self.weight_decay >= 0, "weight_decay", "a float >= 0")
        need(isinstance(self.seed, int), "seed", "an int")
        need(self.device in _DEVICES, "device", f"one of {_DEVICES}")
        need(self.threads is None or (isinstance(self.threads, int) and self.threads >= 1), "threads",
             "None or an int >= 1")
        need(self.divergence_factor > 1, "divergence_factor", "a float > 1")
        if isinstance(self.weights, str):
            need(self.weights == "inverse_variance", "weights", "None, a tuple of floats or 'inverse_variance'")
        elif self.weights is not None:
            w = tuple(float(v) for v in self.weights)
            need(all(math.isfinite(v) and v >= 0 for v in w) and any(v > 0 for v in w), "weights",
                 "finite weights >= 0, not all 0")
            object.__setattr__(self, "weights", w)

    @classmethod
    def from_mapping(cls, params: Mapping[str, Any]) -> TrainConfig:
        """A config from a parameter mapping (e.g. a ``params.yaml`` section); unknown keys raise."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(params) - known)
        if unknown:
            raise ConfigError(f"train config: unknown key(s) {unknown}; known: {sorted(known)}")
        values = dict(params)
        if isinstance(values.get("weights"), list):
            values["weights"] = tuple(values["weights"])
        return cls(**values)


@dataclass(frozen=True)
class FitResult:
    """What :func:`fit` did. Epochs are 1-based; ``history`` lists hold one entry per epoch run."""

    best_val_loss: float
    best_epoch: int
    epochs_run: int
    stopped_early: bool
    initial_val_loss: float               # before the first update
    history: dict[str, list[float]] = field(default_factory=dict)  # train_loss, val_loss, lr, seconds
    device: str = "cpu"


@dataclass(frozen=True)
class PretrainFinetuneResult:
    """The two phases of :func:`pretrain_then_finetune`."""

    pretrain: FitResult
    finetune: FitResult


def resolve_device(device: str) -> torch.device:
    """``"auto"``: CUDA when available, else CPU; ``"cuda"`` without CUDA raises."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("train config: device: 'cuda' requested but torch sees no CUDA device")
    if device not in _DEVICES:
        raise ConfigError(f"train config: device: expected one of {_DEVICES}, got {device!r}")
    return torch.device(device)


def _tensors(data: TrainData, config: TrainConfig, dtype: torch.dtype, device: torch.device) -> tuple[torch.Tensor, ...]:
    if config.loss == "one_step":
        parts, mask = data.pairs(), data.pair_mask()
    else:
        parts, mask = data.horizon_windows(config.horizon), data.horizon_mask(config.horizon)
    parts = (*parts, mask) if mask is not None else parts
    return tuple(t.to(device=device, dtype=dtype) for t in parts)


def _loss(model: Any, config: TrainConfig, batch: tuple[torch.Tensor, ...], weights: torch.Tensor | None) -> torch.Tensor:
    fn = one_step_loss if config.loss == "one_step" else multi_step_loss
    return fn(model, *batch, weights=weights)


def _evaluate(model: Any, config: TrainConfig, tensors: tuple[torch.Tensor, ...], weights: torch.Tensor | None,
              chunk: int = 8192) -> float:
    """The loss over all of ``tensors`` (sample-weighted mean over chunks), no gradient."""
    n = tensors[0].shape[0]
    was_training = model.training
    model.eval()
    total = 0.0
    with torch.no_grad():
        for i in range(0, n, chunk):
            part = tuple(t[i:i + chunk] for t in tensors)
            total += float(_loss(model, config, part, weights)) * part[0].shape[0]
    model.train(was_training)
    return total / n


def _first_bad(t: torch.Tensor) -> int:
    """Index of the first sample (row) of ``t`` with a non-finite value."""
    return int(torch.nonzero(~torch.isfinite(t.reshape(t.shape[0], -1)).all(1))[0])


def _hms(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class _Lines:
    """Progress lines without a terminal: one at most every PROGRESS_EVERY_S s, and the last epoch."""

    def __init__(self, description: str, total: int) -> None:
        self.description, self.total = description, total
        self.start = self.last = time.monotonic()

    def epoch(self, epoch: int, train_loss: float, val_loss: float, best: float, best_epoch: int,
              last: bool) -> None:
        now = time.monotonic()
        if not last and now - self.last < PROGRESS_EVERY_S:
            return
        self.last = now
        eta = (now - self.start) / epoch * (self.total - epoch)
        _log.info("%s: epoch %d/%d, train %.3e, val %.3e, best %.3e (epoch %d), %s", self.description, epoch,
                  self.total, train_loss, val_loss, best, best_epoch, "done" if last else f"ETA <= {_hms(eta)}")


def _progress(enabled: bool, total: int, description: str) -> Any:
    if not (enabled and sys.stderr.isatty()):
        return None
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
    bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                   TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), TextColumn("{task.fields[losses]}"),
                   transient=True)
    bar.start()
    bar.add_task(description, total=total, losses="")
    return bar


def fit(model: torch.nn.Module, train: TrainData, val: TrainData, config: TrainConfig, *, log: Any = None,
        progress: bool = True, prefix: str = "") -> FitResult:
    """Train ``model`` in place on ``train`` with early stopping on ``val``; see the module docstring.

    ``model`` ends with the weights of its best validation epoch (on the chosen device).
    Raises :class:`TrainingError` on non-finite data, loss or divergence (naming epoch and batch),
    :class:`ConfigError` on bad configuration or mismatched data.
    """
    if not isinstance(config, TrainConfig):
        raise ConfigError(f"fit: config: expected a TrainConfig, got {type(config).__name__}")
    if (train.nx, train.nu) != (val.nx, val.nu):
        raise ConfigError(f"fit: train has (nx, nu) = ({train.nx}, {train.nu}), val has ({val.nx}, {val.nu})")
    old_threads = torch.get_num_threads()
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    try:
        return _fit(model, train, val, config, log, progress, prefix)
    finally:
        if config.threads is not None:
            torch.set_num_threads(old_threads)


def _fit(model: torch.nn.Module, train: TrainData, val: TrainData, config: TrainConfig, log: Any, progress: bool,
         prefix: str) -> FitResult:
    where = f"fit{' ' + prefix.rstrip('/') if prefix else ''}"
    device = resolve_device(config.device)
    torch.manual_seed(config.seed)
    model.to(device)
    params = [p for p in model.parameters() if p.requires_grad]
    if not params:
        raise ConfigError(f"{where}: the model has no trainable parameters")
    dtype = params[0].dtype
    tr = _tensors(train, config, dtype, device)
    va = _tensors(val, config, dtype, device)
    for t in va:
        if not torch.isfinite(t).all():
            raise TrainingError(f"{where}: the validation data has a non-finite value (sample {_first_bad(t)}); "
                                f"checked before epoch 1")
    weights: torch.Tensor | None = None
    if config.weights == "inverse_variance":
        weights = inverse_variance_weights(tr[2])  # the targets (a mask may follow)
    elif config.weights is not None:
        if len(config.weights) != train.nx:
            raise ConfigError(f"{where}: weights: expected {train.nx} (one per state), got {len(config.weights)}")
        weights = torch.tensor(config.weights, dtype=dtype, device=device)

    opt = torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay)
    sched: Any = None
    if config.lr_schedule == "cosine":
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=config.epochs)
    elif config.lr_schedule == "plateau":
        sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=config.plateau_factor,
                                                           patience=config.plateau_patience)
    gen = torch.Generator().manual_seed(config.seed)

    prior = None
    if config.prior_std is not None:
        gains = getattr(model, "gains", None)
        if not isinstance(gains, torch.nn.Parameter):
            raise ConfigError(f"{where}: prior_std: the model ({type(model).__name__}) has no physics `gains` to put a prior on")
        # theta_p: the gains at the start of training; the prior is counted once per pass over the
        # data (the data term is a per-sample mean, so it enters each batch as prior / n)
        prior = gains.detach().clone()
    initial = _evaluate(model, config, va, weights)
    if not math.isfinite(initial):
        raise TrainingError(f"{where}: the initial validation loss is {initial} before epoch 1")
    best, best_epoch = initial, 0
    best_state = copy.deepcopy(model.state_dict())
    history: dict[str, list[float]] = {"train_loss": [], "val_loss": [], "lr": [], "seconds": []}
    n = tr[0].shape[0]
    n_batches = math.ceil(n / config.batch_size)
    stale, epoch = 0, 0
    bar = _progress(progress, config.epochs, f"{prefix or 'fit'} {config.loss}")
    lines = _Lines(f"{prefix or 'fit'} {config.loss}", config.epochs) if progress and bar is None else None
    try:
        for epoch in range(1, config.epochs + 1):
            t0 = time.perf_counter()
            model.train()
            order = torch.randperm(n, generator=gen).to(device)  # own generator: fixed seeds
            total = 0.0
            for b in range(n_batches):
                idx = order[b * config.batch_size:(b + 1) * config.batch_size]
                batch = tuple(t[idx] for t in tr)
                for t in batch:
                    if not torch.isfinite(t).all():
                        model.load_state_dict(best_state)
                        raise TrainingError(f"{where}: epoch {epoch}, batch {b + 1}/{n_batches}: the batch has a "
                                            f"non-finite value (training sample {int(idx[_first_bad(t)])})")
                loss = _loss(model, config, batch, weights)
                if prior is not None:
                    loss = loss + parameter_prior(model.gains, prior, config.prior_std) / n
                if not torch.isfinite(loss):
                    model.load_state_dict(best_state)
                    raise TrainingError(f"{where}: epoch {epoch}, batch {b + 1}/{n_batches}: the training loss is "
                                        f"{float(loss)} (non-finite); the best weights (epoch {best_epoch}) are restored")
                opt.zero_grad(set_to_none=True)
                loss.backward()
                if config.grad_clip is not None:
                    torch.nn.utils.clip_grad_norm_(params, config.grad_clip)
                opt.step()
                total += float(loss.detach()) * idx.shape[0]
            train_loss = total / n
            val_loss = _evaluate(model, config, va, weights)
            lr_now = opt.param_groups[0]["lr"]
            if not math.isfinite(val_loss) or val_loss > config.divergence_factor * initial:
                model.load_state_dict(best_state)
                raise TrainingError(f"{where}: epoch {epoch}: the validation loss diverged to {val_loss:.6g} "
                                    f"(initial {initial:.6g}, limit x{config.divergence_factor:g}); the best weights "
                                    f"(epoch {best_epoch}) are restored")
            history["train_loss"].append(train_loss)
            history["val_loss"].append(val_loss)
            history["lr"].append(lr_now)
            history["seconds"].append(time.perf_counter() - t0)
            if log is not None:
                log.log_metric(f"{prefix}train_loss", train_loss)
                log.log_metric(f"{prefix}val_loss", val_loss)
                log.log_metric(f"{prefix}lr", lr_now)
                log.next_step()
            _log.debug("%s: epoch %d train %.6g val %.6g lr %.3g", where, epoch, train_loss, val_loss, lr_now)
            if bar is not None:
                bar.update(bar.task_ids[0], advance=1, losses=f"train {train_loss:.4g} val {val_loss:.4g}")
            if val_loss < best - config.min_delta:
                best, best_epoch, stale = val_loss, epoch, 0
                best_state = copy.deepcopy(model.state_dict())
            else:
                stale += 1
            if sched is not None:
                sched.step(val_loss) if config.lr_schedule == "plateau" else sched.step()
            if lines is not None:
                lines.epoch(epoch, train_loss, val_loss, best, best_epoch,
                            last=stale >= config.patience or epoch == config.epochs)
            if stale >= config.patience:
                break
    finally:
        if bar is not None:
            bar.stop()
    model.load_state_dict(best_state)
    stopped = stale >= config.patience and epoch < config.epochs
    _log.info("%s: best val loss %.6g at epoch %d of %d run%s", where, best, best_epoch, epoch,
              " (stopped early)" if stopped else "")
    return FitResult(best, best_epoch, epoch, stopped, initial, history, str(device))


def pretrain_then_finetune(model: torch.nn.Module, gen_train: TrainData, gen_val: TrainData, rig_train: TrainData,
                           rig_val: TrainData, cfg_pre: TrainConfig, cfg_fine: TrainConfig, *, log: Any = None,
                           progress: bool = True) -> PretrainFinetuneResult:
    """Pretrain ``model`` on generated (simulated) data, then fine-tune the best pretrained weights
    on rig data; logs under ``pretrain/`` and ``finetune/``. ``model`` ends with the best
    fine-tuned weights."""
    pre = fit(model, gen_train, gen_val, cfg_pre, log=log, progress=progress, prefix="pretrain/")
    fine = fit(model, rig_train, rig_val, cfg_fine, log=log, progress=progress, prefix="finetune/")
    return PretrainFinetuneResult(pre, fine)

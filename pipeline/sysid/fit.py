"""Train an :class:`~pipeline.sysid.models.IOModel` on its simulation error, and score it the benchmark's way.

Contract
--------
:func:`fit` minimises the truncated multi-step **simulation** loss (the SUBNET criterion,
Beintema et al. 2023): windows of ``n_past + T`` samples drawn from the training records, the
model's initial state from the first ``n_past`` (encoder or delay lines), then ``T`` free-run
steps; loss = mean squared output error over those ``T`` steps, divided by the training output's
variance. A family with a closed-form start (``pnarx``'s least squares, :meth:`IOModel.initialise`,
with ``refine`` Levenberg-Marquardt iterations on the simulation error over the training records)
gets it first, and its validation RMSE is the best to beat. Adam with a fixed iteration count; every ``val_every`` iterations the model is
simulated over the **whole** validation record (carved from the training data by the caller, never
from a test set) and the weights with the lowest validation RMSE are kept (the model is left with
them). Fixed seeds (``torch.manual_seed`` and an own generator for the windows): the same call on
the same machine gives the same weights. A non-finite loss stops with the best weights so far and
:attr:`FitResult.diverged` set, never a NaN model. ``max_seconds`` (only for the equal-budget peer
comparison, benchmarks/sysid_peers.py) ends training at a wall-clock budget counted from the call
(the closed-form start included, as :attr:`FitResult.seconds` is), which makes the
result machine-dependent; the pipeline uses iteration counts. With a ``stability`` record (the
pipeline passes the whole training record), a candidate for the best weights must also simulate
that record freely with an RMSE below ``stability_factor`` times its output's spread: a model with
a slowly unstable mode can look fine over a short validation record and blow up over a test
record five times longer (seen on EMPS: 1.9e10 mm); such weights are never kept
(``stability_rmse`` in the history), the starting weights included. In the history a free run
that diverged has ``val_rmse`` (or ``stability_rmse``) ``None``. The check uses training data only, never a test set.

:func:`simulate_record` is the benchmark protocol (nonlinear_benchmarks' submission examples):
only ``u`` and the first ``n_init`` outputs are given; the prediction of ``y(n_init ..)`` is a free
run. :func:`score` is the RMSE over ``y(n_init ..)`` in the benchmark's reporting unit.
"""

from __future__ import annotations

import copy
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from pipeline.errors import RigtwinError
from pipeline.sysid.models import IOModel

__all__ = ["FitSettings", "FitResult", "SysidFitError", "fit", "simulate_record", "score", "PROGRESS_EVERY_S"]

_log = logging.getLogger(__name__)

#: Seconds between two progress lines.
PROGRESS_EVERY_S = 10.0


class SysidFitError(RigtwinError, ValueError):
    """Training data or settings that cannot be used (too short a record, a window the benchmark forbids)."""


@dataclass(frozen=True)
class FitSettings:
    """How :func:`fit` trains (see the module docstring)."""

    iterations: int = 2000
    batch_size: int = 256
    horizon: int = 50                  # T, free-run steps per window
    lr: float = 1e-3
    lr_final: float = 1e-4             # cosine decay from lr to lr_final over the iterations
    val_every: int = 100
    grad_clip: float = 10.0            # max gradient 2-norm
    stability_factor: float = 3.0      # a best candidate's free run over the stability record: RMSE < this x std(y)
    seed: int = 0
    threads: int = 1
    max_seconds: float | None = None   # wall-clock budget (peer comparison only)
    refine: int = 0                    # pnarx: Levenberg-Marquardt iterations on the simulation error after least squares

    def __post_init__(self) -> None:
        for name in ("iterations", "batch_size", "horizon", "val_every", "seed", "threads", "refine"):
            v = getattr(self, name)
            low = 0 if name in ("seed", "refine") else 1
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise SysidFitError(f"FitSettings.{name}: expected an integer >= {low}, got {v!r}")
        for name in ("lr", "lr_final", "grad_clip", "stability_factor"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not (math.isfinite(v) and v > 0):
                raise SysidFitError(f"FitSettings.{name}: expected a finite number > 0, got {v!r}")


@dataclass
class FitResult:
    """What :func:`fit` did: the best validation RMSE (loader units), when, and the history."""

    best_val_rmse: float
    best_iteration: int
    iterations: int
    seconds: float
    diverged: bool = False
    history: list[dict[str, float | None]] = field(default_factory=list)


def _finite(v: float) -> float | None:
    """``v``, or ``None`` (JSON null: the free run diverged) where it is not finite."""
    return v if math.isfinite(v) else None


def _tensor(a: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a, dtype=np.float32).reshape(-1, 1))


@torch.no_grad()
def simulate_record(model: IOModel, u: np.ndarray, y: np.ndarray, n_init: int) -> np.ndarray:
    """The free-run prediction of ``y[n_init:]`` from ``u`` and ``y[:n_init]`` (module docstring)."""
    n = model.n_past
    if n_init < n:
        raise SysidFitError(f"{model.family}: n_past {n} exceeds the record's initialisation window {n_init}: the "
                            f"benchmark gives only y[:{n_init}]")
    if len(u) != len(y) or len(u) <= n_init:
        raise SysidFitError(f"record: expected u and y of equal length > {n_init}, got {len(u)} and {len(y)}")
    ut, yt = _tensor(u)[None], _tensor(y[:n_init])[None]
    model.eval()
    x = model.initial_state(ut[:, n_init - n:n_init], yt[:, n_init - n:n_init])
    return model.simulate(x, ut[:, n_init:]).numpy()[0].astype(float)


def score(model: IOModel, u: np.ndarray, y: np.ndarray, n_init: int, scale: float = 1.0) -> float:
    """Simulation RMSE over ``y[n_init:]`` times ``scale`` (the benchmark's reporting unit)."""
    y_hat = simulate_record(model, u, y, n_init)
    return float(scale * np.sqrt(np.mean((np.asarray(y, float)[n_init:] - y_hat) ** 2)))


def fit(model: IOModel, train: list[tuple[np.ndarray, np.ndarray]], val: tuple[np.ndarray, np.ndarray],
        settings: FitSettings, *, label: str = "", stability: tuple[np.ndarray, np.ndarray] | None = None
        ) -> FitResult:
    """Train ``model`` in place on ``train`` (records ``(u, y)``), keep the best weights on ``val``;
    ``stability``: a long record (the whole training record) a candidate must simulate without
    diverging to become the best (module docstring)."""
    s = settings
    n, T = model.n_past, s.horizon
    L = n + T
    recs = [(_tensor(u), _tensor(y)) for u, y in train]
    counts = [max(0, len(u) - L + 1) for u, _ in recs]
    if sum(counts) == 0:
        raise SysidFitError(f"{label or model.family}: training records of {[len(u) for u, _ in recs]} samples are "
                            f"shorter than a window of n_past + horizon = {L}")
    if len(val[0]) <= n:
        raise SysidFitError(f"{label or model.family}: validation record of {len(val[0])} samples: expected more "
                            f"than n_past = {n}")
    u_all = torch.cat([u for u, _ in recs])
    y_all = torch.cat([y for _, y in recs])
    wins_u = torch.cat([u.unfold(0, L, 1) for (u, _), c in zip(recs, counts) if c])   # (W, 1, L)
    wins_y = torch.cat([y.unfold(0, L, 1) for (_, y), c in zip(recs, counts) if c])
    old_threads = torch.get_num_threads()
    torch.set_num_threads(s.threads)
    torch.manual_seed(s.seed)
    gen = torch.Generator().manual_seed(s.seed)
    t0 = time.monotonic()      # the budget and the seconds count the closed-form start (pnarx's refinement) too
    try:
        fresh = type(model)(ts=model.ts, n_past=n, **model.structure())   # seeded initial weights
        model.load_state_dict(fresh.state_dict())
        model.set_normalisation(u_all, y_all)
        model.initialise(recs, refine=s.refine)                            # a closed-form start, where the family has one
        var_y = float(model.norm_y.std[0]) ** 2
        opt = torch.optim.Adam(model.parameters(), lr=s.lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=s.iterations, eta_min=s.lr_final)
        best_state, best, best_it = copy.deepcopy(model.state_dict()), score(model, val[0], val[1], n), 0
        if not math.isfinite(best):
            best = math.inf
        history: list[dict[str, float | None]] = [{"iteration": 0, "train_loss": None, "val_rmse": _finite(best)}]

        def stable(entry: dict[str, float | None]) -> bool:
            """The free run over the stability record stays within the bound (its RMSE into ``entry``)."""
            r = score(model, stability[0], stability[1], n)
            entry["stability_rmse"] = _finite(r)
            return r < s.stability_factor * float(np.std(stability[1]))

        if math.isfinite(best) and stability is not None and not stable(history[0]):
            best = math.inf             # the start (pnarx: least squares) must pass the check too
        t_loop = last_line = time.monotonic()
        diverged = False
        it = 0
        running = 0.0
        for it in range(1, s.iterations + 1):
            model.train()
            idx = torch.randint(0, wins_u.shape[0], (s.batch_size,), generator=gen)
            wu, wy = wins_u[idx].transpose(1, 2), wins_y[idx].transpose(1, 2)        # (B, L, 1)
            x0 = model.initial_state(wu[:, :n], wy[:, :n])
            y_hat = model.simulate(x0, wu[:, n:])
            loss = torch.mean((y_hat - wy[:, n:]) ** 2) / var_y
            if not torch.isfinite(loss):
                diverged = True
                _log.warning("%s: non-finite loss at iteration %d; keeping the best weights (iteration %d)",
                             label or model.family, it, best_it)
                break
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), s.grad_clip)
            opt.step()
            sched.step()
            lv = float(loss.detach())
            running = lv if it == 1 else 0.95 * running + 0.05 * lv
            timed_out = s.max_seconds is not None and time.monotonic() - t0 > s.max_seconds
            if it % s.val_every == 0 or it == s.iterations or timed_out:
                v = score(model, val[0], val[1], n)
                entry: dict[str, float | None] = {"iteration": it, "train_loss": running, "val_rmse": _finite(v)}
                if math.isfinite(v) and v < best and stability is not None and not stable(entry):
                    v = math.inf            # diverges over the long record: not eligible as the best weights
                history.append(entry)
                if math.isfinite(v) and v < best:
                    best, best_it, best_state = v, it, copy.deepcopy(model.state_dict())
                now = time.monotonic()
                if now - last_line >= PROGRESS_EVERY_S or it == s.iterations:
                    eta = (now - t_loop) / it * (s.iterations - it)
                    _log.info("%s: iteration %d/%d, loss %.3e, val RMSE %.4g (best %.4g at %d), ETA %.0f s",
                              label or model.family, it, s.iterations, running, v, best, best_it, eta)
                    last_line = now
            if timed_out:
                break
        if not math.isfinite(best):
            check = (f" that also simulates the whole stability record within {s.stability_factor:g} x its std"
                     if stability is not None else "")
            raise SysidFitError(f"{label or model.family}: no weights with a finite validation RMSE{check} in {it} "
                                f"iterations (the free run diverges); try a smaller lr or horizon")
        model.load_state_dict(best_state)
        model.eval()
        return FitResult(best, best_it, it, time.monotonic() - t0, diverged, history)
    finally:
        torch.set_num_threads(old_threads)

"""The n-step-ahead recurrent predictor (seed 000, section 3.4) for any model, and its errors.

From each start ``k0`` (every ``stride`` samples of every contiguous piece of a dataset) the
predictor is initialised with the **reconstructed** state ``x(k0)`` (the ``x_*`` columns), runs
``n`` steps on the **measured** inputs ``u(k0 .. k0+n-1)`` feeding itself its own predictions,
and its outputs ``psi, phi`` at ``k0+1 .. k0+n`` are compared with the **measured** angles.
An axis that the data mark as mechanically locked over the whole window (``psi_locked`` /
``phi_locked``: the single-axis experiments) is held at its start angle with zero velocity after
every step by every predictor, as the lock holds the plant — no model knows the locks.
:class:`NStepWindows` cuts the windows (never across a run or a split: :meth:`Dataset.windows`);
each window also carries ``history`` samples before ``k0`` for models whose state is built from
the past (``narx``: delay lines) and the input applied just before ``k0`` (the rig's one-sample
input delay, for the truth predictor).

Predictors (all return (W, n, 2) outputs in rad):

* :func:`predict_model` — any trained family of :mod:`pipeline.models`, through its
  training view's convention (``nnss``/``rnn_ff``: the six states; ``rnn``: encoded from them;
  ``mnn``: from the reconstructed angles, memories at rest; ``narx``: delay lines from the
  history);
* :func:`predict_gray_box` — the nominal gray-box model :class:`~pipeline.plants.ce150.CE150Nominal`
  (the seed's gray-box predictor), with an input delay for the identified one (:func:`delayed_inputs`);
* :func:`predict_truth` — the virtual rig's truth :class:`~pipeline.plants.ce150.CE150Truth` (the
  best achievable on the virtual rig), its 9-state vector started from the reconstructed six with
  the motor accelerations and the reaction filter at rest, the rig's input delay applied.

:func:`mse_by_horizon` gives the mean squared error per horizon and output; the error "at
n steps" (the seed's Table 2) is its last row.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch

from pipeline.errors import RigtwinError
from pipeline.plants.ce150 import INPUT_NAMES, OUTPUT_NAMES, STATE_NAMES

__all__ = ["NStepWindows", "ValidationError", "predict_model", "predict_gray_box", "delayed_inputs", "predict_truth",
           "mse_by_horizon", "history_needed", "hold_locked", "state_index", "STATES", "INPUTS", "OUTPUTS"]

STATES, INPUTS, OUTPUTS = STATE_NAMES, INPUT_NAMES, OUTPUT_NAMES


class ValidationError(RigtwinError, ValueError):
    """Data that cannot be validated on (too short, missing columns)."""


@dataclass(frozen=True, eq=False)
class NStepWindows:
    """W windows: ``x0`` (W, 6) reconstructed state at k0; ``u`` (W, n, 2) inputs k0..k0+n-1;
    ``y`` (W, n, 2) measured outputs k0+1..k0+n; ``u_prev`` (W, 2) input at k0-1; ``past_y``
    (W, h+1, 2) and ``past_u`` (W, h, 2): measured outputs k0-h..k0 and inputs k0-h..k0-1
    (oldest first); ``t`` (W, n) times of the predicted samples; ``run`` (W,) the piece ids;
    ``locked`` (W, 2): psi / phi axis mechanically locked over the whole window (the
    single-axis experiments) — every predictor holds a locked axis at its start angle;
    ``experiment`` (W,) the experiment name of each window (when the data has the column);
    ``k0_row`` (W,) the dataset row of each window's start ``k0``."""

    x0: np.ndarray
    u: np.ndarray
    y: np.ndarray
    u_prev: np.ndarray
    past_y: np.ndarray
    past_u: np.ndarray
    t: np.ndarray
    run: np.ndarray
    n: int
    history: int
    locked: np.ndarray | None = None
    experiment: np.ndarray | None = None
    k0_row: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.x0.shape[0])

    def take(self, rows: np.ndarray) -> NStepWindows:
        """The windows ``rows`` (an index or boolean array), in that order."""
        per_window = ("x0", "u", "y", "u_prev", "past_y", "past_u", "t", "run", "locked", "experiment", "k0_row")
        return dataclasses.replace(self, **{name: None if getattr(self, name) is None else getattr(self, name)[rows]
                                            for name in per_window})

    @classmethod
    def from_dataset(cls, dataset: object, n: int, stride: int = 1, history: int = 1,
                     where: str = "validation") -> NStepWindows:
        """Windows of ``history + n + 1`` samples from ``dataset`` (a :class:`Dataset` with
        columns ``t``, ``u_m, u_t``, ``psi, phi`` and ``x_<state>``). ``history`` >= 1."""
        if n < 1 or stride < 1 or history < 1:
            raise ValidationError(f"{where}: expected n, stride, history >= 1, got {n}, {stride}, {history}")
        cols = ("t", *INPUTS, *OUTPUTS, *(f"x_{s}" for s in STATES))
        missing = [c for c in cols if c not in dataset.frame.columns]  # type: ignore[attr-defined]
        if missing:
            raise ValidationError(f"{where}: the data has no column(s) {missing}")
        h = history
        win = dataset.windows(h + n + 1, cols, stride=stride)  # type: ignore[attr-defined]
        if len(win) == 0:
            raise ValidationError(f"{where}: no contiguous piece of {h + n + 1} samples (n = {n}, history {h})")
        d = win.data  # (W, h+n+1, C)
        ti, ui, yi, xi = 0, slice(1, 3), slice(3, 5), slice(5, 11)
        locked = np.zeros((len(d), 2), dtype=bool)
        for j, col in enumerate(("psi_locked", "phi_locked")):
            if col in dataset.frame.columns:  # type: ignore[attr-defined]
                flags = dataset.windows(h + n + 1, (col,), stride=stride).data[:, h:, 0]  # type: ignore[attr-defined]
                locked[:, j] = flags.all(axis=1) > 0
        experiment = None
        if "experiment" in dataset.frame.columns:  # type: ignore[attr-defined]
            experiment = dataset.frame["experiment"].cast(str).to_numpy()[win.start]  # type: ignore[attr-defined]
        return cls(x0=d[:, h, xi].copy(), u=d[:, h:h + n, ui].copy(), y=d[:, h + 1:, yi].copy(),
                   u_prev=d[:, h - 1, ui].copy(), past_y=d[:, :h + 1, yi].copy(), past_u=d[:, :h, ui].copy(),
                   t=d[:, h + 1:, ti].copy(), run=dataset.piece_ids()[win.start],  # type: ignore[attr-defined]
                   n=n, history=h, locked=locked, experiment=experiment, k0_row=win.start + h)


def history_needed(model: object) -> int:
    """Samples before k0 that ``model``'s initial state needs (>= 1)."""
    d = int(getattr(model, "input_delay", 0))
    if getattr(model, "family", None) == "narx":  # its input lines hold inputs d samples late
        return max(1, model.n_y_past - 1, model.n_u_past + d)  # type: ignore[attr-defined]
    return max(1, d)


def hold_locked(x: np.ndarray | torch.Tensor, locked: np.ndarray | None, start: np.ndarray,
                index: dict[str, int | None]) -> np.ndarray | torch.Tensor:
    """``x`` (W, nx) with the locked axes held: angle at its start value ``start`` (W, 2: psi,
    phi), velocity 0. ``locked`` (W, 2) or None; ``index``: the states' positions
    (:func:`state_index`). A copy when anything is held."""
    if locked is None or not locked.any():
        return x
    tensor = isinstance(x, torch.Tensor)
    x = x.clone() if tensor else x.copy()
    for j, (angle, vel) in enumerate((("psi", "dpsi"), ("phi", "dphi"))):
        rows = np.flatnonzero(locked[:, j])
        if len(rows) == 0 or index.get(angle) is None:
            continue
        value = start[rows, j]
        x[rows, index[angle]] = torch.as_tensor(value, dtype=x.dtype) if tensor else value
        if index.get(vel) is not None:
            x[rows, index[vel]] = 0.0
    return x


def state_index(names: tuple[str, ...]) -> dict[str, int | None]:
    def find(*cands: str) -> int | None:
        return next((names.index(c) for c in cands if c in names), None)
    return {"psi": find("psi", "psi[k]"), "dpsi": find("dpsi"), "phi": find("phi", "phi[k]"), "dphi": find("dphi")}


@torch.no_grad()
def predict_model(model: object, w: NStepWindows, rows: int = 8192, input_delay: int = 0) -> np.ndarray:
    """Outputs (W, n, 2) of a trained family model (see the module docstring); locked axes are
    held at their start angle after every step. ``input_delay``: the model takes the logged input
    of ``input_delay`` samples earlier (:func:`delayed_inputs`; a model trained with
    ``train.input_delay``)."""
    fam = getattr(model, "family", None)
    dtype = next(model.parameters()).dtype  # type: ignore[attr-defined]
    index = state_index(tuple(model.state_names))  # type: ignore[attr-defined]
    order = [list(model.output_names).index(o) for o in OUTPUTS]  # type: ignore[attr-defined]
    out = []
    u_all = delayed_inputs(w, input_delay)
    for a in range(0, len(w), rows):
        b = min(a + rows, len(w))
        x0 = torch.from_numpy(w.x0[a:b]).to(dtype)
        u = torch.from_numpy(np.ascontiguousarray(u_all[a:b])).to(dtype)
        if fam in ("nnss", "rnn_ff"):
            x = x0[:, [STATES.index(s) for s in model.state_names]]  # type: ignore[attr-defined]
        elif fam == "rnn":
            x = model.encode(x0[:, [STATES.index(s) for s in model.physical_states]])  # type: ignore[attr-defined]
        elif fam == "mnn":
            y0 = x0[:, [STATES.index(o) for o in model.output_names]]  # type: ignore[attr-defined]
            x = model.initial_state(y0, u[:, 0])  # type: ignore[attr-defined]
        elif fam == "narx":
            h, need = w.history, max(1, model.n_y_past - 1, model.n_u_past + input_delay)  # type: ignore[attr-defined]
            if h < need:
                raise ValidationError(f"narx: the windows carry {h} samples of history, the model needs {need}")
            py = torch.from_numpy(w.past_y[a:b]).to(dtype)
            pu = torch.from_numpy(np.ascontiguousarray(w.past_u[a:b, :h - input_delay])).to(dtype)  # inputs acting before k0
            x = model.delay_state(py, pu)  # type: ignore[attr-defined]
        else:
            raise ValidationError(f"predict_model: no rule for family {fam!r}")
        locked = None if w.locked is None else w.locked[a:b]
        start = w.x0[a:b][:, [1, 5]]
        ys = []
        for k in range(w.n):
            x = hold_locked(model.step(x, u[:, k]), locked, start, index)  # type: ignore[attr-defined]
            ys.append(model.observe(x)[:, order])  # type: ignore[attr-defined]
        out.append(torch.stack(ys, dim=1).double().numpy())
    return np.concatenate(out)


def delayed_inputs(w: NStepWindows, delay: int) -> np.ndarray:
    """(W, n, 2): the inputs acting at k0 .. k0+n-1 when a logged input reaches the plant ``delay``
    samples later (the last ``delay`` inputs before k0, then ``w.u``); needs ``w.history >= delay``."""
    if delay == 0:
        return w.u
    if w.history < delay:
        raise ValidationError(f"an input delay of {delay} samples needs windows with a history of at least "
                              f"{delay} samples, got {w.history}")
    return np.concatenate([w.past_u[:, w.history - delay:], w.u], axis=1)[:, :w.n]


def predict_gray_box(w: NStepWindows, plant: object | None = None, ts: float = 0.05, substeps: int = 10,
                     input_delay: int = 0) -> np.ndarray:
    """Outputs (W, n, 2) of the nominal gray-box model (or ``plant``: e.g. the identified one)
    from the reconstructed states; RK4 in ``substeps`` per sample; the logged inputs reach the
    model ``input_delay`` samples later (:func:`delayed_inputs`; the identified gray box's)."""
    from pipeline.plants.ce150 import CE150Nominal

    plant = plant or CE150Nominal()
    u = delayed_inputs(w, input_delay)
    x = w.x0.astype(float).copy()
    out = np.empty((len(w), w.n, 2))
    index = state_index(STATES)
    start = w.x0[:, [1, 5]]
    for k in range(w.n):
        x = hold_locked(plant.step(x, u[:, k], ts, substeps), w.locked, start, index)  # type: ignore[attr-defined]
        out[:, k] = x[:, [1, 5]]
    return out


def predict_truth(w: NStepWindows, params: object | None = None, ts: float = 0.05) -> np.ndarray:
    """Outputs (W, n, 2) of the virtual rig's truth (see the module docstring)."""
    from pipeline.plants.ce150 import _TO_NOMINAL, CE150Truth, CE150TruthParams

    params = params or CE150TruthParams()
    plant = CE150Truth(params)  # type: ignore[arg-type]
    x = np.zeros((len(w), 9))
    x[:, _TO_NOMINAL] = w.x0
    delay = int(params.delay_samples)  # type: ignore[attr-defined]
    u_all = np.concatenate([np.repeat(w.u_prev[:, None], max(delay, 1), axis=1), w.u], axis=1)
    out = np.empty((len(w), w.n, 2))
    index9 = {"psi": int(_TO_NOMINAL[1]), "dpsi": int(_TO_NOMINAL[2]), "phi": int(_TO_NOMINAL[5]),
              "dphi": int(_TO_NOMINAL[4])}
    start = w.x0[:, [1, 5]]
    for k in range(w.n):
        uk = u_all[:, max(delay, 1) + k - delay]
        x = hold_locked(plant.step(x, plant.saturate(uk), ts), w.locked, start, index9)
        out[:, k] = CE150Truth.to_nominal_state(x)[:, [1, 5]]
    return out


def mse_by_horizon(pred: np.ndarray, w: NStepWindows, rows: np.ndarray | None = None,
                   exclude_locked: bool = False) -> np.ndarray:
    """Mean squared error (n, 2) per horizon 1..n and output (psi, phi) [rad^2] over the windows
    ``rows`` (a boolean (W,) mask; default all); with ``exclude_locked`` an axis's locked windows
    do not count for that axis (NaN where no window counts). Windows whose prediction is not
    finite count as a failure (an error is raised naming how many)."""
    err = (pred - w.y) ** 2  # (W, n, 2)
    bad = ~np.isfinite(err).all(axis=(1, 2))
    if bad.any():
        raise ValidationError(f"the prediction is not finite in {int(bad.sum())} of {len(w)} windows")
    use = np.ones((len(w), 2), dtype=bool) if rows is None else np.repeat(np.asarray(rows, bool)[:, None], 2, axis=1)
    if exclude_locked and w.locked is not None:
        use &= ~w.locked
    out = np.full((w.n, 2), np.nan)
    for j in range(2):
        if use[:, j].any():
            out[:, j] = err[use[:, j], :, j].mean(axis=0)
    return out

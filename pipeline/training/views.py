"""How each model family meets measured data: build a family for a dataset, and its training view.

The datasets hold measured (reconstructed) physical states and the applied inputs: for the
CE 150 the six states ``omega_m, psi, dpsi, omega_t, dphi, phi`` and ``u_m, u_t``. A family's
own state is not always that, so :func:`training_view` turns ``(model, data)`` into a
:class:`TrainingView` — a model the engine's losses can call and the data in that model's state
space — without the engine knowing any family:

* ``nnss``, ``rnn_ff`` — the state *is* the physical state: the model itself, the data's state
  columns reordered to the model's ``state_names``.
* ``narx`` — the state is the delay lines of outputs and inputs, all measured: the model itself,
  the data turned into delay-line states (the first ``max(n_y_past - 1, n_u_past)`` steps of each
  sequence become history). The loss weights keep only the newest output block ``y(k+1)``; the
  older blocks are shifted copies, which would count each prediction error several times.
* ``mnn``, ``rnn`` — the state carries hidden memories no sensor sees. The view wraps the model
  in :class:`ObservedModel`, whose state is the measured part (``mnn``: the outputs; ``rnn``: the
  physical states); ``simulate`` starts the hidden part at rest (``initial_state`` / ``encode``)
  and runs the family's own recurrence. A one-step prediction "from rest" is not the family's
  one-step map, so these families need the multi-step loss (:attr:`TrainingView.needs_multi_step`).

:func:`build_for_data` builds a family from a structure mapping (the constructor's keyword
arguments, e.g. from ``params.yaml``) with the data's sampling period and names, and fits its
normalisation on the training data (every family: zero mean, unit std of what its networks see).
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from pipeline.models import FAMILIES, DynamicalModel, ModelError
from pipeline.training.data import TrainData
from pipeline.training.errors import TrainingError

__all__ = ["TrainingView", "ObservedModel", "build_for_data", "training_view", "unwrap"]


@dataclass(frozen=True, eq=False)
class TrainingView:
    """What the engine trains: ``model`` (a StepModel), ``data`` in its state space and the
    per-state loss ``weights`` (None: all 1)."""

    model: nn.Module
    data: TrainData
    weights: tuple[float, ...] | None = None
    needs_multi_step: bool = False


class ObservedModel(nn.Module):
    """A recurrent family seen through its measured states: ``step``/``simulate`` take and
    return the first ``n_measured`` state channels; the hidden channels start at rest.

    ``inner`` must provide ``initial_state(y0, u0)`` (``mnn``) or ``encode(p0)`` (``rnn``), and
    its state must begin with the measured channels (both families' layout)."""

    def __init__(self, inner: DynamicalModel, n_measured: int) -> None:
        super().__init__()
        if not (hasattr(inner, "initial_state") or hasattr(inner, "encode")):
            raise ModelError(f"ObservedModel: {type(inner).__name__} has neither initial_state nor encode")
        self.inner = inner
        self.n_measured = int(n_measured)

    def full_state(self, p: Tensor, u0: Tensor) -> Tensor:
        """The inner model's state (B, nx) from measured channels p (B, n_measured) at rest."""
        if hasattr(self.inner, "initial_state"):
            return self.inner.initial_state(p, u0)
        return self.inner.encode(p)

    def step(self, p: Tensor, u: Tensor) -> Tensor:
        return self.inner.step(self.full_state(p, u), u)[:, : self.n_measured]

    def simulate(self, p0: Tensor, u_seq: Tensor) -> Tensor:
        full = self.full_state(p0, u_seq[:, 0])                        # (B, nx)
        return self.inner.simulate(full, u_seq)[..., : self.n_measured]  # (B, H, n_measured)

    def forward(self, p: Tensor, u: Tensor) -> Tensor:
        return self.step(p, u)


def unwrap(model: nn.Module) -> DynamicalModel:
    """The family model inside a view's model (the model itself when not wrapped)."""
    return model.inner if isinstance(model, ObservedModel) else model  # type: ignore[return-value]


def _columns(data: TrainData, names: tuple[str, ...], who: str) -> np.ndarray:
    missing = [n for n in names if n not in data.states]
    if missing:
        raise TrainingError(f"{who}: the data has no state column(s) {missing}; it has {list(data.states)}")
    return data.x[:, :, [data.states.index(n) for n in names]]


def _mask_columns(data: TrainData, names: tuple[str, ...]) -> np.ndarray | None:
    if data.mask is None:
        return None
    return data.mask[:, :, [data.states.index(n) for n in names]]


def _moments(v: np.ndarray) -> tuple[list[float], list[float]]:
    flat = v.reshape(-1, v.shape[-1])
    std = flat.std(axis=0)
    return flat.mean(axis=0).tolist(), np.where(std > 1e-12, std, 1.0).tolist()


def _names(family: str, data: TrainData, outputs: tuple[str, ...]) -> dict[str, list[str]]:
    if family in ("narx", "mnn", "rnn"):
        return {"inputs": list(data.inputs), "outputs": list(outputs)}
    if family == "nnss":
        return {"states": list(data.states), "inputs": list(data.inputs), "outputs": list(outputs)}
    return {"outputs": list(outputs)}  # rnn_ff: states and inputs are the CE 150's


def build_for_data(family: str, structure: Mapping[str, Any], data: TrainData, outputs: tuple[str, ...],
                   *, seed: int = 0) -> DynamicalModel:
    """A new ``family`` model for ``data`` (its ``ts`` and names), initialised with ``seed``, with
    its normalisation fitted on ``data``. ``structure``: the constructor's keyword arguments."""
    if family not in FAMILIES:
        raise ModelError(f"build_for_data: unknown family {family!r}; expected one of {sorted(FAMILIES)}")
    if data.ts is None:
        raise TrainingError("build_for_data: the training data has no sampling period ts")
    kwargs = dict(structure)
    if family == "rnn":
        kwargs.setdefault("physical_states", list(data.states))
    _check_finite(data, f"build_for_data ({family})")
    torch.manual_seed(seed)
    try:
        model = FAMILIES[family](ts=data.ts, names=_names(family, data, outputs), **kwargs)
    except TypeError as e:  # an unknown keyword: name it and list the known ones
        known = [k for k in inspect.signature(FAMILIES[family]).parameters if k not in ("ts", "names", "normalisation")]
        raise ModelError(f"{family}: structure: {e}; expected keys among {known}") from e
    fit_normalisation(model, data)
    return model


def _check_finite(data: TrainData, who: str) -> None:
    for what, arr, names in (("state", data.x, data.states), ("input", data.u, data.inputs)):
        bad = np.argwhere(~np.isfinite(arr))
        if len(bad):
            s, k, j = (int(v) for v in bad[0])
            name = names[j] if names else str(j)
            raise TrainingError(f"{who}: the training data has a non-finite {what} {name!r} = {arr[s, k, j]} "
                                f"(sequence {s}, step {k}; {len(bad)} such values)")


@torch.no_grad()
def fit_normalisation(model: DynamicalModel, data: TrainData) -> None:
    """Set ``model``'s normalisers from ``data`` (physical units): zero mean, unit std."""
    fam, who = model.family, f"fit_normalisation ({model.family})"
    u = data.u
    if fam == "nnss":
        x = _columns(data, model.state_names, who)
        xt = torch.from_numpy(x)
        flat = lambda t: t.reshape(-1, t.shape[-1]).float()  # noqa: E731
        model.fit_normalisation(flat(xt[:, :-1]), flat(torch.from_numpy(u)[:, :-1]), flat(xt[:, 1:]))
        return
    if fam in ("narx", "mnn"):
        model.set_normalisation("inputs", *_moments(u))
        model.set_normalisation("outputs", *_moments(_columns(data, model.output_names, who)))
        return
    if fam == "rnn":
        model.set_normalisation("states", *_moments(_columns(data, model.physical_states, who)))
        model.set_normalisation("inputs", *_moments(u))
        return
    if fam == "rnn_ff":
        x = _columns(data, model.state_names, who)
        model.set_normalisation("states", *_moments(x))
        model.set_normalisation("inputs", *_moments(u))
        xt = torch.from_numpy(x.reshape(-1, x.shape[-1])).to(model.gains.dtype)
        ut = torch.from_numpy(u.reshape(-1, u.shape[-1])).to(model.gains.dtype)
        model.set_normalisation("accelerations", *_moments(model.physics(xt, ut).numpy()))
        return
    raise ModelError(f"fit_normalisation: no rule for family {fam!r}")


def _delay_data(model: DynamicalModel, data: TrainData) -> TrainData:
    """Delay-line states (S, L - d, nx) for a ``narx`` model, d = max(n_y_past - 1, n_u_past)."""
    y = _columns(data, model.output_names, "training_view (narx)")  # (S, L, ny)
    u = data.u                                                          # (S, L, nu)
    ny_p, nu_p = model.n_y_past, model.n_u_past
    d = max(ny_p - 1, nu_p)
    L = data.length
    if L - d < 2:
        raise TrainingError(f"training_view (narx): sequences of {L} steps are too short for {d} steps of history")
    blocks = [y[:, d - j: L - j] for j in range(ny_p)] + [u[:, d - j: L - j] for j in range(1, nu_p + 1)]
    x = np.concatenate(blocks, axis=2)  # (S, L - d, nx), newest first like NARXModel
    mask = None
    ym = _mask_columns(data, model.output_names)
    if ym is not None:  # the newest output block carries the outputs' mask; the rest weigh 0 anyway
        mask = np.ones_like(x)
        mask[:, :, : ym.shape[2]] = ym[:, d:]
    return TrainData(x, u[:, d:], model.state_names, data.inputs, data.ts, mask)


def training_view(model: DynamicalModel, data: TrainData) -> TrainingView:
    """The engine's view of ``model`` on ``data`` (see the module docstring)."""
    fam = model.family
    if fam in ("nnss", "rnn_ff"):
        x = _columns(data, model.state_names, f"training_view ({fam})")
        return TrainingView(model, TrainData(x, data.u, model.state_names, data.inputs, data.ts,
                                             _mask_columns(data, model.state_names)))
    if fam == "narx":
        ny = len(model.output_names)
        w = tuple(1.0 if i < ny else 0.0 for i in range(model.nx))
        return TrainingView(model, _delay_data(model, data), weights=w)
    if fam == "mnn":
        names = model.output_names
    elif fam == "rnn":
        names = model.physical_states
    else:
        raise ModelError(f"training_view: no rule for family {fam!r}")
    x = _columns(data, names, f"training_view ({fam})")
    return TrainingView(ObservedModel(model, len(names)),
                        TrainData(x, data.u, names, data.inputs, data.ts, _mask_columns(data, names)),
                        needs_multi_step=True)

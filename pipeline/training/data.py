"""Training data: state and input sequences in physical units, cut from a dataset's pieces.

:class:`TrainData` holds ``S`` sequences of ``L`` steps: ``x[s, k]`` is the state (``nx``
columns) and ``u[s, k]`` the input (``nu`` columns) at step ``k`` of sequence ``s``. A sequence
never crosses a run boundary because it is one :meth:`pipeline.datasets.Dataset.windows` window.
The losses read it two ways:

* one-step (series-parallel) pairs ``(x(k), u(k)) -> x(k+1)``: every consecutive pair inside a
  sequence, ``S * (L - 1)`` pairs (:meth:`TrainData.pairs`);
* multi-step windows of ``H`` steps: ``x(0)``, ``u(0..H-1)`` -> ``x(1..H)``, every start inside a
  sequence, ``S * (L - H)`` windows (:meth:`TrainData.horizon_windows`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from pipeline.training.errors import TrainingError

__all__ = ["TrainData", "LOCKED_AXES"]

#: The ``locks`` of :meth:`TrainData.from_dataset` for the CE 150 datasets: a mechanically locked
#: axis (the single-axis experiments) is held by the lock, not by the dynamics, so its angle and
#: velocity do not count in a training loss there.
LOCKED_AXES: dict[str, tuple[str, ...]] = {"psi_locked": ("x_psi", "x_dpsi"), "phi_locked": ("x_phi", "x_dphi")}


@dataclass(frozen=True, eq=False)
class TrainData:
    """``S`` sequences of ``L`` steps: ``x`` (S, L, nx) states, ``u`` (S, L, nu) inputs (float64)."""

    x: np.ndarray
    u: np.ndarray
    states: tuple[str, ...] = ()
    inputs: tuple[str, ...] = ()
    ts: float | None = None
    #: (S, L, nx) 0/1: which state values count in a loss (None: all). The train stage masks the
    #: angle and velocity of a mechanically locked axis (the lock, not the dynamics, holds them).
    mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        x = np.asarray(self.x, dtype=np.float64)
        u = np.asarray(self.u, dtype=np.float64)
        if x.ndim != 3 or u.ndim != 3:
            raise TrainingError(f"train data: expected x (S, L, nx) and u (S, L, nu), got shapes {x.shape}, {u.shape}")
        if x.shape[:2] != u.shape[:2]:
            raise TrainingError(f"train data: x and u must have the same (S, L), got {x.shape[:2]} vs {u.shape[:2]}")
        if x.shape[1] < 2:
            raise TrainingError(f"train data: sequences need L >= 2 steps, got L={x.shape[1]}")
        for what, names, n in (("states", self.states, x.shape[2]), ("inputs", self.inputs, u.shape[2])):
            if names and len(names) != n:
                raise TrainingError(f"train data: {len(names)} {what} names for {n} columns")
        if self.mask is not None:
            m = np.asarray(self.mask, dtype=np.float64)
            if m.shape != x.shape:
                raise TrainingError(f"train data: mask shape {m.shape} != x shape {x.shape}")
            object.__setattr__(self, "mask", m)
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "states", tuple(self.states))
        object.__setattr__(self, "inputs", tuple(self.inputs))

    @property
    def nx(self) -> int:
        return int(self.x.shape[2])

    @property
    def nu(self) -> int:
        return int(self.u.shape[2])

    @property
    def length(self) -> int:
        return int(self.x.shape[1])

    def __len__(self) -> int:
        return int(self.x.shape[0])

    @classmethod
    def from_dataset(cls, dataset: object, states: Sequence[str], inputs: Sequence[str] | None = None, *,
                     length: int = 50, stride: int | None = None,
                     locks: dict[str, Sequence[str]] | None = None, input_delay: int = 0) -> TrainData:
        """Cut ``dataset`` (a :class:`pipeline.datasets.Dataset`) into sequences of ``length``
        steps starting every ``stride`` rows (default ``length``: no overlap) inside each piece;
        the tail of a piece shorter than ``length`` is dropped. ``inputs`` default: the
        dataset's inputs. ``locks``: flag column -> state columns it masks where it is set
        (e.g. ``{"psi_locked": ("x_psi", "x_dpsi")}``); absent flag columns mask nothing.
        ``input_delay`` ``d``: the input at step ``k`` is the logged input of ``k - d`` (windows of
        ``length + d`` rows, inside one piece: a sequence's first input is logged ``d`` rows before
        its first state)."""
        inputs = tuple(inputs) if inputs is not None else tuple(dataset.inputs)  # type: ignore[attr-defined]
        states = tuple(states)
        flags = [c for c in (locks or {}) if c in dataset.frame.columns]  # type: ignore[attr-defined]
        d = int(input_delay)
        if d < 0:
            raise TrainingError(f"train data: input_delay: expected an int >= 0, got {input_delay!r}")
        win = dataset.windows(length + d, (*inputs, *states, *flags), stride=stride or length)  # type: ignore[attr-defined]
        if len(win) == 0:
            raise TrainingError(f"train data: the dataset has no piece of {length + d} steps")
        data = win.data
        if d:  # states and flags from row d on, inputs d rows earlier
            data = np.concatenate([data[:, :length, :len(inputs)], data[:, d:, len(inputs):]], axis=2)
        nu, nx = len(inputs), len(states)
        mask = None
        if flags:
            mask = np.ones(data[:, :, nu:nu + nx].shape)
            for j, flag in enumerate(flags):
                on = data[:, :, nu + nx + j] > 0  # (S, L)
                for name in locks[flag]:  # type: ignore[index]
                    if name in states:
                        mask[:, :, states.index(name)][on] = 0.0
        return cls(data[:, :, nu:nu + nx], data[:, :, :nu], states, inputs, win.ts, mask)

    def pairs(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One-step pairs: x(k) (P, nx), u(k) (P, nu), x(k+1) (P, nx), P = S * (L - 1)."""
        x = torch.from_numpy(self.x)
        u = torch.from_numpy(self.u)
        return (x[:, :-1].reshape(-1, self.nx), u[:, :-1].reshape(-1, self.nu), x[:, 1:].reshape(-1, self.nx))

    def pair_mask(self) -> torch.Tensor | None:
        """The mask of the one-step targets x(k+1) (P, nx), or None."""
        if self.mask is None:
            return None
        return torch.from_numpy(self.mask)[:, 1:].reshape(-1, self.nx)

    def horizon_mask(self, horizon: int) -> torch.Tensor | None:
        """The mask of the multi-step targets x(1..H) (W, H, nx), or None."""
        if self.mask is None:
            return None
        m = torch.from_numpy(self.mask).unfold(1, horizon + 1, 1)  # (S, L-H, nx, H+1)
        return m[..., 1:].permute(0, 1, 3, 2).reshape(-1, horizon, self.nx).contiguous()

    def horizon_windows(self, horizon: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Multi-step windows: x(0) (W, nx), u(0..H-1) (W, H, nu), x(1..H) (W, H, nx),
        W = S * (L - H)."""
        if not 1 <= horizon < self.length:
            raise TrainingError(f"train data: horizon must be in [1, L-1] = [1, {self.length - 1}], got {horizon}")
        x = torch.from_numpy(self.x)
        u = torch.from_numpy(self.u)
        xw = x.unfold(1, horizon + 1, 1)  # (S, L-H, nx, H+1)
        uw = u.unfold(1, horizon + 1, 1)  # (S, L-H, nu, H+1)
        x0 = xw[..., 0].reshape(-1, self.nx)                                        # (W, nx)
        useq = uw[..., :horizon].permute(0, 1, 3, 2).reshape(-1, horizon, self.nu)  # (W, H, nu)
        target = xw[..., 1:].permute(0, 1, 3, 2).reshape(-1, horizon, self.nx)      # (W, H, nx)
        return x0.contiguous(), useq.contiguous(), target.contiguous()

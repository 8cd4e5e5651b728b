"""``narx``: Narendra & Parthasarathy's series-parallel tapped-delay model (seed paper 001,
section 2.1, Tables 1-2)::

    y(k+1) = N(u(k), u(k-1), ..., u(k-n_u_past), y(k), y(k-1), ..., y(k-n_y_past+1))

``N`` is an MLP (default 1 hidden layer of 20 sigmoid neurons). The seed's networks N1/N2: one
input (a cyclic stick), 2 past inputs, 4 past values of 2 outputs (rate, attitude) -> 11 net
inputs, 20 hidden, 2 outputs: 11x20 + 20x2 = 260 connection weights, 282 with the 22 biases.

State = the delay lines, in physical units, newest first::

    x(k) = [y(k), y(k-1), ..., y(k-n_y_past+1), u(k-1), ..., u(k-n_u_past)]
           (each y(.) block holds all outputs, each u(.) block all inputs)

so ``nx = n_y_past * ny + n_u_past * nu`` (10 for the seed). ``simulate(x0, u_seq)`` takes the
initial delay-line contents ``x0`` (build it from past data with :meth:`delay_state`) and
feeds its own predictions back (parallel model); ``step`` with a measured ``x`` is the
series-parallel (one-step) predictor. State names are ``"<output>[k]"``, ``"<output>[k-1]"``,
..., ``"<input>[k-1]"``, ...; :meth:`observe` returns ``y(k)``.

``increment=True`` (not the seed's form; docs/models.md): ``N`` gives the step of the normalised
outputs, ``yn(k+1) = yn(k) + N(...)`` — the same weights, an identity path added around them (a
model that does nothing predicts "no change" instead of a constant). A config without the key is
the seed's form.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from pipeline.models.base import DynamicalModel, ModelError, check_bool, check_hidden, check_int, mlp

__all__ = ["NARXModel"]

# Seed 001 network N1: longitudinal cyclic D_beta -> pitch rate q, pitch attitude theta.
_SEED = {"inputs": ("D_beta",), "outputs": ("q", "theta")}


def _lag(name: str, j: int) -> str:
    return f"{name}[k]" if j == 0 else f"{name}[k-{j}]"


class NARXModel(DynamicalModel):
    """Tapped-delay (Narendra) model; the state is the delay lines (see module docstring)."""

    family = "narx"

    def __init__(self, *, ts: float = 1 / 26, names: dict | None = None, normalisation: dict | None = None,
                 n_u_past: int = 2, n_y_past: int = 4, hidden: Sequence[int] = (20,),
                 activation: str = "sigmoid", increment: bool = False) -> None:
        super().__init__()
        who = "NARXModel"
        n = self._init_common(ts, names, _SEED, derived=("states",))
        self.input_names, self.output_names = n["inputs"], n["outputs"]
        self.n_u_past = check_int(who, "n_u_past", n_u_past, 0)
        self.n_y_past = check_int(who, "n_y_past", n_y_past, 1)
        self.hidden = check_hidden(who, hidden)
        self.activation = activation
        self.increment = check_bool(who, "increment", increment)
        ny, nu = len(self.output_names), len(self.input_names)
        self.state_names = tuple(_lag(o, j) for j in range(self.n_y_past) for o in self.output_names) + tuple(
            _lag(i, j) for j in range(1, self.n_u_past + 1) for i in self.input_names)
        self._check_derived_names()
        self.ny = ny
        self.n_features = nu * (1 + self.n_u_past) + ny * self.n_y_past
        self.net = mlp(self.n_features, self.hidden, ny, activation, who)
        self._normalisers(normalisation, {"inputs": nu, "outputs": ny})

    def structure(self) -> dict:
        out = {"n_u_past": self.n_u_past, "n_y_past": self.n_y_past, "hidden": list(self.hidden),
               "activation": self.activation}
        return out | {"increment": True} if self.increment else out  # a config without the key: False

    def observe(self, x: Tensor) -> Tensor:
        return x[..., : self.ny]  # y(k)

    def step(self, x: Tensor, u: Tensor) -> Tensor:
        self._check_xu(x, u, "step")
        B, ny, nu = x.shape[0], self.ny, self.nu
        y_lines = x[:, : ny * self.n_y_past].reshape(B, self.n_y_past, ny)     # (B, n_y_past, ny)
        u_lines = x[:, ny * self.n_y_past :].reshape(B, self.n_u_past, nu)     # (B, n_u_past, nu)
        u_all = torch.cat([u.unsqueeze(1), u_lines], dim=1)                    # (B, 1+n_u_past, nu)
        yn_lines = self.norm_outputs(y_lines)                                   # (B, n_y_past, ny)
        z = torch.cat([self.norm_inputs(u_all).reshape(B, -1), yn_lines.reshape(B, -1)], dim=1)  # (B, n_features)
        o = self.net(z)                                                         # (B, ny), normalised
        if self.increment:                                                      # the net gives yn(k+1) - yn(k)
            o = yn_lines[:, 0] + o
        y_next = self.norm_outputs.inverse(o)                                   # (B, ny)
        y_new = torch.cat([y_next.unsqueeze(1), y_lines[:, :-1]], dim=1)       # (B, n_y_past, ny)
        u_new = u_all[:, :-1]                                                  # (B, n_u_past, nu)
        return torch.cat([y_new.reshape(B, -1), u_new.reshape(B, -1)], dim=1)  # (B, nx)

    def delay_state(self, y_past: Tensor, u_past: Tensor) -> Tensor:
        """Delay-line state x(k) (B, nx) from ``y_past`` (B, >= n_y_past, ny) and ``u_past``
        (B, >= n_u_past, nu), both in time order (last row = y(k), resp. u(k-1))."""
        B = y_past.shape[0]
        if y_past.ndim != 3 or y_past.shape[1] < self.n_y_past or y_past.shape[2] != self.ny:
            raise ModelError(f"NARXModel.delay_state: y_past: expected (B, >={self.n_y_past}, {self.ny}), got {tuple(y_past.shape)}")
        if u_past.ndim != 3 or u_past.shape[1] < self.n_u_past or u_past.shape[2] != self.nu:
            raise ModelError(f"NARXModel.delay_state: u_past: expected (B, >={self.n_u_past}, {self.nu}), got {tuple(u_past.shape)}")
        y = y_past.flip(1)[:, : self.n_y_past].reshape(B, -1)
        u = u_past.flip(1)[:, : self.n_u_past].reshape(B, -1)
        return torch.cat([y, u], dim=1)

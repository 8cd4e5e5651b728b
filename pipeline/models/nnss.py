"""``nnss``: the MLP state-space model of seed paper 000 (sections 2, 3.2-3.3, Figure 12).

``x(k+1) = f(x(k), u(k))`` with ``f`` an MLP of 1 to 3 hidden layers (sigmoid or tanh); default
structure = the seed's best network: 1 hidden layer of 132 sigmoid neurons.

Layers, in order (physical units at both ends)::

    features = [x without the blind states, psi replaced by (sin psi, cos psi), u]
    z        = (features - mean_in) / std_in            # normalisation.inputs
    out      = MLP(z) * std_out + mean_out               # normalisation.outputs
    x_net(k+1) = out                 (increments=False)
               = x_net(k) + out      (increments=True: the net predicts x(k+1) - x(k))

``trig_states`` (default ``["psi"]``) enter the net as (sin, cos): the trigonometric input layer
of Figure 12. ``integrated`` maps a state to the velocity state it integrates (default
``{"phi": "dphi"}``; with the default ``blind`` the net neither sees nor predicts phi);
``phi(k+1) = phi(k) + Ts (dphi(k) + dphi(k+1)) / 2`` with ``integration="mean"`` (default,
trapezoidal) or ``phi(k) + Ts dphi(k+1)`` with ``integration="explicit"`` (the seed's
``Phi(k+1) = Phi(k) + Ts dPhi(k+1)``).

``blind`` lists the integrated states the net does not see (default: those outside the trig
layer, i.e. phi). An integrated state the net sees stays among its inputs *and* outputs; the
integral replaces its prediction (the output is unused, so one state list serves the net's
inputs and outputs, as the generated C and the device image read it). The CE 150 pipeline's
``integrated={"phi": "dphi", "psi": "dpsi"}, blind=[]`` makes a steady state exact (dpsi = 0
holds psi) and lets the net see phi (the cable torque): 9 inputs, 6 outputs (docs/models.md).

For CE 150 with the defaults: 8 net inputs (omega_m, sin psi, cos psi, dpsi, omega_t, dphi,
u_m, u_t) and 5 net outputs (omega_m, psi, dpsi, omega_t, dphi).
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from pipeline.models.base import DynamicalModel, ModelError, check_hidden, mlp

__all__ = ["NNSSModel"]

_CE150 = {"states": ("omega_m", "psi", "dpsi", "omega_t", "dphi", "phi"),
          "inputs": ("u_m", "u_t"), "outputs": ("psi", "phi")}


class NNSSModel(DynamicalModel):
    """Neural state-space model (seed 000); ``step`` takes and returns physical units."""

    family = "nnss"

    def __init__(self, *, ts: float = 0.05, names: dict | None = None, normalisation: dict | None = None,
                 hidden: Sequence[int] = (132,), activation: str = "sigmoid", increments: bool = False,
                 trig_states: Sequence[str] = ("psi",), integrated: dict | None = None,
                 integration: str = "mean", blind: Sequence[str] | None = None) -> None:
        super().__init__()
        who = "NNSSModel"
        n = self._init_common(ts, names, _CE150)
        self.state_names, self.input_names, self.output_names = n["states"], n["inputs"], n["outputs"]
        self.hidden = check_hidden(who, hidden)
        self.activation = activation
        if not isinstance(increments, bool):
            raise ModelError(f"{who}: increments: expected a bool, got {increments!r}")
        self.increments = increments
        if integration not in ("mean", "explicit"):
            raise ModelError(f"{who}: integration: expected 'mean' or 'explicit', got {integration!r}")
        self.integration = integration
        integrated = {"phi": "dphi"} if integrated is None else dict(integrated)
        for name in list(trig_states) + list(integrated) + list(integrated.values()) + list(self.output_names):
            if name not in self.state_names:
                raise ModelError(f"{who}: state {name!r} is not one of names.states {list(self.state_names)}")
        self.trig_states = tuple(trig_states)
        self.integrated = integrated
        si = self.state_names.index
        self._int_idx = [si(s) for s in integrated]                 # integrated states
        self._vel_idx = [si(v) for v in integrated.values()]        # their velocities
        if blind is None:  # default: the integrated states outside the trig layer (the seed's phi)
            blind = [s for s in integrated if s not in self.trig_states]
        for name in blind:
            if name not in integrated:
                raise ModelError(f"{who}: blind: state {name!r} is not integrated ({list(integrated)}); the net must "
                                 f"predict every state it is blind to")
        self.blind = tuple(blind)
        # the states the net sees and predicts: all but the blind ones; the integral replaces the net's
        # prediction of an integrated state that it sees
        self._net_idx = [i for i in range(self.nx) if self.state_names[i] not in self.blind]
        self._trig = [s in self.trig_states for s in (self.state_names[i] for i in self._net_idx)]
        self.n_features = len(self._net_idx) + sum(self._trig) + self.nu
        self.n_net_out = len(self._net_idx)
        self.net = mlp(self.n_features, self.hidden, self.n_net_out, activation, who)
        self._normalisers(normalisation, {"inputs": self.n_features, "outputs": self.n_net_out})

    def structure(self) -> dict:
        return {"hidden": list(self.hidden), "activation": self.activation, "increments": self.increments,
                "trig_states": list(self.trig_states), "integrated": dict(self.integrated),
                "integration": self.integration, "blind": list(self.blind)}

    def features(self, x: Tensor, u: Tensor) -> Tensor:
        """Net input (B, n_features) in physical units: trig layer applied, blind states out."""
        cols = []
        for i, trig in zip(self._net_idx, self._trig):
            v = x[:, i : i + 1]  # (B, 1)
            cols += [torch.sin(v), torch.cos(v)] if trig else [v]
        return torch.cat(cols + [u], dim=1)  # (B, n_features)

    def step(self, x: Tensor, u: Tensor) -> Tensor:
        self._check_xu(x, u, "step")
        z = self.norm_inputs(self.features(x, u))  # (B, n_features)
        return self.next_state(x, self.norm_outputs.inverse(self.net(z)))

    def next_state(self, x: Tensor, out: Tensor) -> Tensor:
        """x(k+1) (B, nx) from x(k) (B, nx) and the net's de-normalised output ``out``
        (B, n_net_out): increments added if configured, the integrated states integrated. The
        tuning population uses it to simulate many nets with this model's exact semantics."""
        x_net = x[:, self._net_idx] + out if self.increments else out  # (B, n_net_out)
        cols = [None] * self.nx
        for j, i in enumerate(self._net_idx):
            cols[i] = x_net[:, j]
        for i, iv in zip(self._int_idx, self._vel_idx):
            v_new = cols[iv]
            v = 0.5 * (x[:, iv] + v_new) if self.integration == "mean" else v_new
            cols[i] = x[:, i] + self.ts * v
        return torch.stack(cols, dim=1)  # (B, nx)

    @torch.no_grad()
    def fit_normalisation(self, x: Tensor, u: Tensor, x_next: Tensor) -> None:
        """Set the input and output normalisers from one-step training pairs (physical units):
        the network's features and its targets (next states, or increments) get zero mean and
        unit std on this data."""
        self._check_xu(x, u, "fit_normalisation")
        feats = self.features(x, u)  # (P, n_features)
        target = x_next[:, self._net_idx] - (x[:, self._net_idx] if self.increments else 0.0)  # (P, n_net_out)
        for key, v in (("inputs", feats), ("outputs", target)):
            std = v.std(dim=0)
            self.set_normalisation(key, v.mean(dim=0).tolist(), torch.where(std > 1e-12, std, torch.ones_like(std)).tolist())

    def parameter_counts(self) -> dict:
        c = super().parameter_counts()
        c["layers"] = [self.n_features, *self.hidden, self.n_net_out]
        return c

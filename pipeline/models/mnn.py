"""``mnn``: the Memory Neuron Network of Sastry, Santharam & Unnikrishnan (IEEE TNN 5(2), 1994),
as used by seed paper 001 (section 2.2, Tables 1-2).

Every network neuron of the input and hidden layers has one memory neuron with self-feedback;
each output neuron has a cascade of ``n_out_memory`` memory neurons. With the network value
``s_i(k)`` and memory coefficient ``alpha_i`` in (0, 1) (``sigmoid`` of a free parameter)::

    v_i(k+1)   = alpha_i s_i(k) + (1 - alpha_i) v_i(k)                  input / hidden memory
    h_j(k)     = g(sum_i w_ij s_i(k) + sum_i f_ij v_i(k) + b_j)         hidden (sigmoid/tanh)
    o_l(k)     = sum_j w_jl h_j(k) + sum_j f_jl v^h_j(k) + b_l
                 + sum_m beta_lm v^o_lm(k)                              output (linear)
    v^o_l1(k+1) = alpha_l1 o_l(k) + (1 - alpha_l1) v^o_l1(k)            output cascade
    v^o_lm(k+1) = alpha_lm v^o_l,m-1(k) + (1 - alpha_lm) v^o_lm(k)

Series-parallel as in the seed: the network input is ``[u(k), y(k)]`` (3 for one input and two
outputs) and ``o(k)`` is the prediction of ``y(k+1)``; in :meth:`simulate` ``y(k)`` is the
model's own previous prediction. Memory values are in the normalised units of the network.
``increment=True`` (not the seed's form; docs/models.md): ``o(k) = yn(k) + (the sum above)``, the
network gives the step of the normalised outputs (no weight added); a config without the key is the
seed's form.

State ``x(k) = [y(k) (ny, physical), v_in (n_in), v_h (n_hidden), v_out (ny * n_out_memory)]``;
:meth:`initial_state` builds it from ``y(0)`` and ``u(0)`` (memories at rest on the current
values; output memories at normalised ``y(0)``).

Counts, the seed's convention (Table 2: 117 for the 3-10-2 network with 2 output memory
neurons): connection weights between network/memory neurons and the next layer's network
neurons ``(3+3)x10 + (10+10)x2 = 100`` plus memory coefficients ``3 + 10 + 2x2 = 17``, biases
not counted. The output-memory weights ``beta`` (2x2 = 4, initialised at 0) are reported apart:
the seed's count leaves them out.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from pipeline.models.base import ACTIVATIONS, DynamicalModel, ModelError, check_bool, check_int

__all__ = ["MNNModel"]

_SEED = {"inputs": ("D_beta",), "outputs": ("q", "theta")}


def _logit(p: float) -> float:
    return float(torch.logit(torch.tensor(p)))


class MNNModel(DynamicalModel):
    """Memory Neuron Network (Sastry et al. 1994) in series-parallel form (seed 001)."""

    family = "mnn"

    def __init__(self, *, ts: float = 1 / 26, names: dict | None = None, normalisation: dict | None = None,
                 hidden: int = 10, n_out_memory: int = 2, activation: str = "sigmoid",
                 alpha_init: float = 0.5, increment: bool = False) -> None:
        super().__init__()
        who = "MNNModel"
        n = self._init_common(ts, names, _SEED, derived=("states",))
        self.input_names, self.output_names = n["inputs"], n["outputs"]
        self.hidden = check_int(who, "hidden", hidden, 1)
        self.n_out_memory = check_int(who, "n_out_memory", n_out_memory, 0)
        if activation not in ACTIVATIONS:
            raise ModelError(f"{who}: activation: expected one of {sorted(ACTIVATIONS)}, got {activation!r}")
        self.activation = activation
        if not (isinstance(alpha_init, (int, float)) and 0.0 < alpha_init < 1.0):
            raise ModelError(f"{who}: alpha_init: expected a number in (0, 1), got {alpha_init!r}")
        self.alpha_init = float(alpha_init)
        self.increment = check_bool(who, "increment", increment)
        self.ny, nu = len(self.output_names), len(self.input_names)
        self.n_in = nu + self.ny
        M = self.n_out_memory
        self.state_names = (
            tuple(f"{o}[k]" for o in self.output_names)
            + tuple(f"v_in{i}" for i in range(self.n_in))
            + tuple(f"v_h{j}" for j in range(self.hidden))
            + tuple(f"v_out{l}_{m}" for l in range(self.ny) for m in range(M)))
        self._check_derived_names()
        self.hid = nn.Linear(self.n_in, self.hidden)                    # w_ij, b_j
        self.hid_mem = nn.Linear(self.n_in, self.hidden, bias=False)    # f_ij
        self.out = nn.Linear(self.hidden, self.ny)                      # w_jl, b_l
        self.out_mem = nn.Linear(self.hidden, self.ny, bias=False)      # f_jl
        a0 = _logit(self.alpha_init)
        self.alpha_in = nn.Parameter(torch.full((self.n_in,), a0))      # memory coefficients (logits)
        self.alpha_h = nn.Parameter(torch.full((self.hidden,), a0))
        self.alpha_out = nn.Parameter(torch.full((self.ny, M), a0))
        self.beta_out = nn.Parameter(torch.zeros(self.ny, M))           # output-memory weights
        self.act = ACTIVATIONS[activation]()
        self._normalisers(normalisation, {"inputs": nu, "outputs": self.ny})

    def structure(self) -> dict:
        out = {"hidden": self.hidden, "n_out_memory": self.n_out_memory, "activation": self.activation,
               "alpha_init": self.alpha_init}
        return out | {"increment": True} if self.increment else out  # a config without the key: False

    def observe(self, x: Tensor) -> Tensor:
        return x[..., : self.ny]

    def _split(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        a, b, c = self.ny, self.ny + self.n_in, self.ny + self.n_in + self.hidden
        return x[:, :a], x[:, a:b], x[:, b:c], x[:, c:].reshape(x.shape[0], self.ny, self.n_out_memory)

    def step(self, x: Tensor, u: Tensor) -> Tensor:
        self._check_xu(x, u, "step")
        y, v_in, v_h, v_out = self._split(x)          # (B,ny) (B,n_in) (B,H) (B,ny,M)
        s_in = torch.cat([self.norm_inputs(u), self.norm_outputs(y)], dim=1)  # (B, n_in)
        h = self.act(self.hid(s_in) + self.hid_mem(v_in))                     # (B, H)
        o = self.out(h) + self.out_mem(v_h) + (self.beta_out * v_out).sum(-1)  # (B, ny), normalised
        if self.increment:                                                    # the net gives yn(k+1) - yn(k)
            o = s_in[:, self.nu:] + o
        a_in, a_h, a_out = torch.sigmoid(self.alpha_in), torch.sigmoid(self.alpha_h), torch.sigmoid(self.alpha_out)
        v_in_new = a_in * s_in + (1 - a_in) * v_in                            # (B, n_in)
        v_h_new = a_h * h + (1 - a_h) * v_h                                   # (B, H)
        prev = torch.cat([o.unsqueeze(-1), v_out[:, :, :-1]], dim=-1)         # (B, ny, M)
        v_out_new = a_out * prev + (1 - a_out) * v_out                        # (B, ny, M)
        y_next = self.norm_outputs.inverse(o)                                 # (B, ny), physical
        return torch.cat([y_next, v_in_new, v_h_new, v_out_new.reshape(x.shape[0], -1)], dim=1)

    def initial_state(self, y0: Tensor, u0: Tensor) -> Tensor:
        """State (B, nx) at rest: memories equal to the current (normalised) values."""
        s_in = torch.cat([self.norm_inputs(u0), self.norm_outputs(y0)], dim=1)  # (B, n_in)
        h = self.act(self.hid(s_in) + self.hid_mem(s_in))                       # (B, H)
        v_out = self.norm_outputs(y0).unsqueeze(-1).expand(-1, -1, self.n_out_memory)
        return torch.cat([y0, s_in, h, v_out.reshape(y0.shape[0], -1)], dim=1)

    def parameter_counts(self) -> dict:
        conn = sum(m.weight.numel() for m in (self.hid, self.hid_mem, self.out, self.out_mem))
        mem = self.alpha_in.numel() + self.alpha_h.numel() + self.alpha_out.numel()
        return {
            "trainable": sum(p.numel() for p in self.parameters() if p.requires_grad),
            "connection_weights": conn,
            "memory_coefficients": mem,
            "output_memory_weights": self.beta_out.numel(),
            "biases": self.hid.bias.numel() + self.out.bias.numel(),
            "weights_seed_convention": conn + mem,
        }

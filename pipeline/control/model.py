"""The discrete-time model a controller is designed from: ``x(k+1) = f(x(k), u(k))`` in float64 NumPy.

Contract: a :class:`ControlModel` has ``nx``, ``nu``, ``ts``, ``state_names``, ``input_names``,
``output_names`` and

* ``f(x (nx,), u (nu,)) -> (nx,)``: one step, physical units;
* ``jacobians(x, u) -> (A (nx, nx), B (nx, nu))``: ``df/dx``, ``df/du`` at ``(x, u)``;
* ``output_index``: the state index of each output (CE 150: psi, phi);
* optionally ``weighted_hessian(x, u, lam) -> (nx + nu, nx + nu)``: ``d^2 (lam . f) / d[x, u]^2``, the
  dynamics' curvature the MPC's Newton pass uses (:class:`MLPControlModel` has it, analytic; a model
  without it gets Gauss-Newton passes).

:class:`MLPControlModel` is the trained ``nnss`` black box (seed 000 eq. 1) read out of its torch
module into NumPy: the same features (the trigonometric layer), normalisation, MLP and
integration as :class:`pipeline.models.nnss.NNSSModel`, with **analytic** Jacobians (seed eq. 3
computes them symbolically; here by the chain rule through the layers). :class:`GrayBoxControlModel`
is the CE 150 nominal model (datasheet or identified parameters) integrated over one sample by
RK4, with the Jacobians of that map (RK4's sensitivities of the analytic continuous-time ones). Both are plain data once built (no torch at run time), so
the same numbers go to the C code of the deploy stage. :class:`DelayedControlModel` is any of them
behind a line of ``delay`` samples of input delay (the loop's timing: the host-in-the-loop
protocol's one sample, the rig's transport delay), the state extended by the inputs in flight.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from pipeline.errors import RigtwinError

__all__ = ["ControlError", "ControlModel", "MLPControlModel", "GrayBoxControlModel", "DelayedControlModel",
           "from_dynamical_model"]


class ControlError(RigtwinError, ValueError):
    """A controller cannot be designed or run: bad settings, no operating point, an unstable design."""


class ControlModel(Protocol):
    nx: int
    nu: int
    ts: float
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    output_index: tuple[int, ...]

    def f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray: ...

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


_ACT = {
    "sigmoid": (lambda a: 1.0 / (1.0 + np.exp(-a)), lambda h: h * (1.0 - h)),
    "tanh": (np.tanh, lambda h: 1.0 - h * h),
}
#: the activation's second derivative, in terms of its value h
_D2ACT = {"sigmoid": lambda h: h * (1.0 - h) * (1.0 - 2.0 * h), "tanh": lambda h: -2.0 * h * (1.0 - h * h)}


@dataclass(frozen=True)
class MLPControlModel:
    """The ``nnss`` model as arrays (see the module docstring); build with :meth:`from_nnss`."""

    ts: float
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    weights: tuple[np.ndarray, ...]      # per layer (n_out, n_in)
    biases: tuple[np.ndarray, ...]
    activation: str
    mean_in: np.ndarray
    std_in: np.ndarray
    mean_out: np.ndarray
    std_out: np.ndarray
    net_idx: tuple[int, ...]             # states the net predicts, in its output order
    trig: tuple[bool, ...]               # per net state: enters as (sin, cos)
    int_idx: tuple[int, ...]             # integrated states ...
    vel_idx: tuple[int, ...]             # ... and their velocities
    increments: bool
    integration: str                     # mean | explicit

    @property
    def nx(self) -> int:
        return len(self.state_names)

    @property
    def nu(self) -> int:
        return len(self.input_names)

    @property
    def output_index(self) -> tuple[int, ...]:
        return tuple(self.state_names.index(o) for o in self.output_names)

    @classmethod
    def from_nnss(cls, model: Any) -> "MLPControlModel":
        import torch

        if getattr(model, "family", None) != "nnss":
            raise ControlError(f"MLPControlModel: expected an nnss model, got family {getattr(model, 'family', None)!r}")
        linears = [m for m in model.net if isinstance(m, torch.nn.Linear)]
        as64 = lambda t: t.detach().cpu().double().numpy().copy()  # noqa: E731
        return cls(ts=float(model.ts), state_names=tuple(model.state_names), input_names=tuple(model.input_names),
                   output_names=tuple(model.output_names), weights=tuple(as64(m.weight) for m in linears),
                   biases=tuple(as64(m.bias) for m in linears), activation=model.activation,
                   mean_in=as64(model.norm_inputs.mean), std_in=as64(model.norm_inputs.std),
                   mean_out=as64(model.norm_outputs.mean), std_out=as64(model.norm_outputs.std),
                   net_idx=tuple(model._net_idx), trig=tuple(model._trig), int_idx=tuple(model._int_idx),
                   vel_idx=tuple(model._vel_idx), increments=bool(model.increments), integration=model.integration)

    # ------------------------------------------------------------------ evaluation

    def _features(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Net features (nf,) and d features / d [x, u] (nf, nx + nu)."""
        nx, nu = self.nx, self.nu
        cols: list[float] = []
        rows: list[np.ndarray] = []
        for i, trig in zip(self.net_idx, self.trig):
            if trig:
                s, c = np.sin(x[i]), np.cos(x[i])
                cols += [s, c]
                r1, r2 = np.zeros(nx + nu), np.zeros(nx + nu)
                r1[i], r2[i] = c, -s
                rows += [r1, r2]
            else:
                cols.append(x[i])
                r = np.zeros(nx + nu)
                r[i] = 1.0
                rows.append(r)
        for j in range(nu):
            cols.append(u[j])
            r = np.zeros(nx + nu)
            r[nx + j] = 1.0
            rows.append(r)
        return np.asarray(cols), np.asarray(rows)

    def _net(self, feats: np.ndarray, want_jac: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """De-normalised net output (n_out,) and its Jacobian wrt the features (n_out, nf)."""
        act, dact = _ACT[self.activation]
        h = (feats - self.mean_in) / self.std_in
        jac = np.diag(1.0 / self.std_in) if want_jac else None
        for W, b in zip(self.weights[:-1], self.biases[:-1]):
            h = act(W @ h + b)
            if want_jac:
                jac = (dact(h)[:, None] * W) @ jac
        out = (self.weights[-1] @ h + self.biases[-1]) * self.std_out + self.mean_out
        if want_jac:
            jac = (self.std_out[:, None] * self.weights[-1]) @ jac
        return out, jac

    def _next(self, x: np.ndarray, out: np.ndarray, d_out: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        nx, nu = self.nx, self.nu
        xn = np.empty(nx)
        J = np.zeros((nx, nx + nu)) if d_out is not None else None
        for j, i in enumerate(self.net_idx):
            xn[i] = out[j] + (x[i] if self.increments else 0.0)
            if J is not None:
                J[i] = d_out[j]
                if self.increments:
                    J[i, i] += 1.0
        for i, iv in zip(self.int_idx, self.vel_idx):
            if self.integration == "mean":
                xn[i] = x[i] + self.ts * 0.5 * (x[iv] + xn[iv])
                if J is not None:
                    J[i] = self.ts * 0.5 * J[iv]
                    J[i, iv] += self.ts * 0.5
            else:
                xn[i] = x[i] + self.ts * xn[iv]
                if J is not None:
                    J[i] = self.ts * J[iv]
            if J is not None:
                J[i, i] += 1.0
        return xn, J

    def f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x, u = np.asarray(x, float), np.asarray(u, float)
        feats, _ = self._features(x, u)
        out, _ = self._net(feats, False)
        return self._next(x, out, None)[0]

    def f_and_jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, u = np.asarray(x, float), np.asarray(u, float)
        feats, dfeat = self._features(x, u)
        out, dnet = self._net(feats, True)
        xn, J = self._next(x, out, dnet @ dfeat)
        return xn, J[:, : self.nx], J[:, self.nx:]

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        _, A, B = self.f_and_jacobians(x, u)
        return A, B

    def weighted_hessian(self, x: np.ndarray, u: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """``d^2 (lam . f(x, u)) / d[x, u]^2`` (nx + nu, nx + nu): the dynamics' second-order term of
        a DDP step (the ``lam``-weighted curvature of the network, its trigonometric features included;
        the integration and increments are linear in the net's outputs and add none)."""
        x, u, lam = np.asarray(x, float), np.asarray(u, float), np.asarray(lam, float)
        act, dact = _ACT[self.activation]
        d2act = _D2ACT[self.activation]
        mu = lam[list(self.net_idx)].copy()           # the weight of each net output in lam . f
        pos = {i: j for j, i in enumerate(self.net_idx)}
        for i in self.int_idx:                        # an integrated state the net sees: its integral replaces
            if i in pos:                              # the net's prediction, whose weight is 0
                mu[pos[i]] = 0.0
        for i, iv in zip(self.int_idx, self.vel_idx):
            mu[pos[iv]] += lam[i] * (0.5 * self.ts if self.integration == "mean" else self.ts)
        feats, dfeat = self._features(x, u)
        h = (feats - self.mean_in) / self.std_in       # normalised features
        Jh = np.eye(len(h))                            # d h / d normalised features
        layers = []
        for W, b in zip(self.weights[:-1], self.biases[:-1]):
            Ja = W @ Jh                                # d pre-activation / d normalised features
            h = act(W @ h + b)
            layers.append((W, h, Ja))
            Jh = dact(h)[:, None] * Ja
        adj = (mu * self.std_out) @ self.weights[-1]   # d (mu . out) / d the last hidden layer
        Hn = np.zeros((len(feats), len(feats)))
        for W, h, Ja in reversed(layers):
            Hn += Ja.T @ ((adj * d2act(h))[:, None] * Ja)
            adj = (adj * dact(h)) @ W                  # to the layer's input
        scale = 1.0 / self.std_in                      # d normalised / d raw feature
        D = scale[:, None] * dfeat                     # d normalised features / d [x, u]
        H = D.T @ Hn @ D
        f = 0
        for i, trig in zip(self.net_idx, self.trig):  # the features' own curvature: sin'' = -sin, cos'' = -cos
            if trig:
                H[i, i] += adj[f] * scale[f] * -np.sin(x[i]) + adj[f + 1] * scale[f + 1] * -np.cos(x[i])
                f += 2
            else:
                f += 1
        return 0.5 * (H + H.T)


@dataclass(frozen=True)
class GrayBoxControlModel:
    """The CE 150 nominal model (``params``: datasheet or identified) over one sample, RK4."""

    params: Any = None
    ts: float = 0.05
    substeps: int = 10

    state_names = ("omega_m", "psi", "dpsi", "omega_t", "dphi", "phi")
    input_names = ("u_m", "u_t")
    output_names = ("psi", "phi")
    nx, nu = 6, 2
    output_index = (1, 5)

    @functools.cached_property
    def _plant(self) -> Any:
        """The nominal plant, built once (f and the Jacobians run once per MPC stage and EKF step)."""
        from pipeline.plants.ce150 import CE150Nominal, CE150Params

        return CE150Nominal(self.params if self.params is not None else CE150Params())

    def f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.asarray(self._plant.step(np.asarray(x, float), np.asarray(u, float), self.ts, self.substeps),
                          float)

    def f_and_jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``f`` and the Jacobians of the discrete map: RK4's sensitivities, the analytic continuous-time
        Jacobians (``CE150Nominal.jacobians``; the saturation's derivative 0 outside [-1, 1]) carried
        through every stage of every substep; a stop that clamps an angle zeroes its row, and the row of
        a velocity it zeroes. The state these steps end on is ``f``'s (the same RK4, the same stops)."""
        from pipeline.plants.ce150.backends import ScalarMath

        plant, x, u = self._plant, np.asarray(x, float), np.asarray(u, float)
        p, n = plant.params, self.nx
        um, ut = float(u[0]), float(u[1])
        h = self.ts / self.substeps
        xs = x.copy()
        S = np.zeros((n, n + self.nu))
        S[:, :n] = np.eye(n)
        E = np.zeros((self.nu, n + self.nu))
        E[:, n:] = np.eye(self.nu)
        for _ in range(self.substeps):
            k, d = [], []
            xi, Si = xs, S
            for c in (0.5 * h, 0.5 * h, h, None):
                A, B = plant.jacobians(xi, u)
                k.append(np.array(plant._rhs(ScalarMath, tuple(float(v) for v in xi), um, ut)))  # as step() does
                d.append(A @ Si + B @ E)
                if c is not None:
                    xi, Si = xs + c * k[-1], S + c * d[-1]
            xs = xs + (h / 6.0) * (k[0] + 2.0 * k[1] + 2.0 * k[2] + k[3])
            S = S + (h / 6.0) * (d[0] + 2.0 * d[1] + 2.0 * d[2] + d[3])
            for ia, iv, low, high in ((1, 2, p.psi_low, p.psi_high), (5, 4, p.phi_low, p.phi_high)):
                if xs[ia] >= high or xs[ia] <= low:
                    outward = xs[iv] > 0.0 if xs[ia] >= high else xs[iv] < 0.0
                    xs[ia] = high if xs[ia] >= high else low
                    S[ia] = 0.0
                    if outward:
                        xs[iv] = 0.0
                        S[iv] = 0.0
        return xs, S[:, :n], S[:, n:]

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        _, A, B = self.f_and_jacobians(x, u)
        return A, B


class DelayedControlModel:
    """``base`` with ``delay`` samples of input delay: an input given at sample k acts from k + delay.

    State ``[x; u(k-1); ...; u(k-delay)]`` (newest first; names ``<input>_d1`` ...), so
    ``f([x; b], u) = [base.f(x, b_oldest); u; b_1 .. b_(delay-1)]`` and the Jacobians are the base
    model's placed in the shift structure. ``delay = 0`` is the base model itself (same numbers).
    The inputs in flight are known to the controller that gave them: its EKF runs on ``base`` with
    the input that acts, and the delay states are filled from its own history."""

    def __init__(self, base: Any, delay: int) -> None:
        if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or delay < 0:
            raise ControlError(f"DelayedControlModel: delay: expected an integer >= 0 samples, got {delay!r}")
        self.base, self.delay = base, int(delay)
        self.ts, self.nu = base.ts, base.nu
        self.nx = base.nx + self.delay * base.nu
        self.state_names = tuple(base.state_names) + tuple(
            f"{name}_d{i + 1}" for i in range(self.delay) for name in base.input_names)
        self.input_names, self.output_names = tuple(base.input_names), tuple(base.output_names)
        self.output_index = tuple(base.output_index)

    def extend(self, x: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """The extended state of base state ``x`` and the inputs in flight (delay, nu), newest first."""
        return np.concatenate([np.asarray(x, float), np.asarray(inputs, float).reshape(-1)])

    def _split(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = np.asarray(z, float)
        return z[: self.base.nx], z[self.base.nx:].reshape(self.delay, self.nu)

    def f(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        if not self.delay:
            return np.asarray(self.base.f(z, u), float)
        x, buf = self._split(z)
        u = np.asarray(u, float)
        return np.concatenate([np.asarray(self.base.f(x, buf[-1]), float), u, buf[:-1].reshape(-1)])

    def f_and_jacobians(self, z: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        base, d, m = self.base, self.delay, self.nu
        x, buf = self._split(z)
        u = np.asarray(u, float)
        acting = buf[-1] if d else u
        if hasattr(base, "f_and_jacobians"):
            xn, A0, B0 = base.f_and_jacobians(x, acting)
        else:
            xn = np.asarray(base.f(x, acting), float)
            A0, B0 = base.jacobians(x, acting)
        if not d:
            return np.asarray(xn, float), np.asarray(A0, float), np.asarray(B0, float)
        n = base.nx
        A, B = np.zeros((self.nx, self.nx)), np.zeros((self.nx, m))
        A[:n, :n] = A0
        A[:n, n + (d - 1) * m:] = B0                       # the oldest input in flight acts now
        B[n:n + m] = np.eye(m)                             # the new input enters the line
        for i in range(1, d):
            A[n + i * m:n + (i + 1) * m, n + (i - 1) * m:n + i * m] = np.eye(m)
        return np.concatenate([xn, u, buf[:-1].reshape(-1)]), A, B

    def jacobians(self, z: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        _, A, B = self.f_and_jacobians(z, u)
        return A, B

    @property
    def has_hessian(self) -> bool:
        return hasattr(self.base, "weighted_hessian")

    def weighted_hessian(self, z: np.ndarray, u: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """The base model's ``weighted_hessian`` placed on ``[x; acting input]`` (the line is linear)."""
        base, d, m = self.base, self.delay, self.nu
        x, buf = self._split(z)
        u = np.asarray(u, float)
        lam = np.asarray(lam, float)
        Hb = base.weighted_hessian(x, buf[-1] if d else u, lam[: base.nx])
        if not d:
            return Hb
        n, N = base.nx, self.nx + m
        idx = list(range(n)) + list(range(n + (d - 1) * m, n + d * m))
        H = np.zeros((N, N))
        H[np.ix_(idx, idx)] = Hb
        return H


def from_dynamical_model(model: Any) -> MLPControlModel:
    """The control view of a trained model (``nnss`` only: the seed's controllers are designed from it)."""
    return MLPControlModel.from_nnss(model)

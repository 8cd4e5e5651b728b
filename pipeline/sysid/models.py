"""The model families rigtwin fits to input/output benchmark data (only ``u`` and ``y`` are measured).

Contract
--------
Every family is an :class:`IOModel`: a ``torch.nn.Module`` in **physical units** at both ends
(normalisation inside, from the training data, stored in its config) with

- ``n_past``: how many past samples of ``u`` and ``y`` its initial state needs;
- ``initial_state(u_past (B, n_past, nu), y_past (B, n_past, ny)) -> x (B, nx)``: the state at
  the first predicted sample ``k`` from ``u(k-n_past .. k-1)``, ``y(k-n_past .. k-1)``;
- ``simulate(x, u (B, T, nu)) -> y (B, T, ny)``: the free-run (simulation) prediction of
  ``y(k .. k+T-1)`` from ``u(k .. k+T-1)``, the model fed its own predictions;
- ``config()`` (JSON) / :func:`from_config`; the weights are the ``state_dict`` (safetensors).

Families (:data:`FAMILIES`):

- ``nnss``: the neural state-space model with an encoder (the SUBNET structure of Beintema,
  Schoukens & Tóth 2023): ``[x(j+1); y(j+1)] = W [x(j); u(j)] + MLP([x(j); u(j)])`` (a linear map
  beside a tanh MLP, in normalised units; one evaluation gives the next state and output, so
  ``y(j+1)`` depends on ``x(j), u(j)`` only), ``x(k-1) = encoder(u_past, y_past)`` (linear map plus a
  tanh MLP).
- ``narx``: the tapped-delay model of :class:`pipeline.models.narx.NARXModel` (seed 001's
  Narendra model), trained here on its simulation error; its state is the delay lines, filled from
  the measured past (no encoder).
- ``gru``: a GRU cell as the state update, ``y = C x + c``, the same encoder as ``nnss``.
- ``pnarx``: a polynomial NARX model, ``y(j) = theta^T phi(y(j-1) .. y(j-na), u(j-1) .. u(j-nb))``
  with ``phi`` every monomial of the (normalised) regressors up to ``degree`` (the constant
  included); :meth:`IOModel.initialise` sets ``theta`` by least squares on the one-step (equation)
  error of the training records, and training then refines it on the simulation error like every
  other family. Its state is the delay lines, filled from the measured past (no encoder). With
  ``terms: K`` it keeps only ``K`` of the monomials, chosen by forward orthogonal least squares
  (FROLS: Billings, Chen & Korenberg 1989; the error-reduction ratio of each candidate after
  orthogonalising it against those already chosen, greedily) on the same one-step regression, then
  fitted by least squares on them; the chosen monomials are part of its structure (``selected``,
  their indices in the full list, in the order chosen), so a saved model rebuilds them. With
  ``nonlinear: [qy, qu]`` the monomials of degree 2 and up use only ``y(j-1) .. y(j-qy)`` and
  ``u(j-1) .. u(j-qu)`` (the constant and every linear term stay): long linear lags beside a
  nonlinearity of few regressors, as in an oscillator with a nonlinear spring (Silverbox: a cubic
  in the last outputs). ``initialise(records, refine=N)`` then refines ``theta`` by up to ``N``
  Levenberg-Marquardt iterations on the **simulation** error over the whole training records
  (float64, the Jacobian from the sensitivity recursion ``dy(j)/dtheta = phi(j) + sum_i
  df/dy(j-i) dy(j-i)/dtheta``; Ljung 1999, ch. 10.2 on output-error models): the prediction-error
  optimum of a linear-in-parameters model is not its simulation-error optimum, and gradient steps
  on short windows approach the latter slowly.

:meth:`IOModel.initialise` is the hook a family with a closed-form start uses (after the
normalisation is set, before gradient training); the others keep their seeded random weights.
"""

from __future__ import annotations

from typing import Any, ClassVar, Sequence

import itertools
import logging
import math
import time

import numpy as np
import torch
from torch import Tensor, nn

from pipeline.models.base import ModelError, Normaliser, check_hidden, check_int
from pipeline.models.narx import NARXModel

__all__ = ["IOModel", "NNSSEncoder", "NARXIO", "GRUEncoder", "PolyNARX", "FAMILIES", "build", "from_config", "frols",
           "pnarx_monomials"]

_log = logging.getLogger(__name__)

#: Seconds between two progress lines of the output-error refinement.
_PROGRESS_EVERY_S = 10.0


def _mlp(n_in: int, hidden: Sequence[int], n_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for n in hidden:
        layers += [nn.Linear(n_in, n), nn.Tanh()]
        n_in = n
    layers.append(nn.Linear(n_in, n_out))
    return nn.Sequential(*layers)


class _ResNet(nn.Module):
    """``W v + MLP(v)``: a linear map beside a tanh MLP (SUBNET's ``MLP_res_net``)."""

    def __init__(self, n_in: int, hidden: Sequence[int], n_out: int) -> None:
        super().__init__()
        self.linear = nn.Linear(n_in, n_out, bias=False)
        self.net = _mlp(n_in, hidden, n_out)

    def forward(self, v: Tensor) -> Tensor:
        return self.linear(v) + self.net(v)


class IOModel(nn.Module):
    """Base of the input/output families: names, normalisers and the shared checks."""

    family: ClassVar[str] = ""

    def __init__(self, *, ts: float, n_past: int, normalisation: dict | None = None) -> None:
        super().__init__()
        who = type(self).__name__
        if not isinstance(ts, (int, float)) or isinstance(ts, bool) or not ts > 0:
            raise ModelError(f"{who}: ts: expected a number > 0 s, got {ts!r}")
        self.ts = float(ts)
        self.n_past = check_int(who, "n_past", n_past, 1)
        norm = dict(normalisation or {})
        unknown = sorted(set(norm) - {"u", "y"})
        if unknown:
            raise ModelError(f"{who}: normalisation: unknown key {unknown[0]!r}; expected 'u' and 'y'")
        self.norm_u = Normaliser(1, **norm.get("u", {}), who=f"{who}: normalisation.u")
        self.norm_y = Normaliser(1, **norm.get("y", {}), who=f"{who}: normalisation.y")

    def set_normalisation(self, u: Tensor, y: Tensor) -> None:
        """Zero mean, unit std of ``u`` and ``y`` (training data, physical units)."""
        for key, v in (("u", u), ("y", y)):
            std = float(v.std())
            setattr(self, f"norm_{key}", Normaliser(1, [float(v.mean())], [std if std > 1e-12 else 1.0]))

    def structure(self) -> dict:
        raise NotImplementedError

    def initialise(self, records: Sequence[tuple[Tensor, Tensor]], *, refine: int = 0) -> None:
        """A closed-form start from the training records ``(u (N, 1), y (N, 1))`` in physical units,
        called after :meth:`set_normalisation`; the default keeps the seeded random weights.
        ``refine``: iterations of a deterministic refinement where the family has one (``pnarx``)."""

    def config(self) -> dict:
        return {"family": self.family, "ts": self.ts, "n_past": self.n_past, "structure": self.structure(),
                "normalisation": {"u": self.norm_u.to_config(), "y": self.norm_y.to_config()}}

    def _check(self, name: str, v: Tensor, length: int | None) -> None:
        if v.ndim != 3 or v.shape[2] != 1 or (length is not None and v.shape[1] != length):
            want = f"(B, {length if length is not None else 'T'}, 1)"
            raise ModelError(f"{type(self).__name__}: {name}: expected shape {want}, got {tuple(v.shape)}")

    def parameter_count(self) -> int:
        return sum(p.numel() for p in self.parameters())


class _EncodedStateSpace(IOModel):
    """Encoder + a state update that also gives the next output (the ``nnss`` and ``gru`` families).

    The encoder estimates ``x(k-1)`` from the past window; each step maps ``(x(j), u(j))`` to
    ``(x(j+1), y(j+1))``, so the first step uses the last past input ``u(k-1)`` and the prediction of
    ``y(k .. k+T-1)`` uses ``u(k-1 .. k+T-2)`` (strictly proper: ``y(j)`` never sees ``u(j)``).
    One network evaluation per step gives both (half the work of separate ``f`` and ``h``)."""

    def __init__(self, *, ts: float, n_past: int = 20, nx: int = 4, hidden: Sequence[int] = (64, 64),
                 normalisation: dict | None = None) -> None:
        super().__init__(ts=ts, n_past=n_past, normalisation=normalisation)
        who = type(self).__name__
        self.nx = check_int(who, "nx", nx, 1)
        self.hidden = check_hidden(who, hidden)
        self.encoder = _ResNet(2 * self.n_past, self.hidden, self.nx)

    def structure(self) -> dict:
        return {"nx": self.nx, "hidden": list(self.hidden)}

    def initial_state(self, u_past: Tensor, y_past: Tensor) -> Tensor:
        """``[x(k-1), u(k-1)]`` (normalised): the encoder's state and the input still to apply."""
        self._check("u_past", u_past, self.n_past)
        self._check("y_past", y_past, self.n_past)
        un = self.norm_u(u_past)
        z = torch.cat([un.flatten(1), self.norm_y(y_past).flatten(1)], dim=1)
        return torch.cat([self.encoder(z), un[:, -1]], dim=1)

    def step(self, x: Tensor, un: Tensor) -> tuple[Tensor, Tensor]:
        """``(x(j+1), y(j+1))`` (normalised) from ``x(j)`` and the normalised ``u(j)``."""
        raise NotImplementedError

    def simulate(self, x: Tensor, u: Tensor) -> Tensor:
        self._check("u", u, None)
        un = self.norm_u(u)
        state, pending = x[:, :-1], x[:, -1:]
        out = []
        for k in range(u.shape[1]):
            state, y = self.step(state, pending)
            out.append(y)
            pending = un[:, k]
        return self.norm_y.inverse(torch.stack(out, dim=1))


class NNSSEncoder(_EncodedStateSpace):
    """``nnss``: ``[x(j+1); y(j+1)] = W [x; u] + MLP([x; u])`` (see the module docstring); with
    ``increments`` the network gives ``x(j+1) - x(j)`` (an integrator is then the zero map: the form for
    finely sampled plants whose state moves little per sample)."""

    family = "nnss"

    def __init__(self, *, increments: bool = False, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if not isinstance(increments, bool):
            raise ModelError(f"NNSSEncoder: increments: expected a bool, got {increments!r}")
        self.increments = increments
        self.f = _ResNet(self.nx + 1, self.hidden, self.nx + 1)
        if increments:   # start near the identity map: a long free run of the fresh model stays finite
            with torch.no_grad():
                self.f.linear.weight[: self.nx].zero_()
                self.f.net[-1].weight[: self.nx].mul_(0.01)
                self.f.net[-1].bias[: self.nx].zero_()

    def structure(self) -> dict:
        return {**super().structure(), "increments": self.increments}

    def step(self, x: Tensor, un: Tensor) -> tuple[Tensor, Tensor]:
        o = self.f(torch.cat([x, un], dim=1))
        nxt = x + o[:, : self.nx] if self.increments else o[:, : self.nx]
        return nxt, o[:, self.nx:]


class GRUEncoder(_EncodedStateSpace):
    """``gru``: ``x(j+1) = GRUCell(u(j), x(j))``, ``y(j+1) = C x(j+1) + c`` (see the module docstring)."""

    family = "gru"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.cell = nn.GRUCell(1, self.nx)
        self.head = nn.Linear(self.nx, 1)

    def step(self, x: Tensor, un: Tensor) -> tuple[Tensor, Tensor]:
        x = self.cell(un, x)
        return x, self.head(x)


class NARXIO(IOModel):
    """``narx``: :class:`~pipeline.models.narx.NARXModel` on the benchmark's signals (module docstring)."""

    family = "narx"

    def __init__(self, *, ts: float, n_past: int = 10, n_u_past: int | None = None, hidden: Sequence[int] = (64, 64),
                 normalisation: dict | None = None) -> None:
        super().__init__(ts=ts, n_past=n_past, normalisation=normalisation)
        self.hidden = check_hidden(type(self).__name__, hidden)
        self.n_u_past = self.n_past - 1 if n_u_past is None else check_int("NARXIO", "n_u_past", n_u_past, 0,
                                                                            self.n_past - 1)
        self.net = NARXModel(ts=self.ts, names={"inputs": ["u"], "outputs": ["y"]}, n_u_past=self.n_u_past,
                             n_y_past=self.n_past, hidden=self.hidden, activation="tanh")

    def structure(self) -> dict:
        return {"n_u_past": self.n_u_past, "hidden": list(self.hidden)}

    def _sync_norm(self) -> None:
        for key, mine in (("inputs", self.norm_u), ("outputs", self.norm_y)):
            self.net.set_normalisation(key, mine.mean.tolist(), mine.std.tolist())

    def set_normalisation(self, u: Tensor, y: Tensor) -> None:
        super().set_normalisation(u, y)
        self._sync_norm()

    def initial_state(self, u_past: Tensor, y_past: Tensor) -> Tensor:
        """The delay lines at ``k - 1``: ``y(k-1) .. y(k-n_past)``, ``u(k-2) .. u(k-1-n_u_past)``; the
        last past input ``u(k-1)`` is kept as the first input of :meth:`simulate`'s sequence."""
        self._check("u_past", u_past, self.n_past)
        self._check("y_past", y_past, self.n_past)
        x = self.net.delay_state(y_past, u_past[:, :-1]) if self.n_u_past else self.net.delay_state(
            y_past, u_past[:, :0])
        return torch.cat([x, u_past[:, -1]], dim=1)          # the pending input u(k-1) rides along

    def simulate(self, x: Tensor, u: Tensor) -> Tensor:
        self._check("u", u, None)
        state, pending = x[:, :-1], x[:, -1:]
        out = []
        for k in range(u.shape[1]):
            state = self.net.step(state, pending)          # y(k) from y(k-1..), u(k-1..)
            out.append(state[:, :1])
            pending = u[:, k]
        return torch.stack(out, dim=1)


class PolyNARX(IOModel):
    """``pnarx``: the polynomial NARX model of the module docstring, least-squares initialised."""

    family = "pnarx"

    def __init__(self, *, ts: float, n_past: int = 10, na: int = 2, nb: int = 2, degree: int = 2,
                 terms: int | None = None, selected: Sequence[int] | None = None,
                 nonlinear: Sequence[int] | None = None, normalisation: dict | None = None) -> None:
        super().__init__(ts=ts, n_past=n_past, normalisation=normalisation)
        who = type(self).__name__
        self.na = check_int(who, "na", na, 1, self.n_past)
        self.nb = check_int(who, "nb", nb, 1, self.n_past)
        self.degree = check_int(who, "degree", degree, 1, 4)
        n_reg = self.na + self.nb
        self.nonlinear = None
        if nonlinear is not None:
            if not isinstance(nonlinear, (list, tuple)) or len(nonlinear) != 2:
                raise ModelError(f"{who}: nonlinear: expected [qy, qu] (0 <= qy <= na, 0 <= qu <= nb), "
                                 f"got {nonlinear!r}")
            self.nonlinear = [check_int(who, "nonlinear[0] (qy)", nonlinear[0], 0, self.na),
                              check_int(who, "nonlinear[1] (qu)", nonlinear[1], 0, self.nb)]
        monomials = pnarx_monomials(self.na, self.nb, self.degree, self.nonlinear)
        # each monomial as `degree` indices into [regressors, 1] (the index n_reg is the constant)
        self._candidates = [list(t) + [n_reg] * (self.degree - len(t)) for t in monomials]
        n = len(self._candidates)
        self.n_terms = None if terms is None else check_int(who, "terms", terms, 1, n)
        if selected is None:
            selected = list(range(n if self.n_terms is None else self.n_terms))   # until initialise chooses
        elif self.n_terms is None or not isinstance(selected, (list, tuple)) or len(selected) != self.n_terms or \
                len(set(selected)) != len(selected) or \
                not all(isinstance(i, int) and not isinstance(i, bool) and 0 <= i < n for i in selected):
            raise ModelError(f"{who}: selected: expected {self.n_terms if self.n_terms is not None else 'terms'} "
                             f"distinct monomial indices in [0, {n}) (with terms set), got {selected!r}")
        self._select(list(selected))
        self.theta = nn.Parameter(torch.zeros(len(self.selected)))

    def _select(self, selected: list[int]) -> None:
        self.selected = selected
        self.register_buffer("terms", torch.tensor([self._candidates[i] for i in selected], dtype=torch.long),
                             persistent=False)

    def structure(self) -> dict:
        extra = {} if self.n_terms is None else {"terms": self.n_terms, "selected": list(self.selected)}
        if self.nonlinear is not None:
            extra["nonlinear"] = list(self.nonlinear)
        return {"na": self.na, "nb": self.nb, "degree": self.degree, **extra}

    def _phi(self, r: Tensor, terms: Tensor | None = None) -> Tensor:
        """The monomials (B, n_terms) of the regressors ``r`` (B, na + nb): the model's, or ``terms``'."""
        ext = torch.cat([r, torch.ones_like(r[:, :1])], dim=1)
        return ext[:, self.terms if terms is None else terms].prod(dim=2)

    def initialise(self, records: Sequence[tuple[Tensor, Tensor]], *, refine: int = 0) -> None:
        """``theta`` by least squares on the one-step error over every training sample with a full
        past (float64; ``lstsq``'s minimum-norm solution where the monomials are collinear); with
        ``terms`` set, on the monomials FROLS chooses first (:func:`frols`); then ``refine``
        Levenberg-Marquardt iterations on the simulation error (:meth:`refine_output_error`)."""
        rows, targets, normed = [], [], []
        p = max(self.na, self.nb)
        for u, y in records:
            un, yn = self.norm_u(u)[:, 0].double(), self.norm_y(y)[:, 0].double()
            if len(yn) <= p:
                continue
            normed.append((un.numpy(), yn.numpy()))
            ylags = torch.stack([yn[p - i:len(yn) - i] for i in range(1, self.na + 1)], dim=1)
            ulags = torch.stack([un[p - i:len(un) - i] for i in range(1, self.nb + 1)], dim=1)
            rows.append(torch.cat([ylags, ulags], dim=1))
            targets.append(yn[p:])
        if not rows:
            raise ModelError(f"PolyNARX: initialise: expected a training record longer than {p} samples")
        r = torch.cat(rows)
        target = torch.cat(targets).numpy()
        if self.n_terms is not None:
            chosen = frols(self._phi(r, torch.tensor(self._candidates, dtype=torch.long)).numpy(), target, self.n_terms)
            if len(chosen) < self.n_terms:
                raise ModelError(f"PolyNARX: terms: expected at most {len(chosen)} (the monomials linearly "
                                 f"independent on the training records), got {self.n_terms}")
            self._select(chosen)
        phi = self._phi(r).numpy()
        theta = np.linalg.lstsq(phi, target, rcond=None)[0]
        if refine > 0:
            theta = self.refine_output_error(normed, theta, refine, phi=phi, target=target)
        with torch.no_grad():
            self.theta.copy_(torch.as_tensor(theta, dtype=self.theta.dtype))

    def _free_run(self, theta: np.ndarray, un: np.ndarray, yn: np.ndarray) -> np.ndarray | None:
        """The free run (float64, normalised) over a whole record from its first ``max(na, nb)``
        measured outputs; ``None`` where it leaves ``|y| < 1e6``."""
        na, nb, p = self.na, self.nb, max(self.na, self.nb)
        terms = self.terms.numpy()
        ext = np.ones(na + nb + 1)
        y_hat = np.array(yn, dtype=np.float64, copy=True)
        for k in range(p, len(yn)):
            ext[:na] = y_hat[k - na:k][::-1]
            ext[na:na + nb] = un[k - nb:k][::-1]
            v = float(ext[terms].prod(axis=1) @ theta)
            if not abs(v) < 1e6:
                return None
            y_hat[k] = v
        return y_hat

    def _sensitivity(self, theta: np.ndarray, un: np.ndarray, y_hat: np.ndarray) -> np.ndarray:
        """``d y_hat(j) / d theta`` (N, n_terms) along a free run ``y_hat`` (zero over the given past)."""
        na, nb, p, n = self.na, self.nb, max(self.na, self.nb), len(y_hat)
        terms = self.terms.numpy()
        m = n - p
        ext = np.ones((m, na + nb + 1))
        for i in range(na):
            ext[:, i] = y_hat[p - 1 - i:n - 1 - i]
        for i in range(nb):
            ext[:, na + i] = un[p - 1 - i:n - 1 - i]
        factors = ext[:, terms]                                   # (m, K, D)
        phi = factors.prod(axis=2)
        a = np.zeros((m, na))                                     # d y_hat(j) / d y_hat(j-1-i)
        for i in range(na):
            d = np.zeros_like(phi)
            for j in range(terms.shape[1]):
                hit = terms[:, j] == i
                if hit.any():
                    others = np.delete(factors[:, hit], j, axis=2).prod(axis=2)
                    d[:, hit] += others
            a[:, i] = d @ theta
        s = np.zeros((n, len(theta)))
        for k in range(p, n):
            s[k] = phi[k - p] + a[k - p] @ s[k - na:k][::-1]
        return s

    def refine_output_error(self, records: Sequence[tuple[np.ndarray, np.ndarray]], theta: np.ndarray,
                            iterations: int, *, phi: np.ndarray | None = None,
                            target: np.ndarray | None = None) -> np.ndarray:
        """``theta`` after up to ``iterations`` Levenberg-Marquardt steps on the mean squared
        simulation error over ``records`` (``(u, y)`` normalised, float64), each from its first
        ``max(na, nb)`` measured outputs; a step is taken only where it lowers that error, so the
        result is never worse than the start. Where the start's free run diverges and ``phi``,
        ``target`` (the one-step regression) are given, it starts from the least squares of the
        constant and linear terms alone; where that diverges too, ``theta`` is returned unchanged
        (a warning says so)."""
        p = max(self.na, self.nb)
        records = [(u, y) for u, y in records if len(y) > p]

        def cost(th: np.ndarray) -> tuple[float, list[np.ndarray] | None, np.ndarray | None]:
            """The mean squared free-run error, the free runs and their errors (inf, None, None: diverged)."""
            runs = []
            for u, y in records:
                y_hat = self._free_run(th, u, y)
                if y_hat is None:
                    return math.inf, None, None
                runs.append(y_hat)
            e = np.concatenate([(r - y)[p:] for r, (_, y) in zip(runs, records)])
            return float(np.mean(e ** 2)), runs, e

        theta = np.asarray(theta, dtype=np.float64)
        c, runs, err = cost(theta)
        if runs is None and phi is not None and target is not None:
            linear = [j for j, t in enumerate(self.terms.tolist()) if sum(i != self.na + self.nb for i in t) <= 1]
            start = np.zeros_like(theta)
            start[linear] = np.linalg.lstsq(phi[:, linear], target, rcond=None)[0]
            c, runs, err = cost(start)
            if runs is not None:
                _log.info("pnarx: the least-squares start diverges in free run; refining from its linear terms")
                theta = start
        if runs is None:
            _log.warning("pnarx: output-error refinement skipped: the start's free run diverges over the training "
                         "records")
            return theta
        lam, t0, last = 1e-3, time.monotonic(), time.monotonic()
        c0 = c
        for it in range(1, iterations + 1):
            jac = np.concatenate([self._sensitivity(theta, u, r)[p:] for r, (u, _) in zip(runs, records)])
            h, g = jac.T @ jac, jac.T @ err
            step_taken = False
            while lam < 1e10:
                try:
                    delta = np.linalg.solve(h + lam * np.diag(np.diag(h) + 1e-12), -g)
                except np.linalg.LinAlgError:
                    lam *= 10.0
                    continue
                c_new, runs_new, err_new = cost(theta + delta)
                if c_new < c:
                    step_taken = True
                    break
                lam *= 10.0
            if not step_taken:
                break
            converged = (c - c_new) <= 1e-9 * c
            theta, c, runs, err, lam = theta + delta, c_new, runs_new, err_new, max(lam / 10.0, 1e-9)
            now = time.monotonic()
            if now - last >= _PROGRESS_EVERY_S or it == iterations or converged:
                _log.info("pnarx: output-error refinement %d/%d: training free-run RMSE %.4g (normalised; %.4g at "
                          "the start), %.0f s", it, iterations, math.sqrt(c), math.sqrt(c0), now - t0)
                last = now
            if converged:
                break
        return theta

    def initial_state(self, u_past: Tensor, y_past: Tensor) -> Tensor:
        """``[y(k-1) .. y(k-na), u(k-1) .. u(k-nb)]`` (normalised) from the last past samples."""
        self._check("u_past", u_past, self.n_past)
        self._check("y_past", y_past, self.n_past)
        yn, un = self.norm_y(y_past)[:, :, 0], self.norm_u(u_past)[:, :, 0]
        return torch.cat([yn.flip(1)[:, : self.na], un.flip(1)[:, : self.nb]], dim=1)

    def simulate(self, x: Tensor, u: Tensor) -> Tensor:
        self._check("u", u, None)
        un = self.norm_u(u)[:, :, 0]
        ys, us = x[:, : self.na], x[:, self.na:]
        out = []
        for k in range(u.shape[1]):
            y = self._phi(torch.cat([ys, us], dim=1)) @ self.theta          # y(k) from y(k-1..), u(k-1..)
            out.append(y)
            ys = torch.cat([y[:, None], ys[:, :-1]], dim=1)
            us = torch.cat([un[:, k:k + 1], us[:, :-1]], dim=1)
        return self.norm_y.inverse(torch.stack(out, dim=1)[:, :, None])


def pnarx_monomials(na: int, nb: int, degree: int, nonlinear: Sequence[int] | None = None) -> list[tuple[int, ...]]:
    """The candidate monomials of :class:`PolyNARX`, each a tuple of regressor indices (``0 .. na-1``
    the past outputs, ``na ..`` the past inputs; ``()`` the constant), in the order ``selected``
    indexes: every one up to ``degree``, or with ``nonlinear = [qy, qu]`` the constant and linear
    terms, then those of degree >= 2 in the first ``qy`` outputs and ``qu`` inputs."""
    n_reg = na + nb
    if nonlinear is None:
        return [c for d in range(degree + 1) for c in itertools.combinations_with_replacement(range(n_reg), d)]
    inner = list(range(nonlinear[0])) + [na + i for i in range(nonlinear[1])]
    return [()] + [(i,) for i in range(n_reg)] + \
        [c for d in range(2, degree + 1) for c in itertools.combinations_with_replacement(inner, d)]


def frols(phi: np.ndarray, target: np.ndarray, k: int) -> list[int]:
    """The ``k`` columns of ``phi`` (N, M) that forward orthogonal least squares chooses for ``target``
    (N,), in the order chosen: each step takes the column with the largest error-reduction ratio
    ``(w . t)^2 / ((w . w) (t . t))``, ``w`` the column orthogonalised (Gram-Schmidt) against those
    already chosen; a column already (numerically) in their span is never taken. Fewer than ``k``
    when no column adds a direction."""
    w = np.array(phi, dtype=np.float64, copy=True)
    t = np.asarray(target, dtype=np.float64)
    tt = float(t @ t) or 1.0
    scale = np.einsum("ij,ij->j", w, w)
    chosen: list[int] = []
    for _ in range(min(k, w.shape[1])):
        den = np.einsum("ij,ij->j", w, w)
        ok = den > 1e-10 * np.maximum(scale, 1e-300)
        ok[chosen] = False
        if not ok.any():
            break
        err = np.where(ok, (w.T @ t) ** 2 / np.where(ok, den, 1.0) / tt, -1.0)
        j = int(np.argmax(err))
        chosen.append(j)
        q = w[:, j] / np.sqrt(den[j])
        w -= np.outer(q, q @ w)
    return chosen


FAMILIES: dict[str, type[IOModel]] = {"nnss": NNSSEncoder, "narx": NARXIO, "gru": GRUEncoder, "pnarx": PolyNARX}


def build(family: str, ts: float, structure: dict, n_past: int, normalisation: dict | None = None) -> IOModel:
    """A fresh model of ``family`` (one of :data:`FAMILIES`)."""
    if family not in FAMILIES:
        raise ModelError(f"family: expected one of {sorted(FAMILIES)}, got {family!r}")
    return FAMILIES[family](ts=ts, n_past=n_past, normalisation=normalisation, **structure)


def from_config(cfg: dict) -> IOModel:
    """The model a :meth:`IOModel.config` describes (weights not included)."""
    try:
        model = build(cfg["family"], cfg["ts"], cfg["structure"], cfg["n_past"], cfg.get("normalisation"))
    except KeyError as exc:
        raise ModelError(f"model config: expected key {exc.args[0]!r}") from None
    except TypeError as exc:
        raise ModelError(f"model config: structure: {exc}") from None
    if isinstance(model, NARXIO):
        model._sync_norm()
    return model

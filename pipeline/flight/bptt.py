"""The flight networks' free run and its back-propagation through time, as one recurrence in numpy.

Contract
--------
Both families' free runs (in the network's normalised units) are one recurrence of a state ``X``::

    a_1(m)   = g(pre(m) + X(m) P)               pre(m): the input part of the first layer, bias included
    a_l(m)   = g(a_{l-1}(m) W_l^T + b_l)         the further hidden layers (Narendra networks with several)
    X(m+1)   = X(m) A + a_L(m) C + U(m)          the outputs yn(k0+1+m) are X(m+1)[:, :ny]

- Narendra: ``X`` is the output delay line ``[yn(k), yn(k-1), .., yn(k-n_y_past+1)]``; ``pre`` holds the
  input lags; ``A`` shifts the line (and, with ``increment``, adds ``yn(k)`` to the new value), ``C`` and
  ``U`` are the output layer.
- Memory Neuron Network: ``X = [yn, v_in, v_h, v_out]`` (its state, :mod:`pipeline.models.mnn`); the
  output neuron ``o`` is linear in ``X`` and the hidden activations, so the output, its memory cascade
  and the other memories' updates all fold into ``A``, ``C`` and ``U``.

:func:`_recurrence` builds ``pre, X(0), P, A, C, U`` (and the layers) from the parameters in torch, a few
dozen operations per epoch; the 150-step loop and its adjoint (:func:`_forward`, :func:`_adjoint`), each
step a handful of small products, run compiled (:mod:`pipeline.flight.kernel`: ``recurrence.c``, for one
hidden layer, where the C compiler builds it; ``$RIGTWIN_FLIGHT_KERNEL``) or in numpy (deeper networks,
no compiler, or ``RIGTWIN_FLIGHT_KERNEL=numpy``), the same arithmetic to rounding; every weight gradient
is one product over the whole record, in numpy; the matrices' gradients go back to the parameters by
autograd through the few operations that built them.

- :func:`supports`: whether ``model`` is one this module computes (a
  :class:`~pipeline.models.narx.NARXModel` or :class:`~pipeline.models.mnn.MNNModel`, sigmoid or tanh:
  every network the flight case builds).
- :func:`normalised`: batches ``(u (B, N, nu), y (B, N, ny))`` (physical, torch) as numpy arrays in the
  network's normalised units; the normalisation is fixed while training, so this is done once.
- :func:`free_run`: ``yn(k0+1 .. N-1)`` (B, N-k0-1, ny) of one normalised batch, the same arithmetic as
  the family's ``step`` fed its own predictions (the Narendra delay lines start on the measured
  ``y(k0-n_y_past+1 .. k0)`` and ``u(k0-n_u_past .. k0-1)``, the MNN's memories at rest on ``y(k0), u(k0)``).
- :func:`backward`: the free run's mean squared error over every predicted sample of every batch (the
  training loss of :func:`pipeline.flight.fit.fit_network`, ``mode="simulation"``), its gradient
  accumulated into every parameter's ``.grad``; returns the loss. :func:`backward_members` does it
  for several networks of one structure at once (a training's restarts), one recurrence with a
  members' axis: at these sizes three networks cost little more than one.

Why: these networks are so small (a few hundred weights, two 156-sample records) that autograd's cost
per operation, not arithmetic, was the training time. tests/test_flight_bptt.py checks the free runs,
losses and gradients against autograd through the families' ``step`` (1e-10 relative), both
families, both activations, with and without ``increment``, several depths and memory cascades,
batches of different lengths, with the compiled loops and with numpy's; ``benchmarks/flight_fit.py``
measures the speed-ups.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from scipy.special import expit
from torch import Tensor, nn

from pipeline.flight.kernel import Loops, loops
from pipeline.models.base import DynamicalModel
from pipeline.models.mnn import MNNModel
from pipeline.models.narx import NARXModel

__all__ = ["supports", "normalised", "free_run", "backward", "backward_members"]

Batch = tuple[np.ndarray, np.ndarray]


def supports(model: DynamicalModel) -> bool:
    """Whether this module computes ``model`` (module docstring)."""
    return isinstance(model, (NARXModel, MNNModel)) and model.activation in ("sigmoid", "tanh")


def normalised(model: DynamicalModel, batches: Sequence[tuple[Tensor, Tensor]]) -> list[Batch]:
    """``batches`` (physical units, torch) in the network's normalised units (numpy float64)."""
    with torch.no_grad():
        return [(model.norm_inputs(u).double().numpy(), model.norm_outputs(y).double().numpy()) for u, y in batches]


#: The recurrence's tensors besides the further layers, in the order :meth:`_Rec.tensors` and the
#: gradients of :func:`_adjoint` list them.
_NAMES = ("pre", "x0", "P", "A", "C", "U")


@dataclass
class _Rec:
    """The recurrence's tensors (module docstring), functions of the parameters."""

    pre: Tensor                        # (B, M, H1)
    x0: Tensor                         # (B, nx)
    P: Tensor                          # (nx, H1)
    layers: list[tuple[Tensor, Tensor]]  # (W_l (H_l, H_{l-1}), b_l) for l >= 2
    A: Tensor                          # (nx, nx)
    C: Tensor                          # (H_L, nx)
    U: Tensor                          # (nx,) or (B, M, nx)

    def tensors(self) -> list[Tensor]:
        return [getattr(self, n) for n in _NAMES] + [t for wb in self.layers for t in wb]


def _narx_recurrence(model: NARXModel, un: Tensor, yn: Tensor, k0: int) -> _Rec:
    nu, n_u, n_y, ny = model.nu, model.n_u_past, model.n_y_past, model.ny
    N = un.shape[1]
    lin = [layer for layer in model.net if isinstance(layer, nn.Linear)]
    first, out = lin[0], lin[-1]
    split = nu * (1 + n_u)
    feats = torch.cat([un[:, k0 - j: N - 1 - j] for j in range(n_u + 1)], dim=2)     # u(k), u(k-1), ..
    pre = nn.functional.linear(feats, first.weight[:, :split], first.bias)
    x0 = torch.cat([yn[:, k0 - j] for j in range(n_y)], dim=1)                        # yn(k), yn(k-1), ..
    nx = n_y * ny
    dt = out.weight.dtype
    shift = torch.zeros(nx, nx, dtype=dt)
    for j in range(n_y - 1):                                                         # y(k-j) -> y(k-j-1)
        shift[j * ny:(j + 1) * ny, (j + 1) * ny:(j + 2) * ny] = torch.eye(ny, dtype=dt)
    if model.increment:
        shift[:ny, :ny] = torch.eye(ny, dtype=dt)
    place = torch.zeros(ny, nx, dtype=dt)
    place[:, :ny] = torch.eye(ny, dtype=dt)
    return _Rec(pre=pre, x0=x0, P=first.weight[:, split:].T, layers=[(w.weight, w.bias) for w in lin[1:-1]],
                A=shift, C=out.weight.T @ place, U=out.bias @ place)


def _mnn_recurrence(model: MNNModel, un: Tensor, yn: Tensor, k0: int) -> _Rec:
    nu, ny, H, Mo = model.nu, model.ny, model.hidden, model.n_out_memory
    n_in = nu + ny
    N = un.shape[1]
    iy, ii, ih, io = 0, ny, ny + n_in, ny + n_in + H                 # where each block of X starts
    nx = io + ny * Mo
    dt = model.hid.weight.dtype
    wh, fin = model.hid.weight, model.hid_mem.weight
    a_in, a_h, a_out = torch.sigmoid(model.alpha_in), torch.sigmoid(model.alpha_h), torch.sigmoid(model.alpha_out)
    pre = nn.functional.linear(un[:, k0: N - 1], wh[:, :nu], model.hid.bias)
    P = torch.zeros(nx, H, dtype=dt)
    P[iy:ii] = wh[:, nu:].T                                             # y(k) at the network input
    P[ii:ih] = fin.T                                                    # the input memories
    # o = h Wo^T + X Po + b_o
    Po = torch.zeros(nx, ny, dtype=dt)
    Po[ih:io] = model.out_mem.weight.T
    if model.increment:
        Po[iy:ii] = torch.eye(ny, dtype=dt)
    # X(m+1) = X A0 + h C0 + o E + U0(m)
    A0 = torch.zeros(nx, nx, dtype=dt)
    A0[ii:ih, ii:ih] = torch.diag(1 - a_in)
    A0[iy:ii, ii + nu:ih] = torch.diag(a_in[nu:])                      # y(k) into the input memories
    A0[ih:io, ih:io] = torch.diag(1 - a_h)
    E = torch.zeros(ny, nx, dtype=dt)
    E[:, iy:ii] = torch.eye(ny, dtype=dt)
    for l in range(ny):
        base = io + l * Mo
        for k in range(Mo):
            Po[base + k, l] = model.beta_out[l, k]
            A0[base + k, base + k] = 1 - a_out[l, k]
            if k == 0:
                E[l, base] = a_out[l, 0]                                # the cascade's first memory follows o
            else:
                A0[base + k - 1, base + k] = a_out[l, k]
    C0 = torch.zeros(H, nx, dtype=dt)
    C0[:, ih:io] = torch.diag(a_h)
    U0 = torch.zeros(un.shape[0], N - 1 - k0, nx, dtype=dt)
    U0[:, :, ii:ii + nu] = a_in[:nu] * un[:, k0: N - 1]
    wo_e = model.out.weight.T @ E
    y0 = yn[:, k0]
    s0 = torch.cat([un[:, k0], y0], dim=1)
    v_h0 = model.act(model.hid(s0) + model.hid_mem(s0))
    x0 = torch.cat([y0, s0, v_h0, y0.repeat_interleave(Mo, dim=1)], dim=1)
    return _Rec(pre=pre, x0=x0, P=P, layers=[], A=A0 + Po @ E, C=C0 + wo_e, U=U0 + model.out.bias @ E)


def _recurrence(model: DynamicalModel, un: np.ndarray, yn: np.ndarray, k0: int) -> _Rec:
    dt = next(model.parameters()).dtype
    u, y = torch.as_tensor(un, dtype=dt), torch.as_tensor(yn, dtype=dt)
    if isinstance(model, NARXModel):
        return _narx_recurrence(model, u, y, k0)
    return _mnn_recurrence(model, u, y, k0)


def _np(t: Tensor) -> np.ndarray:
    return t.detach().double().numpy()


def _T(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.swapaxes(a, -1, -2))


def _compiled(r: dict) -> Loops | None:
    """The compiled loops for ``r``'s networks: :func:`pipeline.flight.kernel.loops` where the network has
    one hidden layer (``recurrence.c``'s), else ``None`` (numpy's loops)."""
    return None if r["layers"] else loops()


def _forward(r: dict, act: str) -> tuple[np.ndarray, list[np.ndarray]]:
    """``X`` (K, B, M+1, nx) and every layer's activations (K, B, M, H_l) of ``K`` networks of one
    structure at once (every array of ``r`` has the members' axis first); the compiled loops
    (:mod:`pipeline.flight.kernel`) where they are loaded and take the shape, else numpy's."""
    pre, x0, P, A, C, U = r["pre"], r["x0"], r["P"], r["A"], r["C"], r["U"]
    lib = _compiled(r)
    compiled = lib.forward(pre, x0, P, A, C, U, act) if lib is not None else None
    if compiled is not None:
        return compiled[0], [compiled[1]]
    f = expit if act == "sigmoid" else np.tanh
    K, B, M = pre.shape[0], pre.shape[1], pre.shape[2]
    X = np.empty((K, B, M + 1, x0.shape[2]))
    X[:, :, 0] = x0
    layers = [(_T(w), b[:, None, :]) for w, b in r["layers"]]
    acts = [np.empty((K, B, M, pre.shape[3]))] + [np.empty((K, B, M, w.shape[2])) for w, _ in layers]
    per_step = U.ndim == 4
    u_const = None if per_step else U[:, None, :]
    for m in range(M):
        x = X[:, :, m]
        a = f(pre[:, :, m] + x @ P)
        acts[0][:, :, m] = a
        for l, (wT, b) in enumerate(layers, start=1):
            a = f(a @ wT + b)
            acts[l][:, :, m] = a
        X[:, :, m + 1] = x @ A + a @ C + (U[:, :, m] if per_step else u_const)
    return X, acts


def _adjoint_loop(r: dict, act: str, acts: list[np.ndarray], g_out: np.ndarray
                  ) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """The adjoint's loop in numpy: every layer's ``delta`` (K, B, M, H_l), ``lam_all`` (K, B, M, nx)
    (the adjoint of ``X(m+1)``) and the final ``lam`` (K, B, nx) (the adjoint of ``X(0)``)."""
    layers = r["layers"]
    K, B, M, ny = g_out.shape
    nx = r["A"].shape[2]
    d = [a * (1.0 - a) if act == "sigmoid" else 1.0 - a * a for a in acts]        # g' from g's value
    deltas = [np.empty_like(a) for a in acts]
    lam_all = np.empty((K, B, M, nx))
    lam = np.zeros((K, B, nx))
    AT, CT, PT = _T(r["A"]), _T(r["C"]), _T(r["P"])
    L = len(acts)
    for m in range(M - 1, -1, -1):
        lam[:, :, :ny] += g_out[:, :, m]              # lam: the adjoint of X(m+1), now complete
        lam_all[:, :, m] = lam
        da = lam @ CT
        for l in range(L - 1, 0, -1):
            dz = da * d[l][:, :, m]
            deltas[l][:, :, m] = dz
            da = dz @ layers[l - 1][0]
        dz = da * d[0][:, :, m]
        deltas[0][:, :, m] = dz
        lam = lam @ AT + dz @ PT                      # the adjoint of X(m)
    return deltas, lam_all, lam


def _adjoint(r: dict, act: str, X: np.ndarray, acts: list[np.ndarray], g_out: np.ndarray) -> dict:
    """Gradients of ``sum(g_out * X[:, :, 1:, :ny])`` with respect to the recurrence's tensors, per
    member; the loop compiled (:mod:`pipeline.flight.kernel`) where it is loaded and takes the shape."""
    K, M = g_out.shape[0], g_out.shape[2]
    L = len(acts)
    lib = _compiled(r)
    compiled = lib.adjoint(acts[0], g_out, r["P"], r["A"], r["C"], act) if lib is not None else None
    if compiled is not None:
        deltas, lam_all, lam = [compiled[0]], compiled[1], compiled[2]
    else:
        deltas, lam_all, lam = _adjoint_loop(r, act, acts, g_out)
    flat = lambda a: a.reshape(K, -1, a.shape[-1])   # noqa: E731
    xsT, lams = np.swapaxes(flat(X[:, :, :M]), 1, 2), flat(lam_all)
    g = {"pre": deltas[0], "x0": lam, "P": xsT @ flat(deltas[0]), "A": xsT @ lams,
         "C": np.swapaxes(flat(acts[-1]), 1, 2) @ lams, "U": lam_all if r["U"].ndim == 4 else lams.sum(axis=1)}
    g["layers"] = [(np.swapaxes(flat(deltas[l]), 1, 2) @ flat(acts[l - 1]), flat(deltas[l]).sum(axis=1))
                   for l in range(1, L)]
    return g


def _stacked(recs: Sequence[_Rec]) -> dict:
    """The members' recurrences as numpy arrays with the members' axis first."""
    out: dict = {n: np.stack([_np(getattr(rec, n)) for rec in recs]) for n in _NAMES}
    out["layers"] = [(np.stack([_np(rec.layers[i][0]) for rec in recs]), np.stack([_np(rec.layers[i][1]) for rec in recs]))
                     for i in range(len(recs[0].layers))]
    return out


def free_run(model: DynamicalModel, un: np.ndarray, yn: np.ndarray, k0: int) -> np.ndarray:
    """The free run of one normalised batch (module docstring)."""
    with torch.no_grad():
        r = _stacked([_recurrence(model, un, yn, k0)])
    with np.errstate(all="ignore"):                   # a diverged network's inf/NaN are the caller's to judge
        return _forward(r, model.activation)[0][0, :, 1:, : model.ny]


def backward(model: DynamicalModel, batches: Sequence[Batch], k0: int) -> float:
    """The free-run mean squared error over ``batches`` (:func:`normalised`); its gradient accumulated
    into the parameters' ``.grad`` (module docstring). A non-finite loss returns no gradient."""
    return backward_members([model], batches, k0)[0]


def backward_members(models: Sequence[DynamicalModel], batches: Sequence[Batch], k0: int) -> list[float]:
    """:func:`backward` of several networks of one family and structure (the restarts of one training)
    at once, one recurrence with the members' axis first: each member's loss, each gradient into its
    own parameters (a member with a non-finite loss gets none). The products are small enough that
    ``K`` members cost little more than one."""
    first = models[0]
    if any(type(m) is not type(first) or m.config() != first.config() for m in models[1:]):
        raise ValueError("backward_members: expected networks of one family, structure and normalisation")
    K = len(models)
    count = sum(un.shape[0] * (un.shape[1] - 1 - k0) * first.ny for un, _ in batches)
    totals = np.zeros(K)
    work = []
    for un, yn in batches:
        recs = [_recurrence(m, un, yn, k0) for m in models]
        r = _stacked(recs)
        with np.errstate(all="ignore"):               # a non-finite loss is returned, not warned about
            X, acts = _forward(r, first.activation)
            err = X[:, :, 1:, : first.ny] - yn[None, :, k0 + 1:]
            totals += np.sum(err * err, axis=(1, 2, 3))
        work.append((recs, r, X, acts, err))
    losses = totals / count
    finite = np.isfinite(losses)
    if not finite.any():
        return losses.tolist()
    for recs, r, X, acts, err in work:
        with np.errstate(all="ignore"):
            g = _adjoint(r, first.activation, X, acts, (2.0 / count) * err)
        tensors, grads = [], []
        for i, rec in enumerate(recs):
            if not finite[i]:
                continue
            gi = [g[n][i] for n in _NAMES] + [t[i] for wb in g["layers"] for t in wb]
            for t, gr in zip(rec.tensors(), gi):
                if t.requires_grad:
                    tensors.append(t)
                    grads.append(torch.as_tensor(gr, dtype=t.dtype))
        torch.autograd.backward(tensors, grads)
    return losses.tolist()

"""The flight case's linear model: ARX on the Narendra network's regressors (the baseline), the linear start.

Contract
--------
:func:`fit_arx` fits, on the training records only, the linear model with the Narendra network's
regressors (:class:`~pipeline.models.narx.NARXModel`: its past inputs and outputs)::

    y(k+1) = Theta [u(k), u(k-1), ..., u(k-n_u_past), y(k), ..., y(k-n_y_past+1)] + c

by least squares on the one-step (equation) error over every training sample with a full past, in
the records' units (an affine rescaling of the channels gives the same predictor, and since ``y(k)``
is a regressor, fitting ``y(k+1) - y(k)`` — the networks' increment form — gives the same model
too). It has no hidden layer, no initial weights and no seed: the network "without its
nonlinearity", what the seed's fourth-order structure reaches when the plant is (near) linear.

With ``horizon`` H the least-squares solution is refined by Levenberg-Marquardt
(``scipy.optimize.least_squares``) on the *H-step-ahead* error instead: the free run of H
predictions from every training sample's measured past (the windows of
:func:`pipeline.flight.fit.horizon_windows`, stride 1; a record too short for one is run whole), the
criterion between the one-step error and the whole record's free run that the networks'
``horizon`` is (docs/flight.md). Units matter here, as the channels' errors are summed:
:func:`linear_start` passes the network's normalised records. A window whose free run leaves the
finite numbers counts as a residual of 1e3 per sample, so the search steps back. The residuals
are summed in a fixed order, not by a matrix product whose rounding can depend on where its arrays
lie in memory; scipy's Levenberg-Marquardt itself (1.17) can still end in other last digits for the
same input (measured: only coefficients near 1e-20 of a fit whose optimum is its start; the hover
networks' fits were the same to the bit in six calls).

:meth:`ARX.predict` gives ``yhat(k0+1 .. N-1)`` per record, free run from the measured
``y(k0-n_y_past+1 .. k0)`` and ``u(k0-n_u_past .. k0)`` (the start :mod:`pipeline.flight.fit` gives
both families) or one step ahead from the measured outputs, so
:func:`pipeline.flight.fit.score_predictions` scores it on the networks' samples. ``weights`` counts
``Theta``'s coefficients, ``c`` apart (the networks' convention of leaving the biases out). A free
run that leaves the finite numbers is ``inf`` from there on (scored as a diverged run), never an
exception.

The linear start (:func:`linear_start`, used by :func:`pipeline.flight.fit.fit_network` with
``start="linear"``): the ARX model of a Narendra network's regressors, fitted on the ``horizon``-step
error of its normalised training records, carried by its first ``ny`` hidden units — unit ``i``'s
input weights are ``e_i theta_i`` (the row of output ``i``, in the network's increment form if it
has it), scaled so that its pre-activation stays within ``LINEAR_START_SPAN`` on the training
regressors, where the sigmoid (tanh) is linear to a relative ``span**2 / 12`` (``span**2 / 3``); unit ``i``
feeds output ``i`` alone, with the weight that undoes that scale and the activation's slope at 0, and
the output bias takes the constant. The other hidden units keep their seeded input weights, their
output weights zero: the network starts as (very nearly) the linear model and training adds the
nonlinearity from there — the "best linear approximation" start of the nonlinear system
identification literature (e.g. Schoukens & Ljung, "Nonlinear system identification: a user-oriented
road map", IEEE Control Systems 39(6), 2019). Networks it cannot hold (more than one hidden layer,
fewer hidden units than outputs, an activation other than sigmoid and tanh) are a
:class:`~pipeline.flight.fit.FlightFitError`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from scipy.optimize import least_squares

from pipeline.flight.fit import FlightFitError, Record, _check_records, _tensors, horizon_windows, start_index
from pipeline.models.narx import NARXModel

__all__ = ["ARX", "fit_arx", "linear_start", "LinearStart", "LINEAR_START_SPAN"]

#: The largest |pre-activation| of the linear start's units on the training regressors.
LINEAR_START_SPAN = 0.5


def _k0_min(n_u_past: int, n_y_past: int) -> int:
    """The first sample with a full past: the Narendra network's (:func:`pipeline.flight.fit.start_index`)."""
    return start_index([("narx", {"n_u_past": n_u_past, "n_y_past": n_y_past})])


def _regressors(u: np.ndarray, y: np.ndarray, k: int, n_u_past: int, n_y_past: int) -> np.ndarray:
    return np.concatenate([u[k - j] for j in range(n_u_past + 1)] + [y[k - j] for j in range(n_y_past)])


@dataclass(frozen=True)
class ARX:
    """A fitted linear ARX model (module docstring): ``y(k+1) = theta @ z(k) + bias``."""

    n_u_past: int
    n_y_past: int
    theta: np.ndarray      # (ny, n_features)
    bias: np.ndarray       # (ny,)

    @property
    def weights(self) -> int:
        return int(self.theta.size)

    @property
    def k0_min(self) -> int:
        """The first sample a prediction can start from."""
        return _k0_min(self.n_u_past, self.n_y_past)

    def predict(self, records: Sequence[Record], k0: int,
                kind: Literal["simulation", "one_step"] = "simulation") -> list[np.ndarray]:
        """``yhat(k0+1 .. N-1)`` (N-k0-1, ny) per record, physical units (module docstring)."""
        if k0 < self.k0_min:
            raise FlightFitError(f"ARX.predict: k0: expected >= {self.k0_min} for {self.n_u_past} past inputs and "
                                 f"{self.n_y_past} past outputs, got {k0}")
        out = []
        for u, y in records:
            yy = np.array(y, dtype=np.float64)
            src = y if kind == "one_step" else yy          # the free run writes its predictions into yy
            pred = np.empty((len(u) - k0 - 1, yy.shape[1]))
            with np.errstate(over="ignore", invalid="ignore"):
                for k in range(k0, len(u) - 1):
                    pred[k - k0] = self.theta @ _regressors(u, src, k, self.n_u_past, self.n_y_past) + self.bias
                    if kind == "simulation":
                        yy[k + 1] = pred[k - k0]
            out.append(np.where(np.isfinite(pred), pred, np.inf))
        return out


def fit_arx(train: Sequence[Record], n_u_past: int, n_y_past: int, *, k0: int | None = None,
            horizon: int | None = None) -> ARX:
    """Least squares on the one-step error over ``train`` from sample ``k0`` on, refined on the
    ``horizon``-step-ahead error where one is given (module docstring)."""
    if not train:
        raise FlightFitError("fit_arx: expected at least one training record, got none")
    low = _k0_min(n_u_past, n_y_past)
    k0 = low if k0 is None else k0
    if k0 < low:
        raise FlightFitError(f"fit_arx: k0: expected >= {low}, got {k0}")
    _check_records(train, train[0][0].shape[-1], train[0][1].shape[-1], k0, "fit_arx: training records")
    rows, targets = [], []
    for u, y in train:
        for k in range(k0, len(u) - 1):
            rows.append(_regressors(u, y, k, n_u_past, n_y_past))
            targets.append(y[k + 1])
    n_features = (n_u_past + 1) * train[0][0].shape[1] + n_y_past * train[0][1].shape[1]
    if len(rows) < n_features + 1:
        raise FlightFitError(f"fit_arx: training samples: expected at least {n_features + 1} for {n_features} "
                             f"coefficients and a bias, got {len(rows)}")
    phi = np.hstack([np.asarray(rows), np.ones((len(rows), 1))])
    sol = np.linalg.lstsq(phi, np.asarray(targets), rcond=None)[0]      # (n_features + 1, ny)
    arx = ARX(n_u_past, n_y_past, np.ascontiguousarray(sol[:-1].T), sol[-1].copy())
    if horizon is None:
        return arx
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise FlightFitError(f"fit_arx: horizon: expected None or an integer >= 1, got {horizon!r}")
    return _refine(arx, train, k0, horizon)


#: The residual per sample of a window whose free run left the finite numbers.
_DIVERGED_RESIDUAL = 1e3


def _affine(z: np.ndarray, theta: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """``z @ theta.T + bias`` (M, ny), summed feature by feature in a fixed order: a matrix product's
    rounding can depend on the arrays' alignment in memory, and Levenberg-Marquardt's finite
    differences would carry that into the fit, so two calls could differ in the last digits."""
    out = np.broadcast_to(bias, (z.shape[0], theta.shape[0])).copy()
    for j in range(theta.shape[1]):
        out += z[:, j, None] * theta[:, j]
    return out


def _window_errors(theta: np.ndarray, bias: np.ndarray, groups: list[tuple[np.ndarray, np.ndarray]], k0: int,
                   n_u_past: int, n_y_past: int) -> np.ndarray:
    """The free-run errors of ``y(k0+1 ..)`` of every window, all windows of a length at once."""
    out = []
    with np.errstate(over="ignore", invalid="ignore"):
        for u, y in groups:                                       # (W, L, nu), (W, L, ny)
            yy = y.copy()
            for k in range(k0, u.shape[1] - 1):
                z = np.concatenate([u[:, k - j] for j in range(n_u_past + 1)]
                                   + [yy[:, k - j] for j in range(n_y_past)], axis=1)
                yy[:, k + 1] = _affine(z, theta, bias)
            e = (yy[:, k0 + 1:] - y[:, k0 + 1:]).ravel()
            out.append(np.where(np.isfinite(e), np.clip(e, -_DIVERGED_RESIDUAL, _DIVERGED_RESIDUAL),
                                _DIVERGED_RESIDUAL))
    return np.concatenate(out)


def _refine(arx: ARX, train: Sequence[Record], k0: int, horizon: int) -> ARX:
    """``arx`` refined by Levenberg-Marquardt on the ``horizon``-step-ahead free-run error (module docstring)."""
    groups = [(u.numpy(), y.numpy()) for u, y in _tensors(horizon_windows(train, horizon, 1, k0))]   # by length
    ny, nf = arx.theta.shape

    def residuals(p: np.ndarray) -> np.ndarray:
        return _window_errors(p[: ny * nf].reshape(ny, nf), p[ny * nf:], groups, k0, arx.n_u_past, arx.n_y_past)

    # from the one-step solution; Levenberg-Marquardt never ends above its starting cost
    p = least_squares(residuals, np.concatenate([arx.theta.ravel(), arx.bias]), method="lm",
                      max_nfev=100 * (ny * nf + ny + 1)).x
    return ARX(arx.n_u_past, arx.n_y_past, np.ascontiguousarray(p[: ny * nf].reshape(ny, nf)), p[ny * nf:].copy())


#: Per activation: its value and slope at 0.
_AT_ZERO = {"sigmoid": (0.5, 0.25), "tanh": (0.0, 1.0)}


@dataclass(frozen=True)
class LinearStart:
    """The linear start's weights (module docstring): hidden units ``0 .. ny-1``'s input weights and
    biases, and the whole output layer."""

    w_in: torch.Tensor      # (ny, n_features)
    b_in: torch.Tensor      # (ny,)
    w_out: torch.Tensor     # (ny, hidden)
    b_out: torch.Tensor     # (ny,)

    def apply(self, net: NARXModel) -> None:
        """Write the start into ``net`` (a network like the one it was fitted for); the other hidden
        units keep their input weights."""
        ny = self.w_in.shape[0]
        first, out = net.net[0], net.net[2]
        with torch.no_grad():
            first.weight[:ny] = self.w_in.to(first.weight.dtype)
            first.bias[:ny] = self.b_in.to(first.bias.dtype)
            out.weight.copy_(self.w_out.to(out.weight.dtype))
            out.bias.copy_(self.b_out.to(out.bias.dtype))


def linear_start(model: NARXModel, train: Sequence[Record], k0: int, horizon: int | None) -> LinearStart:
    """The linear start of ``model`` on ``train`` (module docstring); :meth:`LinearStart.apply` writes it."""
    who = f"linear start ({model.family})"
    if not isinstance(model, NARXModel):
        raise FlightFitError(f"{who}: expected a Narendra (narx) network, got family {model.family!r}")
    ny = len(model.output_names)
    if len(model.hidden) != 1 or model.hidden[0] < ny or model.activation not in _AT_ZERO:
        raise FlightFitError(f"{who}: expected one hidden layer of at least {ny} sigmoid or tanh units, got hidden "
                             f"{list(model.hidden)} {model.activation}")
    with torch.no_grad():
        normed = [(model.norm_inputs(torch.as_tensor(u, dtype=torch.float64)).numpy(),
                   model.norm_outputs(torch.as_tensor(y, dtype=torch.float64)).numpy()) for u, y in train]
    arx = fit_arx(normed, model.n_u_past, model.n_y_past, k0=k0, horizon=horizon)
    theta = arx.theta.copy()                                  # (ny, n_features): yn(k+1) = theta z + bias
    if model.increment:                                       # the network gives yn(k+1) - yn(k)
        first_y = (model.n_u_past + 1) * model.nu             # z = [u(k) .. u(k-n_u_past), yn(k), ...]
        theta[np.arange(ny), first_y + np.arange(ny)] -= 1.0
    z = np.concatenate([np.stack([_regressors(u, y, k, model.n_u_past, model.n_y_past)
                                  for k in range(k0, len(u) - 1)]) for u, y in normed])
    reach = np.abs(_affine(z, theta, np.zeros(ny))).max(axis=0)   # (ny,): the largest |theta_i z| on the data
    scale = LINEAR_START_SPAN / np.where(reach > 1e-12, reach, 1.0)
    value0, slope0 = _AT_ZERO[model.activation]
    gain = 1.0 / (scale * slope0)                              # undoes the scale and the slope
    w_out = np.zeros((ny, model.hidden[0]))
    w_out[np.arange(ny), np.arange(ny)] = gain
    f64 = torch.float64
    return LinearStart(torch.as_tensor(scale[:, None] * theta, dtype=f64), torch.zeros(ny, dtype=f64),
                       torch.as_tensor(w_out, dtype=f64), torch.as_tensor(arx.bias - value0 * gain, dtype=f64))

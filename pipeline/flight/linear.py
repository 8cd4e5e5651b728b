"""The flight case's linear baseline: an ARX model on the Narendra network's regressors, by least squares.

Contract
--------
:func:`fit_arx` fits, on the training records only, the linear model with the Narendra network's
regressors (:class:`~pipeline.models.narx.NARXModel`: its past inputs and outputs)::

    y(k+1) = Theta [u(k), u(k-1), ..., u(k-n_u_past), y(k), ..., y(k-n_y_past+1)] + c

by least squares on the one-step (equation) error over every training sample with a full past, in
physical units (an affine rescaling of the channels gives the same predictor, and since ``y(k)`` is
a regressor, fitting ``y(k+1) - y(k)`` — the networks' increment form — gives the same model too).
It has no hidden layer, no initial weights and no seed: the network "without its nonlinearity",
what the seed's fourth-order structure reaches when the plant is (near) linear. :meth:`ARX.predict`
gives ``yhat(k0+1 .. N-1)`` per record, free run from the measured ``y(k0-n_y_past+1 .. k0)`` and
``u(k0-n_u_past .. k0)`` (the start :mod:`pipeline.flight.fit` gives both families) or one step
ahead from the measured outputs, so :func:`pipeline.flight.fit.score_predictions` scores it on the
networks' samples. ``weights`` counts ``Theta``'s coefficients, ``c`` apart (the networks'
convention of leaving the biases out). A free run that leaves the finite numbers is ``inf`` from
there on (scored as a diverged run), never an exception.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from pipeline.flight.fit import FlightFitError, Record, _check_records, start_index

__all__ = ["ARX", "fit_arx"]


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


def fit_arx(train: Sequence[Record], n_u_past: int, n_y_past: int, *, k0: int | None = None) -> ARX:
    """Least squares on the one-step error over ``train`` from sample ``k0`` on (module docstring)."""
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
    return ARX(n_u_past, n_y_past, np.ascontiguousarray(sol[:-1].T), sol[-1].copy())

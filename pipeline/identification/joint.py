"""Output-error fits with every window's start state as an unknown: variable projection.

Contract: a multi-step output-error problem over ``W`` windows, each with ``R`` residuals that
depend on the ``P`` model parameters and on that window's own ``S`` start-state components
(MATLAB ``nlgreyest``'s ``InitialState: 'estimate'``, per window). ``residuals(theta, x0)``
returns the ``(W, R)`` residuals for parameters ``theta`` (P,) and start states ``x0`` (W, S); given states (K, W, S) it returns (K, W, R) (K
sets of start states at once: the finite differences of the states take one call).

The states are *projected out* (Golub and Pereyra's variable projection): for given parameters,
:func:`fit_states` fits every window's state by its own damped Gauss-Newton (Levenberg-Marquardt)
iteration — W independent S-dimensional problems, batched (each from the better of its last
fit and the first guess, clipped to the states the plant can be in): one residual call per finite-difference
column for all windows, each window with its own damping, so one badly conditioned window
never slows the others down. :func:`fit_projected` then minimises the projected residual
``r(theta, x0*(theta))`` over the parameters alone with :func:`scipy.optimize.least_squares`
(trust-region reflective, bounds), the inner fit warm-started from the last one, and its
Jacobian by Kaufman's approximation ``(I - J_x J_x^+) J_theta`` per window (forward
differences). The parameters' covariance with the states estimated too (the Schur complement)
is :func:`parameter_covariance` of that reduced Jacobian. A ``free`` mask (W, S) keeps the
components that are not estimated (a mechanically locked axis's angle and rate) at their
start values.

Nothing is written; nothing here knows the plant.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["StateFit", "fit_states", "fit_projected", "parameter_covariance"]

Residuals = Callable[[np.ndarray, np.ndarray], np.ndarray]
_EPS = 1.5e-8  # forward-difference step relative to 1 + |value| (about sqrt of float64's epsilon)


@dataclass(frozen=True)
class StateFit:
    """Fitted start states ``x0`` (W, S), their residuals ``r`` (W, R) and Jacobian ``jx`` (W, R, S)."""

    x0: np.ndarray
    r: np.ndarray
    jx: np.ndarray
    iterations: int


def _state_jacobian(residuals: Callable[[np.ndarray], np.ndarray], x: np.ndarray, r: np.ndarray,
                    free: np.ndarray | None = None) -> np.ndarray:
    """(W, R, S) forward differences, all columns in one call of ``residuals`` on (S, W, S)
    states; zero columns for the components that are not ``free``."""
    W, S = x.shape
    h = _EPS * (1.0 + np.abs(x))  # (W, S)
    xp = np.repeat(x[None], S, axis=0)
    xp[np.arange(S), :, np.arange(S)] += h.T
    jx = np.moveaxis((residuals(xp) - r[None]) / h.T[:, :, None], 0, 2)  # (S, W, R) -> (W, R, S)
    if free is not None:
        jx = jx * free[:, None, :]
    return jx


def fit_states(residuals: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, iterations: int = 30,
               rtol: float = 1e-6, free: np.ndarray | None = None,
               box: tuple[np.ndarray, np.ndarray] | None = None) -> StateFit:
    """The start states (W, S) minimising each window's ``sum residuals(x0)[w]^2`` for fixed
    parameters: batched Levenberg-Marquardt from ``x0``, at most ``iterations`` steps, stopping
    when a step lowers the summed cost by no more than ``rtol`` relative. ``free`` (W, S): the components
    that are fitted (default all); the others keep ``x0``'s values. ``box``: (lower, upper) (S,)
    bounds every step is clipped to (the states a plant can be in)."""
    x = np.array(x0, dtype=float)
    r = residuals(x)
    cost = np.einsum("wr,wr->w", r, r)
    lam = np.full(len(x), 1e-3)
    S = x.shape[1]
    it, current = 0, True
    jx = _state_jacobian(residuals, x, r, free)
    for it in range(1, iterations + 1):
        cost_before = float(cost.sum())
        a = np.einsum("wrs,wrt->wst", jx, jx)
        g = np.einsum("wrs,wr->ws", jx, r)
        diag = np.einsum("wss->ws", a)
        floor = 1e-12 * np.maximum(diag.max(axis=1, keepdims=True), 1e-300)  # a state no residual sees
        damped = a + (lam[:, None] * (diag + floor) + floor)[:, :, None] * np.eye(S)
        dx = -np.linalg.solve(damped, g[:, :, None])[:, :, 0]
        if box is not None:
            dx = np.clip(x + dx, box[0], box[1]) - x
        r_new = residuals(x + dx)
        cost_new = np.einsum("wr,wr->w", r_new, r_new)
        better = np.isfinite(cost_new) & (cost_new < cost)
        x[better], r[better], cost[better] = x[better] + dx[better], r_new[better], cost_new[better]
        lam = np.where(better, np.maximum(lam / 3.0, 1e-9), np.minimum(lam * 4.0, 1e9))
        if (cost_before - cost.sum()) <= rtol * cost_before:
            current = False
            break
        if not better.any() and lam.min() >= 1e9:
            break
        current = not better.any()
        if not current and it < iterations:
            jx, current = _state_jacobian(residuals, x, r, free), True
    if not current:
        jx = _state_jacobian(residuals, x, r, free)
    return StateFit(x0=x, r=r, jx=jx, iterations=it)


def reduced_jacobian(residuals: Residuals, theta: np.ndarray, fit: StateFit) -> np.ndarray:
    """(W*R, P): Kaufman's ``(I - J_x J_x^+) J_theta`` per window at the fitted states."""
    W, R = fit.r.shape
    jt = np.empty((W, R, len(theta)))
    for i in range(len(theta)):
        h = _EPS * (1.0 + abs(theta[i]))
        tp = theta.copy()
        tp[i] += h
        jt[:, :, i] = (residuals(tp, fit.x0) - fit.r) / h
    # the part of each window's parameter columns its own state columns cannot explain
    perp = jt - fit.jx @ (np.linalg.pinv(fit.jx) @ jt)
    return perp.reshape(W * R, len(theta))


class _Projected:
    """The outer problem: residuals and reduced Jacobian at ``theta``, the inner fit warm-started."""

    def __init__(self, residuals: Residuals, x0: np.ndarray, iterations: int, free: np.ndarray | None,
                 box: tuple[np.ndarray, np.ndarray] | None) -> None:
        self.residuals, self.guess, self.iterations = residuals, np.array(x0, dtype=float), iterations
        self.warm, self.free, self.box = self.guess, free, box
        self.at: tuple[bytes, StateFit] | None = None

    def fit(self, theta: np.ndarray) -> StateFit:
        key = np.asarray(theta, dtype=float).tobytes()
        if self.at is None or self.at[0] != key:
            def res(x: np.ndarray) -> np.ndarray:
                return self.residuals(theta, x)
            # per window the better start of the last fit's states and the first guess: a window
            # the last parameters led astray starts again from the guess
            start = self.warm
            if start is not self.guess:
                c_warm, c_guess = (np.einsum("wr,wr->w", r, r) for r in (res(self.warm), res(self.guess)))
                start = np.where((np.nan_to_num(c_guess, nan=np.inf) < np.nan_to_num(c_warm, nan=np.inf))[:, None],
                                 self.guess, self.warm)
            fit = fit_states(res, start, self.iterations, free=self.free, box=self.box)
            self.warm = np.where(np.isfinite(fit.r).all(axis=1)[:, None], fit.x0, self.guess)
            self.at = (key, fit)
        return self.at[1]

    def fun(self, theta: np.ndarray) -> np.ndarray:
        return self.fit(theta).r.ravel()

    def jac(self, theta: np.ndarray) -> np.ndarray:
        return reduced_jacobian(self.residuals, np.asarray(theta, dtype=float), self.fit(theta))


def fit_projected(residuals: Residuals, theta0: np.ndarray, x0: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                  max_nfev: int, iterations: int = 30, free: np.ndarray | None = None,
                  box: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, StateFit, Any]:
    """Minimise ``sum residuals(theta, x0*(theta))^2`` over ``theta`` within the bounds (the
    ``free`` components of the states fitted within ``box``, the others kept); returns (theta, the states
    fitted at it, the scipy result: ``jac`` is the reduced Jacobian)."""
    from scipy.optimize import least_squares

    problem = _Projected(residuals, x0, iterations, free, box)
    res = least_squares(problem.fun, theta0, jac=problem.jac, bounds=(lower, upper), method="trf", x_scale="jac",
                        max_nfev=max_nfev)
    return res.x, problem.fit(res.x), res


def parameter_covariance(jac: np.ndarray, fun: np.ndarray, estimated: int, counted: int) -> np.ndarray:
    """``s^2 (J^T J)^-1`` of a reduced Jacobian ``jac`` (the states profiled out), with
    ``s^2 = |fun|^2 / (counted - P - estimated)``; ``counted``: the data residuals that count,
    ``estimated``: the state components fitted."""
    P = jac.shape[1]
    dof = max(1, counted - P - estimated)
    return float(fun @ fun) / dof * np.linalg.pinv(jac.T @ jac)

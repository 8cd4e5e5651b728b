"""Reference implementation: filterpy's ExtendedKalmanFilter, one sample at a time.

The issue asks for the EKF to be filterpy's. This module runs
:class:`filterpy.kalman.ExtendedKalmanFilter` per step on one run, with the same model, the same
Jacobians (computed here independently of the batched kernel: the dense chain rule through the
RK4 stages with :meth:`CE150Nominal.jacobians`), the same Q, R and P0 as
:func:`pipeline.estimation.ekf.reconstruct`, followed by a plain per-step RTS loop (Rauch, Tung &
Striebel 1965; Särkkä 2013, algorithm 9.1; filterpy's own ``rts_smoother`` is for *linear*
models and predicts with ``F x``, not the nonlinear step). Tests prove the batched production
path equal to it; benchmarks/ekf.py uses it as the baseline. Slow (~20x per sample): not for
production.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from pipeline.estimation.ekf import (
    EstimationError,
    ReconstructParams,
    Reconstruction,
    validate_setup,
    validate_locks,
    validate_pair,
    validate_ts,
    validate_x0,
)
from pipeline.plants.ce150 import CE150Nominal

__all__ = ["discrete_jacobian_reference", "reconstruct_filterpy"]

#: Measurement matrix: y = (psi, phi).
H = np.zeros((2, 6))
H[0, 1] = 1.0
H[1, 5] = 1.0


def _lock(value: float) -> float | None:
    return None if np.isnan(value) else float(value)


def discrete_jacobian_reference(
    plant: CE150Nominal, x: np.ndarray, u: np.ndarray, ts: float, substeps: int,
    lock_psi: float | None = None, lock_phi: float | None = None,
) -> np.ndarray:
    """``d F_d(x, u) / dx`` (6, 6) for one state, by the chain rule written out densely.

    Per RK4 substep of length h with stages ``x1 = x, x2 = x + h/2 k1, x3 = x + h/2 k2,
    x4 = x + h k3``: ``J1 = A(x1)``, ``J2 = A(x2) (I + h/2 J1)``, ``J3 = A(x3) (I + h/2 J2)``,
    ``J4 = A(x4) (I + h J3)``, ``G = I + h/6 (J1 + 2 J2 + 2 J3 + J4)``; then the stop (a clamped
    angle's row and a zeroed rate's row of G become 0); the step's Jacobian is the product of the
    substeps' G. ``A`` is :meth:`CE150Nominal.jacobians`, the states come from
    :meth:`CE150Nominal.derivatives` (same RK4 as :meth:`CE150Nominal.step`). A locked axis
    (``lock_psi`` / ``lock_phi``) is set to its lock with zero rate first (its incoming value
    is discarded: a zero column) and has zero dynamics (zero rows of f and A).
    """
    p = plant.params
    x = np.array(x, dtype=float)
    u = np.asarray(u, dtype=float)
    h = ts / substeps
    eye = np.eye(6)
    J = np.eye(6)
    locked = [(ia, iv, lk) for ia, iv, lk in ((1, 2, lock_psi), (5, 4, lock_phi)) if lk is not None]
    free_rows = np.ones(6)
    for ia, iv, lk in locked:
        x[ia], x[iv] = lk, 0.0
        J[ia, ia] = J[iv, iv] = 0.0
        free_rows[[ia, iv]] = 0.0

    def f(z: np.ndarray) -> np.ndarray:
        return plant.derivatives(z, u) * free_rows

    def a(z: np.ndarray) -> np.ndarray:
        return plant.jacobians(z, u)[0] * free_rows[:, None]

    stops = [(ia, iv, lo, hi) for ia, iv, lo, hi, lk in
             ((1, 2, p.psi_low, p.psi_high, lock_psi), (5, 4, p.phi_low, p.phi_high, lock_phi)) if lk is None]
    for _ in range(substeps):
        k1 = f(x)
        x2 = x + 0.5 * h * k1
        k2 = f(x2)
        x3 = x + 0.5 * h * k2
        k3 = f(x3)
        x4 = x + h * k3
        k4 = f(x4)
        J1 = a(x)
        J2 = a(x2) @ (eye + 0.5 * h * J1)
        J3 = a(x3) @ (eye + 0.5 * h * J2)
        J4 = a(x4) @ (eye + h * J3)
        G = eye + h / 6.0 * (J1 + 2.0 * J2 + 2.0 * J3 + J4)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        for ia, iv, low, high in stops:
            if x[ia] >= high or x[ia] <= low:
                outward = (x[ia] >= high and x[iv] > 0.0) or (x[ia] <= low and x[iv] < 0.0)
                x[ia] = min(max(x[ia], low), high)
                G[ia, :] = 0.0
                if outward:
                    x[iv] = 0.0
                    G[iv, :] = 0.0
        for ia, iv, _ in locked:
            G[ia, :] = G[iv, :] = 0.0
        J = G @ J
    return J


class _NominalEKF(ExtendedKalmanFilter):
    """filterpy's EKF with the nominal CE 150 discrete step as its state transition."""

    def __init__(self, plant: CE150Nominal, ts: float, substeps: int) -> None:
        super().__init__(dim_x=6, dim_z=2)
        self.plant = plant
        self.ts = ts
        self.substeps = substeps

    def predict_x(self, u: np.ndarray = 0) -> None:
        # u = (u_m, u_t, lock_psi, lock_phi), NaN = free
        self.x = self.plant.step(self.x, u[:2], self.ts, self.substeps, _lock(u[2]), _lock(u[3]))


def reconstruct_filterpy(
    y: np.ndarray,
    u: np.ndarray,
    ts: float,
    params: ReconstructParams = ReconstructParams(),
    x0: np.ndarray | None = None,
    plant: CE150Nominal | None = None,
    locks: object = None,
) -> Reconstruction:
    """:func:`~pipeline.estimation.ekf.reconstruct` computed with filterpy, one step at a time."""
    plant = validate_setup(params, plant)
    ts = validate_ts(ts)
    y, u = validate_pair(y, u, "")
    lk = validate_locks(locks, len(y), plant, "")
    x0 = validate_x0(x0, y, lk, plant, "")
    u = np.concatenate([u, lk], axis=1)
    n = len(y)
    ekf = _NominalEKF(plant, ts, params.substeps)
    ekf.x = x0
    ekf.P = params.P0
    ekf.Q = params.Q
    ekf.R = params.R

    def hjac(_x: np.ndarray) -> np.ndarray:
        return H

    def hx(x: np.ndarray) -> np.ndarray:
        return H @ x

    xf = np.zeros((n, 6))
    pf = np.zeros((n, 6, 6))
    xp = np.zeros((n, 6))
    pp = np.zeros((n, 6, 6))
    fs = np.zeros((n, 6, 6))
    innov = np.zeros((n, 2))
    s = np.zeros((n, 2, 2))
    nis = np.zeros(n)
    xp[0], pp[0] = ekf.x, ekf.P
    for k in range(n):
        ekf.update(y[k], hjac, hx)
        ekf.P = 0.5 * (ekf.P + ekf.P.T)
        xf[k], pf[k] = ekf.x, ekf.P
        innov[k], s[k] = ekf.y, ekf.S
        nis[k] = float(ekf.y @ ekf.SI @ ekf.y)
        if k + 1 == n:
            break
        ekf.F = discrete_jacobian_reference(plant, ekf.x, u[k, :2], ts, params.substeps,
                                            _lock(u[k, 2]), _lock(u[k, 3]))
        fs[k] = ekf.F
        ekf.predict(u[k])
        ekf.P = 0.5 * (ekf.P + ekf.P.T)
        xp[k + 1], pp[k + 1] = ekf.x, ekf.P

    xs, ps = xf.copy(), pf.copy()
    for k in range(n - 2, -1, -1):
        C = pf[k] @ fs[k].T @ np.linalg.inv(pp[k + 1])
        xs[k] = xf[k] + C @ (xs[k + 1] - xp[k + 1])
        ps[k] = pf[k] + C @ (ps[k + 1] - pp[k + 1]) @ C.T
        ps[k] = 0.5 * (ps[k] + ps[k].T)
    if not np.all(np.isfinite(xs)):
        raise EstimationError("reconstruct_filterpy: the estimates became non-finite")
    return Reconstruction(x_filt=xf, P_filt=pf, x_smooth=xs, P_smooth=ps, innovations=innov, S=s, nis=nis, ts=ts)

"""LQI per operating point, scheduled on the elevation, and the EKF it runs on (seed 000, eqs. 15-16).

Contract:

* :func:`design_lqi` — at one operating point, the extended deviation model with the integral of
  the tracking error (``z(k+1) = z(k) + Ts (r - y(k))``, so in deviations
  ``z(k+1) = z(k) - Ts C dx(k)``): ``A_i = [[A, 0], [-Ts C, I]]``, ``B_i = [[B], [0]]``; the gain
  ``K`` minimising ``sum x_i' Q x_i + u' R u`` (eq. 15) from python-control's ``dlqr``; the law
  ``u = u_d - K [x - x_d; z]`` (eq. 16). Returns the gain and the closed-loop poles of the
  extended linear model; a pole on or outside the unit circle is a :class:`ControlError`.
* :class:`LQIController` — the scheduled law: ``K``, the steady state ``x_d`` and input ``u_d``
  interpolated linearly in the *reference* elevation between operating points (clamped at the
  grid's ends), ``x_d``'s azimuth set to the reference's; the integrator stops integrating
  while an input it drives is saturated in the direction that would wind it up (conditional
  integration). It needs the full state: from :class:`EKF`.
* :class:`EKF` — the extended Kalman filter on any :class:`~pipeline.control.model.ControlModel`
  (the neural model, as the seed's): per sample, ``predict`` with the previous input and
  ``update`` with the measured outputs; process noise ``q_std`` per state, measurement noise
  ``r_std`` per output (the seed's sigma_d, sigma_v, "determined experimentally"; params.yaml).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from pipeline.control.model import ControlError
from pipeline.control.operating import scheduled

__all__ = ["design_lqi", "LQIController", "EKF"]


def augmented(A: np.ndarray, B: np.ndarray, out_idx: Sequence[int], ts: float) -> tuple[np.ndarray, np.ndarray]:
    nx, nu, ny = A.shape[0], B.shape[1], len(out_idx)
    C = np.eye(nx)[list(out_idx)]
    Ai = np.block([[A, np.zeros((nx, ny))], [-ts * C, np.eye(ny)]])
    Bi = np.vstack([B, np.zeros((ny, nu))])
    return Ai, Bi


def design_lqi(A: np.ndarray, B: np.ndarray, out_idx: Sequence[int], ts: float, q: Sequence[float],
               r: Sequence[float], where: str = "lqi") -> tuple[np.ndarray, np.ndarray]:
    """``(K (nu, nx + ny), closed-loop poles)`` at one operating point (module docstring)."""
    import control

    Ai, Bi = augmented(A, B, out_idx, ts)
    if len(q) != Ai.shape[0] or len(r) != Bi.shape[1]:
        raise ControlError(f"{where}: expected {Ai.shape[0]} state weights and {Bi.shape[1]} input weights, got "
                           f"{len(q)} and {len(r)}")
    try:
        K, _, _ = control.dlqr(Ai, Bi, np.diag(q), np.diag(r))
    except Exception as exc:  # python-control raises several types for a non-stabilisable pair
        raise ControlError(f"{where}: no LQI gain: {str(exc).splitlines()[0]}") from None
    K = np.asarray(K, float)
    poles = np.linalg.eigvals(Ai - Bi @ K)
    if np.max(np.abs(poles)) >= 1.0:
        raise ControlError(f"{where}: unstable LQI design: expected every closed-loop pole inside the unit circle, "
                           f"got max |z| = {np.max(np.abs(poles)):.6f}")
    return K, poles


@dataclass
class LQIController:
    """The scheduled LQI law (module docstring); ``step(x_hat, ref) -> u``."""

    grid: np.ndarray          # (G,) elevation of each operating point
    K: np.ndarray             # (G, nu, nx + ny)
    x0: np.ndarray            # (G, nx)
    u0: np.ndarray            # (G, nu)
    out_idx: tuple[int, ...]  # state index of each output
    sched_idx: int            # the scheduling state (psi)
    ts: float
    u_low: np.ndarray
    u_high: np.ndarray
    z: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.reset()

    @classmethod
    def from_design(cls, doc: dict[str, Any]) -> "LQIController":
        pts = doc["points"]
        return cls(grid=np.array([p["value"] for p in pts]), K=np.array([p["K"] for p in pts]),
                   x0=np.array([p["x0"] for p in pts]), u0=np.array([p["u0"] for p in pts]),
                   out_idx=tuple(doc["output_index"]), sched_idx=int(doc["schedule_index"]), ts=float(doc["ts"]),
                   u_low=np.asarray(doc["u_low"], float), u_high=np.asarray(doc["u_high"], float))

    def reset(self) -> None:
        self.z = np.zeros(len(self.out_idx))

    def scheduled(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        K, x0, u0 = scheduled(self.grid, s, self.K, self.x0, self.u0)
        return K, x0, u0

    def step(self, x_hat: np.ndarray, ref: np.ndarray) -> np.ndarray:
        x_hat, ref = np.asarray(x_hat, float), np.asarray(ref, float)
        K, x_d, u_d = self.scheduled(ref[list(self.out_idx).index(self.sched_idx)])
        x_d = x_d.copy()
        x_d[list(self.out_idx)] = ref
        nx = len(x_hat)
        u = u_d - K[:, :nx] @ (x_hat - x_d) - K[:, nx:] @ self.z
        u_sat = np.clip(u, self.u_low, self.u_high)
        e = ref - x_hat[list(self.out_idx)]
        dz = self.ts * e
        # conditional integration: freeze an error integral whose growth would push a saturated input further
        grow = -K[:, nx:] * dz[None, :]  # (nu, ny): the change of u each integral's step would cause
        for j in range(len(self.z)):
            pushes = ((u > self.u_high) & (grow[:, j] > 0)) | ((u < self.u_low) & (grow[:, j] < 0))
            if not pushes.any():
                self.z[j] += dz[j]
        return u_sat


@dataclass
class EKF:
    """Extended Kalman filter on a control model (module docstring)."""

    model: Any
    q_std: np.ndarray
    r_std: np.ndarray
    x: np.ndarray
    P: np.ndarray

    @classmethod
    def create(cls, model: Any, q_std: Sequence[float], r_std: Sequence[float], x0: Sequence[float],
               p0_std: Sequence[float]) -> "EKF":
        q, r, p0 = (np.asarray(v, float) for v in (q_std, r_std, p0_std))
        if len(q) != model.nx or len(p0) != model.nx or len(r) != len(model.output_index):
            raise ControlError(f"EKF: expected {model.nx} process and initial std and {len(model.output_index)} "
                               f"measurement std, got {len(q)}, {len(p0)} and {len(r)}")
        return cls(model, q, r, np.asarray(x0, float).copy(), np.diag(p0 ** 2))

    def predict(self, u: np.ndarray) -> None:
        if hasattr(self.model, "f_and_jacobians"):
            x, A, _ = self.model.f_and_jacobians(self.x, u)
        else:
            A, _ = self.model.jacobians(self.x, u)
            x = self.model.f(self.x, u)
        self.x = x
        self.P = A @ self.P @ A.T + np.diag(self.q_std ** 2)

    def update(self, y: np.ndarray) -> np.ndarray:
        idx = list(self.model.output_index)
        S = self.P[np.ix_(idx, idx)] + np.diag(self.r_std ** 2)
        K = np.linalg.solve(S, self.P[idx]).T  # P H' S^-1 with H = rows idx of I
        self.x = self.x + K @ (np.asarray(y, float) - self.x[idx])
        self.P = self.P - K @ self.P[idx]
        self.P = 0.5 * (self.P + self.P.T)
        return self.x

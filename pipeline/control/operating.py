"""Operating points and linearisation (seed paper 000, section 4, eqs. 2-4).

Contract: :func:`operating_point` finds the steady state ``x0`` and input ``u0`` of a
:class:`~pipeline.control.model.ControlModel` at a given value of the scheduling state (CE 150:
the elevation ``psi``) by nonlinear least squares on the seed's residual
``r = q_OP * (x0 - f(x0, u0))`` (eq. 2; ``q_OP`` normalises each state), with the scheduling
state held at its value and the states of ``zero`` (velocities, and the azimuth ``phi``, which
is an integrator) held at 0; the other states and every input are the unknowns, inputs within
their bounds. It returns the point with its linearisation ``A = df/dx``, ``B = df/du`` (eq. 3)
for the deviation model ``dx(k+1) = A dx(k) + B du(k)`` (eq. 4). A point whose residual stays
above ``tol`` is a :class:`~pipeline.control.model.ControlError` naming the point.
:func:`operating_points` runs a grid, each point started from its neighbour's solution
(continuation from the grid's middle outwards). :func:`schedule_weights` and :func:`scheduled` interpolate
per-point tables (gains, states, terminal costs) in the scheduling variable.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from scipy.optimize import least_squares

from pipeline.control.model import ControlError

__all__ = ["OperatingPoint", "operating_point", "operating_points", "schedule_weights", "scheduled"]


@dataclass(frozen=True)
class OperatingPoint:
    value: float              # the scheduling state's value (psi, rad)
    x0: np.ndarray            # (nx,)
    u0: np.ndarray            # (nu,)
    A: np.ndarray             # (nx, nx)
    B: np.ndarray             # (nx, nu)
    residual: float           # max |x0 - f(x0, u0)| (physical units)

    def to_json(self) -> dict[str, Any]:
        return {"value": self.value, "x0": self.x0.tolist(), "u0": self.u0.tolist(), "A": self.A.tolist(),
                "B": self.B.tolist(), "residual": self.residual}


def operating_point(model: Any, schedule: str, value: float, *, zero: Sequence[str], q_op: Sequence[float],
                    u_low: Sequence[float], u_high: Sequence[float], guess_x: np.ndarray, guess_u: np.ndarray,
                    tol: float = 1e-3) -> OperatingPoint:
    """The steady state at ``schedule = value`` (see the module docstring)."""
    names = list(model.state_names)
    for n in [schedule, *zero]:
        if n not in names:
            raise ControlError(f"operating point: state {n!r} is not one of the model's states {names}")
    fixed = {names.index(schedule): float(value), **{names.index(n): 0.0 for n in zero}}
    free = [i for i in range(model.nx) if i not in fixed]
    q = np.asarray(q_op, float)
    lo = np.concatenate([np.full(len(free), -np.inf), np.asarray(u_low, float)])
    hi = np.concatenate([np.full(len(free), np.inf), np.asarray(u_high, float)])

    def unpack(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.empty(model.nx)
        for i, v in fixed.items():
            x[i] = v
        x[free] = z[: len(free)]
        return x, z[len(free):]

    def residual(z: np.ndarray) -> np.ndarray:
        x, u = unpack(z)
        return q * (x - model.f(x, u))

    z0 = np.clip(np.concatenate([np.asarray(guess_x, float)[free], np.asarray(guess_u, float)]), lo + 1e-9, hi - 1e-9)
    sol = least_squares(residual, z0, bounds=(lo, hi), xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=400)
    x0, u0 = unpack(sol.x)
    err = float(np.max(np.abs(x0 - model.f(x0, u0))))
    if not np.isfinite(err) or err > tol:
        raise ControlError(f"operating point {schedule} = {value:g}: no steady state found: expected a residual "
                           f"<= {tol:g}, got {err:.3g} (u0 = {np.round(u0, 4).tolist()}; the model may not reach "
                           f"this point within the input bounds)")
    A, B = model.jacobians(x0, u0)
    return OperatingPoint(float(value), x0, u0, np.asarray(A, float), np.asarray(B, float), err)


def operating_points(model: Any, schedule: str, values: Sequence[float], **kw: Any) -> list[OperatingPoint]:
    """Every point of the grid ``values`` (ascending), by continuation from the middle."""
    values = [float(v) for v in values]
    if sorted(values) != values or len(set(values)) != len(values):
        raise ControlError(f"operating points: expected ascending distinct grid values, got {values}")
    mid = len(values) // 2
    out: dict[int, OperatingPoint] = {}
    guess_x, guess_u = kw.pop("guess_x"), kw.pop("guess_u")
    for order in (range(mid, len(values)), range(mid - 1, -1, -1)):
        gx, gu = guess_x, guess_u
        if order.start != mid and mid in out:
            gx, gu = out[mid].x0, out[mid].u0
        for i in order:
            op = operating_point(model, schedule, values[i], guess_x=gx, guess_u=gu, **kw)
            out[i], gx, gu = op, op.x0, op.u0
    return [out[i] for i in range(len(values))]


def schedule_weights(grid: np.ndarray, s: float) -> tuple[int, int, float]:
    """``(i, j, w)``: a table scheduled on the grid is ``(1 - w) T[i] + w T[j]`` at ``s`` (linear
    between neighbouring operating points, clamped at the grid's ends; ``j = i`` for one point)."""
    if len(grid) == 1:
        return 0, 0, 0.0
    s = float(np.clip(s, grid[0], grid[-1]))
    i = int(np.clip(np.searchsorted(grid, s) - 1, 0, len(grid) - 2))
    return i, i + 1, (s - grid[i]) / (grid[i + 1] - grid[i])


def scheduled(grid: np.ndarray, s: float, *tables: np.ndarray) -> tuple[np.ndarray, ...]:
    """Each table (one row per operating point of ``grid``) interpolated at ``s`` (:func:`schedule_weights`)."""
    i, j, w = schedule_weights(grid, s)
    return tuple((1 - w) * np.asarray(T)[i] + w * np.asarray(T)[j] for T in tables)

"""Closed-loop evaluation of a designed controller on a plant model (seed 000, Tables 3-5, eq. 14).

Contract:

* :func:`reference` — the seeded reference of an evaluation: random trapezoids (the seed's
  "trapezoidal signal with random period and amplitude") on both axes, elevation over
  ``psi_range``, azimuth over ``phi_range``.
* :func:`make_controller` — the run-time law of a design document of the ``design`` stage
  (``models/controllers/<name>.json``) as ``step(y, ref) -> u``: ``polynomial`` on the measured
  angles; ``lqi`` and ``mpc`` on the state of an EKF built on the model the design came from
  (the seed's structure, Figures 18 and 20). A design for a loop delay (``delay_samples``) keeps
  the inputs it gave: its EKF predicts with the one that acted, its law sees the ones in flight.
  The MPC's terminal cost (``terminal: riccati``) is each point's ``P_terminal`` at the
  reference's elevation, around that point's state with the outputs at the reference.
  A refused design is a :class:`ControlError`.
* :func:`run_closed_loop` — the loop: at every sample the plant's angles (plus seeded white
  noise) go to the controller, its input reaches the plant ``delay_samples`` samples later (the
  loop's timing; until then the safe input 0) and is held for one sample. Returns the traces and
  the seed's figures, over the samples from ``score_from`` on (before it the loop settles):
  ``mse_psi``, ``mse_phi`` (tracking error, rad^2), ``ve_um``, ``ve_ut`` (eq. 14:
  ``V_E = 1/(N-1) sum (u(k) - u(k-1))^2``), ``step_ms`` (median wall time of one controller step
  on this machine), ``deadline_misses`` (steps slower than the sample period).
* :func:`tracking_metrics` — those figures of any run (the ``rig`` environment's, recorded over
  the serial protocol); :func:`checked_step` — a law with its input clipped and checked.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from pipeline.control.lqi import EKF, LQIController
from pipeline.control.model import ControlError
from pipeline.control.polynomial import PolynomialController, feedforward_at

__all__ = ["reference", "make_controller", "mpc_integral_gains", "run_closed_loop", "tracking_metrics", "checked_step", "ClosedLoop"]


def reference(n: int, ts: float, seed: int, psi_range: tuple[float, float],
              phi_range: tuple[float, float]) -> np.ndarray:
    """(n, 2) references for psi and phi [rad]."""
    from pipeline.experiments.excitation import random_trapezoids

    rng = np.random.default_rng(seed)
    psi = random_trapezoids(n, ts, rng, *psi_range, start=0.5 * (psi_range[0] + psi_range[1]))
    phi = random_trapezoids(n, ts, rng, *phi_range, start=0.0)
    return np.stack([psi, phi], axis=1)


def make_controller(doc: dict[str, Any], model: Any) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """``step(y, ref) -> u`` for the design ``doc`` (module docstring); ``model`` is the design's."""
    name = doc.get("controller")
    if doc.get("status") != "accepted":
        raise ControlError(f"{name}: the design was refused, it is not run: {doc.get('reason')}")
    if name == "polynomial":
        ctrl = PolynomialController.from_design(doc)
        return ctrl.step
    e = doc["ekf"]
    d = int(doc.get("delay_samples", 0))
    x_start = np.asarray(doc["points"][len(doc["points"]) // 2]["x0"], float)[: model.nx]
    ekf = EKF.create(model, e["q_std"], e["r_std"], x_start, e["p0_std"])
    # the inputs given, newest first: [u(k-1) .. u(k-1-d)]; the oldest is the one that acted over the
    # last sample (the EKF's), the first d are the delay line's state; none given yet: the safe input 0
    given = [np.zeros(model.nu) for _ in range(d + 1)]
    state = {"u": None}

    def estimate(y: np.ndarray) -> np.ndarray:
        if state["u"] is not None:
            ekf.predict(given[d])
        x = ekf.update(y)
        return np.concatenate([x] + given[:d]) if d else x

    def remember(u: np.ndarray) -> np.ndarray:
        state["u"] = u
        given.insert(0, np.asarray(u, float).copy())
        given.pop()
        return u

    if name == "lqi":
        law = LQIController.from_design(doc)

        def step_lqi(y: np.ndarray, ref: np.ndarray) -> np.ndarray:
            return remember(law.step(estimate(y), ref))

        return step_lqi
    if name == "mpc":
        from pipeline.control.cmpc import mpc_solver
        from pipeline.control.model import DelayedControlModel
        from pipeline.control.ctables import mpc_settings
        from pipeline.control.operating import scheduled

        grid = [pt["value"] for pt in doc["points"]]
        pts = doc["points"]
        P_T = np.array([pt["P_terminal"] for pt in pts]) if doc.get("terminal", "none") == "riccati" else None
        X0 = np.array([pt["x0"] for pt in pts], float)
        out_idx = list(doc["output_index"])
        solver = mpc_solver(DelayedControlModel(model, d) if d else model, mpc_settings(doc), doc.get("backend", "auto"))
        ki, integral = mpc_integral_gains(doc), np.zeros(len(out_idx))
        lo, hi, ts = np.asarray(doc["u_low"], float), np.asarray(doc["u_high"], float), float(doc["ts"])

        def step_mpc(y: np.ndarray, ref: np.ndarray) -> np.ndarray:
            z = estimate(y)
            u_ref = feedforward_at(doc["feedforward"], grid, ref[0])
            if ki is not None:  # offset-free: the outputs' reference shifted by the error's integral
                ref, y = np.asarray(ref, float), np.asarray(y, float)
                free = (lo < state["u"]) & (state["u"] < hi) if state["u"] is not None else np.ones(len(lo), bool)
                integral[free] += ts * (ref[free] - y[free])
                ref = ref + ki * integral
            u_prev = state["u"] if state["u"] is not None else u_ref
            terminal = None
            if P_T is not None:  # the tail's cost-to-go at the reference's point (scheduled as the LQI)
                P, x_d = scheduled(grid, float(ref[0]), P_T, X0)
                x_d[out_idx] = ref
                terminal = (P, np.concatenate([x_d, u_ref]))
            return remember(solver.step(z, ref, u_ref, u_prev, terminal=terminal))

        return step_mpc
    raise ControlError(f"make_controller: controller: expected polynomial, lqi or mpc, got {name!r}")


def mpc_integral_gains(doc: dict[str, Any]) -> np.ndarray | None:
    """The MPC design's integral gains ``ki`` [1/s], one per output, or ``None`` where every gain is 0
    (the seed's MPC). The MPC tracks ``ref + ki * s`` with ``s = sum ts (ref - y)`` over the samples
    whose last input of the output's paired input (the same index) was inside its bounds
    (conditional integration): at a steady state the measured output equals the reference, whatever
    the model's error (offset-free)."""
    ki = np.asarray(doc.get("ki", []), float)
    if not ki.size or not ki.any():
        return None
    ny, nu = len(doc["output_index"]), len(doc["u_low"])
    if ki.shape != (ny,) or ny != nu:
        raise ControlError(f"mpc: ki: expected {ny} gains, one per output paired with the input of the same index "
                           f"({nu} inputs), got {ki.tolist()}")
    return ki


@dataclass(frozen=True)
class ClosedLoop:
    t: np.ndarray          # (N,)
    ref: np.ndarray        # (N, 2)
    y: np.ndarray          # (N, 2) the plant's true angles
    u: np.ndarray          # (N, 2) the applied inputs
    metrics: dict[str, float]


def run_closed_loop(step: Callable[[np.ndarray, np.ndarray], np.ndarray], plant: Any, x0: np.ndarray,
                    ref: np.ndarray, ts: float, noise_std: tuple[float, float], seed: int,
                    u_low: np.ndarray, u_high: np.ndarray, output_index: tuple[int, int] = (1, 5), *,
                    delay_samples: int = 0, score_from: int = 0, noise: np.ndarray | None = None) -> ClosedLoop:
    """Run the loop over ``ref`` (module docstring); ``plant.f(x, u)`` is one sample of the plant;
    ``u`` in the result is each sample's input as given (it acts ``delay_samples`` later). ``noise``
    (n, 2): each sample's measurement noise, given (the deploy bundle stores it with its test
    vectors); default: drawn from ``seed`` with ``noise_std``, sample by sample."""
    rng = np.random.default_rng(seed)
    n = len(ref)
    x = np.asarray(x0, float).copy()
    y, u, times = np.empty((n, 2)), np.empty((n, 2)), np.empty(n)
    idx = list(output_index)
    line = [np.zeros(2) for _ in range(delay_samples)]  # given, not yet acting (oldest first)
    for k in range(n):
        y[k] = x[idx]
        meas = y[k] + (rng.normal(0.0, 1.0, 2) * np.asarray(noise_std) if noise is None else noise[k])
        t0 = time.perf_counter()
        uk = np.asarray(step(meas, ref[k]), float)
        times[k] = time.perf_counter() - t0
        if not np.all(np.isfinite(uk)):
            raise ControlError(f"closed loop: step {k}: the controller returned {uk.tolist()}: expected finite inputs")
        u[k] = np.clip(uk, u_low, u_high)
        line.append(u[k])
        x = plant.f(x, line.pop(0))
        if not np.all(np.isfinite(x)):
            raise ControlError(f"closed loop: step {k}: the plant's state is not finite")
    s = score_from
    metrics = tracking_metrics(ref[s:], y[s:], u[s:]) | {"step_ms": float(np.median(times) * 1e3),
                                             "deadline_misses": int(np.sum(times > ts))}
    return ClosedLoop(np.arange(n) * ts, ref, y, u, metrics)


def tracking_metrics(ref: np.ndarray, y: np.ndarray, u: np.ndarray) -> dict[str, float]:
    """The seed's figures of one run: ``mse_psi``, ``mse_phi`` (tracking error [rad^2]), ``ve_um``,
    ``ve_ut`` (eq. 14, the inputs' increments), ``samples``."""
    n = len(ref)
    err = y - ref
    du = np.diff(u, axis=0)
    return {"mse_psi": float(np.mean(err[:, 0] ** 2)), "mse_phi": float(np.mean(err[:, 1] ** 2)),
            "ve_um": float(np.sum(du[:, 0] ** 2) / (n - 1)), "ve_ut": float(np.sum(du[:, 1] ** 2) / (n - 1)),
            "samples": n}


def checked_step(step: Callable[[np.ndarray, np.ndarray], np.ndarray], u_low: np.ndarray,
                 u_high: np.ndarray) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """``step`` with its input clipped to the bounds; a non-finite input is a :class:`ControlError`."""
    calls = [0]

    def wrapped(y: np.ndarray, ref: np.ndarray) -> np.ndarray:
        uk = np.asarray(step(y, ref), float)
        if not np.all(np.isfinite(uk)):
            raise ControlError(f"closed loop: step {calls[0]}: the controller returned {uk.tolist()}: "
                               "expected finite inputs")
        calls[0] += 1
        return np.clip(uk, u_low, u_high)

    return wrapped

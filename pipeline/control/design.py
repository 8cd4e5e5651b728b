"""Design every controller of seed 000 section 4 from one model: the tables the deploy bundle ships.

Contract: :func:`design_controllers` takes a :class:`~pipeline.control.model.ControlModel` (the
trained black box, as the seed; or the identified gray box, for comparison) and
:class:`~pipeline.control.params.DesignParams`, and returns one JSON-able document per
controller — ``polynomial``, ``lqi``, ``mpc`` — each with ``status`` ``"accepted"`` or
``"refused"`` (and ``reason``, naming the operating point), the operating points (``x0``,
``u0``, ``A``, ``B``), and per point the controller's coefficients or gains and the poles of the
**full** linearised model in closed loop with it (``max_abs_pole``). A design with a closed-loop
pole on or outside the unit circle at any operating point is refused: its tables are kept for
inspection but the deploy stage never ships it.

* polynomial: per point and loop the transfer function (from ss2tf of the full model, pole-zero
  pairs within ``cancel_tol`` cancelled), the Diophantine controller for the requested poles,
  the full-loop poles with both loops closed; the feedforward polynomials of ``u0`` in ``psi``.
* lqi: per point the gain on the extended state and its closed-loop poles (the extended model's,
  i.e. the full state); the EKF's covariances.
* mpc: the settings (horizon, weights, bounds, ``terminal``), the feedforward, the EKF's
  covariances; per point the terminal cost ``P_terminal`` (``design.mpc.terminal: riccati``: the
  infinite-horizon cost-to-go on the linearisation, :func:`lq_terminal`), the first-step gain of
  the unconstrained finite-horizon problem with it (what the MPC computes when no bound is
  active) and the closed-loop poles with that gain.

**The loop's delay** (``design.delay_samples``, ``d``; docs/control.md): every design is made on
the model behind ``d`` samples of input delay (:class:`~pipeline.control.model.DelayedControlModel`:
the operating points are the model's, their linearisations extended by the delay line), so the
poles checked are those of the loop as it runs. The polynomial loop's transfer function then has
``d`` more poles at ``z = 0``; its ``2 d`` extra closed-loop poles are placed at ``z = 0`` too (the
delay is not sped up: placing them at ``extra`` asks for gains that the coupling between the loops
makes unstable). The LQI weighs the inputs in flight with 0; its gain acts on them (a predictor).
``operating_points`` stay the model's own (``x0`` without the delay line); a controller's
``points`` carry the extended ``x0``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.control.lqi import design_lqi
from pipeline.control.model import ControlError, DelayedControlModel
from pipeline.control.operating import OperatingPoint, operating_point, operating_points
from pipeline.control.params import DesignParams
from pipeline.control.polynomial import (LoopSpec, closed_loop_poles, design_loop, desired_poles, feedforward,
                                         siso_plant)
from pipeline.errors import ConfigError

__all__ = ["check_loop_delay", "design_controllers", "FORMAT", "loop_specs", "lq_first_gain", "lq_first_gains",
           "lq_terminal", "mpc_extended_poles"]

FORMAT = "rigtwin-controller/1"
_GUESS_X = np.array([0.55, 0.0, 0.0, 0.03, 0.0, 0.0])
_GUESS_U = np.array([0.55, 0.03])


def loop_specs(p: DesignParams) -> tuple[LoopSpec, LoopSpec]:
    e, a = p.polynomial.psi, p.polynomial.phi
    return (LoopSpec("psi", "u_m", ("omega_m", "psi", "dpsi"), e.omega_n, e.zeta, e.extra, e.rate_ff),
            LoopSpec("phi", "u_t", ("omega_t", "dphi", "phi"), a.omega_n, a.zeta, a.extra, a.rate_ff))


def _complex(z: np.ndarray) -> list[list[float]]:
    return [[float(v.real), float(v.imag)] for v in np.asarray(z, complex)]


def _common(model: Any, p: DesignParams, ops: list[OperatingPoint], source: str) -> dict[str, Any]:
    return {"format": FORMAT, "source": source, "ts": model.ts, "state_names": list(model.state_names),
            "input_names": list(model.input_names), "output_names": list(model.output_names),
            "output_index": list(model.output_index), "schedule": "psi",
            "schedule_index": list(model.state_names).index("psi"), "u_low": list(p.u_low), "u_high": list(p.u_high),
            "delay_samples": int(getattr(model, "delay", 0)),
            "feedforward": feedforward([o.value for o in ops], np.array([o.u0 for o in ops]))}


def _verdict(doc: dict[str, Any], name: str) -> dict[str, Any]:
    bad = [pt for pt in doc["points"] if pt.get("error") or pt["max_abs_pole"] >= 1.0]
    if bad:
        pt = bad[0]
        why = pt.get("error") or (f"closed-loop pole of the linearised model at |z| = {pt['max_abs_pole']:.6f}: "
                                  f"expected every pole inside the unit circle")
        doc.update(status="refused", reason=f"{name}: operating point psi = {pt['value']:g}: {why}"
                                            + (f" (and {len(bad) - 1} more points)" if len(bad) > 1 else ""))
    else:
        doc.update(status="accepted", reason=None)
    doc["max_abs_pole"] = max((pt["max_abs_pole"] for pt in doc["points"] if pt["max_abs_pole"] is not None),
                              default=None)
    return doc


def _polynomial(model: Any, p: DesignParams, ops: list[OperatingPoint], base: dict[str, Any]) -> dict[str, Any]:
    loops = loop_specs(p)
    points = []
    for op in ops:
        pt: dict[str, Any] = {"value": op.value, "controllers": [], "plants": [], "max_abs_pole": None}
        try:
            for loop in loops:
                a, b = siso_plant(op.A, op.B, model.state_names, model.input_names, loop, p.polynomial.cancel_tol)
                n = len(a) - 1
                d = min(int(getattr(model, "delay", 0)), n - 1)  # the delay's poles at z = 0 (module docstring)
                poles = np.concatenate([desired_poles(loop, model.ts, 2 * (n - d)), np.zeros(2 * d)])
                ctrl = design_loop(a, b, poles, where=f"{loop.output}/{loop.input}")
                pt["plants"].append({"a": a.tolist(), "b": b.tolist(), "order": n})
                pt["controllers"].append(ctrl)
            poles = closed_loop_poles(op.A, op.B, model.state_names, model.input_names, loops, pt["controllers"])
            pt.update(poles=_complex(poles), max_abs_pole=float(np.max(np.abs(poles))))
        except ControlError as exc:
            pt["error"] = str(exc)
        points.append(pt)
    doc = base | {"controller": "polynomial", "loops": [l.__dict__ | {"states": list(l.states)} for l in loops],
                  "feedforward_at": p.polynomial.feedforward_at, "points": points}
    return _verdict(doc, "polynomial")


def _lqi(model: Any, p: DesignParams, ops: list[OperatingPoint], base: dict[str, Any]) -> dict[str, Any]:
    points = []
    for op in ops:
        pt: dict[str, Any] = {"value": op.value, "x0": op.x0.tolist(), "u0": op.u0.tolist(), "max_abs_pole": None}
        try:
            nx0 = getattr(model, "base", model).nx  # the inputs in flight weigh 0
            q = list(p.lqi.q[:nx0]) + [0.0] * (model.nx - nx0) + list(p.lqi.q[nx0:])
            K, poles = design_lqi(op.A, op.B, model.output_index, model.ts, q, p.lqi.r)
            pt.update(K=K.tolist(), poles=_complex(poles), max_abs_pole=float(np.max(np.abs(poles))))
        except ControlError as exc:
            pt["error"] = str(exc)
        points.append(pt)
    doc = base | {"controller": "lqi", "q": list(p.lqi.q), "r": list(p.lqi.r), "points": points,
                  "ekf": {"q_std": list(p.ekf.q_std), "r_std": list(p.ekf.r_std), "p0_std": list(p.ekf.p0_std)}}
    return _verdict(doc, "lqi")


def _z_system(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(Az, Bz)``: the linearisation with the last input in the state, ``z = [dx; u_prev]``,
    ``z+ = Az z + Bz u`` (the MPC's increment weight needs it)."""
    nx, nu = B.shape
    Az = np.block([[A, np.zeros((nx, nu))], [np.zeros((nu, nx)), np.zeros((nu, nu))]])
    return Az, np.vstack([B, np.eye(nu)])


def _lq_problem(A: np.ndarray, B: np.ndarray, out_idx: Any, q: Any, r: Any, r_du: Any) -> tuple:
    """The MPC's problem on a linearisation: ``z = [dx; u_prev]``, ``z+ = Az z + Bz u``; stage cost
    ``z+' Qz z+ + u'Ru + (u - S z)' R_du (u - S z)`` (outputs of the next state, input, increment)."""
    nx, nu = B.shape
    C = np.eye(nx)[list(out_idx)]
    Q, R, Rd = np.diag(q), np.diag(r), np.diag(r_du)
    Az, Bz = _z_system(A, B)
    Qz = np.zeros((nx + nu, nx + nu))
    Qz[:nx, :nx] = C.T @ Q @ C
    S = np.hstack([np.zeros((nu, nx)), np.eye(nu)])
    return Az, Bz, Qz, R, Rd, S


def lq_terminal(A: np.ndarray, B: np.ndarray, out_idx: Any, q: Any, r: Any, r_du: Any,
                where: str = "mpc") -> np.ndarray:
    """``P_T`` (nx + nu, nx + nu): the cost-to-go of the MPC's problem over an infinite horizon on a
    linear model (the stabilising solution of its discrete algebraic Riccati equation, the cross
    term included); the MPC's terminal cost. No solution is a :class:`ControlError` naming ``where``."""
    from scipy.linalg import solve_discrete_are

    Az, Bz, Qz, R, Rd, S = _lq_problem(A, B, out_idx, q, r, r_du)
    # in (z, u): z+'Qz z+ = z'Az'Qz Az z + 2 z'Az'Qz Bz u + u'Bz'Qz Bz u
    Qt = Az.T @ Qz @ Az + S.T @ Rd @ S
    Rt = R + Rd + Bz.T @ Qz @ Bz
    Nt = Az.T @ Qz @ Bz - S.T @ Rd
    try:
        P = solve_discrete_are(Az, Bz, Qt, Rt, s=Nt)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ControlError(f"{where}: no terminal cost (the Riccati equation has no stabilising solution): "
                           f"{str(exc).splitlines()[0]}") from None
    if not np.all(np.isfinite(P)):
        raise ControlError(f"{where}: no terminal cost: the Riccati solution is not finite")
    return 0.5 * (P + P.T)


def lq_first_gains(A: np.ndarray, B: np.ndarray, out_idx: Any, q: Any, r: Any, r_du: Any, horizon: int,
                   terminal: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(K, G)``: the first-step law ``u = -K z + G dr`` of the MPC's problem on a linear model with
    no bound active, by the backward Riccati recursion.

    State ``z = [dx; u_prev]`` (for the increment weight): stage cost ``y'Qy`` on the next state's
    outputs less the reference shift ``dr``, ``u'Ru`` and ``(u - u_prev)' R_du (u - u_prev)``, and the
    terminal cost ``terminal`` (``P_T`` of :func:`lq_terminal`, or none) around its point with the
    outputs at ``dr``. ``K`` (nu, nx + nu) is the feedback; ``G`` (nu, ny) how the first input moves
    with ``dr`` over the whole horizon (the cost-to-go ``z'Pz - 2 p'z``, ``p`` linear in ``dr``): the
    offset-free MPC's integral acts through it (:func:`mpc_extended_poles`)."""
    nx, nu = B.shape
    Az, Bz, Qz, R, Rd, S = _lq_problem(A, B, out_idx, q, r, r_du)
    n, ny = nx + nu, len(out_idx)
    E = np.zeros((n, ny))
    E[list(out_idx), np.arange(ny)] = 1.0                      # the outputs' rows of z
    CQ = E @ np.diag(q)                                        # C_z' Q
    P = np.zeros((n, n)) if terminal is None else np.asarray(terminal, float)
    pv = P @ E                                                 # p of the terminal cost (z - E dr)' P (z - E dr)
    K, G = np.zeros((nu, n)), np.zeros((nu, ny))
    for _ in range(horizon):
        W, w = Qz + P, CQ + pv
        H = R + Rd + Bz.T @ W @ Bz
        K = np.linalg.solve(H, Bz.T @ W @ Az - Rd @ S)
        G = np.linalg.solve(H, Bz.T @ w)
        Acl = Az - Bz @ K
        pv = Acl.T @ w - Acl.T @ W @ Bz @ G + K.T @ R @ G + (K + S).T @ Rd @ G
        P = Acl.T @ W @ Acl + K.T @ R @ K + (K + S).T @ Rd @ (K + S)
        P = 0.5 * (P + P.T)
    return K, G


def lq_first_gain(A: np.ndarray, B: np.ndarray, out_idx: Any, q: Any, r: Any, r_du: Any, horizon: int,
                  terminal: np.ndarray | None = None) -> np.ndarray:
    """``K`` of :func:`lq_first_gains`: ``u = -K [dx; u_prev]`` at the reference."""
    return lq_first_gains(A, B, out_idx, q, r, r_du, horizon, terminal)[0]


def mpc_extended_poles(A: np.ndarray, B: np.ndarray, out_idx: Any, K: np.ndarray, G: np.ndarray, ki: Any,
                       ts: float) -> np.ndarray:
    """The poles of the linearised loop of the offset-free MPC (no bound active): ``z+ = Az z + Bz u``,
    ``u = -K z + G diag(ki) s``, ``s+ = s - ts C z`` (the error's integral at a fixed reference), over
    the outputs whose gain is not 0; with none, those of ``Az - Bz K`` (the MPC without integral)."""
    Az, Bz = _z_system(A, B)
    ki = np.asarray(ki, float)
    used = np.flatnonzero(ki)  # an output whose gain is 0 integrates nothing the loop sees
    if not used.size:
        return np.linalg.eigvals(Az - Bz @ K)
    Cz = np.zeros((len(used), Az.shape[0]))
    Cz[np.arange(len(used)), np.asarray(out_idx)[used]] = 1.0
    Gi = G[:, used] * ki[used]
    M = np.block([[Az - Bz @ K, Bz @ Gi], [-ts * Cz, np.eye(len(used))]])
    return np.linalg.eigvals(M)


def _mpc(model: Any, p: DesignParams, ops: list[OperatingPoint], base: dict[str, Any]) -> dict[str, Any]:
    m = p.mpc
    points = []
    for op in ops:
        pt: dict[str, Any] = {"value": op.value, "x0": op.x0.tolist(), "u0": op.u0.tolist(), "max_abs_pole": None}
        try:
            P = (lq_terminal(op.A, op.B, model.output_index, m.q, m.r, m.r_du)
                 if m.terminal == "riccati" else None)
        except ControlError as exc:
            pt["error"] = str(exc)
            points.append(pt)
            continue
        K, G = lq_first_gains(op.A, op.B, model.output_index, m.q, m.r, m.r_du, m.horizon, terminal=P)
        poles = mpc_extended_poles(op.A, op.B, model.output_index, K, G, m.ki, model.ts)  # with its integral
        pt.update(K_unconstrained=K.tolist(), poles=_complex(poles), max_abs_pole=float(np.max(np.abs(poles))))
        if P is not None:
            pt["P_terminal"] = P.tolist()
        points.append(pt)
    doc = base | {"controller": "mpc", "horizon": m.horizon, "q": list(m.q), "r": list(m.r), "r_du": list(m.r_du),
                  "terminal": m.terminal, "ki": list(m.ki),
                  "max_iter": m.max_iter, "solver": "box-DDP (pipeline.control.mpc)", "backend": m.backend,
                  "points": points,
                  "ekf": {"q_std": list(p.ekf.q_std), "r_std": list(p.ekf.r_std), "p0_std": list(p.ekf.p0_std)}}
    return _verdict(doc, "mpc")


def _points(model: Any, p: DesignParams) -> tuple[list[OperatingPoint], list[str]]:
    """The operating points that exist, and a line per grid value that has none."""
    try:
        return operating_points(model, "psi", p.grid, zero=p.zero_states, q_op=p.q_op, u_low=p.u_low,
                                u_high=p.u_high, guess_x=_GUESS_X, guess_u=_GUESS_U), []
    except ControlError:
        pass
    ops, errors = [], []  # one by one from the hover guess: say which points fail
    for v in p.grid:
        try:
            ops.append(operating_point(model, "psi", v, zero=p.zero_states, q_op=p.q_op, u_low=p.u_low,
                                       u_high=p.u_high, guess_x=_GUESS_X, guess_u=_GUESS_U))
        except ControlError as exc:
            errors.append(str(exc))
    return ops, errors


def _delayed(model: DelayedControlModel, op: OperatingPoint) -> OperatingPoint:
    """``op`` of the base model as a point of ``model`` (the inputs in flight all ``u0``)."""
    z0 = model.extend(op.x0, np.tile(op.u0, (model.delay, 1)))
    _, A, B = model.f_and_jacobians(z0, op.u0)
    return OperatingPoint(op.value, z0, op.u0, A, B, op.residual)


def check_loop_delay(p: DesignParams, input_delay: int, where: str,
                     what: str = "the gray box's input delay {d} (identify.input_delay)") -> None:
    """``p.delay_samples`` must be the host loop's sample plus a design model's ``input_delay`` (the
    gray box's identified one; the trained model's ``train.input_delay``; docs/control.md); otherwise
    a :class:`~pipeline.errors.ConfigError` naming both. ``what`` names the delay (``{d}``: its value)."""
    if p.delay_samples != 1 + input_delay:
        raise ConfigError(f"{where}: design.delay_samples: expected 1 (host in the loop) + "
                          f"{what.format(d=input_delay)} = {1 + input_delay}, got {p.delay_samples}")


def design_controllers(model: Any, p: DesignParams, source: str) -> dict[str, dict[str, Any]]:
    """``{"polynomial": doc, "lqi": doc, "mpc": doc}`` designed from ``model`` (module docstring);
    no timing in them: the same model and params give the same documents, byte for byte."""
    ops, errors = _points(model, p)
    if errors:  # no design without every operating point: each controller is refused, naming the first
        doc = {"format": FORMAT, "source": source, "status": "refused", "reason": errors[0]
               + (f" (and {len(errors) - 1} more points)" if len(errors) > 1 else ""),
               "max_abs_pole": None, "points": [], "operating_points": [op.to_json() for op in ops]}
        return {name: doc | {"controller": name} for name in ("polynomial", "lqi", "mpc")}
    own = [op.to_json() for op in ops]
    if p.delay_samples:
        model = DelayedControlModel(model, p.delay_samples)
        ops = [_delayed(model, op) for op in ops]
    base = _common(model, p, ops, source)
    base["operating_points"] = own
    return {"polynomial": _polynomial(model, p, ops, base), "lqi": _lqi(model, p, ops, base),
            "mpc": _mpc(model, p, ops, base)}

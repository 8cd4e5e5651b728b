"""A model and the designs as the tables of ``csrc/rt_control.h``'s structs, field by field.

Contract: each ``*_table`` function returns ``{field: value}`` for one struct of the header: scalars as
``int`` / ``float``, arrays as contiguous NumPy arrays (``float64`` for ``rt_real``, ``intc`` for
``int``); a pointer to another struct is left out (the caller links it). The host's ctypes wrappers
(:mod:`pipeline.control.cmpc`, :mod:`pipeline.control.ccontrol`) and the deploy bundle's C generator
(:mod:`pipeline.deploy.codegen`) both build from these, so the host library and the bundle hold the
same numbers. A design that does not fit the C code's static buffers (:data:`MAX_STATE` extended
states, :data:`MAX_NY` outputs, :data:`MAX_NU` inputs, :data:`MAX_H` horizon, :data:`MAX_LOOPS` loops
of :data:`MAX_COEF` coefficients) is a :class:`~pipeline.control.model.ControlError`.

* :func:`mlp_table` (``rt_mlp``), :func:`gray_table` (``rt_ce150``): the design's base model;
* :func:`ddp_table` (``rt_ddp_settings``): the MPC's solver settings;
* :func:`lqi_tables` (``rt_lqi`` + the EKF's ``rt_ekf_noise``, start state and covariance),
  :func:`poly_table` (``rt_poly``), :func:`mpc_tables` (``rt_mpc`` + its EKF): an accepted design
  document of the ``design`` stage (``models/controllers/<name>.json``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.control.model import ControlError, GrayBoxControlModel, MLPControlModel

__all__ = ["mlp_table", "gray_table", "ddp_table", "lqi_tables", "poly_table", "mpc_tables", "mpc_settings",
           "CE150_FIELDS", "MAX_STATE", "MAX_NY", "MAX_NU", "MAX_H", "MAX_LOOPS", "MAX_COEF"]

MAX_STATE, MAX_NY, MAX_NU, MAX_H, MAX_LOOPS, MAX_COEF = 16, 8, 8, 64, 8, 16  # rt_control.h's RT_MAX_*
ACTIVATIONS = {"sigmoid": 1, "tanh": 2}
INTEGRATIONS = {"mean": 0, "explicit": 1}
#: rt_ce150's physical fields, in the header's order (then ts, substeps)
CE150_FIELDS = ("a1", "b1", "a2", "b2", "I", "B_psi", "I_phi", "B_phi", "K_r", "K_gy", "tau_g", "T_M", "T_T", "T_d",
                "k_c", "psi_low", "psi_high", "phi_low", "phi_high")


def reals(a: Any) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64))


def ints(a: Any) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.intc))


def mlp_table(base: MLPControlModel) -> dict[str, Any]:
    """``rt_mlp`` of the nnss network: per layer W, W^T and b in one array."""
    if base.activation not in ACTIVATIONS or base.integration not in INTEGRATIONS:
        raise ControlError(f"C model: activation {base.activation!r} / integration {base.integration!r}: "
                           f"expected one of {sorted(ACTIVATIONS)} / {sorted(INTEGRATIONS)}")
    return {
        "nx": base.nx, "nu": base.nu, "n_layers": len(base.weights),
        "width": ints([base.weights[0].shape[1]] + [w.shape[0] for w in base.weights]),
        "params": reals(np.concatenate([np.concatenate([w.ravel(), w.T.ravel(), b])
                                        for w, b in zip(base.weights, base.biases)])),
        **{k: reals(getattr(base, k)) for k in ("mean_in", "std_in", "mean_out", "std_out")},
        "net_idx": ints(base.net_idx), "trig": ints([int(t) for t in base.trig]),
        "n_int": len(base.int_idx), "int_idx": ints(base.int_idx or [0]), "vel_idx": ints(base.vel_idx or [0]),
        "increments": int(base.increments), "integration": INTEGRATIONS[base.integration],
        "activation": ACTIVATIONS[base.activation], "ts": float(base.ts),
    }


def gray_table(base: GrayBoxControlModel) -> dict[str, Any]:
    """``rt_ce150`` of the gray box (its parameters, or the datasheet's)."""
    from pipeline.plants.ce150 import CE150Params

    p = base.params if base.params is not None else CE150Params()
    return {**{k: float(getattr(p, k)) for k in CE150_FIELDS}, "ts": float(base.ts), "substeps": int(base.substeps)}


def ddp_table(settings: Any, out_idx: Any, second_order: bool) -> dict[str, Any]:
    """``rt_ddp_settings`` of :class:`~pipeline.control.mpc.MPCSettings` (``second_order``: Newton passes,
    where the model has its curvature)."""
    s = settings
    if s.horizon > MAX_H:
        raise ControlError(f"C MPC: horizon {s.horizon}: expected at most {MAX_H}")
    return {"horizon": int(s.horizon), **{k: reals(getattr(s, k)) for k in ("q", "r", "r_du", "u_low", "u_high")},
            "out_idx": ints(out_idx), "ny": len(out_idx), "max_iter": int(s.max_iter), "ls_steps": int(s.ls_steps),
            "qp_max_iter": int(s.qp_max_iter), "second_order": int(bool(second_order)), "tol": float(s.tol),
            "mu0": float(s.mu0), "mu_min": float(s.mu_min), "mu_max": float(s.mu_max),
            "mu_factor": float(s.mu_factor), "ls_factor": float(s.ls_factor), "ls_accept": float(s.ls_accept)}


def _accepted(doc: dict[str, Any], name: str, who: str) -> None:
    if doc.get("controller") != name or doc.get("status") != "accepted":
        raise ControlError(f"{who}: expected an accepted {name} design, got {doc.get('controller')!r} "
                           f"({doc.get('status')})")


def _ekf(doc: dict[str, Any], n: int) -> dict[str, Any]:
    """The EKF of an lqi or mpc design: noise variances, start state (the middle point's), covariance."""
    e, pts = doc["ekf"], doc["points"]
    return {"noise": {"q_var": reals(np.asarray(e["q_std"], float) ** 2),
                      "r_var": reals(np.asarray(e["r_std"], float) ** 2)},
            "x_start": reals(np.asarray(pts[len(pts) // 2]["x0"], float)[:n]),
            "p0_var": reals(np.asarray(e["p0_std"], float) ** 2), "n": n}


def lqi_tables(doc: dict[str, Any], model: Any) -> dict[str, Any]:
    """``{"lqi": rt_lqi, "noise", "x_start", "p0_var", "n"}`` of an accepted lqi design on ``model`` (its base)."""
    _accepted(doc, "lqi", "C LQI")
    pts = doc["points"]
    d, nu = int(doc.get("delay_samples", 0)), model.nu
    out_idx = list(doc["output_index"])
    ny, n = len(out_idx), model.nx
    nx = n + d * nu
    if nx > MAX_STATE or ny > MAX_NY or nu > MAX_NU:
        raise ControlError(f"C LQI: {nx} extended states, {ny} outputs, {nu} inputs: expected at most "
                           f"{MAX_STATE}, {MAX_NY}, {MAX_NU}")
    lqi = {"n_points": len(pts), "nx": nx, "nu": nu, "ny": ny, "sched": out_idx.index(int(doc["schedule_index"])),
           "delay": d, "grid": reals([pt["value"] for pt in pts]), "K": reals([pt["K"] for pt in pts]).ravel(),
           "x0": reals([pt["x0"] for pt in pts]).ravel(), "u0": reals([pt["u0"] for pt in pts]).ravel(),
           "u_low": reals(doc["u_low"]), "u_high": reals(doc["u_high"]), "out_idx": ints(out_idx),
           "ts": float(doc["ts"])}
    if lqi["K"].size != len(pts) * nu * (nx + ny) or lqi["x0"].size != len(pts) * nx:
        raise ControlError(f"C LQI: the design's tables do not fit {nx} extended states and {nu} inputs")
    return {"lqi": lqi, **_ekf(doc, n)}


def poly_table(doc: dict[str, Any]) -> dict[str, Any]:
    """``rt_poly`` of an accepted polynomial design (trailing zeros pad the controllers, leading zeros the
    feedforward polynomials: the same polynomials)."""
    from pipeline.control.polynomial import PolynomialController

    _accepted(doc, "polynomial", "C polynomial")
    py = PolynomialController.from_design(doc)
    n = max(py.p.shape[2], py.q.shape[2])
    if len(py.loops) > MAX_LOOPS or n > MAX_COEF:
        raise ControlError(f"C polynomial: {len(py.loops)} loops of {n} coefficients: expected at most "
                           f"{MAX_LOOPS} and {MAX_COEF}")
    pad = lambda a: np.pad(a, ((0, 0), (0, 0), (0, n - a.shape[2])))  # noqa: E731
    ff_n = max(len(c) for c in py.ff)
    return {"n_points": len(py.grid), "n_loops": len(py.loops), "n_coef": n, "nu": len(py.input_names),
            "ny": len(py.output_names), "sched": py.output_names.index(py.schedule), "ff_n": ff_n,
            "ff_ref": int(py.feedforward_at == "reference"),
            "grid": reals(py.grid), "p": reals(pad(py.p)).ravel(), "q": reals(pad(py.q)).ravel(),
            "ff": reals([[0.0] * (ff_n - len(c)) + list(c) for c in py.ff]).ravel(), "u_low": reals(py.u_low),
            "u_high": reals(py.u_high), "loop_out": ints([py.output_names.index(lp.output) for lp in py.loops]),
            "loop_in": ints([py.input_names.index(lp.input) for lp in py.loops]),
            "rate_ff": reals([lp.rate_ff for lp in py.loops]), "ts": float(doc["ts"])}


def mpc_settings(doc: dict[str, Any]) -> Any:
    """The :class:`~pipeline.control.mpc.MPCSettings` of an mpc design."""
    from pipeline.control.mpc import MPCSettings

    return MPCSettings(horizon=doc["horizon"], q=tuple(doc["q"]), r=tuple(doc["r"]), r_du=tuple(doc["r_du"]),
                       u_low=tuple(doc["u_low"]), u_high=tuple(doc["u_high"]), max_iter=doc["max_iter"])


def mpc_tables(doc: dict[str, Any], model: Any) -> dict[str, Any]:
    """``{"mpc": rt_mpc (without its ddp), "settings", "delay", "noise", "x_start", "p0_var", "n"}`` of an
    accepted mpc design on ``model`` (its base)."""
    from pipeline.control.closed_loop import mpc_integral_gains

    _accepted(doc, "mpc", "C MPC")
    d, n, nu, H = int(doc.get("delay_samples", 0)), model.nx, model.nu, int(doc["horizon"])
    nx = n + d * nu
    if nx > MAX_STATE or H > MAX_H or nu > MAX_NU:
        raise ControlError(f"C MPC: {nx} extended states, horizon {H}, {nu} inputs: expected at most "
                           f"{MAX_STATE}, {MAX_H}, {MAX_NU}")
    pts = doc["points"]
    ff_n = max(len(c) for c in doc["feedforward"])
    terminal = doc.get("terminal", "none") == "riccati"
    ki = mpc_integral_gains(doc)
    mpc = {"n_points": len(pts), "ff_n": ff_n, "grid": reals([pt["value"] for pt in pts]),
           "ff": reals([[0.0] * (ff_n - len(c)) + list(c) for c in doc["feedforward"]]).ravel(),
           "P_T": reals([pt["P_terminal"] for pt in pts]).ravel() if terminal else None,
           "X0": reals([pt["x0"] for pt in pts]).ravel(), "ki": None if ki is None else reals(ki),
           "ts": float(doc["ts"])}
    return {"mpc": mpc, "settings": mpc_settings(doc), "delay": d, **_ekf(doc, n)}

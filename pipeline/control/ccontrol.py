"""The LQI + EKF, polynomial and MPC + EKF controllers in C (``csrc/rt_lqi.c``, ``rt_mpc.c``): what the device will run.

Contract: :class:`CPolynomialController` ``(doc)`` is the C form of the accepted polynomial design's
:class:`~pipeline.control.polynomial.PolynomialController` (``step(y, ref) -> u``).
:class:`CLQIController` ``(doc, model)`` is the C form of
:func:`pipeline.control.closed_loop.make_controller` for an accepted ``lqi`` design: per sample
``step(y, ref) -> u`` predicts the EKF (on ``model``, the design's base model: the nnss network or
the gray box, through their C forms in :mod:`pipeline.control.cmpc`) with the input that acted, updates
it with the measured outputs, runs the scheduled LQI law (conditional integration, saturation) on
``[x_hat; inputs in flight]`` and keeps the input. The same numbers as the Python controller to
rounding (tests/test_control_ccontrol.py: 2,000 closed-loop steps, both controllers). Static buffers: at most
``RT_MAX_STATE`` = 16 extended states and 8 outputs (a larger design is a :class:`ControlError`).
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np

from pipeline.control.cmpc import CModel, _doubles, _ints, _p
from pipeline.control.model import ControlError

__all__ = ["CLQIController", "CPolynomialController", "CMPCController", "MAX_STATE"]

MAX_STATE, MAX_NY, MAX_NU = 16, 8, 8
_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)


class _LQI(ctypes.Structure):
    _fields_ = [("n_points", ctypes.c_int), ("nx", ctypes.c_int), ("nu", ctypes.c_int), ("ny", ctypes.c_int),
                ("sched", ctypes.c_int), ("delay", ctypes.c_int), ("grid", _D), ("K", _D), ("x0", _D), ("u0", _D),
                ("u_low", _D), ("u_high", _D), ("out_idx", _I), ("ts", ctypes.c_double)]


class _Noise(ctypes.Structure):
    _fields_ = [("q_var", _D), ("r_var", _D)]


class _Loop(ctypes.Structure):
    _fields_ = [("x", ctypes.c_double * MAX_STATE), ("P", ctypes.c_double * (MAX_STATE * MAX_STATE)),
                ("z", ctypes.c_double * MAX_NY), ("given", ctypes.c_double * ((MAX_STATE + 1) * MAX_NU)),
                ("started", ctypes.c_int)]


class CLQIController:
    """``step(y, ref) -> u`` of an accepted LQI design in C (module docstring)."""

    def __init__(self, doc: dict[str, Any], model: Any) -> None:
        if doc.get("controller") != "lqi" or doc.get("status") != "accepted":
            raise ControlError(f"CLQIController: expected an accepted lqi design, got {doc.get('controller')!r} "
                               f"({doc.get('status')})")
        self.c = CModel(model)
        lib = self.c.lib
        lib.rt_lqi_loop_step.restype = ctypes.c_int
        lib.rt_lqi_loop_step.argtypes = [ctypes.POINTER(_LQI), ctypes.c_void_p, ctypes.POINTER(_Noise),
                                         ctypes.POINTER(_Loop), _D, _D, _D, _D]
        lib.rt_lqi_loop_reset.restype = None
        lib.rt_lqi_loop_reset.argtypes = [ctypes.POINTER(_Loop), _D, _D, ctypes.c_int]
        lib.rt_ekf_work_reals.restype = ctypes.c_size_t
        lib.rt_ekf_work_reals.argtypes = [ctypes.c_void_p]
        pts = doc["points"]
        d, nu = int(doc.get("delay_samples", 0)), model.nu
        out_idx = list(doc["output_index"])
        ny, n = len(out_idx), model.nx
        nx = n + d * nu
        if nx > MAX_STATE or ny > MAX_NY or nu > MAX_NU:
            raise ControlError(f"CLQIController: {nx} extended states, {ny} outputs, {nu} inputs: expected at most "
                               f"{MAX_STATE}, {MAX_NY}, {MAX_NU}")
        e = doc["ekf"]
        self._keep = k = {
            "grid": _doubles([pt["value"] for pt in pts]), "K": _doubles([pt["K"] for pt in pts]).ravel(),
            "x0": _doubles([pt["x0"] for pt in pts]).ravel(), "u0": _doubles([pt["u0"] for pt in pts]).ravel(),
            "u_low": _doubles(doc["u_low"]), "u_high": _doubles(doc["u_high"]), "out_idx": _ints(out_idx),
            "q_var": _doubles(np.asarray(e["q_std"], float) ** 2),
            "r_var": _doubles(np.asarray(e["r_std"], float) ** 2),
            "p0_var": _doubles(np.asarray(e["p0_std"], float) ** 2),
            "x_start": _doubles(np.asarray(pts[len(pts) // 2]["x0"], float)[:n]),
        }
        if k["K"].size != len(pts) * nu * (nx + ny) or k["x0"].size != len(pts) * nx:
            raise ControlError(f"CLQIController: the design's tables do not fit {nx} extended states and {nu} inputs")
        self._lqi = _LQI(len(pts), nx, nu, ny, out_idx.index(int(doc["schedule_index"])), d, _p(k["grid"]),
                         _p(k["K"]), _p(k["x0"]), _p(k["u0"]), _p(k["u_low"]), _p(k["u_high"]), _p(k["out_idx"]),
                         float(doc["ts"]))
        self._noise = _Noise(_p(k["q_var"]), _p(k["r_var"]))
        self._work = np.zeros(int(lib.rt_ekf_work_reals(ctypes.byref(self.c.ref))))
        self._loop = _Loop()
        lib.rt_lqi_loop_reset(ctypes.byref(self._loop), _p(k["x_start"]), _p(k["p0_var"]), n)
        self._y, self._ref, self._u = np.zeros(ny), np.zeros(ny), np.zeros(nu)
        self._ptr = [_p(self._y), _p(self._ref), _p(self._u), _p(self._work)]

    def run(self, Y: Any, REF: Any) -> np.ndarray:
        """:meth:`step` over the rows of ``Y`` and ``REF`` (steps, ny) in one C call; (steps, nu)."""
        Y, REF = _doubles(Y), _doubles(REF)
        U = np.zeros((len(Y), self._u.size))
        lib = self.c.lib
        lib.rt_lqi_loop_run.restype = ctypes.c_int
        lib.rt_lqi_loop_run.argtypes = [ctypes.POINTER(_LQI), ctypes.c_void_p, ctypes.POINTER(_Noise),
                                        ctypes.POINTER(_Loop), ctypes.c_int, _D, _D, _D, _D]
        if lib.rt_lqi_loop_run(ctypes.byref(self._lqi), ctypes.byref(self.c.ref), ctypes.byref(self._noise),
                               ctypes.byref(self._loop), len(Y), _p(Y), _p(REF), _p(U), _p(self._work)) != 0:
            raise ControlError("CLQIController: the EKF's innovation covariance is not positive definite")
        return U

    def step(self, y: Any, ref: Any) -> np.ndarray:
        self._y[:], self._ref[:] = y, ref
        st = self.c.lib.rt_lqi_loop_step(ctypes.byref(self._lqi), ctypes.byref(self.c.ref), ctypes.byref(self._noise),
                                         ctypes.byref(self._loop), *self._ptr)
        if st != 0:
            raise ControlError("CLQIController: the EKF's innovation covariance is not positive definite")
        return self._u.copy()


class _Poly(ctypes.Structure):
    _fields_ = [("n_points", ctypes.c_int), ("n_loops", ctypes.c_int), ("n_coef", ctypes.c_int), ("nu", ctypes.c_int),
                ("ny", ctypes.c_int), ("sched", ctypes.c_int), ("ff_n", ctypes.c_int), ("grid", _D), ("p", _D),
                ("q", _D), ("ff", _D), ("u_low", _D), ("u_high", _D), ("loop_out", _I), ("loop_in", _I)]


MAX_LOOPS, MAX_COEF = 8, 16


class _PolyState(ctypes.Structure):
    _fields_ = [("e", ctypes.c_double * (MAX_LOOPS * MAX_COEF)), ("ufb", ctypes.c_double * (MAX_LOOPS * MAX_COEF))]


class CPolynomialController:
    """``step(y, ref) -> u`` of an accepted polynomial design in C (``rt_poly_step``: the law of
    :class:`~pipeline.control.polynomial.PolynomialController`, scheduling, feedforward and
    anti-windup included)."""

    def __init__(self, doc: dict[str, Any]) -> None:
        from pipeline.control.cmpc import control_library
        from pipeline.control.polynomial import PolynomialController

        if doc.get("controller") != "polynomial" or doc.get("status") != "accepted":
            raise ControlError(f"CPolynomialController: expected an accepted polynomial design, got "
                               f"{doc.get('controller')!r} ({doc.get('status')})")
        py = PolynomialController.from_design(doc)
        n = max(py.p.shape[2], py.q.shape[2])
        if len(py.loops) > MAX_LOOPS or n > MAX_COEF:
            raise ControlError(f"CPolynomialController: {len(py.loops)} loops of {n} coefficients: expected at most "
                               f"{MAX_LOOPS} and {MAX_COEF}")
        pad = lambda a: np.pad(a, ((0, 0), (0, 0), (0, n - a.shape[2])))  # noqa: E731 - trailing zeros
        ff_n = max(len(c) for c in py.ff)
        ff = [[0.0] * (ff_n - len(c)) + list(c) for c in py.ff]          # leading zeros: the same polynomial
        self.lib = lib = control_library()
        lib.rt_poly_step.restype = None
        lib.rt_poly_step.argtypes = [ctypes.POINTER(_Poly), ctypes.POINTER(_PolyState), _D, _D, _D]
        self._keep = k = {
            "grid": _doubles(py.grid), "p": _doubles(pad(py.p)).ravel(), "q": _doubles(pad(py.q)).ravel(),
            "ff": _doubles(ff).ravel(), "u_low": _doubles(py.u_low), "u_high": _doubles(py.u_high),
            "loop_out": _ints([py.output_names.index(lp.output) for lp in py.loops]),
            "loop_in": _ints([py.input_names.index(lp.input) for lp in py.loops]),
        }
        nu, ny = len(py.input_names), len(py.output_names)
        self._c = _Poly(len(py.grid), len(py.loops), n, nu, ny, py.output_names.index(py.schedule), ff_n,
                        *(_p(k[name]) for name in ("grid", "p", "q", "ff", "u_low", "u_high", "loop_out", "loop_in")))
        self._state = _PolyState()
        self._y, self._ref, self._u = np.zeros(ny), np.zeros(ny), np.zeros(nu)

    def step(self, y: Any, ref: Any) -> np.ndarray:
        self._y[:], self._ref[:] = y, ref
        self.lib.rt_poly_step(ctypes.byref(self._c), ctypes.byref(self._state), _p(self._y), _p(self._ref),
                              _p(self._u))
        return self._u.copy()


MAX_H = 64


class _MPC(ctypes.Structure):
    _fields_ = [("ddp", ctypes.c_void_p), ("n_points", ctypes.c_int), ("ff_n", ctypes.c_int), ("grid", _D),
                ("ff", _D), ("P_T", _D), ("X0", _D)]


class _MPCLoop(ctypes.Structure):
    _fields_ = [("x", ctypes.c_double * MAX_STATE), ("P", ctypes.c_double * (MAX_STATE * MAX_STATE)),
                ("given", ctypes.c_double * ((MAX_STATE + 1) * MAX_NU)), ("u_warm", ctypes.c_double * (MAX_H * MAX_NU)),
                ("started", ctypes.c_int), ("warm", ctypes.c_int), ("iterations", ctypes.c_int)]


class CMPCController:
    """``step(y, ref) -> u`` of an accepted MPC design in C (``rt_mpc_loop_step``: the EKF, the
    feedforward as ``u_ref``, the scheduled terminal cost, the box-DDP on the delayed model warm-started
    by shifting — the "mpc" controller of :func:`~pipeline.control.closed_loop.make_controller`)."""

    def __init__(self, doc: dict[str, Any], model: Any) -> None:
        from pipeline.control.cmpc import CBoxDDP
        from pipeline.control.model import DelayedControlModel
        from pipeline.control.mpc import MPCSettings

        if doc.get("controller") != "mpc" or doc.get("status") != "accepted":
            raise ControlError(f"CMPCController: expected an accepted mpc design, got {doc.get('controller')!r} "
                               f"({doc.get('status')})")
        d = int(doc.get("delay_samples", 0))
        settings = MPCSettings(horizon=doc["horizon"], q=tuple(doc["q"]), r=tuple(doc["r"]), r_du=tuple(doc["r_du"]),
                               u_low=tuple(doc["u_low"]), u_high=tuple(doc["u_high"]), max_iter=doc["max_iter"])
        self.ddp = CBoxDDP(DelayedControlModel(model, d) if d else model, settings)
        self.base = CModel(model)
        lib = self.lib = self.base.lib
        lib.rt_mpc_loop_step.restype = ctypes.c_int
        lib.rt_mpc_loop_step.argtypes = [ctypes.POINTER(_MPC), ctypes.c_void_p, ctypes.c_void_p,
                                         ctypes.POINTER(_Noise), ctypes.POINTER(_MPCLoop), _D, _D, _D, _D]
        lib.rt_mpc_loop_reset.restype = None
        lib.rt_mpc_loop_reset.argtypes = [ctypes.POINTER(_MPCLoop), _D, _D, ctypes.c_int]
        lib.rt_mpc_loop_work_reals.restype = ctypes.c_size_t
        lib.rt_mpc_loop_work_reals.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        n, nu, H = model.nx, model.nu, int(doc["horizon"])
        nx = n + d * nu
        if nx > MAX_STATE or H > MAX_H or nu > MAX_NU:
            raise ControlError(f"CMPCController: {nx} extended states, horizon {H}, {nu} inputs: expected at most "
                               f"{MAX_STATE}, {MAX_H}, {MAX_NU}")
        pts, e = doc["points"], doc["ekf"]
        ff_n = max(len(c) for c in doc["feedforward"])
        terminal = doc.get("terminal", "none") == "riccati"
        self._keep = k = {
            "grid": _doubles([pt["value"] for pt in pts]),
            "ff": _doubles([[0.0] * (ff_n - len(c)) + list(c) for c in doc["feedforward"]]).ravel(),
            "P_T": _doubles([pt["P_terminal"] for pt in pts]).ravel() if terminal else None,
            "X0": _doubles([pt["x0"] for pt in pts]).ravel(),
            "q_var": _doubles(np.asarray(e["q_std"], float) ** 2),
            "r_var": _doubles(np.asarray(e["r_std"], float) ** 2),
            "p0_var": _doubles(np.asarray(e["p0_std"], float) ** 2),
            "x_start": _doubles(np.asarray(pts[len(pts) // 2]["x0"], float)[:n]),
        }
        self._c = _MPC(ctypes.cast(ctypes.byref(self.ddp._settings), ctypes.c_void_p), len(pts), ff_n, _p(k["grid"]),
                       _p(k["ff"]), _p(k["P_T"]) if terminal else ctypes.cast(None, _D), _p(k["X0"]))
        self._noise = _Noise(_p(k["q_var"]), _p(k["r_var"]))
        self._work = np.zeros(int(lib.rt_mpc_loop_work_reals(ctypes.byref(self.base.ref), ctypes.byref(self.ddp.c.ref),
                                                             ctypes.byref(self.ddp._settings))))
        self._loop = _MPCLoop()
        lib.rt_mpc_loop_reset(ctypes.byref(self._loop), _p(k["x_start"]), _p(k["p0_var"]), n)
        ny = len(doc["output_index"])
        self._y, self._ref, self._u = np.zeros(ny), np.zeros(ny), np.zeros(nu)

    def run(self, Y: Any, REF: Any) -> np.ndarray:
        """:meth:`step` over the rows of ``Y`` and ``REF`` (steps, ny) in one C call; (steps, nu)."""
        Y, REF = _doubles(Y), _doubles(REF)
        U = np.zeros((len(Y), self._u.size))
        lib = self.lib
        lib.rt_mpc_loop_run.restype = ctypes.c_int
        lib.rt_mpc_loop_run.argtypes = [ctypes.POINTER(_MPC), ctypes.c_void_p, ctypes.c_void_p, ctypes.POINTER(_Noise),
                                        ctypes.POINTER(_MPCLoop), ctypes.c_int, _D, _D, _D, _D]
        st = lib.rt_mpc_loop_run(ctypes.byref(self._c), ctypes.byref(self.base.ref), ctypes.byref(self.ddp.c.ref),
                                 ctypes.byref(self._noise), ctypes.byref(self._loop), len(Y), _p(Y), _p(REF), _p(U),
                                 _p(self._work))
        if st != 0:
            raise ControlError(f"CMPCController: the C step failed (status {st})")
        return U

    def step(self, y: Any, ref: Any) -> np.ndarray:
        self._y[:], self._ref[:] = y, ref
        st = self.lib.rt_mpc_loop_step(ctypes.byref(self._c), ctypes.byref(self.base.ref), ctypes.byref(self.ddp.c.ref),
                                       ctypes.byref(self._noise), ctypes.byref(self._loop), _p(self._y), _p(self._ref),
                                       _p(self._u), _p(self._work))
        if st != 0:
            raise ControlError(f"CMPCController: the C step failed (status {st})")
        return self._u.copy()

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
import functools
from typing import Any

import numpy as np

from pipeline.control.cmpc import CModel, _doubles, _p, struct
from pipeline.control.ctables import (MAX_COEF, MAX_H, MAX_LOOPS, MAX_NU, MAX_NY, MAX_STATE, lqi_tables, mpc_tables,
                                     poly_table)
from pipeline.control.model import ControlError

__all__ = ["CLQIController", "CPolynomialController", "CMPCController", "MAX_STATE"]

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
        self._keep = t = lqi_tables(doc, model)
        self.c = CModel(model)
        lib = _declared(self.c.lib)
        self._lqi = struct(_LQI, t["lqi"])
        self._noise = struct(_Noise, t["noise"])
        ny, nu, n = t["lqi"]["ny"], t["lqi"]["nu"], t["n"]
        self._work = np.zeros(int(lib.rt_ekf_work_reals(ctypes.byref(self.c.ref))))
        self._loop = _Loop()
        lib.rt_lqi_loop_reset(ctypes.byref(self._loop), _p(t["x_start"]), _p(t["p0_var"]), n)
        self._y, self._ref, self._u = np.zeros(ny), np.zeros(ny), np.zeros(nu)
        self._ptr = [_p(self._y), _p(self._ref), _p(self._u), _p(self._work)]

    def run(self, Y: Any, REF: Any) -> np.ndarray:
        """:meth:`step` over the rows of ``Y`` and ``REF`` (steps, ny) in one C call; (steps, nu)."""
        Y, REF = _doubles(Y), _doubles(REF)
        U = np.zeros((len(Y), self._u.size))
        lib = self.c.lib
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
                ("ny", ctypes.c_int), ("sched", ctypes.c_int), ("ff_n", ctypes.c_int), ("ff_ref", ctypes.c_int), ("grid", _D), ("p", _D),
                ("q", _D), ("ff", _D), ("u_low", _D), ("u_high", _D), ("loop_out", _I), ("loop_in", _I),
                ("rate_ff", _D), ("ts", ctypes.c_double)]


class _PolyState(ctypes.Structure):
    _fields_ = [("e", ctypes.c_double * (MAX_LOOPS * MAX_COEF)), ("ufb", ctypes.c_double * (MAX_LOOPS * MAX_COEF)),
                ("r_prev", ctypes.c_double * MAX_LOOPS), ("started", ctypes.c_int)]


class CPolynomialController:
    """``step(y, ref) -> u`` of an accepted polynomial design in C (``rt_poly_step``: the law of
    :class:`~pipeline.control.polynomial.PolynomialController`, scheduling, feedforward and
    anti-windup included)."""

    def __init__(self, doc: dict[str, Any]) -> None:
        from pipeline.control.cmpc import control_library

        self._keep = t = poly_table(doc)
        self.lib = _declared(control_library())
        self._c = struct(_Poly, t)
        nu, ny = t["nu"], t["ny"]
        self._state = _PolyState()
        self._y, self._ref, self._u = np.zeros(ny), np.zeros(ny), np.zeros(nu)

    def step(self, y: Any, ref: Any) -> np.ndarray:
        self._y[:], self._ref[:] = y, ref
        self.lib.rt_poly_step(ctypes.byref(self._c), ctypes.byref(self._state), _p(self._y), _p(self._ref),
                              _p(self._u))
        return self._u.copy()




class _MPC(ctypes.Structure):
    _fields_ = [("ddp", ctypes.c_void_p), ("n_points", ctypes.c_int), ("ff_n", ctypes.c_int), ("grid", _D),
                ("ff", _D), ("P_T", _D), ("X0", _D), ("ki", _D), ("ts", ctypes.c_double)]


class _MPCLoop(ctypes.Structure):
    _fields_ = [("x", ctypes.c_double * MAX_STATE), ("P", ctypes.c_double * (MAX_STATE * MAX_STATE)),
                ("given", ctypes.c_double * ((MAX_STATE + 1) * MAX_NU)), ("u_warm", ctypes.c_double * (MAX_H * MAX_NU)),
                ("integral", ctypes.c_double * MAX_NY), ("started", ctypes.c_int), ("warm", ctypes.c_int), ("iterations", ctypes.c_int)]


_V, _C = ctypes.c_void_p, ctypes.c_int
#: the C functions this module calls: name -> (restype, argtypes), declared once per library
_SIGNATURES: dict[str, tuple[Any, list[Any]]] = {
    "rt_ekf_work_reals": (ctypes.c_size_t, [_V]),
    "rt_lqi_loop_reset": (None, [ctypes.POINTER(_Loop), _D, _D, _C]),
    "rt_lqi_loop_step": (_C, [ctypes.POINTER(_LQI), _V, ctypes.POINTER(_Noise), ctypes.POINTER(_Loop), _D, _D, _D, _D]),
    "rt_lqi_loop_run": (_C, [ctypes.POINTER(_LQI), _V, ctypes.POINTER(_Noise), ctypes.POINTER(_Loop), _C, _D, _D, _D,
                             _D]),
    "rt_poly_step": (None, [ctypes.POINTER(_Poly), ctypes.POINTER(_PolyState), _D, _D, _D]),
    "rt_mpc_loop_work_reals": (ctypes.c_size_t, [_V, _V, _V]),
    "rt_mpc_loop_reset": (None, [ctypes.POINTER(_MPCLoop), _D, _D, _C]),
    "rt_mpc_loop_step": (_C, [ctypes.POINTER(_MPC), _V, _V, ctypes.POINTER(_Noise), ctypes.POINTER(_MPCLoop), _D, _D,
                              _D, _D]),
    "rt_mpc_loop_run": (_C, [ctypes.POINTER(_MPC), _V, _V, ctypes.POINTER(_Noise), ctypes.POINTER(_MPCLoop), _C, _D,
                             _D, _D, _D]),
}


@functools.lru_cache(maxsize=None)
def _declared(lib: ctypes.CDLL) -> ctypes.CDLL:
    """``lib`` with :data:`_SIGNATURES` declared (once per library)."""
    for name, (restype, argtypes) in _SIGNATURES.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = restype, argtypes
    return lib


class CMPCController:
    """``step(y, ref) -> u`` of an accepted MPC design in C (``rt_mpc_loop_step``: the EKF, the
    feedforward as ``u_ref``, the scheduled terminal cost, the box-DDP on the delayed model warm-started
    by shifting — the "mpc" controller of :func:`~pipeline.control.closed_loop.make_controller`)."""

    def __init__(self, doc: dict[str, Any], model: Any) -> None:
        from pipeline.control.cmpc import CBoxDDP
        from pipeline.control.model import DelayedControlModel

        self._keep = t = mpc_tables(doc, model)
        d = t["delay"]
        self.ddp = CBoxDDP(DelayedControlModel(model, d) if d else model, t["settings"])
        self.base = CModel(model)
        lib = self.lib = _declared(self.base.lib)
        self._c = struct(_MPC, t["mpc"], ddp=ctypes.cast(ctypes.byref(self.ddp._settings), ctypes.c_void_p))
        self._noise = struct(_Noise, t["noise"])
        n, nu = t["n"], model.nu
        self._work = np.zeros(int(lib.rt_mpc_loop_work_reals(ctypes.byref(self.base.ref), ctypes.byref(self.ddp.c.ref),
                                                             ctypes.byref(self.ddp._settings))))
        self._loop = _MPCLoop()
        lib.rt_mpc_loop_reset(ctypes.byref(self._loop), _p(t["x_start"]), _p(t["p0_var"]), n)
        ny = len(doc["output_index"])
        self._y, self._ref, self._u = np.zeros(ny), np.zeros(ny), np.zeros(nu)

    def run(self, Y: Any, REF: Any) -> np.ndarray:
        """:meth:`step` over the rows of ``Y`` and ``REF`` (steps, ny) in one C call; (steps, nu)."""
        Y, REF = _doubles(Y), _doubles(REF)
        U = np.zeros((len(Y), self._u.size))
        lib = self.lib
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

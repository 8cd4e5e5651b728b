"""The compiled box-DDP MPC: ``csrc/`` (C99) through ctypes, the same solver as :class:`~pipeline.control.mpc.BoxDDP`.

Contract
--------
:class:`CBoxDDP` is a :class:`~pipeline.control.mpc.BoxDDP` (same settings, arguments, checks, warm
start and :class:`~pipeline.control.mpc.MPCSolution`) whose iterations run in C (``csrc/rt_ddp.c``: the
algorithm of :mod:`pipeline.control.mpc`'s docstring, step for step, in double precision) on the model
in C (``csrc/rt_mlp.c``: :class:`~pipeline.control.model.MLPControlModel` with its analytic Jacobians
and curvature; ``csrc/rt_ce150.c``: :class:`~pipeline.control.model.GrayBoxControlModel`, RK4 with the
stops and RK4-sensitivity Jacobians; either behind a
:class:`~pipeline.control.model.DelayedControlModel`, ``csrc/rt_model.c``). The two agree to rounding
(tests/test_control_cmpc.py: the same iterations and inputs to 1e-9 on the trained model); they differ
in speed (benchmarks/mpc.py). :func:`c_supported` says whether a model has a C form (the nnss black box
and the CE 150 gray box, delayed or not). :class:`CModel` is that C form on its own (one step,
optionally with the Jacobians).

The library is built on first use by :func:`pipeline.cbuild.shared_library` (``$CC``, default gcc;
cached under ``~/.cache/rigtwin``); a missing or failing compiler is a :class:`ControlError` naming
it. :func:`mpc_solver` picks the solver for a run: ``"c"`` (C, an error where the model has no C
form or no compiler works), ``"numpy"``, or ``"auto"`` (C where :func:`c_supported`, else NumPy; a
compiler that does not work falls back to NumPy with a logged warning).
"""

from __future__ import annotations

import ctypes
import functools
import logging
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.cbuild import shared_library
from pipeline.control.ctables import CE150_FIELDS, ddp_table, gray_table, mlp_table
from pipeline.control.model import ControlError, DelayedControlModel, GrayBoxControlModel, MLPControlModel
from pipeline.control.mpc import BoxDDP, MPCSettings, MPCSolution

__all__ = ["CModel", "CBoxDDP", "c_supported", "mpc_solver", "control_library", "SOURCES", "SOLVERS"]

log = logging.getLogger(__name__)

CSRC = Path(__file__).with_name("csrc")
SOURCES = (CSRC / "rt_mlp.c", CSRC / "rt_ce150.c", CSRC / "rt_model.c", CSRC / "rt_ddp.c", CSRC / "rt_lqi.c",
           CSRC / "rt_mpc.c")
FLAGS = ("-std=c99", "-O3", "-fno-trapping-math")  # no FP traps: the clamps in loops vectorise; -march= added
SOLVERS = ("auto", "c", "numpy")

_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)


class _Mlp(ctypes.Structure):
    _fields_ = [("nx", ctypes.c_int), ("nu", ctypes.c_int), ("n_layers", ctypes.c_int), ("width", _I),
                ("params", _D), ("mean_in", _D), ("std_in", _D), ("mean_out", _D), ("std_out", _D),
                ("net_idx", _I), ("trig", _I), ("n_int", ctypes.c_int), ("int_idx", _I), ("vel_idx", _I),
                ("increments", ctypes.c_int), ("integration", ctypes.c_int), ("activation", ctypes.c_int),
                ("ts", ctypes.c_double)]


class _CE150(ctypes.Structure):
    _fields_ = [(name, ctypes.c_double) for name in (*CE150_FIELDS, "ts")] + [("substeps", ctypes.c_int)]


class _Model(ctypes.Structure):
    _fields_ = [("mlp", ctypes.POINTER(_Mlp)), ("gray", ctypes.POINTER(_CE150)), ("delay", ctypes.c_int)]


class _Settings(ctypes.Structure):
    _fields_ = [("horizon", ctypes.c_int), ("q", _D), ("r", _D), ("r_du", _D), ("u_low", _D), ("u_high", _D),
                ("out_idx", _I), ("ny", ctypes.c_int), ("max_iter", ctypes.c_int), ("ls_steps", ctypes.c_int),
                ("qp_max_iter", ctypes.c_int), ("second_order", ctypes.c_int), ("tol", ctypes.c_double),
                ("mu0", ctypes.c_double),
                ("mu_min", ctypes.c_double), ("mu_max", ctypes.c_double), ("mu_factor", ctypes.c_double),
                ("ls_factor", ctypes.c_double), ("ls_accept", ctypes.c_double)]


class _Result(ctypes.Structure):
    _fields_ = [("cost", ctypes.c_double), ("iterations", ctypes.c_int), ("converged", ctypes.c_int),
                ("status", ctypes.c_int)]


@functools.lru_cache(maxsize=None)
def control_library(werror: bool = False, march: str = "native") -> ctypes.CDLL:
    """The built ``csrc/`` library (module docstring); ``werror`` builds with ``-Werror`` (the tests),
    ``march`` another ``-march=`` target (benchmarks/mpc.py ``--march``; the caller makes sure this CPU
    runs it)."""
    lib = ctypes.CDLL(str(shared_library("rt_control", SOURCES, (*FLAGS, f"-march={march}"), error=ControlError,
                                         werror=werror)))
    lib.rt_model_work_reals.restype = ctypes.c_size_t
    lib.rt_model_work_reals.argtypes = [ctypes.POINTER(_Model)]
    lib.rt_mlp_work_reals.restype = ctypes.c_size_t
    lib.rt_mlp_work_reals.argtypes = [ctypes.POINTER(_Mlp)]
    lib.rt_model_nx.restype = ctypes.c_int
    lib.rt_model_nx.argtypes = [ctypes.POINTER(_Model)]
    lib.rt_model_step.restype = None
    lib.rt_model_step.argtypes = [ctypes.POINTER(_Model), _D, _D, _D, _D, _D, _D]
    lib.rt_model_hessian.restype = None
    lib.rt_model_hessian.argtypes = [ctypes.POINTER(_Model), _D, _D, _D, _D, _D]
    lib.rt_mlp_hessian_work_reals.restype = ctypes.c_size_t
    lib.rt_mlp_hessian_work_reals.argtypes = [ctypes.POINTER(_Mlp)]
    lib.rt_ddp_work_reals.restype = ctypes.c_size_t
    lib.rt_ddp_work_reals.argtypes = [ctypes.POINTER(_Model), ctypes.POINTER(_Settings)]
    lib.rt_ddp_solve.restype = _Result
    lib.rt_ddp_solve.argtypes = [ctypes.POINTER(_Model), ctypes.POINTER(_Settings), _D, _D, _D, _D, _D, _D, _D, _D,
                                 _D]
    return lib


def _base_and_delay(model: Any) -> tuple[Any, int]:
    if isinstance(model, DelayedControlModel):
        return model.base, model.delay
    return model, 0


def c_supported(model: Any) -> bool:
    """Whether ``model`` has a C form: an :class:`MLPControlModel` or a :class:`GrayBoxControlModel`,
    delayed or not."""
    return isinstance(_base_and_delay(model)[0], (MLPControlModel, GrayBoxControlModel))


def struct(cls: type, table: dict[str, Any], **links: Any) -> Any:
    """The ctypes structure ``cls`` of a :mod:`~pipeline.control.ctables` table (arrays as pointers into
    them: keep the table alive; None a null pointer) with the struct pointers ``links``."""
    kw: dict[str, Any] = {}
    for name, ctype in cls._fields_:
        if name in links:
            kw[name] = links[name]
        elif name in table:
            v = table[name]
            kw[name] = ctypes.cast(None, ctype) if v is None else _p(v) if isinstance(v, np.ndarray) else v
    return cls(**kw)


def _doubles(a: Any) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64))


def _ints(a: Any) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.intc))


def _p(a: np.ndarray) -> Any:
    return a.ctypes.data_as(_I if a.dtype == np.intc else _D)


class CModel:
    """The C form of ``model``: an :class:`MLPControlModel` or a :class:`GrayBoxControlModel`, or one of them
    behind a :class:`DelayedControlModel`."""

    def __init__(self, model: Any, *, werror: bool = False, march: str = "native") -> None:
        base, delay = _base_and_delay(model)
        if not isinstance(base, (MLPControlModel, GrayBoxControlModel)):
            raise ControlError(f"CModel: expected an nnss (MLPControlModel) or gray-box (GrayBoxControlModel) model, "
                               f"delayed or not, got {type(base).__name__}: its MPC runs in NumPy "
                               f"(design.mpc.backend: numpy or auto)")
        self.lib = control_library(werror, march)
        self.model, self.nx, self.nu = model, model.nx, model.nu
        self.has_hessian = isinstance(base, MLPControlModel)
        if isinstance(base, MLPControlModel):
            self._keep = mlp_table(base)
            self._mlp = struct(_Mlp, self._keep)
            self.ref = _Model(ctypes.pointer(self._mlp), ctypes.POINTER(_CE150)(), delay)
        else:
            self._gray = struct(_CE150, gray_table(base))
            self.ref = _Model(ctypes.POINTER(_Mlp)(), ctypes.pointer(self._gray), delay)
        self._work = np.zeros(int(self.lib.rt_model_work_reals(ctypes.byref(self.ref))))

    def step(self, x: Any, u: Any, jacobians: bool = False) -> Any:
        """``f(x, u)`` (nx,), with ``(A, B)`` when ``jacobians``."""
        x, u = _doubles(x), _doubles(u)
        if x.shape != (self.nx,) or u.shape != (self.nu,):
            raise ControlError(f"CModel.step: expected x ({self.nx},) and u ({self.nu},), got {x.shape}, {u.shape}")
        xn = np.empty(self.nx)
        A, B = (np.empty((self.nx, self.nx)), np.empty((self.nx, self.nu))) if jacobians else (None, None)
        null = ctypes.cast(None, _D)
        self.lib.rt_model_step(ctypes.byref(self.ref), _p(x), _p(u), _p(xn), _p(A) if jacobians else null,
                               _p(B) if jacobians else null, _p(self._work))
        return (xn, A, B) if jacobians else xn

    def weighted_hessian(self, x: Any, u: Any, lam: Any) -> np.ndarray:
        """``d^2 (lam . f(x, u)) / d[x, u]^2`` (nx + nu, nx + nu), as the Python model's."""
        if not self.has_hessian:
            raise ControlError("CModel.weighted_hessian: the gray box has no curvature in C (its MPC uses "
                               "Gauss-Newton passes)")
        x, u, lam = _doubles(x), _doubles(u), _doubles(lam)
        if x.shape != (self.nx,) or u.shape != (self.nu,) or lam.shape != (self.nx,):
            raise ControlError(f"CModel.weighted_hessian: expected x and lam ({self.nx},), u ({self.nu},), got "
                               f"{x.shape}, {lam.shape}, {u.shape}")
        H = np.empty((self.nx + self.nu, self.nx + self.nu))
        self.lib.rt_model_hessian(ctypes.byref(self.ref), _p(x), _p(u), _p(lam), _p(H), _p(self._work))
        return H


class CBoxDDP(BoxDDP):
    """:class:`BoxDDP` with its iterations in C (module docstring); ``model`` must satisfy :func:`c_supported`."""

    def __init__(self, model: Any, settings: MPCSettings | None = None, *, werror: bool = False,
                 march: str = "native") -> None:
        super().__init__(model, settings)
        self.c = CModel(model, werror=werror, march=march)
        s, H, nx, nu = self.settings, self.H, self.nx, self.nu
        self._arrays = ddp_table(s, self._out, s.second_order and self._hessian is not None)
        self._settings = struct(_Settings, self._arrays)
        lib = self.c.lib
        self._work = np.zeros(int(lib.rt_ddp_work_reals(ctypes.byref(self.c.ref), ctypes.byref(self._settings))))
        n = nx + nu
        self._buf = {"x0": np.zeros(nx), "y_ref": np.zeros((H, self.ny)), "u_ref": np.zeros((H, nu)),
                     "u_prev": np.zeros(nu), "P": np.zeros((n, n)), "zt": np.zeros(n)}
        self._ptr = {k: _p(v) for k, v in self._buf.items()} | {"work": _p(self._work)}

    def _iterate(self, x0: np.ndarray, u: np.ndarray, ref: tuple[np.ndarray, np.ndarray, np.ndarray]
                 ) -> MPCSolution:
        b, ptr = self._buf, self._ptr
        b["x0"][:] = x0
        b["y_ref"][:], b["u_ref"][:], b["u_prev"][:] = ref
        null = ctypes.cast(None, _D)
        P = zt = null
        if self._terminal is not None:
            b["P"][:], b["zt"][:] = self._terminal
            P, zt = ptr["P"], ptr["zt"]
        u = np.ascontiguousarray(u, dtype=np.float64).copy()
        x = np.empty((self.H + 1, self.nx))
        res = self.c.lib.rt_ddp_solve(ctypes.byref(self.c.ref), ctypes.byref(self._settings), ptr["x0"],
                                      ptr["y_ref"], ptr["u_ref"], ptr["u_prev"], P, zt, _p(u), _p(x), ptr["work"])
        if res.status == 1:
            raise ControlError(f"BoxDDP: the initial guess gives a non-finite cost ({res.cost}) from x0 "
                               f"{x0.tolist()}")
        if res.status != 0:
            raise ControlError(f"CBoxDDP: the C solver refused its arguments (status {res.status})")
        return MPCSolution(u, x, float(res.cost), int(res.iterations), bool(res.converged))


def mpc_solver(model: Any, settings: MPCSettings, solver: str = "auto") -> BoxDDP:
    """The MPC of ``model`` with ``settings`` in C or NumPy (``solver``: module docstring)."""
    if solver not in SOLVERS:
        raise ControlError(f"mpc_solver: solver: expected one of {', '.join(SOLVERS)}, got {solver!r}")
    if solver == "numpy" or (solver == "auto" and not c_supported(model)):
        return BoxDDP(model, settings)
    if solver == "c":
        return CBoxDDP(model, settings)
    try:
        return CBoxDDP(model, settings)
    except ControlError as e:
        log.warning("the C MPC is not available (%s); the NumPy box-DDP runs instead", e)
        return BoxDDP(model, settings)

"""The flight recurrence's two loops compiled: ``recurrence.c``, built by :mod:`pipeline.cbuild`, via ctypes.

Contract
--------
:func:`loops` returns the loaded :class:`Loops`, or ``None`` where :mod:`pipeline.flight.bptt` keeps its
numpy loops, as ``$RIGTWIN_FLIGHT_KERNEL`` says:

- ``auto`` (the default): the compiled loops where the C compiler (``$CC``, default ``gcc``) builds
  them, else ``None``, with one warning naming why;
- ``native``: the compiled loops, or :class:`FlightKernelError` naming why not;
- ``numpy``: ``None``.

Any other value is a :class:`~pipeline.errors.ConfigError`. The library is built on first use into
rigtwin's cache folder (``$RIGTWIN_CACHE_DIR``; :mod:`pipeline.cbuild`) with ``-O3 -march=native``
and without ``-ffast-math``: float64 IEEE arithmetic, so its results equal numpy's loops to rounding
(tests/test_flight_bptt.py). One object per process (``loops.cache_clear()`` forgets it: tests).

:meth:`Loops.forward` and :meth:`Loops.adjoint` are the loops of :func:`pipeline.flight.bptt._forward`
and :func:`~pipeline.flight.bptt._adjoint` for networks of one hidden layer (every network the
flight case builds), the arrays' layout in ``recurrence.c``'s header comment. They return ``None``
for a shape the C code does not take (a state or layer wider than its ``MAXDIM``, 256), and the caller
runs numpy's.

Why: the loops are a handful of products of a few dozen numbers per time step, where numpy's cost
per call, not arithmetic, is the time (docs/flight.md, *Training speed*); in C a training epoch of
the MNN takes a third of the time (``benchmarks/flight_fit.py``).
"""

from __future__ import annotations

import ctypes
import functools
import logging
import os
from pathlib import Path

import numpy as np

from pipeline.cbuild import shared_library
from pipeline.errors import ConfigError, RigtwinError

__all__ = ["FlightKernelError", "Loops", "loops", "ENV", "SOURCE"]

log = logging.getLogger(__name__)

ENV = "RIGTWIN_FLIGHT_KERNEL"
SOURCE = Path(__file__).with_name("recurrence.c")
FLAGS = ("-O3", "-std=gnu11", "-fno-math-errno", "-march=native")
_CODES = {"sigmoid": 1, "tanh": 2}


class FlightKernelError(RigtwinError, RuntimeError):
    """The compiled loops were asked for (``$RIGTWIN_FLIGHT_KERNEL=native``) and cannot be had."""


def _c(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


class Loops:
    """ctypes bindings of ``recurrence.c`` (module docstring)."""

    def __init__(self, lib: ctypes.CDLL, path: Path):
        self.lib, self.path = lib, path
        p, i = ctypes.c_void_p, ctypes.c_int
        lib.rec_forward.restype = lib.rec_adjoint.restype = i
        lib.rec_forward.argtypes = [i] * 7 + [p] * 8
        lib.rec_adjoint.argtypes = [i] * 7 + [p] * 8

    def forward(self, pre: np.ndarray, x0: np.ndarray, P: np.ndarray, A: np.ndarray, C: np.ndarray,
                U: np.ndarray, act: str) -> tuple[np.ndarray, np.ndarray] | None:
        """``X`` (K, B, M+1, nx) and the activations (K, B, M, H); ``None`` for a shape too wide
        (recurrence.c's ``MAXDIM`` says which, and refuses it before writing)."""
        pre, x0, P, A, C, U = (_c(a) for a in (pre, x0, P, A, C, U))
        K, B, M, H = pre.shape
        nx = x0.shape[2]
        X, acts = np.empty((K, B, M + 1, nx)), np.empty((K, B, M, H))
        rc = self.lib.rec_forward(K, B, M, nx, H, _CODES[act], int(U.ndim == 4), pre.ctypes.data, x0.ctypes.data,
                                  P.ctypes.data, A.ctypes.data, C.ctypes.data, U.ctypes.data, X.ctypes.data,
                                  acts.ctypes.data)
        return (X, acts) if rc == 0 else None

    def adjoint(self, acts: np.ndarray, g_out: np.ndarray, P: np.ndarray, A: np.ndarray, C: np.ndarray,
                act: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``delta`` (K, B, M, H), ``lam_all`` (K, B, M, nx) and the final ``lam`` (K, B, nx);
        ``None`` for a shape too wide."""
        acts, g_out, P, A, C = (_c(a) for a in (acts, g_out, P, A, C))
        K, B, M, H = acts.shape
        nx, ny = A.shape[1], g_out.shape[3]
        deltas, lam_all, lam = np.empty((K, B, M, H)), np.empty((K, B, M, nx)), np.empty((K, B, nx))
        rc = self.lib.rec_adjoint(K, B, M, nx, H, ny, _CODES[act], acts.ctypes.data, g_out.ctypes.data,
                                  P.ctypes.data, A.ctypes.data, C.ctypes.data, deltas.ctypes.data,
                                  lam_all.ctypes.data, lam.ctypes.data)
        return (deltas, lam_all, lam) if rc == 0 else None


def _build() -> Loops:
    path = shared_library("flight_recurrence", [SOURCE], FLAGS, error=FlightKernelError)
    try:
        return Loops(ctypes.CDLL(str(path)), path)
    except OSError as e:
        raise FlightKernelError(f"flight kernel: cannot load {path} ({e})") from None


@functools.lru_cache(maxsize=None)
def loops() -> Loops | None:
    """The compiled loops, or ``None`` for numpy's (module docstring)."""
    choice = os.environ.get(ENV, "auto") or "auto"
    if choice not in ("auto", "native", "numpy"):
        raise ConfigError(f"${ENV}: expected auto, native or numpy, got {choice!r}")
    if choice == "numpy":
        return None
    try:
        return _build()
    except RigtwinError as e:
        if choice == "native":
            raise
        log.warning("flight kernel: the compiled loops are not available (%s); training with numpy's (slower; "
                    "$%s=numpy says so without trying)", e, ENV)
        return None

"""The two numeric backends of the CE 150 dynamics: numpy arrays and Python floats.

Contract: each backend is a namespace class with the same static functions (``abs``, ``sin``,
``cos``, ``exp``, ``tanh``, ``sign``, ``maximum``, ``clip``, ``where``, ``zeros_like``), so one
backend-generic right-hand side (``CE150Nominal._rhs``, ``CE150Truth._rhs``, the laws of
:mod:`pipeline.plants.ce150.laws`) runs on either. :class:`NumpyMath` works on arrays of any
leading dimensions; :class:`ScalarMath` on one state in Python floats (~20x faster for one
trajectory: the virtual rig and the generator step one state at a time). The two agree up to
libm-vs-numpy rounding (tests/test_plants.py checks it to 1e-12). No state, no side effects.
"""

from __future__ import annotations

import math
from typing import Union

import numpy as np

__all__ = ["NumpyMath", "ScalarMath", "Backend"]


class NumpyMath:
    """Array backend of the dynamics (any leading dims)."""

    abs = staticmethod(np.abs)
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    exp = staticmethod(np.exp)
    tanh = staticmethod(np.tanh)
    sign = staticmethod(np.sign)
    maximum = staticmethod(np.maximum)
    clip = staticmethod(np.clip)
    where = staticmethod(np.where)

    @staticmethod
    def zeros_like(v: np.ndarray) -> np.ndarray:
        return np.zeros_like(v)


class ScalarMath:
    """Python-float backend of the same dynamics: ~20x faster for one trajectory (the virtual
    rig and the generator step one state at a time); tests check it against the array one."""

    abs = staticmethod(abs)
    sin = staticmethod(math.sin)
    cos = staticmethod(math.cos)
    exp = staticmethod(math.exp)
    tanh = staticmethod(math.tanh)
    maximum = staticmethod(max)

    @staticmethod
    def sign(v: float) -> float:
        return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)

    @staticmethod
    def clip(v: float, lo: float, hi: float) -> float:
        return lo if v < lo else (hi if v > hi else v)

    @staticmethod
    def where(c: bool, a: float, b: float) -> float:
        return a if c else b

    @staticmethod
    def zeros_like(v: float) -> float:
        return 0.0


#: Either backend (the class itself is passed, never an instance).
Backend = Union[type[NumpyMath], type[ScalarMath]]

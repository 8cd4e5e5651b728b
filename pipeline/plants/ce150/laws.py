"""Static component laws of the CE 150 models: rotor torque, its inverse, friction, dead zone.

Contract: pure functions of their arguments and parameters, no state. :func:`rotor_torque`,
:func:`friction` and :func:`dead_zone` are backend-generic (``xp``: a backend of
:mod:`pipeline.plants.ce150.backends`, numpy arrays by default, any leading dims);
:func:`inverse_rotor` is numpy only (the closed-form equilibrium). Units: speeds and drives in
MU, torques in N·m, velocities in rad/s (ce150_reference.md quirks 7.1 and 7.5, section 10).
"""

from __future__ import annotations

import numpy as np

from pipeline.plants.ce150.backends import Backend, NumpyMath

__all__ = ["rotor_torque", "inverse_rotor", "friction", "dead_zone"]


def rotor_torque(w: np.ndarray, a: float, b: float, reverse_ratio: float = 1.0,
                 xp: Backend = NumpyMath) -> np.ndarray:
    """Static rotor characteristic ``a w|w| + b w`` [N·m] (sign-symmetric, ce150_reference.md quirk 7.1);
    torques for ``w < 0`` are scaled by ``reverse_ratio`` (asymmetric propeller)."""
    tau = (a * xp.abs(w) + b) * w
    if reverse_ratio != 1.0:
        tau = xp.where(w < 0.0, reverse_ratio * tau, tau)
    return tau


def inverse_rotor(tau: np.ndarray | float, a: float, b: float) -> np.ndarray:
    """The speed ``w`` with ``a w|w| + b w = tau`` (odd, monotone, closed form)."""
    tau = np.asarray(tau, dtype=float)
    mag = (-b + np.sqrt(b * b + 4.0 * a * np.abs(tau))) / (2.0 * a)
    return np.sign(tau) * mag


def friction(v: np.ndarray, coulomb: float, stiction: float, v_s: float, v_eps: float,
             xp: Backend = NumpyMath) -> np.ndarray:
    """Smooth Coulomb + Stribeck friction torque [N·m] opposing velocity ``v`` [rad/s]."""
    if stiction == 0.0 and coulomb == 0.0:
        return xp.zeros_like(v)
    level = coulomb + (stiction - coulomb) * xp.exp(-((v / v_s) ** 2))
    return level * xp.tanh(v / v_eps)


def dead_zone(u: np.ndarray, d: float, xp: Backend = NumpyMath) -> np.ndarray:
    """Motor drive with a dead zone ``d`` [MU]: ``sign(u) max(|u| - d, 0) / (1 - d)``."""
    if d == 0.0:
        return u
    return xp.sign(u) * xp.maximum(xp.abs(u) - d, 0.0) / (1.0 - d)

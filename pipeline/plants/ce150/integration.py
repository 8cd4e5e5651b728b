"""Fixed-step integration of the CE 150 models with mechanical stops and locks, and its checks.

Contract: :func:`integrate` advances a state over ``ts`` by ``substeps`` classical RK4 steps
(:func:`~pipeline.plants.base.rk4_step`) with the input held; after every substep each axis is
either clamped to its stops (:func:`apply_stop`: inelastic, the outward rate zeroed) or, when
locked, set to its lock angle with zero rate (a locked axis also has zero derivatives inside the
stages). A single state with a backend-generic right-hand side goes through
:func:`integrate_scalar` in Python floats (same RK4, same stops; equal to the array path up to
rounding). An axis is ``(angle index, rate index, low stop, high stop, lock angle or None)``.

The argument checks shared by the models and the rig raise
:class:`~pipeline.plants.base.PlantError` naming the caller (``who``): :func:`as_arrays`
(state and input shapes), :func:`check_steps` (``ts``, ``substeps``), :func:`check_lock` (a
lock angle inside the stops).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from pipeline.plants.base import PlantError, rk4_step
from pipeline.plants.ce150.backends import ScalarMath

__all__ = ["Axes", "as_arrays", "check_steps", "check_lock", "apply_stop", "integrate", "integrate_scalar"]

#: Per axis: (angle index, rate index, low stop, high stop, lock angle or None).
Axes = tuple[tuple[int, int, float, float, float | None], ...]


def as_arrays(x: np.ndarray, u: np.ndarray, n: int, m: int, who: str) -> tuple[np.ndarray, np.ndarray]:
    """``x`` and ``u`` as float arrays of shapes ``(..., n)`` and ``(..., m)``, else PlantError."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.ndim == 0 or x.shape[-1] != n:
        raise PlantError(f"{who}: expected a state of shape (..., {n}), got {x.shape}")
    if u.ndim == 0 or u.shape[-1] != m:
        raise PlantError(f"{who}: expected an input of shape (..., {m}), got {u.shape}")
    return x, u


def check_steps(ts: float, substeps: int, who: str) -> None:
    """Raise PlantError unless ``ts`` is a finite number > 0 and ``substeps`` an integer >= 1."""
    if not (isinstance(ts, (int, float)) and math.isfinite(ts) and ts > 0):
        raise PlantError(f"{who}: ts: expected a finite number > 0 s, got {ts!r}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise PlantError(f"{who}: substeps: expected an integer >= 1, got {substeps!r}")


def apply_stop(x: np.ndarray, ia: int, iv: int, low: float, high: float) -> None:
    """Inelastic stop, in place: clamp the angle, zero the velocity that points outward."""
    a = x[..., ia]
    v = x[..., iv]
    hi = a >= high
    lo = a <= low
    if np.any(hi) or np.any(lo):
        x[..., ia] = np.clip(a, low, high)
        x[..., iv] = np.where((hi & (v > 0.0)) | (lo & (v < 0.0)), 0.0, v)


def check_lock(angle: float | None, low: float, high: float, axis: str, who: str) -> None:
    """Raise PlantError unless ``angle`` is None or a number in ``[low, high]`` [rad]."""
    if angle is None:
        return
    if not (isinstance(angle, (int, float, np.floating)) and low <= angle <= high):
        raise PlantError(
            f"{who}: lock_{axis}: expected an angle in [{low:.4f}, {high:.4f}] rad or None, "
            f"got {angle!r}"
        )


def integrate_scalar(
    rhs: Callable, x: np.ndarray, u: np.ndarray, ts: float, substeps: int, axes: Axes,
) -> np.ndarray:
    """:func:`integrate` for one state (x (n,), u (2,)) in Python floats: same RK4, same stops."""
    xs = [float(v) for v in x]
    um, ut = float(u[0]), float(u[1])
    n = len(xs)
    locked = [(ia, iv, lock) for ia, iv, _, _, lock in axes if lock is not None]
    free = [(ia, iv, low, high) for ia, iv, low, high, lock in axes if lock is None]
    for ia, iv, lock in locked:
        xs[ia], xs[iv] = float(lock), 0.0
    h = ts / substeps
    half, sixth = 0.5 * h, h / 6.0
    rng = range(n)

    def f(state: list) -> list:
        d = list(rhs(ScalarMath, state, um, ut))
        for ia, iv, _ in locked:
            d[ia] = d[iv] = 0.0
        return d

    for _ in range(substeps):
        k1 = f(xs)
        k2 = f([xs[i] + half * k1[i] for i in rng])
        k3 = f([xs[i] + half * k2[i] for i in rng])
        k4 = f([xs[i] + h * k3[i] for i in rng])
        xs = [xs[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in rng]
        for ia, iv, low, high in free:
            a, v = xs[ia], xs[iv]
            if a >= high:
                xs[ia] = high
                if v > 0.0:
                    xs[iv] = 0.0
            elif a <= low:
                xs[ia] = low
                if v < 0.0:
                    xs[iv] = 0.0
        for ia, iv, lock in locked:
            xs[ia], xs[iv] = float(lock), 0.0
    return np.array(xs)


def integrate(
    f: Callable[[np.ndarray, np.ndarray], np.ndarray], x: np.ndarray, u: np.ndarray, ts: float,
    substeps: int, axes: Axes, rhs: Callable | None = None,
) -> np.ndarray:
    """RK4 over ``ts`` in ``substeps`` steps; after each, stops then locks per axis.

    ``axes``: (angle index, rate index, low stop, high stop, lock angle or None). With ``rhs``
    (the backend-generic dynamics), a single state is integrated in Python floats.
    """
    if rhs is not None and x.ndim == 1 and u.ndim == 1:
        return integrate_scalar(rhs, x, u, ts, substeps, axes)
    lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    x = np.array(np.broadcast_to(x, lead + x.shape[-1:]), dtype=float)
    for ia, iv, _, _, lock in axes:
        if lock is not None:
            x[..., ia] = lock
            x[..., iv] = 0.0
    locked = [(ia, iv) for ia, iv, _, _, lock in axes if lock is not None]
    if locked:
        base = f

        def f(xx: np.ndarray, uu: np.ndarray) -> np.ndarray:  # noqa: F811 - locked variant
            d = base(xx, uu)
            for ia, iv in locked:
                d[..., ia] = 0.0
                d[..., iv] = 0.0
            return d

    h = ts / substeps
    for _ in range(substeps):
        x = rk4_step(f, x, u, h)
        for ia, iv, low, high, lock in axes:
            if lock is None:
                apply_stop(x, ia, iv, low, high)
            else:
                x[..., ia] = lock
                x[..., iv] = 0.0
    return x

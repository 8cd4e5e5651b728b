"""The nominal CE 150 discrete transition and its exact Jacobian, batched (the EKF's model).

Contract
--------
:class:`NominalTransition` ``(plant, ts, substeps)`` steps ``b`` nominal states at once:
:meth:`NominalTransition.step` ``(x (b, 6), u (b, 2) or (b, 4)) -> (x_next (b, 6), F (b, 6, 6))``
where ``x_next`` is :meth:`CE150Nominal.step <pipeline.plants.ce150.nominal.CE150Nominal.step>`
with ``substeps`` RK4 steps (stops and locks included) and ``F = d x_next / d x``; columns 2 and
3 of ``u``, where present, are the lock angles of psi and phi (NaN = free). It is the
``transition`` of :func:`pipeline.estimation.ekf.ekf_rts_batch` for the CE 150.
:func:`discrete_step` is the same for arrays of any leading dims with the locks as arguments.
:class:`NominalTransition` checks nothing (it runs inside the filter's loop);
:func:`discrete_step` checks its arguments and raises :class:`~pipeline.plants.base.PlantError`.
The checks (:func:`check_ts`, :func:`check_locks`, :func:`check_plant`) are public and take the
error class to raise (``error``), so that callers such as :mod:`pipeline.estimation.ekf` raise
their own error with the same messages.

The Jacobian
------------
``F`` is the *exact* Jacobian of the discrete RK4 map: the sensitivity ``M = dx/dx0`` is
integrated alongside the state with the same RK4 stages (``dk_i/dx0 = A(x_i) dx_i/dx0``, ``A``
the analytic continuous Jacobian of :meth:`CE150Nominal.jacobians`), i.e. the chain rule through
every stage and substep. The stops: after a substep that clamps an angle its row of ``M`` is
zeroed, and the rate's row too where the stop zeroes the rate — the derivative of the clamped
step. So while the rig rests on the lower elevation stop (where every experiment starts) the
model says psi = psi_low, dpsi = 0 with no sensitivity to the previous estimate. Locks (the
'elevation' and 'azimuth' experiments, seed paper section 3.1 A2): the model holds a locked axis
at its lock angle with zero rate, as ``CE150Nominal.step(lock_psi=..., lock_phi=...)`` does; its
rows and columns of ``F`` vanish.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.plants.base import PlantError
from pipeline.plants.ce150.constants import MAX_TS
from pipeline.plants.ce150.nominal import CE150Nominal

__all__ = ["NominalTransition", "discrete_step", "check_ts", "check_locks", "check_plant"]

# the reductions without ndarray.min's Python-level wrapper (called 20 times per step)
_min = np.minimum.reduce
_max = np.maximum.reduce


# --------------------------------------------------------------------------------------------
# argument checks (the error class is the caller's)
# --------------------------------------------------------------------------------------------


def check_ts(ts: object, error: type[Exception] = PlantError) -> float:
    """``ts`` as a float in ``(0, MAX_TS]`` s; else ``error``."""
    if isinstance(ts, bool) or not isinstance(ts, (int, float, np.floating, np.integer)):
        raise error(f"ts: expected a sampling period in seconds (a number), got {ts!r}")
    ts = float(ts)
    if not (math.isfinite(ts) and 0.0 < ts <= MAX_TS):
        raise error(
            f"ts: expected a sampling period in (0, {MAX_TS}] s (the CE 150 runs at 0.05 s), got {ts!r}"
        )
    return ts


def check_locks(spec: object, n: int, plant: CE150Nominal, where: str,
                error: type[Exception] = PlantError) -> np.ndarray:
    """Locks of one run as an (n, 2) array of (psi, phi) lock angles [rad], NaN = free.

    ``spec``: None (both free), a pair ``(lock_psi, lock_phi)`` of angles or None held over the
    run, or an (n, 2) array with NaN where the axis is free (locks that change within the run).
    ``error`` for a bad spec or an angle outside the plant's stops (``where`` prefixes the message).
    """
    p = plant.params
    if spec is None:
        return np.full((n, 2), np.nan)
    if isinstance(spec, tuple) and len(spec) == 2 and all(v is None or np.isscalar(v) for v in spec):
        arr = np.array([[np.nan if v is None else v for v in spec]], dtype=float).repeat(n, axis=0)
    else:
        try:
            arr = np.asarray(spec, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape != (n, 2):
            raise error(
                f"{where}locks: expected None, a pair (lock_psi, lock_phi) of angles or None, or an "
                f"array ({n}, 2) with NaN = free; got {spec!r:.80}"
            )
    for j, (axis, low, high) in enumerate((("psi", p.psi_low, p.psi_high), ("phi", p.phi_low, p.phi_high))):
        col = arr[:, j]
        bad = ~np.isnan(col) & ~((col >= low) & (col <= high))
        if bad.any():
            k = int(np.argmax(bad))
            raise error(
                f"{where}locks: lock_{axis} at sample k={k}: expected an angle in [{low:.4f}, {high:.4f}] rad "
                f"or NaN (free), got {col[k]!r}"
            )
    return arr


def check_plant(plant: object, error: type[Exception] = PlantError) -> CE150Nominal:
    """``plant``, or the default :class:`CE150Nominal` for None; ``error`` for anything else."""
    if plant is None:
        return CE150Nominal()
    if not isinstance(plant, CE150Nominal):
        raise error(f"plant: expected CE150Nominal or None, got {type(plant).__name__}")
    return plant


# --------------------------------------------------------------------------------------------
# the discrete model and its Jacobian, vectorised over a batch
# --------------------------------------------------------------------------------------------


class NominalTransition:
    """The nominal CE 150 step and its exact RK4 Jacobian for a batch of states.

    The dynamics of :meth:`CE150Nominal._rhs` and the state-dependent entries of their Jacobian
    ``A = df/dx`` (:meth:`CE150Nominal.jacobians`: ``A[2,0], A[2,1], A[2,4], A[4,3]``; the rest
    is constant) are all linear in 19 features of the state and input::

        g = (omega_m, psi, dpsi, omega_t, dphi, phi,              0-5
             |omega_m| omega_m, cos psi, sin psi dphi omega_m,    6-8
             |omega_t| omega_t, u_m, u_t,                         9-11
             |omega_m|, sin psi dphi, sin psi,                    12-14
             cos psi dphi omega_m, sin psi omega_m, |omega_t|, 1) 15-18

    so one small matmul ``W g`` (10 x 19 @ 19 x b) per RK4 stage gives ``dx/dt`` (rows 0-5) and
    the four entries (rows 6-9). Layout: stage states and features ``(·, b)`` (one contiguous row
    per component), sensitivities ``(b, 6, 6)`` (batched matmul). Tests check the step against
    :meth:`CE150Nominal.step` and the Jacobian against the dense reference and finite differences.
    """

    #: flat indices (row * 6 + column) of the state-dependent entries of A
    _A_VAR = np.array([2 * 6 + 0, 2 * 6 + 1, 2 * 6 + 4, 4 * 6 + 3])

    def __init__(self, plant: CE150Nominal, ts: float, substeps: int) -> None:
        p = plant.params
        self.h = ts / substeps
        self.substeps = substeps
        W = np.zeros((10, 19))
        W[0, 0], W[0, 10] = -1.0 / p.T_M, 1.0 / p.T_M
        W[1, 2] = 1.0
        W[2, 0], W[2, 6], W[2, 2] = p.b1 / p.I, p.a1 / p.I, -p.B_psi / p.I
        W[2, 7], W[2, 8] = -p.tau_g / p.I, p.K_gy / p.I
        W[3, 3], W[3, 11] = -1.0 / p.T_T, 1.0 / p.T_T
        W[4, 3], W[4, 9], W[4, 4] = p.b2 / p.I_phi, p.a2 / p.I_phi, -p.B_phi / p.I_phi
        W[4, 0] = -p.K_r * (1.0 - p.T_d / p.T_M) / p.I_phi
        W[4, 10] = -p.K_r * p.T_d / (p.T_M * p.I_phi)
        W[4, 5] = -p.k_c / p.I_phi
        W[5, 4] = 1.0
        # A[2,0] = (2 a1 |w_m| + b1 + K_gy sin psi dphi) / I
        W[6, 12], W[6, 18], W[6, 13] = 2.0 * p.a1 / p.I, p.b1 / p.I, p.K_gy / p.I
        # A[2,1] = (tau_g sin psi + K_gy cos psi dphi w_m) / I
        W[7, 14], W[7, 15] = p.tau_g / p.I, p.K_gy / p.I
        # A[2,4] = K_gy sin psi w_m / I
        W[8, 16] = p.K_gy / p.I
        # A[4,3] = (2 a2 |w_t| + b2) / I_phi
        W[9, 17], W[9, 18] = 2.0 * p.a2 / p.I_phi, p.b2 / p.I_phi
        self.W = W
        # the constant entries of A: the state columns of the dynamics rows, variable ones zeroed
        a = W[:6, :6].copy()
        a.reshape(36)[self._A_VAR] = 0.0
        self.a_const = a
        self.stops = ((1, 2, p.psi_low, p.psi_high), (5, 4, p.phi_low, p.phi_high))
        self._templates: dict[tuple[int, str], np.ndarray] = {}

    def _template(self, b: int, which: str) -> np.ndarray:
        """``a_const`` ("A") or the identity ("I") repeated b times (b, 6, 6), cached per b."""
        key = (b, which)
        t = self._templates.get(key)
        if t is None:
            t = np.repeat((self.a_const if which == "A" else np.eye(6))[None], b, axis=0)
            self._templates[key] = t
        return t

    def _rate(self, g: np.ndarray, r: list, A: np.ndarray | None, a_flat: np.ndarray | None,
              free: tuple) -> np.ndarray:
        """dx/dt (6, b) at the stage state in ``g[:6]`` (``r``: the rows of ``g`` as views, made
        once per step: view creation is a good part of the cost of such small operations); fills
        the features and, if given, the state-dependent entries of ``A`` (b, 6, 6) through its
        flat view ``a_flat`` (b, 36). ``free``: per axis None (all runs free) or a (b,) 0/1
        array, 0 where the axis is locked (its rows of dx/dt and A vanish)."""
        wm, psi, wt, dphi = r[0], r[1], r[3], r[4]
        np.abs(wm, out=r[12])
        np.abs(wt, out=r[17])
        np.sin(psi, out=r[14])
        np.cos(psi, out=r[7])
        np.multiply(r[12], wm, out=r[6])
        np.multiply(r[17], wt, out=r[9])
        np.multiply(r[14], wm, out=r[16])
        np.multiply(r[16], dphi, out=r[8])
        np.multiply(r[14], dphi, out=r[13])
        np.multiply(r[7], dphi, out=r[15])
        np.multiply(r[15], wm, out=r[15])
        out = self.W @ g
        dx = out[:6]
        if a_flat is not None:
            a_flat[:, self._A_VAR] = out[6:].T
        if free[0] is not None or free[1] is not None:
            for (ia, iv), f in zip(((1, 2), (5, 4)), free):
                if f is not None:
                    dx[ia] *= f
                    dx[iv] *= f
                    if A is not None:
                        A[:, iv, :] *= f[:, None]
        return dx

    def step(self, x: np.ndarray, u: np.ndarray, jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """``(x(k+1), F)`` for states ``x`` (b, 6) and inputs ``u`` (b, 2) or (b, 4): the
        stop-clamped RK4 step of :meth:`CE150Nominal.step` and its Jacobian
        ``F = dx(k+1)/dx(k)`` (b, 6, 6). Columns 2 and 3 of ``u``, if present, are the lock
        angles of psi and phi (NaN = free), as ``lock_psi`` / ``lock_phi`` of the plant: the
        locked angle is set, its rate zeroed, and both have no dynamics and no sensitivity."""
        b = x.shape[0]
        xt = np.array(x.T)  # (6, b)
        g = np.empty((19, b))
        g[10] = np.clip(u[:, 0], -1.0, 1.0)
        g[11] = np.clip(u[:, 1], -1.0, 1.0)
        g[18] = 1.0
        A = self._template(b, "A").copy() if jacobian else None
        M = self._template(b, "I").copy() if jacobian else None
        free: list = [None, None]
        if u.shape[1] >= 4:
            for j, (ia, iv) in enumerate(((1, 2), (5, 4))):
                lock = u[:, 2 + j]
                locked = ~np.isnan(lock)
                if locked.any():
                    free[j] = (~locked).astype(float)
                    xt[ia, locked] = lock[locked]
                    xt[iv, locked] = 0.0
                    if jacobian:
                        # the incoming angle and rate are discarded: zero rows and columns
                        M[locked, ia, ia] = M[locked, iv, iv] = 0.0
                        A[locked, ia, :] = 0.0
        h = self.h
        half, sixth = 0.5 * h, h / 6.0
        r = list(g)
        g6 = g[:6]
        a_flat = A.reshape(b, 36) if jacobian else None
        for _ in range(self.substeps):
            g6[...] = xt
            k1 = self._rate(g, r, A, a_flat, free)
            if jacobian:
                K1 = A @ M
            np.add(xt, half * k1, out=g6)
            k2 = self._rate(g, r, A, a_flat, free)
            if jacobian:
                K2 = A @ (M + half * K1)
            np.add(xt, half * k2, out=g6)
            k3 = self._rate(g, r, A, a_flat, free)
            if jacobian:
                K3 = A @ (M + half * K2)
            np.add(xt, h * k3, out=g6)
            k4 = self._rate(g, r, A, a_flat, free)
            if jacobian:
                K4 = A @ (M + h * K3)
                M = M + sixth * (K1 + 2.0 * K2 + 2.0 * K3 + K4)
            xt = xt + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            for ia, iv, low, high in self.stops:
                a = xt[ia]
                if _min(a) <= low or _max(a) >= high:
                    hi = a >= high
                    lo = a <= low
                    v = xt[iv]
                    out = (hi & (v > 0.0)) | (lo & (v < 0.0))
                    xt[ia] = np.clip(a, low, high)
                    xt[iv] = np.where(out, 0.0, v)
                    if jacobian:
                        M[hi | lo, ia, :] = 0.0
                        M[out, iv, :] = 0.0
        return xt.T, M



def discrete_step(
    x: np.ndarray,
    u: np.ndarray,
    ts: float,
    substeps: int = 5,
    plant: CE150Nominal | None = None,
    lock_psi: float | None = None,
    lock_phi: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The nominal discrete step and its exact Jacobian, batched.

    ``x`` (..., 6), ``u`` (..., 2) -> ``(x_next (..., 6), F (..., 6, 6))``: ``x_next`` equals
    :meth:`CE150Nominal.step` ``(x, u, ts, substeps, lock_psi, lock_phi)`` (stops and locks
    included) and ``F`` is ``d x_next / d x`` through every RK4 stage (module docstring).
    Bad arguments raise :class:`~pipeline.plants.base.PlantError`.
    """
    plant = check_plant(plant)
    ts = check_ts(ts)
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise PlantError(f"substeps: expected an integer >= 1, got {substeps!r}")
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.ndim == 0 or x.shape[-1] != 6 or u.ndim == 0 or u.shape[-1] != 2:
        raise PlantError(f"discrete_step: expected x (..., 6) and u (..., 2), got {x.shape} and {u.shape}")
    locks = check_locks((lock_psi, lock_phi), 1, plant, "discrete_step: ")
    lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    xb = np.broadcast_to(x, lead + (6,)).reshape(-1, 6)
    ub = np.broadcast_to(u, lead + (2,)).reshape(-1, 2)
    ub = np.concatenate([ub, np.broadcast_to(locks, (len(ub), 2))], axis=1)
    xn, F = NominalTransition(plant, ts, int(substeps)).step(xb, ub)
    return xn.reshape(lead + (6,)), F.reshape(lead + (6, 6))

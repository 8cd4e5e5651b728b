"""Offline state reconstruction of the CE 150: EKF forward, Rauch-Tung-Striebel smoother backward.

Contract
--------
Input: the measured angles ``y`` (N, 2) = ``(psi, phi)`` [rad] (quantised, noisy) and the
applied inputs ``u`` (N, 2) = ``(u_m, u_t)`` [MU] of one contiguous run sampled every ``ts``
seconds. Output (:class:`Reconstruction`): the filtered and smoothed estimates of the nominal
state ``x = (omega_m, psi, dpsi, omega_t, dphi, phi)`` [MU, rad, rad/s, MU, rad/s, rad]
(:data:`STATE_NAMES`) with their covariances, the innovations, their covariances and the
normalised innovation squared (NIS) per sample.

Conventions
-----------
- Sample ``k``: the measurement ``y(k)`` is taken *before* ``u(k)`` is applied, and ``u(k)`` is
  held over ``[k Ts, (k+1) Ts)``: ``x(k+1) = F_d(x(k), u(k))`` with ``F_d`` the nominal model's
  discrete step :meth:`CE150Nominal.step` (``substeps`` RK4 steps, inelastic stops after each).
  ``u`` of the last sample is not used.
- Measurement ``y(k) = H x(k) + v(k)``, ``H`` picks ``psi`` and ``phi``, ``v ~ N(0, R)``,
  ``R = diag(r_std²)``. Process noise ``w(k) ~ N(0, Q)`` added per step, ``Q = diag(q_std²)``.
- ``x_filt[k] = E[x(k) | y(0..k)]``, ``x_smooth[k] = E[x(k) | y(0..N-1)]`` (Gaussian
  approximations). ``innovations[k] = y(k) - H x(k|k-1)``, ``S[k] = H P(k|k-1) H' + R``,
  ``nis[k] = innovations[k]' S[k]^-1 innovations[k]`` (expected value 2 for a consistent filter,
  Bar-Shalom, Li & Kirubarajan 2001, section 5.4).

Equations (Särkkä 2013, *Bayesian Filtering and Smoothing*: algorithm 5.4, the additive-noise EKF;
theorem 8.2 and algorithm 9.1, the RTS and extended RTS smoothers; Rauch, Tung & Striebel 1965)::

    update:   S = H P- H' + R,  K = P- H' S^-1,  x = x- + K (y - H x-),
              P = (I - K H) P- (I - K H)' + K R K'            (Joseph form)
    predict:  x-(k+1) = F_d(x(k), u(k)),  F(k) = dF_d/dx at x(k),  P-(k+1) = F P F' + Q
    smooth:   C = P(k) F(k)' P-(k+1)^-1,  xs(k) = x(k) + C (xs(k+1) - x-(k+1)),
              Ps(k) = P(k) + C (Ps(k+1) - P-(k+1)) C'

The filter core (:func:`ekf_rts_batch`) is generic over the discrete model: any
:data:`Transition` that steps a batch of states and returns their Jacobians ``F(k)``.
:func:`reconstruct_batch` and :func:`reconstruct` run it with the nominal CE 150 model,
:class:`~pipeline.plants.ce150.transition.NominalTransition`: ``F(k)`` is the *exact* Jacobian
of the discrete RK4 map, stops and locks included (that module's docstring). So while the rig
rests on the lower elevation stop (where every experiment starts) the model says psi = psi_low,
dpsi = 0 with no sensitivity to the previous estimate: the filter's psi/dpsi uncertainty there is
one step of process noise, the measurement pins psi, and nothing integrates or diverges.
Estimates themselves are not clamped (an update may put psi a fraction of the noise below the
stop; the next prediction clamps it again). Covariances are symmetrised after every step. Locks
(the 'elevation' and 'azimuth' experiments, seed paper section 3.1 A2; the ``locks`` argument):
the model holds a locked axis at its lock angle with zero rate, as
``CE150Nominal.step(lock_psi=..., lock_phi=...)`` does; its rows and columns of ``F`` vanish.

Batching: :func:`reconstruct_batch` runs any number of independent sequences (of different
lengths) together, every array operation vectorised over the sequences; that is the production
path and how the pipeline reaches its throughput. :func:`reconstruct` is the batch of one. The
per-step filterpy loop of :mod:`pipeline.estimation.reference` is the reference implementation;
tests/test_estimation.py proves both equal to 1e-9.

Errors: :class:`EstimationError` (a :class:`~pipeline.errors.RigtwinError` and ``ValueError``)
for bad data or arguments: NaN/inf samples (naming the sample and channel), mismatched lengths or
shapes, a bad ``ts``; :class:`~pipeline.errors.ConfigError` for bad :class:`ReconstructParams`.
:func:`discrete_step` (the plant package's, re-exported) raises
:class:`~pipeline.plants.base.PlantError` for bad arguments, with the same messages as before.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from pipeline.errors import ConfigError, RigtwinError
from pipeline.plants.ce150 import MAX_TS, STATE_NAMES, CE150Nominal, NominalTransition, discrete_step
from pipeline.plants.ce150.transition import check_locks, check_plant, check_ts

__all__ = [
    "STATE_NAMES",
    "MEASURED",
    "UNMEASURED",
    "MAX_TS",
    "EstimationError",
    "ReconstructParams",
    "validate_locks",
    "validate_pair",
    "validate_setup",
    "validate_ts",
    "validate_x0",
    "Reconstruction",
    "reconstruct",
    "reconstruct_batch",
    "ekf_rts_batch",
    "Transition",
    "discrete_step",
    "consistency",
    "rmse",
]

#: Names of the nominal state, in order (the columns of every ``x_*`` array): ``STATE_NAMES`` of
#: :mod:`pipeline.plants.ce150`, imported above, as are ``MAX_TS`` (the largest accepted sampling
#: period, 1 s) and ``discrete_step`` (the nominal discrete step with its exact Jacobian).
#: Indices of the measured states (psi, phi) in the state vector.
MEASURED: tuple[int, int] = (1, 5)
#: Indices of the unmeasured states (omega_m, dpsi, omega_t, dphi).
UNMEASURED: tuple[int, ...] = (0, 2, 3, 4)


class EstimationError(RigtwinError, ValueError):
    """Bad data or arguments for state reconstruction (NaN samples, shapes, lengths, ts)."""


@dataclass(frozen=True)
class ReconstructParams:
    """Noise model of the reconstruction (``params.yaml`` section ``reconstruct``).

    ``q_std`` (6) [MU, rad, rad/s, MU, rad/s, rad per step, at the given ``ts``]: process noise
    std added per sample to ``(omega_m, psi, dpsi, omega_t, dphi, phi)``. It models the nominal
    model's gap to the plant as unmodelled rotor-speed and acceleration changes per step; the
    angle terms (1e-3 rad) are small and keep the covariances well conditioned. The defaults
    ``(0.02, 1e-3, 0.04, 0.02, 0.04, 1e-3)`` come from the sweep of ``benchmarks/ekf.py
    --q-sweep`` (docs/estimation.md): generated (nominal) data has no process noise at all,
    the virtual rig's truth has a one-step gap of std ~(0.005, 5e-4, 0.02, 0.006, 0.14, 0.004);
    the defaults are the scale at which the NIS is consistent on both (mean NIS / 2 = 0.78 on
    generated data, 1.34 on the rig). Half of it makes the filter overconfident on the rig
    (4.6), a quarter 17; twice it leaves the rates noisier and the rig's NIS at 0.38.

    ``r_std`` (2) [rad]: measurement noise std of psi, phi. Default: the generator's white noise
    (``generate.noise_std_deg`` = 0.3, 0.6 deg) combined with the 4096-count quantisation
    (q/sqrt(12) = 4.4e-4 rad). The virtual rig's encoders are quieter (0.5 counts of noise +
    quantisation = 8.9e-4 rad): give that for rig logs.

    ``p0_std`` (6): initial state std around ``x0`` (default rest state: rotors stopped; a run
    that starts spinning is caught within ~T_M of the motor model, which is driven by the known
    input). ``substeps``: RK4 substeps of the discrete model per ``ts`` (5: 10 ms steps, far
    inside RK4's stability and accuracy range for the CE 150's time constants).
    """

    SECTION: ClassVar[str] = "reconstruct"

    q_std: tuple[float, float, float, float, float, float] = (0.02, 1e-3, 0.04, 0.02, 0.04, 1e-3)
    #: hypot(0.3 deg, q/sqrt(12)) and hypot(0.6 deg, q/sqrt(12)) = 5.2547e-3, 1.0481e-2 rad, rounded
    #: as params.yaml holds them (one value in both places: tests/test_config.py)
    r_std: tuple[float, float] = (5.27e-3, 1.048e-2)
    p0_std: tuple[float, float, float, float, float, float] = (0.3, 0.02, 0.1, 0.3, 0.1, 0.02)
    substeps: int = 5
    #: measurement noise std psi, phi [rad] of rig logs (the reconstruct stage uses it for runs
    #: whose source is ``rig``): the virtual rig's encoders, 0.5 counts of noise plus the
    #: 4096-count quantisation, hypot(0.5 q, q/sqrt(12)) with q = 2 pi/4096 = 8.86e-4 rad
    r_std_rig: tuple[float, float] = (8.86e-4, 8.86e-4)

    def __post_init__(self) -> None:
        w = "reconstruct"
        for name, n in (("q_std", 6), ("r_std", 2), ("p0_std", 6), ("r_std_rig", 2)):
            value = getattr(self, name)
            if not isinstance(value, tuple) or len(value) != n:
                raise ConfigError(f"{w}.{name}: expected {n} numbers, got {value!r}")
            for i, v in enumerate(value):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                    raise ConfigError(f"{w}.{name}[{i}]: expected a finite number > 0, got {v!r}")
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, int) or not 1 <= self.substeps <= 1000:
            raise ConfigError(f"{w}.substeps: expected an integer >= 1 and <= 1000 (RK4 substeps per sample), "
                              f"got {self.substeps!r}")

    @property
    def Q(self) -> np.ndarray:  # noqa: N802 - the symbol of the equations
        """Process noise covariance per step (6, 6)."""
        return np.diag(np.square(self.q_std))

    @property
    def R(self) -> np.ndarray:  # noqa: N802
        """Measurement noise covariance (2, 2) [rad²]."""
        return np.diag(np.square(self.r_std))

    @property
    def P0(self) -> np.ndarray:  # noqa: N802
        """Initial state covariance (6, 6)."""
        return np.diag(np.square(self.p0_std))


@dataclass
class Reconstruction:
    """Result of one sequence: filtered and smoothed states with covariances and innovations.

    Shapes: ``x_filt``, ``x_smooth`` (N, 6); ``P_filt``, ``P_smooth`` (N, 6, 6); ``innovations``
    (N, 2) [rad]; ``S`` (N, 2, 2) [rad²]; ``nis`` (N,). Columns in :data:`STATE_NAMES` order.
    ``ts`` [s] and ``state_names`` travel with the arrays. The arrays of one
    :func:`reconstruct_batch` call are contiguous views into shared batch arrays (no copies):
    copy one result's arrays to keep it alone.
    """

    x_filt: np.ndarray
    P_filt: np.ndarray
    x_smooth: np.ndarray
    P_smooth: np.ndarray
    innovations: np.ndarray
    S: np.ndarray
    nis: np.ndarray
    ts: float
    state_names: tuple[str, ...] = field(default=STATE_NAMES)

    def __len__(self) -> int:
        return len(self.x_filt)

    @property
    def std_filt(self) -> np.ndarray:
        """Filtered state std (N, 6): square roots of the covariance diagonals."""
        return np.sqrt(np.diagonal(self.P_filt, axis1=-2, axis2=-1))

    @property
    def std_smooth(self) -> np.ndarray:
        """Smoothed state std (N, 6)."""
        return np.sqrt(np.diagonal(self.P_smooth, axis1=-2, axis2=-1))


# --------------------------------------------------------------------------------------------
# input checks
# --------------------------------------------------------------------------------------------


def validate_ts(ts: object) -> float:
    return check_ts(ts, EstimationError)


def _check_signal(a: object, name: str, columns: tuple[str, ...], where: str) -> np.ndarray:
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError) as exc:
        raise EstimationError(f"{where}{name}: expected a numeric array, got {type(a).__name__} ({exc})") from None
    width = len(columns)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise EstimationError(
            f"{where}{name}: expected shape (N, {width}) with columns {columns}, got {arr.shape}"
        )
    if arr.shape[0] < 1:
        raise EstimationError(f"{where}{name}: expected at least 1 sample, got 0")
    bad = ~np.isfinite(arr)
    if bad.any():
        k, c = np.argwhere(bad)[0]
        raise EstimationError(
            f"{where}{name}: non-finite value {float(arr[k, c])!r} at sample k={k}, column {columns[c]} "
            f"({int(bad.sum())} non-finite values in all); split the run at gaps or interpolate first"
        )
    return arr


def validate_pair(y: object, u: object, where: str) -> tuple[np.ndarray, np.ndarray]:
    y = _check_signal(y, "y", ("psi", "phi"), where)
    u = _check_signal(u, "u", ("u_m", "u_t"), where)
    if len(y) != len(u):
        raise EstimationError(
            f"{where}y and u: expected the same number of samples, got {len(y)} (y) and {len(u)} (u)"
        )
    return y, u


def validate_locks(spec: object, n: int, plant: CE150Nominal, where: str) -> np.ndarray:
    """Locks of one run as an (n, 2) array of (psi, phi) lock angles [rad], NaN = free
    (:func:`~pipeline.plants.ce150.transition.check_locks`, raising EstimationError)."""
    return check_locks(spec, n, plant, where, EstimationError)


def validate_x0(x0: object, y: np.ndarray, locks: np.ndarray, plant: CE150Nominal, where: str) -> np.ndarray:
    p = plant.params
    if x0 is None:
        # the rest state (rotors stopped, at rest) at the first measured angles (or the locks)
        x = plant.initial_state()
        x[1] = min(max(float(y[0, 0]), p.psi_low), p.psi_high)
        x[5] = min(max(float(y[0, 1]), p.phi_low), p.phi_high)
    else:
        x = np.array(x0, dtype=float)
        if x.shape != (6,) or not np.all(np.isfinite(x)):
            raise EstimationError(f"{where}x0: expected 6 finite numbers {STATE_NAMES}, got {x0!r}")
    for ia, iv, lock in ((1, 2, locks[0, 0]), (5, 4, locks[0, 1])):
        if not np.isnan(lock):
            x[ia], x[iv] = lock, 0.0
    return x


def _check_r_stds(r_stds: object, params: ReconstructParams, n: int) -> np.ndarray:
    """Measurement noise std per run (n, 2): ``r_stds[i]`` or, where None, ``params.r_std``."""
    if r_stds is None:
        return np.tile(np.asarray(params.r_std, dtype=float), (n, 1))
    items = list(r_stds)  # type: ignore[call-overload]
    if len(items) != n:
        raise EstimationError(f"r_stds: expected {n} entries (a pair of stds or None per run), got {len(items)}")
    out = np.empty((n, 2))
    for i, item in enumerate(items):
        value = params.r_std if item is None else item
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            arr = np.array([np.nan])
        if arr.shape != (2,) or not np.all(np.isfinite(arr) & (arr > 0)):
            raise EstimationError(f"r_stds[{i}]: expected 2 finite numbers > 0 (psi, phi) [rad] or None, got {item!r}")
        out[i] = arr
    return out


def validate_setup(params: object, plant: object) -> CE150Nominal:
    if not isinstance(params, ReconstructParams):
        raise EstimationError(f"params: expected ReconstructParams, got {type(params).__name__}")
    return check_plant(plant, EstimationError)


# --------------------------------------------------------------------------------------------
# the batched filter and smoother
# --------------------------------------------------------------------------------------------


#: A discrete model for :func:`ekf_rts_batch`: ``(x (b, 6), u (b, 2)) -> (x_next (b, 6), F (b, 6, 6))``,
#: the next states and the Jacobians ``d x_next / d x`` of ``b`` independent states at once.
Transition = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def _sym(P: np.ndarray) -> np.ndarray:
    return 0.5 * (P + np.swapaxes(P, -1, -2))


def _run(transition: Transition, Y: np.ndarray, U: np.ndarray, lengths: np.ndarray, X0: np.ndarray,
         params: ReconstructParams, r_var: np.ndarray) -> dict[str, np.ndarray]:
    """EKF + RTS over a batch sorted by length (descending), padded to ``Y (B, N, 2)``.

    At step k only the first ``active[k]`` sequences (those with a sample k) are touched, so a
    finished sequence costs nothing; slicing a prefix is a view. Entries past a sequence's end
    are never written (np.empty) and never read. (Batch-major storage measured faster than
    time-major here: the per-run results are then contiguous views, no copies.)
    """
    B, N = Y.shape[:2]
    Q = params.Q
    # per-run measurement noise variances (B, 2) and covariances (B, 2, 2)
    Rb = np.zeros((B, 2, 2))
    Rb[:, 0, 0], Rb[:, 1, 1] = r_var[:, 0], r_var[:, 1]
    rb = r_var[:, None, :]  # (B, 1, 2): K R K' = (K * r) K'
    eyes = np.repeat(np.eye(6)[None], B, axis=0)
    active = (lengths[None, :] > np.arange(N)[:, None]).sum(axis=1)

    Xf = np.empty((B, N, 6))
    Pf = np.empty((B, N, 6, 6))
    Xp = np.empty((B, N, 6))  # x(k|k-1)
    Pp = np.empty((B, N, 6, 6))  # P(k|k-1)
    Fs = np.empty((B, N, 6, 6))  # F(k): k -> k+1

    x = X0.copy()
    P = np.broadcast_to(params.P0, (B, 6, 6)).copy()
    Xp[:, 0] = x
    Pp[:, 0] = P
    for k in range(N):
        b = active[k]
        x, P = x[:b], P[:b]
        # -- update with y(k); H picks psi and phi, columns 1 and 5: the slice 1::4 --
        S = P[:, 1::4, 1::4] + Rb[:b]  # (b, 2, 2)
        det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
        Si = np.empty_like(S)
        Si[:, 0, 0] = S[:, 1, 1] / det
        Si[:, 1, 1] = S[:, 0, 0] / det
        Si[:, 0, 1] = -S[:, 0, 1] / det
        Si[:, 1, 0] = -S[:, 1, 0] / det
        K = P[:, :, 1::4] @ Si  # (b, 6, 2)
        e = Y[:b, k] - x[:, 1::4]  # (b, 2)
        x = x + (K @ e[:, :, None])[:, :, 0]
        IKH = eyes[:b].copy()
        IKH[:, :, 1::4] -= K
        P = _sym(IKH @ P @ np.swapaxes(IKH, 1, 2) + (K * rb[:b]) @ np.swapaxes(K, 1, 2))  # Joseph
        Xf[:b, k] = x
        Pf[:b, k] = P
        if k + 1 == N:
            break
        # -- predict with u(k) --
        b = active[k + 1]
        x, P = x[:b], P[:b]
        x, F = transition(x, U[:b, k])
        P = _sym(F @ P @ np.swapaxes(F, 1, 2) + Q)
        Fs[:b, k] = F
        Xp[:b, k + 1] = x
        Pp[:b, k + 1] = P
    valid = np.arange(N)[None, :] < lengths[:, None]  # (B, N): the samples that exist
    if not (np.all(np.isfinite(Xf[valid])) and np.all(np.isfinite(Pf[valid]))):
        raise EstimationError("the filter's estimates became non-finite (check the model and the noise parameters)")
    # innovations, their covariances and the NIS, from the stored priors in one pass (the same
    # numbers as the update used); padded entries hold garbage and are never returned
    with np.errstate(all="ignore"):
        innov = Y - Xp[:, :, 1::4]
        S_all = Pp[:, :, 1::4, 1::4] + Rb[:, None]
        s00, s01, s10, s11 = S_all[..., 0, 0], S_all[..., 0, 1], S_all[..., 1, 0], S_all[..., 1, 1]
        e0, e1 = innov[..., 0], innov[..., 1]
        nis = (s11 * e0 * e0 - (s01 + s10) * e0 * e1 + s00 * e1 * e1) / (s00 * s11 - s01 * s10)

    # -- RTS smoother, backward: each sequence starts from its own last filtered sample --
    Xs = np.empty_like(Xf)
    Ps = np.empty_like(Pf)
    a = active[N - 1]
    Xs[:a, N - 1], Ps[:a, N - 1] = Xf[:a, N - 1], Pf[:a, N - 1]
    for k in range(N - 2, -1, -1):
        b = active[k + 1]  # the sequences that have a sample k + 1
        Pk = Pf[:b, k]
        # C' = P-(k+1)^-1 F(k) P(k), as P-(k+1) and P(k) are symmetric
        C = np.swapaxes(np.linalg.solve(Pp[:b, k + 1], Fs[:b, k] @ Pk), 1, 2)
        dx = Xs[:b, k + 1] - Xp[:b, k + 1]
        Xs[:b, k] = Xf[:b, k] + (C @ dx[:, :, None])[:, :, 0]
        Ps[:b, k] = _sym(Pk + C @ (Ps[:b, k + 1] - Pp[:b, k + 1]) @ np.swapaxes(C, 1, 2))
        # sequences whose last sample is k start here
        bk = active[k]
        if bk > b:
            Xs[b:bk, k], Ps[b:bk, k] = Xf[b:bk, k], Pf[b:bk, k]
    return {"x_filt": Xf, "P_filt": Pf, "x_smooth": Xs, "P_smooth": Ps, "innovations": innov,
            "S": S_all, "nis": nis}


def ekf_rts_batch(
    transition: Transition,
    ys: Sequence[np.ndarray],
    us: Sequence[np.ndarray],
    x0s: Sequence[np.ndarray],
    ts: float,
    params: ReconstructParams = ReconstructParams(),
    r_stds: Sequence[tuple[float, float] | None] | None = None,
) -> list[Reconstruction]:
    """The model-agnostic core: EKF + RTS smoother with any discrete model, batched.

    ``transition`` (:data:`Transition`) steps ``b`` states at once and returns their Jacobians;
    it receives the rows ``us[i][k]`` as they are (any number of columns: inputs and whatever
    else the model needs, e.g. the lock angles of :func:`reconstruct_batch`). The measurement
    is always ``(x[1], x[5])`` (:data:`MEASURED`) with noise ``params.r_std`` (or ``r_stds[i]``);
    ``params.substeps`` is the transition's business and unused here. ``ys``, ``us``, ``x0s``:
    one entry per run, as in :func:`reconstruct_batch`, which is this function with the nominal
    CE 150 model; ``r_stds`` likewise. Runs are sorted by length internally; results come back in
    input order.
    """
    if not isinstance(params, ReconstructParams):
        raise EstimationError(f"params: expected ReconstructParams, got {type(params).__name__}")
    if not callable(transition):
        raise EstimationError(f"transition: expected a callable (x, u) -> (x_next, F), got {transition!r}")
    ts = validate_ts(ts)
    if isinstance(ys, np.ndarray) or isinstance(us, np.ndarray):
        raise EstimationError("ys, us: expected lists of (N_i, 2) arrays (one per run), got one array")
    ys, us, x0s = list(ys), list(us), list(x0s)
    if len(ys) != len(us) or len(ys) != len(x0s):
        raise EstimationError(
            f"ys, us, x0s: expected one entry per run in each, got {len(ys)}, {len(us)} and {len(x0s)}"
        )
    if not ys:
        return []
    many = len(ys) > 1
    pairs = []
    for i, (y, u) in enumerate(zip(ys, us)):
        where = f"run {i}: " if many else ""
        y = _check_signal(y, "y", ("psi", "phi"), where)
        u = np.asarray(u, dtype=float)
        if u.ndim != 2 or len(u) != len(y):
            raise EstimationError(f"{where}u: expected shape ({len(y)}, m), one row per sample of y, got {u.shape}")
        pairs.append((y, u))
    X0 = []
    for i, x0 in enumerate(x0s):
        x = np.asarray(x0, dtype=float) if x0 is not None else None
        if x is None or x.shape != (6,) or not np.all(np.isfinite(x)):
            raise EstimationError(f"{f'run {i}: ' if many else ''}x0: expected 6 finite numbers {STATE_NAMES}, got {x0!r}")
        X0.append(x)
    lengths = np.array([len(y) for y, _ in pairs])
    order = np.argsort(-lengths, kind="stable")
    n_max, B = int(lengths.max()), len(pairs)
    widths = {u.shape[1] for _, u in pairs}
    if len(widths) != 1:
        raise EstimationError(f"us: expected the same number of columns in every run, got {sorted(widths)}")
    Y = np.zeros((B, n_max, 2))
    U = np.zeros((B, n_max, widths.pop()))
    for j, i in enumerate(order):
        y, u = pairs[i]
        Y[j, : len(y)] = y
        U[j, : len(u)] = u
    r_var = np.square(_check_r_stds(r_stds, params, B))
    out = _run(transition, Y, U, lengths[order], np.array([X0[i] for i in order]), params, r_var[order])
    results: list[Reconstruction] = [None] * B  # type: ignore[list-item]
    for j, i in enumerate(order):
        n = int(lengths[i])
        # a prefix of one batch row: contiguous views of the batch's arrays, no copies
        results[i] = Reconstruction(**{key: arr[j, :n] for key, arr in out.items()}, ts=ts)
    return results


def reconstruct_batch(
    ys: Sequence[np.ndarray],
    us: Sequence[np.ndarray],
    ts: float,
    params: ReconstructParams = ReconstructParams(),
    x0s: Sequence[np.ndarray | None] | None = None,
    plant: CE150Nominal | None = None,
    locks: Sequence[object] | None = None,
    r_stds: Sequence[tuple[float, float] | None] | None = None,
) -> list[Reconstruction]:
    """Reconstruct several independent runs together; one :class:`Reconstruction` per run.

    ``ys[i]`` (N_i, 2) [rad] and ``us[i]`` (N_i, 2) [MU] are one contiguous run each (lengths
    may differ); ``x0s[i]`` its initial state estimate (None: the rest state at the first
    measured angles). ``locks[i]``: the run's mechanical locks (seed paper section 3.1 A2: the
    'elevation' and 'azimuth' experiments lock one axis) — None (free), a pair
    ``(lock_psi, lock_phi)`` of angles [rad] or None, or an (N_i, 2) array with NaN = free; the
    model then holds that axis as :meth:`CE150Nominal.step` does with ``lock_psi``/``lock_phi``.
    ``r_stds[i]``: the run's measurement noise std (psi, phi) [rad] where it differs from
    ``params.r_std`` (e.g. generated and rig logs in one call), None = ``params.r_std``.
    Every step is one set of array operations over all runs still going, so the cost per step
    hardly grows with the number of runs: put all runs of a table into one call. Results are in
    the order of ``ys``.
    """
    plant = validate_setup(params, plant)
    ts = validate_ts(ts)
    if isinstance(ys, np.ndarray) or isinstance(us, np.ndarray):
        raise EstimationError("ys, us: expected lists of (N_i, 2) arrays (one per run), got one array")
    ys, us = list(ys), list(us)
    if len(ys) != len(us):
        raise EstimationError(f"ys and us: expected the same number of runs, got {len(ys)} and {len(us)}")
    x0s = [None] * len(ys) if x0s is None else list(x0s)
    if len(x0s) != len(ys):
        raise EstimationError(f"x0s: expected {len(ys)} initial states (or None), got {len(x0s)}")
    locks = [None] * len(ys) if locks is None else list(locks)
    if len(locks) != len(ys):
        raise EstimationError(f"locks: expected {len(ys)} entries (or None), got {len(locks)}")
    many = len(ys) > 1
    where = [f"run {i}: " if many else "" for i in range(len(ys))]
    pairs = [validate_pair(y, u, w) for y, u, w in zip(ys, us, where)]
    lock_arrays = [validate_locks(lk, len(y), plant, w) for lk, (y, _), w in zip(locks, pairs, where)]
    x0s = [validate_x0(x0, y, lk, plant, w) for x0, (y, _), lk, w in zip(x0s, pairs, lock_arrays, where)]
    # the locks travel as input columns 2 and 3 (NaN = free) to the model
    us_ext = [np.concatenate([u, lk], axis=1) if not np.isnan(lk).all() else u
              for (_, u), lk in zip(pairs, lock_arrays)]
    if any(u.shape[1] == 4 for u in us_ext):
        us_ext = [u if u.shape[1] == 4 else np.concatenate([u, np.full((len(u), 2), np.nan)], axis=1) for u in us_ext]
    model = NominalTransition(plant, ts, params.substeps)
    return ekf_rts_batch(model.step, [y for y, _ in pairs], us_ext, x0s, ts, params, r_stds)


def reconstruct(
    y: np.ndarray,
    u: np.ndarray,
    ts: float,
    params: ReconstructParams = ReconstructParams(),
    x0: np.ndarray | None = None,
    plant: CE150Nominal | None = None,
    locks: object = None,
) -> Reconstruction:
    """Reconstruct one run: EKF forward, RTS smoother backward (module docstring).

    ``y`` (N, 2) measured ``(psi, phi)`` [rad], ``u`` (N, 2) applied ``(u_m, u_t)`` [MU] (``u[k]``
    held after ``y[k]`` is taken), ``ts`` [s]. ``x0``: initial state estimate (None: the rest
    state at the first measured angles). ``locks``: as one entry of :func:`reconstruct_batch`'s.
    For several runs use :func:`reconstruct_batch`.
    """
    return reconstruct_batch([y], [u], ts, params, [x0], plant, [locks])[0]


# --------------------------------------------------------------------------------------------
# diagnostics
# --------------------------------------------------------------------------------------------


def consistency(rec: Reconstruction | Sequence[Reconstruction], skip: int = 20) -> dict[str, float]:
    """NIS statistics of one or several reconstructions (pooled), the first ``skip`` samples of
    each left out (the initial transient).

    Keys: ``nis_mean``, ``nis_expected`` (2.0: the number of measurements), ``ratio``
    (nis_mean / nis_expected; 1 for a consistent filter), ``samples``, ``frac_above_95``
    (fraction of NIS above the chi²(2) 95 % point 5.991; 0.05 expected), ``innovation_rms``
    (psi, phi) [rad] and ``innovation_lag1`` (psi, phi): the lag-1 autocorrelation of the
    normalised innovations (0 for a white sequence; Bar-Shalom et al. 2001, section 5.4).
    """
    recs = [rec] if isinstance(rec, Reconstruction) else list(rec)
    if not recs or not all(isinstance(r, Reconstruction) for r in recs):
        raise EstimationError("consistency: expected a Reconstruction or a non-empty list of them")
    if isinstance(skip, bool) or not isinstance(skip, (int, np.integer)) or skip < 0:
        raise EstimationError(f"consistency: skip: expected an integer >= 0, got {skip!r}")
    nis = np.concatenate([r.nis[skip:] for r in recs])
    if nis.size == 0:
        raise EstimationError(f"consistency: no samples left after skip={skip}")
    e = [r.innovations[skip:] for r in recs]
    z = [r.innovations[skip:] / np.sqrt(np.diagonal(r.S[skip:], axis1=1, axis2=2)) for r in recs]
    lag1 = []
    for c in range(2):
        num = sum(float(np.sum(zz[1:, c] * zz[:-1, c])) for zz in z)
        den = sum(float(np.sum(zz[:, c] ** 2)) for zz in z)
        lag1.append(num / den if den > 0 else 0.0)
    rms = np.sqrt(np.mean(np.concatenate(e) ** 2, axis=0))
    return {
        "nis_mean": float(nis.mean()),
        "nis_expected": 2.0,
        "ratio": float(nis.mean() / 2.0),
        "samples": int(nis.size),
        "frac_above_95": float(np.mean(nis > 5.991464547107979)),
        "innovation_rms": {"psi": float(rms[0]), "phi": float(rms[1])},
        "innovation_lag1": {"psi": lag1[0], "phi": lag1[1]},
    }


def rmse(x_est: np.ndarray, x_true: np.ndarray, names: Sequence[str] = STATE_NAMES, skip: int = 0) -> dict[str, float]:
    """Root-mean-square error per state column ``{name: value}`` (state units), the first
    ``skip`` samples left out. ``x_est`` and ``x_true``: (N, len(names))."""
    a = np.asarray(x_est, dtype=float)
    b = np.asarray(x_true, dtype=float)
    names = tuple(names)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != len(names):
        raise EstimationError(
            f"rmse: expected x_est and x_true of the same shape (N, {len(names)}), got {a.shape} and {b.shape}"
        )
    if isinstance(skip, bool) or not isinstance(skip, (int, np.integer)) or not 0 <= skip < len(a):
        raise EstimationError(f"rmse: skip: expected an integer in [0, {len(a)}), got {skip!r}")
    err = np.sqrt(np.mean((a[skip:] - b[skip:]) ** 2, axis=0))
    return {n: float(v) for n, v in zip(names, err)}

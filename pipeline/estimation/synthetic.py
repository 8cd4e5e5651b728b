"""Closed-loop runs with a known true state, for testing and benchmarking the reconstruction.

:func:`nominal_run`: the nominal gray-box model (:class:`CE150Nominal`) in closed loop with the
data-collection controller (:func:`pipeline.experiments.closed_loop.nominal_closed_loop`, the loop of
the ``generate`` stage: controller on the noise-free angles,
white noise of ``noise_std_deg`` added to the recorded angles, then quantised to the encoder
resolution). :func:`truth_run`: the virtual rig's hardware (:class:`TruthRig`: 9-state truth,
one-sample delay, quantised noisy encoders, controller on the encoder readings), its true state
mapped onto the nominal 6-state vector: data with the gray-box gap.

Both start at rest on the lower elevation stop and follow random trapezoidal references
(:func:`pipeline.experiments.excitation.random_trapezoids`); deterministic for a given seed.
Convention as in :mod:`pipeline.estimation.ekf`: ``y[k]`` is read at sample k, then ``u[k]`` is
applied until sample k + 1; ``x_true[k]`` is the state when ``y[k]`` is read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pipeline.estimation.ekf import EstimationError
from pipeline.experiments.closed_loop import nominal_closed_loop
from pipeline.experiments.controller import DataCollectionController
from pipeline.experiments.excitation import random_trapezoids
from pipeline.plants.ce150 import TS, CE150Nominal, CE150Truth, CE150TruthParams, TruthRig

if TYPE_CHECKING:
    import polars as pl

__all__ = ["SyntheticRun", "nominal_run", "truth_run", "PSI_RANGE", "PHI_RANGE"]

#: Reference ranges [rad] of the synthetic runs (inside the interactions design's envelope).
PSI_RANGE = (-0.6, 0.5)
PHI_RANGE = (-1.7, 1.7)


@dataclass(frozen=True)
class SyntheticRun:
    """One closed-loop run: measured ``y`` (N, 2) [rad], applied ``u`` (N, 2) [MU], true nominal
    state ``x_true`` (N, 6), references ``ref`` (N, 2) [rad], ``ts`` [s], ``source`` and ``seed``."""

    y: np.ndarray
    u: np.ndarray
    x_true: np.ndarray
    ref: np.ndarray
    ts: float
    source: str
    seed: int

    def frame(self, run: str, experiment: str = "interactions") -> pl.DataFrame:
        """The run as a table with the columns of the split stage's output: ``experiment, run,
        k, t, psi, phi, u_m, u_t`` and the true state as the "reconstructed" ``x_<state>``."""
        import polars as pl

        from pipeline.plants.ce150 import STATE_NAMES

        n = len(self.y)
        cols = {"experiment": [experiment] * n, "run": [run] * n, "k": np.arange(n), "t": np.arange(n) * self.ts,
                "psi": self.y[:, 0], "phi": self.y[:, 1], "u_m": self.u[:, 0], "u_t": self.u[:, 1]}
        return pl.DataFrame(cols | {f"x_{s}": self.x_true[:, i] for i, s in enumerate(STATE_NAMES)})


def _references(n: int, ts: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng([seed, 4])
    return np.stack([random_trapezoids(n, ts, rng, *PSI_RANGE), random_trapezoids(n, ts, rng, *PHI_RANGE)], axis=1)


def _check_n(n: int) -> None:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise EstimationError(f"n: expected a number of samples >= 1, got {n!r}")


def _mode(plant: CE150Nominal, lock_psi: float | None, lock_phi: float | None) -> tuple[int, float]:
    """Controller mode and fixed input of the experiment the locks define (seed paper 3.1 A2)."""
    if lock_psi is not None and lock_phi is not None:
        raise EstimationError("lock_psi and lock_phi: lock at most one axis (both locked leaves nothing to excite)")
    if lock_phi is not None:
        return 1, 0.0  # 'elevation': azimuth locked, u_t = 0
    if lock_psi is not None:
        return 2, float(plant.u_m_star(lock_psi))  # 'azimuth': elevation locked, u_m at hover
    return 0, 0.0


def nominal_run(
    n: int,
    seed: int,
    ts: float = TS,
    noise_std_deg: tuple[float, float] = (0.3, 0.6),
    counts_per_rev: int | None = 4096,
    plant: CE150Nominal | None = None,
    lock_psi: float | None = None,
    lock_phi: float | None = None,
) -> SyntheticRun:
    """``n`` samples of the nominal model in closed loop (the ``generate`` stage's recipe).

    Measured angles: true + white noise (``noise_std_deg`` [deg]), quantised to
    ``counts_per_rev`` counts per revolution (None: not quantised). ``lock_phi`` / ``lock_psi``
    [rad]: the 'elevation' / 'azimuth' experiment (controller mode 1 / 2) with that axis locked.
    """
    _check_n(n)
    plant = plant or CE150Nominal()
    mode, u_fixed = _mode(plant, lock_psi, lock_phi)
    ref = _references(n, ts, seed)
    noise = np.random.default_rng([seed, 5]).standard_normal((n, 2)) * np.radians(noise_std_deg)
    X, U = nominal_closed_loop(plant, DataCollectionController(plant, ts), ref[:, 0], ref[:, 1], ts, mode=mode,
                               u_fixed=u_fixed, lock_psi=lock_psi, lock_phi=lock_phi)
    y = X[:, [1, 5]] + noise
    if counts_per_rev is not None:
        scale = counts_per_rev / (2.0 * math.pi)
        y = np.round(y * scale) / scale
    return SyntheticRun(y=y, u=U, x_true=X, ref=ref, ts=float(ts), source="nominal", seed=int(seed))


def truth_run(
    n: int, seed: int, ts: float = TS, params: CE150TruthParams | None = None,
    lock_psi: float | None = None, lock_phi: float | None = None,
) -> SyntheticRun:
    """``n`` samples of the virtual rig (:class:`TruthRig`) in closed loop on its encoders.

    ``u`` is the applied (saturated) command as the rig logs it; the rig's one-sample transport
    delay is part of the gray-box gap, as on the real rig. Locks as in :func:`nominal_run`.
    """
    _check_n(n)
    rig = TruthRig(params or CE150TruthParams(), seed=int(seed), ts=ts)
    nominal = CE150Nominal()
    mode, u_fixed = _mode(nominal, lock_psi, lock_phi)
    if lock_psi is not None:
        rig.lock("psi", lock_psi)
    if lock_phi is not None:
        rig.lock("phi", lock_phi)
    ctrl = DataCollectionController(nominal, ts)
    ref = _references(n, ts, seed)
    X, U, Y = np.zeros((n, 6)), np.zeros((n, 2)), np.zeros((n, 2))
    for k in range(n):
        psi, phi = rig.counts_to_rad(*rig.read_encoders())
        Y[k] = psi, phi
        X[k] = CE150Truth.to_nominal_state(rig.true_state)
        U[k] = rig.apply(np.array(ctrl.step(psi, phi, float(ref[k, 0]), float(ref[k, 1]), mode, u_fixed)))
        rig.advance()
    return SyntheticRun(y=Y, u=U, x_true=X, ref=ref, ts=float(ts), source="truth", seed=int(seed))

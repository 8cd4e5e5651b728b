"""The simulated CE 150 hardware of the virtual rig (:class:`TruthRig`), one call per sample.

Contract: per sample, :meth:`TruthRig.apply` takes the command ``(u_m, u_t)`` [MU] (saturated to
the hardware range, then delayed by ``delay_samples`` samples), :meth:`TruthRig.advance`
integrates :class:`~pipeline.plants.ce150.truth.CE150Truth` over one ``ts`` (mechanical locks
and stops included) and :meth:`TruthRig.read_encoders` returns quantised, noisy encoder counts
``(psi, phi)`` (zero count + round(angle · cpr / 2π + noise)). All parameters come from
:class:`~pipeline.plants.ce150.truth.CE150TruthParams`. Deterministic for a given seed: the
noise stream is seeded once in ``__init__``, the same calls give the same results. Errors:
:class:`~pipeline.plants.base.PlantError` for bad arguments (types, shapes, axes, angles).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Literal

import numpy as np

from pipeline.plants.base import PlantError
from pipeline.plants.ce150.constants import TRU_DPHI, TRU_DPSI, TRU_PHI, TRU_PSI, TS
from pipeline.plants.ce150.integration import check_lock, check_steps
from pipeline.plants.ce150.truth import CE150Truth, CE150TruthParams

__all__ = ["TruthRig"]


class TruthRig:
    """The simulated CE 150 hardware of the virtual rig: one call per sample.

    Per sample: :meth:`apply` the command (saturated to the hardware range, then delayed by
    ``delay_samples`` samples), :meth:`advance` one ``ts`` (RK4 on :class:`CE150Truth`, locks
    and stops), :meth:`read_encoders` (counts = zero count + round(angle · cpr / 2π + noise),
    noise std in counts). Without an :meth:`apply`, the last command stays. The random stream
    (encoder noise) is seeded once in ``__init__``; the same calls give the same results.
    """

    def __init__(self, params: CE150TruthParams, seed: int, ts: float = TS) -> None:
        if not isinstance(params, CE150TruthParams):
            raise PlantError(f"TruthRig: expected CE150TruthParams, got {type(params).__name__}")
        check_steps(ts, 1, "TruthRig")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise PlantError(f"TruthRig: seed: expected an integer, got {seed!r}")
        self.params = params
        self.plant = CE150Truth(params)
        self.ts = float(ts)
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)
        self._locks: dict[str, float | None] = {"psi": None, "phi": None}
        self._scale_psi = params.counts_per_rev_psi / (2.0 * math.pi)
        self._scale_phi = params.counts_per_rev_phi / (2.0 * math.pi)
        self.reset()

    # -- set-up ------------------------------------------------------------------------------

    def reset(self, psi0: float | None = None) -> None:
        """Rotors stopped, at rest at elevation ``psi0`` [rad] (None = the lower stop), phi = 0.

        Clears the delay line and the command; locks (mechanical) stay as they are. The noise
        stream is not reseeded.
        """
        p = self.params
        if psi0 is not None and not (p.psi_low <= psi0 <= p.psi_high):
            raise PlantError(
                f"TruthRig.reset: psi0: expected an angle in [{p.psi_low:.4f}, {p.psi_high:.4f}] "
                f"rad or None, got {psi0!r}"
            )
        x = self.plant.initial_state()
        if psi0 is not None:
            x[TRU_PSI] = float(psi0)
        self._x = x
        self._command = np.zeros(2)
        self._applied = np.zeros(2)
        self._line: deque[np.ndarray] = deque(np.zeros(2) for _ in range(p.delay_samples))
        self.k = 0
        self._hold_locks()

    def lock(self, axis: Literal["psi", "phi"], angle: float | None) -> None:
        """Lock ``axis`` at ``angle`` [rad] (zero velocity from now on); None unlocks it."""
        p = self.params
        if axis not in self._locks:
            raise PlantError(f"TruthRig.lock: axis: expected 'psi' or 'phi', got {axis!r}")
        low, high = (p.psi_low, p.psi_high) if axis == "psi" else (p.phi_low, p.phi_high)
        check_lock(angle, low, high, axis, "TruthRig.lock")
        self._locks[axis] = None if angle is None else float(angle)
        self._hold_locks()

    def _hold_locks(self) -> None:
        for axis, (ia, iv) in (("psi", (TRU_PSI, TRU_DPSI)), ("phi", (TRU_PHI, TRU_DPHI))):
            if self._locks[axis] is not None:
                self._x[ia] = self._locks[axis]
                self._x[iv] = 0.0

    @property
    def locks(self) -> dict[str, float | None]:
        """The current lock angle of each axis [rad] (None = free)."""
        return dict(self._locks)

    # -- per sample --------------------------------------------------------------------------

    def apply(self, u: np.ndarray) -> np.ndarray:
        """Set the command ``(u_m, u_t)`` [MU]; returns it saturated to the hardware range.

        The returned input reaches the motors ``delay_samples`` :meth:`advance` calls later.
        """
        u = np.asarray(u, dtype=float)
        if u.shape != (2,) or not np.all(np.isfinite(u)):
            raise PlantError(f"TruthRig.apply: expected 2 finite inputs (u_m, u_t), got {u!r}")
        self._command = self.plant.saturate(u)
        return self._command.copy()

    def advance(self) -> None:
        """Integrate the truth over one ``ts`` with the (delayed) command held."""
        self._line.append(self._command)
        self._applied = self._line.popleft()
        self._x = self.plant.step(
            self._x, self._applied, self.ts, 10,
            lock_psi=self._locks["psi"], lock_phi=self._locks["phi"],
        )
        self.k += 1

    def read_encoders(self) -> tuple[int, int]:
        """Encoder counts ``(psi, phi)``: quantised, noisy, offset by the zero counts."""
        p = self.params
        n_psi = self._rng.standard_normal() * p.noise_counts_psi if p.noise_counts_psi else 0.0
        n_phi = self._rng.standard_normal() * p.noise_counts_phi if p.noise_counts_phi else 0.0
        c_psi = p.psi_zero + int(round(self._x[TRU_PSI] * self._scale_psi + n_psi))
        c_phi = p.phi_zero_count + int(round(self._x[TRU_PHI] * self._scale_phi + n_phi))
        return c_psi, c_phi

    def counts_to_rad(self, counts_psi: int | np.ndarray, counts_phi: int | np.ndarray) -> tuple:
        """Angles ``(psi, phi)`` [rad] of encoder counts (vectorised; floats for scalars)."""
        psi = (np.asarray(counts_psi, dtype=float) - self.params.psi_zero) / self._scale_psi
        phi = (np.asarray(counts_phi, dtype=float) - self.params.phi_zero_count) / self._scale_phi
        if psi.ndim == 0 and phi.ndim == 0:
            return float(psi), float(phi)
        return psi, phi

    # -- inspection --------------------------------------------------------------------------

    @property
    def counts_per_rev_psi(self) -> int:
        return self.params.counts_per_rev_psi

    @property
    def counts_per_rev_phi(self) -> int:
        return self.params.counts_per_rev_phi

    @property
    def psi_zero_count(self) -> int:
        return self.params.psi_zero

    @property
    def phi_zero_count(self) -> int:
        return self.params.phi_zero_count

    @property
    def true_state(self) -> np.ndarray:
        """The 9-state truth (a copy)."""
        return self._x.copy()

    @property
    def nominal_state(self) -> np.ndarray:
        """The truth mapped onto the nominal 6-state vector (a copy)."""
        return CE150Truth.to_nominal_state(self._x)

    @property
    def applied_input(self) -> np.ndarray:
        """The input acting on the motors during the last :meth:`advance` [MU]."""
        return self._applied.copy()

    @property
    def at_stop(self) -> tuple[bool, bool]:
        """Whether ``(psi, phi)`` rests on a mechanical stop."""
        p = self.params
        psi, phi = self._x[TRU_PSI], self._x[TRU_PHI]
        return (
            bool(psi <= p.psi_low or psi >= p.psi_high),
            bool(phi <= p.phi_low or phi >= p.phi_high),
        )

"""The data-collection controller: a documented STAND-IN for the seed paper's controller.

The seed paper (000, section 3.1) collects its data in closed loop with a "modified polynomial
controller" from its reference [4]; that controller is **not published** in any source we could
read (docs/ce150_reference.md section 8). This module is **not** that controller. It is the
feedforward + PID stand-in of ce150_reference.md section 8, built on the nominal model
(:class:`~pipeline.plants.ce150.CE150Nominal`), with two changes and retuned gains so that it
also holds the virtual rig's truth:

- elevation: ``u_m = u_m*(psi) + lead(Kp e + Ki ∫e dt - Kd dpsi/dt)``: the hover
  feedforward of ce150_reference.md 5.1 evaluated at the *measured* elevation (gravity compensation; the
  section-8 original evaluates it at the reference, selectable with ``gravity_ff``), a PID with
  the derivative on the measurement (no kick on set-point steps) and a discrete lead
  ``w = v + lead (v_k - v_{k-1})`` that recovers the phase the motor lag takes;
- azimuth: ``u_t = u_t*(u_m) + Kp e + Ki ∫e dt - Kd dphi/dt`` (the feedforward cancels the
  steady reaction torque of the current main input);
- conditional-integration anti-windup (the integrator stops while the output is saturated and
  the error would drive it further), ``u_m`` in [0, 1] MU, ``u_t`` in [-1, 1] MU.

Why not section 8's PID as written: with its gains the elevation loop on the nominal model is
barely damped (slowest mode |z| = 0.994 at Ts = 0.05 s) and it is unstable on the truth
(second-order motors, one-sample delay); no PID with the feedforward at the reference gets the
spectral radius below 0.99 on both over psi in [-40, 35] deg (the plant is unstable above
horizontal). Gravity compensation removes the angle-dependent stiffness and the lead buys back
phase; the gains were tuned on linearised models of the nominal plant and of the truth
(docs/plants.md).

Modes (seed paper section 3.1 A2, the three experiments): ``0`` both axes controlled; ``1``
'elevation' (azimuth locked): ``u_t = u_fixed``, elevation controlled; ``2`` 'azimuth'
(elevation locked): ``u_m = u_fixed``, azimuth controlled with the feedforward ``u_t*(u_fixed)``.

Inputs per :meth:`DataCollectionController.step`: measured ``psi``, ``phi`` and references in
rad; outputs ``(u_m, u_t)`` in MU. One call per sample of period ``ts`` [s]; pure Python floats
(a few microseconds a call), so it can run at 1 kHz inside the virtual rig. Errors:
:class:`~pipeline.errors.ConfigError` for bad gains or ``ts``, :class:`ControllerError` for an
unknown mode or a non-finite measurement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Literal

from pipeline.errors import ConfigError, RigtwinError
from pipeline.plants.ce150 import TS, CE150Nominal

__all__ = ["ControllerGains", "ControllerError", "DataCollectionController", "MODES"]

#: Mode numbers and their names (seed paper 000 section 3.1 A2: the three experiments).
MODES: dict[int, str] = {0: "interactions", 1: "elevation", 2: "azimuth"}


class ControllerError(RigtwinError, ValueError):
    """A bad call to the controller: unknown mode, non-finite measurement or reference."""


@dataclass(frozen=True)
class ControllerGains:
    """Gains of the stand-in controller (all **GUESS** values, retuned here; see docs/plants.md).

    Elevation: ``kp_psi`` [MU/rad], ``ki_psi`` [MU/(rad·s)], ``kd_psi`` [MU·s/rad] and
    ``lead_psi`` [-], the discrete lead on the PID output, ``w = v + lead (v_k - v_{k-1})``
    (zero at z = lead/(1+lead), 0 = no lead). Azimuth: ``kp_phi`` [MU/rad], ``ki_phi``
    [MU/(rad·s)], ``kd_phi`` [MU·s/rad]. ``gravity_ff``: evaluate the hover feedforward
    u_m*(psi) at the measured elevation (``"measured"``, gravity compensation) or at the
    reference (``"reference"``, ce150_reference.md section 8).

    ce150_reference.md section 8's gains (0.4, 0.2, 0.4 / 0.06, 0, 0.01, feedforward at the reference)
    give a closed loop on the nominal model whose slowest elevation mode has |z| = 0.994 (8 s
    time constant) and are unstable on any truth with second-order motors and a one-sample
    delay; the defaults below were chosen by minimising the worst ITAE of linearised step
    responses over psi in [-40, 35] deg on the nominal model and on the truth (one-sample delay),
    subject to a spectral radius < 0.99 (docs/plants.md, "stand-in controller").
    """

    kp_psi: float = 0.27
    ki_psi: float = 0.1
    kd_psi: float = 0.19
    lead_psi: float = 3.5
    kp_phi: float = 0.4
    ki_phi: float = 0.13
    kd_phi: float = 0.25
    gravity_ff: Literal["measured", "reference"] = "measured"

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "gravity_ff":
                continue
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(
                    f"ControllerGains.{f.name}: expected a finite number >= 0, got {value!r}"
                )
        if self.gravity_ff not in ("measured", "reference"):
            raise ConfigError(
                f"ControllerGains.gravity_ff: expected 'measured' or 'reference', got {self.gravity_ff!r}"
            )


def _clamp(v: float, low: float, high: float) -> float:
    return low if v < low else high if v > high else v


class DataCollectionController:
    """Feedforward + PID data-collection controller (stand-in; see the module docstring)."""

    def __init__(
        self, plant: CE150Nominal, ts: float = TS, gains: ControllerGains = ControllerGains()
    ) -> None:
        who = "DataCollectionController"
        if not isinstance(plant, CE150Nominal):
            raise ConfigError(f"{who}: plant: expected CE150Nominal, got {type(plant).__name__}")
        if not (isinstance(ts, (int, float)) and math.isfinite(ts) and ts > 0):
            raise ConfigError(f"{who}: ts: expected a finite number > 0 s, got {ts!r}")
        if not isinstance(gains, ControllerGains):
            raise ConfigError(f"{who}: gains: expected ControllerGains, got {type(gains).__name__}")
        p = plant.params
        self.plant = plant
        self.ts = float(ts)
        self.gains = gains
        # Plain floats for the per-step closed forms (ce150_reference.md 5.1).
        self._a1, self._b1, self._tau_g = p.a1, p.b1, p.tau_g
        self._a2, self._b2, self._k_r = p.a2, p.b2, p.K_r
        self._psi_low, self._psi_high = p.psi_low, p.psi_high
        self._ff_measured = gains.gravity_ff == "measured"
        self.reset()

    def reset(self) -> None:
        """Clear the integrators and the derivative memory (call at the start of a run)."""
        self._i_psi = 0.0
        self._i_phi = 0.0
        self._prev_psi: float | None = None
        self._prev_phi: float | None = None
        self._prev_v: float | None = None

    # -- feedforward (closed forms of ce150_reference.md 5.1, scalar) ---------------------------------

    def u_m_ff(self, psi: float) -> float:
        """Hover main input u_m*(psi) [MU] of the nominal model (psi clamped to the stops)."""
        tau = self._tau_g * math.cos(_clamp(psi, self._psi_low, self._psi_high))
        return (-self._b1 + math.sqrt(self._b1 * self._b1 + 4.0 * self._a1 * tau)) / (2.0 * self._a1)

    def u_t_ff(self, u_m: float) -> float:
        """Tail input u_t*(u_m) [MU] cancelling the steady reaction torque K_r u_m."""
        tau = self._k_r * u_m
        mag = (-self._b2 + math.sqrt(self._b2 * self._b2 + 4.0 * self._a2 * abs(tau))) / (2.0 * self._a2)
        return mag if tau >= 0.0 else -mag

    # -- one sample --------------------------------------------------------------------------

    def step(
        self,
        psi: float,
        phi: float,
        psi_ref: float,
        phi_ref: float,
        mode: int = 0,
        u_fixed: float = 0.0,
    ) -> tuple[float, float]:
        """One control sample: measured angles and references [rad] -> ``(u_m, u_t)`` [MU]."""
        if mode not in MODES:
            raise ControllerError(
                f"DataCollectionController.step: mode: expected one of {sorted(MODES)}, got {mode!r}"
            )
        if not (
            math.isfinite(psi) and math.isfinite(phi) and math.isfinite(psi_ref) and math.isfinite(phi_ref)
        ):
            raise ControllerError(
                f"DataCollectionController.step: expected finite angles, got psi={psi!r}, phi={phi!r}, "
                f"psi_ref={psi_ref!r}, phi_ref={phi_ref!r}"
            )
        g, ts = self.gains, self.ts
        dpsi = 0.0 if self._prev_psi is None else (psi - self._prev_psi) / ts
        dphi = 0.0 if self._prev_phi is None else (phi - self._prev_phi) / ts
        self._prev_psi, self._prev_phi = psi, phi

        if mode == 2:
            u_m = _clamp(float(u_fixed), 0.0, 1.0)
            self._prev_v = None  # the lead restarts without a kick when the elevation resumes
        else:
            e = psi_ref - psi
            v = g.kp_psi * e + g.ki_psi * self._i_psi - g.kd_psi * dpsi
            w = v if self._prev_v is None else v + g.lead_psi * (v - self._prev_v)
            self._prev_v = v
            ff = self.u_m_ff(psi if self._ff_measured else psi_ref)
            raw = ff + w
            u_m = _clamp(raw, 0.0, 1.0)
            if (raw == u_m) or (raw > 1.0 and e < 0.0) or (raw < 0.0 and e > 0.0):
                self._i_psi += e * ts

        if mode == 1:
            u_t = _clamp(float(u_fixed), -1.0, 1.0)
        else:
            e = phi_ref - phi
            v = self.u_t_ff(u_m) + g.kp_phi * e + g.ki_phi * self._i_phi - g.kd_phi * dphi
            u_t = _clamp(v, -1.0, 1.0)
            if (v == u_t) or (v > 1.0 and e < 0.0) or (v < -1.0 and e > 0.0):
                self._i_phi += e * ts
        return u_m, u_t

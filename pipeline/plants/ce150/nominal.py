"""The nominal CE 150 gray-box model (ce150_reference.md section 4) and its parameters.

Contract: :class:`CE150Nominal` (parameters :class:`CE150Params`) implements the
:class:`~pipeline.plants.base.Plant` protocol with states ``(omega_m, psi, dpsi, omega_t, dphi,
phi)`` [MU, rad, rad/s, MU, rad/s, rad], inputs ``(u_m, u_t)`` [MU] (saturated to [-1, 1]) and
outputs ``(psi, phi)`` [rad]: first-order motors, sign-symmetric rotor law ``a w|w| + b w``
(quirk 7.1), reaction torque ``K_r (w_m + T_d w_m')``. Besides the protocol it has the
closed-form equilibrium (ce150_reference.md 5.1: :meth:`~CE150Nominal.equilibrium`,
:meth:`~CE150Nominal.u_m_star`, :meth:`~CE150Nominal.u_t_star`), the analytic continuous-time
Jacobians (:meth:`~CE150Nominal.jacobians`, for the EKF) and mechanical locks in
:meth:`~CE150Nominal.step`. The right-hand side is written once for both backends
(:mod:`pipeline.plants.ce150.backends`); one state steps in Python floats, a batch in numpy.

Sources: each parameter's comment names its ce150_reference.md section or says **GUESS**
(docs/plants.md, table "Nominal model"). Bad parameters raise
:class:`~pipeline.errors.ConfigError`; bad arguments (shapes, locks, an unreachable hover)
:class:`~pipeline.plants.base.PlantError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.errors import ConfigError
from pipeline.plants.base import PlantError, check_positive, check_range
from pipeline.plants.ce150.backends import Backend, NumpyMath
from pipeline.plants.ce150.constants import (
    INPUTS,
    NOM_DPHI,
    NOM_DPSI,
    NOM_PHI,
    NOM_PSI,
    NOMINAL_STATES,
    OUTPUTS,
    PHI_STOP,
    PSI_STOP,
)
from pipeline.plants.ce150.integration import as_arrays, check_lock, check_steps, integrate
from pipeline.plants.ce150.laws import inverse_rotor, rotor_torque

__all__ = ["CE150Params", "CE150Nominal"]


@dataclass(frozen=True)
class CE150Params:
    """Parameters of the nominal 5(+1)-state gray-box model (ce150_reference.md section 4).

    Sources: a1..tau_g are the Humusoft manual values via JurCag (ce150_reference.md section 2, "from the
    Humusoft model"); T_M, T_T, T_d, k_c are **GUESS** values of ce150_reference.md section 4; the stops
    are ce150_reference.md sections 1 and 6.
    """

    #: main rotor torque, quadratic term [N·m/MU²] (ce150_reference.md §2)
    a1: float = 0.105
    #: main rotor torque, linear term [N·m/MU] (ce150_reference.md §2)
    b1: float = 0.00936
    #: tail rotor torque, quadratic term [N·m/MU²] (ce150_reference.md §2)
    a2: float = 0.033
    #: tail rotor torque, linear term [N·m/MU] (ce150_reference.md §2)
    b2: float = 0.0294
    #: elevation moment of inertia [kg·m²] (ce150_reference.md §2)
    I: float = 0.00437  # noqa: E741 - the symbol of ce150_reference.md
    #: elevation viscous damping [N·m·s/rad] (ce150_reference.md §2)
    B_psi: float = 0.00184
    #: azimuth moment of inertia [kg·m²] (ce150_reference.md §2)
    I_phi: float = 0.00414
    #: azimuth viscous damping [N·m·s/rad] (ce150_reference.md §2)
    B_phi: float = 0.00869
    #: reaction (main rotor -> azimuth) gain [N·m/MU] (ce150_reference.md §2)
    K_r: float = 0.00162
    #: gyroscopic coupling gain [N·m·s/(rad·MU)] (ce150_reference.md §2; sign per §4, spin direction unchecked)
    K_gy: float = 0.015
    #: gravity torque amplitude [N·m] (ce150_reference.md §2)
    tau_g: float = 0.0383
    #: main motor first-order time constant [s] (ce150_reference.md §4, GUESS: equivalent of 1/(0.3s+1)²)
    T_M: float = 0.45
    #: tail motor first-order time constant [s] (ce150_reference.md §4, GUESS: equivalent of 1/(0.25s+1)²)
    T_T: float = 0.37
    #: reaction-torque derivative time [s] (ce150_reference.md §4, GUESS: 3.6 x 0.45 s)
    T_d: float = 1.6
    #: azimuth cable stiffness [N·m/rad] (ce150_reference.md §4, GUESS: 0, none in the Humusoft model)
    k_c: float = 0.0
    #: elevation stops [rad] (ce150_reference.md §1, §6: ±45 deg)
    psi_low: float = -PSI_STOP
    psi_high: float = PSI_STOP
    #: azimuth stops [rad] (ce150_reference.md §1, §6: ±130 deg)
    phi_low: float = -PHI_STOP
    phi_high: float = PHI_STOP

    def __post_init__(self) -> None:
        w = type(self).__name__
        check_positive(
            w, a1=self.a1, a2=self.a2, I=self.I, I_phi=self.I_phi, tau_g=self.tau_g,
            T_M=self.T_M, T_T=self.T_T,
        )
        for name in ("b1", "b2", "B_psi", "B_phi", "K_r", "K_gy", "T_d", "k_c"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"{w}.{name}: expected a finite number, got {getattr(self, name)!r}")
        for name in ("b1", "b2", "B_psi", "B_phi", "k_c"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{w}.{name}: expected >= 0, got {getattr(self, name)!r}")
        check_range(w, "psi_low", self.psi_low, -math.pi / 2, 0.0)
        check_range(w, "psi_high", self.psi_high, 0.0, math.pi / 2)
        check_range(w, "phi_low", self.phi_low, -math.pi, 0.0)
        check_range(w, "phi_high", self.phi_high, 0.0, math.pi)


class CE150Nominal:
    """Nominal CE 150 gray-box model (ce150_reference.md section 4), 6 states, implements ``Plant``.

    Equations (psi_TUKE, rotor speeds in MU, inputs saturated to [-1, 1])::

        w_m'  = (u_m - w_m) / T_M
        psi'' = (a1 w_m|w_m| + b1 w_m - B_psi psi' - tau_g cos psi + K_gy sin psi phi' w_m) / I
        w_t'  = (u_t - w_t) / T_T
        phi'' = (a2 w_t|w_t| + b2 w_t - B_phi phi' - K_r (w_m + T_d w_m') - k_c phi) / I_phi

    States ``(omega_m, psi, dpsi, omega_t, dphi, phi)`` [MU, rad, rad/s, MU, rad/s, rad],
    inputs ``(u_m, u_t)`` [MU], outputs ``(psi, phi)`` [rad]. Inelastic stops at
    ``psi_low/high`` and ``phi_low/high``. Rest state: on the lower elevation stop, all else 0
    (ce150_reference.md section 6).
    """

    name = "ce150_nominal"
    states = NOMINAL_STATES
    inputs = INPUTS
    outputs = OUTPUTS

    def __init__(self, params: CE150Params = CE150Params()) -> None:
        if not isinstance(params, CE150Params):
            raise PlantError(f"CE150Nominal: expected CE150Params, got {type(params).__name__}")
        self.params = params

    def __repr__(self) -> str:
        return f"CE150Nominal({self.params!r})"

    # -- dynamics ----------------------------------------------------------------------------

    def derivatives(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``dx/dt`` (..., 6) for ``x`` (..., 6) and ``u`` (..., 2); leading dims broadcast."""
        x, u = as_arrays(x, u, 6, 2, "CE150Nominal.derivatives")
        d = self._rhs(NumpyMath, tuple(x[..., i] for i in range(6)), u[..., 0], u[..., 1])
        return np.stack(np.broadcast_arrays(*d), axis=-1)

    def _rhs(self, xp: Backend, x: tuple, u_m, u_t) -> tuple:
        """The dynamics once, for either backend (``xp``: arrays or Python floats)."""
        p = self.params
        um = xp.clip(u_m, -1.0, 1.0)
        ut = xp.clip(u_t, -1.0, 1.0)
        wm, psi, dpsi, wt, dphi, phi = x
        dwm = (um - wm) / p.T_M
        ddpsi = (
            rotor_torque(wm, p.a1, p.b1, 1.0, xp) - p.B_psi * dpsi - p.tau_g * xp.cos(psi)
            + p.K_gy * xp.sin(psi) * dphi * wm
        ) / p.I
        dwt = (ut - wt) / p.T_T
        ddphi = (
            rotor_torque(wt, p.a2, p.b2, 1.0, xp) - p.B_phi * dphi - p.K_r * (wm + p.T_d * dwm)
            - p.k_c * phi
        ) / p.I_phi
        return dwm, dpsi, ddpsi, dwt, ddphi, dphi

    def output(self, x: np.ndarray) -> np.ndarray:
        """``(psi, phi)`` (..., 2) [rad]."""
        x = np.asarray(x, dtype=float)
        return x[..., [NOM_PSI, NOM_PHI]]

    def step(
        self,
        x: np.ndarray,
        u: np.ndarray,
        ts: float,
        substeps: int = 10,
        lock_psi: float | None = None,
        lock_phi: float | None = None,
    ) -> np.ndarray:
        """State after ``ts`` s, ``u`` held; RK4 in ``substeps`` steps, stops after each.

        ``lock_psi`` / ``lock_phi`` (rad or None) hold that axis at the angle with zero velocity
        (the rig's mechanical locks, seed paper section 3.1 A2).
        """
        x, u = as_arrays(x, u, 6, 2, "CE150Nominal.step")
        check_steps(ts, substeps, "CE150Nominal.step")
        p = self.params
        check_lock(lock_psi, p.psi_low, p.psi_high, "psi", "CE150Nominal.step")
        check_lock(lock_phi, p.phi_low, p.phi_high, "phi", "CE150Nominal.step")
        axes = (
            (NOM_PSI, NOM_DPSI, p.psi_low, p.psi_high, lock_psi),
            (NOM_PHI, NOM_DPHI, p.phi_low, p.phi_high, lock_phi),
        )
        return integrate(self.derivatives, x, u, float(ts), int(substeps), axes, self._rhs)

    def initial_state(self) -> np.ndarray:
        """Resting on the lower elevation stop, rotors stopped (ce150_reference.md section 6)."""
        return np.array([0.0, self.params.psi_low, 0.0, 0.0, 0.0, 0.0])

    # -- steady state ------------------------------------------------------------------------

    def u_m_star(self, psi: np.ndarray | float) -> np.ndarray | float:
        """Hover main input [MU] at elevation ``psi`` [rad] (ce150_reference.md 5.1, closed form).

        ``tau_M(u) = tau_g cos psi`` solved for u: ``(-b1 + sqrt(b1² + 4 a1 tau_g cos psi)) / (2 a1)``.
        Vectorised; returns a float for a scalar argument.
        """
        p = self.params
        out = inverse_rotor(p.tau_g * np.cos(np.asarray(psi, dtype=float)), p.a1, p.b1)
        return float(out) if out.ndim == 0 else out

    def u_t_star(self, u_m: np.ndarray | float) -> np.ndarray | float:
        """Tail input [MU] whose torque cancels the steady reaction ``K_r u_m`` (ce150_reference.md 5.1).

        Solves ``a2 u|u| + b2 u = K_r u_m``. Vectorised; a float for a scalar argument.
        """
        p = self.params
        out = inverse_rotor(p.K_r * np.asarray(u_m, dtype=float), p.a2, p.b2)
        return float(out) if out.ndim == 0 else out

    def equilibrium(self, psi: float) -> tuple[np.ndarray, np.ndarray]:
        """Steady state ``(x*, u*)`` hovering at elevation ``psi`` [rad], ``phi = 0``.

        ``x* = (u_m*, psi, 0, u_t*, 0, 0)``, ``u* = (u_m*, u_t*)`` (ce150_reference.md 5.1; with k_c > 0
        the steady azimuth is phi = 0 as well). Raises :class:`PlantError` when ``psi`` is
        outside the stops or the hover input would exceed 1 MU.
        """
        p = self.params
        if not (isinstance(psi, (int, float, np.floating)) and p.psi_low <= psi <= p.psi_high):
            raise PlantError(
                f"CE150Nominal.equilibrium: psi: expected an angle in [{p.psi_low:.4f}, "
                f"{p.psi_high:.4f}] rad, got {psi!r}"
            )
        um = float(self.u_m_star(float(psi)))
        if um > 1.0:
            raise PlantError(
                f"CE150Nominal.equilibrium: hover input at psi={psi!r} is {um:.4f} MU > 1 MU"
            )
        ut = float(self.u_t_star(um))
        return np.array([um, float(psi), 0.0, ut, 0.0, 0.0]), np.array([um, ut])

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Analytic continuous-time Jacobians ``A = df/dx`` (..., 6, 6), ``B = df/du`` (..., 6, 2).

        The saturation is differentiated as 1 inside [-1, 1] and 0 outside; the stops are not
        part of ``f``. Checked against central differences in tests/test_plants.py.
        """
        x, u = as_arrays(x, u, 6, 2, "CE150Nominal.jacobians")
        p = self.params
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        x = np.broadcast_to(x, lead + (6,))
        u = np.broadcast_to(u, lead + (2,))
        wm, psi, dpsi, wt, dphi, phi = (x[..., i] for i in range(6))
        sm = (np.abs(u[..., 0]) <= 1.0).astype(float)
        st = (np.abs(u[..., 1]) <= 1.0).astype(float)
        s, c = np.sin(psi), np.cos(psi)
        A = np.zeros(lead + (6, 6))
        B = np.zeros(lead + (6, 2))
        A[..., 0, 0] = -1.0 / p.T_M
        B[..., 0, 0] = sm / p.T_M
        A[..., 1, 2] = 1.0
        A[..., 2, 0] = (2.0 * p.a1 * np.abs(wm) + p.b1 + p.K_gy * s * dphi) / p.I
        A[..., 2, 1] = (p.tau_g * s + p.K_gy * c * dphi * wm) / p.I
        A[..., 2, 2] = -p.B_psi / p.I
        A[..., 2, 4] = p.K_gy * s * wm / p.I
        A[..., 3, 3] = -1.0 / p.T_T
        B[..., 3, 1] = st / p.T_T
        A[..., 4, 0] = -p.K_r * (1.0 - p.T_d / p.T_M) / p.I_phi
        A[..., 4, 3] = (2.0 * p.a2 * np.abs(wt) + p.b2) / p.I_phi
        A[..., 4, 4] = -p.B_phi / p.I_phi
        A[..., 4, 5] = -p.k_c / p.I_phi
        B[..., 4, 0] = -p.K_r * p.T_d * sm / (p.T_M * p.I_phi)
        A[..., 5, 4] = 1.0
        return A, B

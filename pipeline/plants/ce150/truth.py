"""The virtual rig's CE 150 truth: the Humusoft 9-state form plus the real rig's effects.

Contract: :class:`CE150Truth` (parameters :class:`CE150TruthParams`) implements the
:class:`~pipeline.plants.base.Plant` protocol: the 9-state Humusoft form of ce150_reference.md
section 3.5 rewritten in psi_TUKE, with its own (perturbed) parameters plus the rig effects of
ce150_reference.md section 10 that the nominal model leaves out (elevation-dependent azimuth
inertia, cable, Coulomb/Stribeck friction, dead zones, reverse thrust, centre-of-gravity
offset). States ``(omega_1, domega_1, omega_2, domega_2, z, psi, dpsi, phi, dphi)``, inputs
``(u_m, u_t)`` [MU] saturated to the hardware range, outputs the true ``(psi, phi)`` [rad]
(noise-free; the encoders live in :class:`~pipeline.plants.ce150.rig.TruthRig`).
:meth:`CE150Truth.to_nominal_state` maps a truth state onto the nominal 6-state vector.
:class:`CE150TruthParams` also holds the simulated hardware's parameters (encoders, delay,
saturation) that the rig uses. The right-hand side is written once for both backends
(:mod:`pipeline.plants.ce150.backends`).

The truth's parameters are documented field by field (a ce150_reference.md section, or
**GUESS** for an engineering choice; all listed in docs/plants.md). A bad parameter raises
:class:`~pipeline.errors.ConfigError`, a bad argument :class:`~pipeline.plants.base.PlantError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from pipeline.errors import ConfigError
from pipeline.plants.base import PlantError, check_positive, check_range
from pipeline.plants.ce150.backends import Backend, NumpyMath
from pipeline.plants.ce150.constants import (
    INPUTS,
    OUTPUTS,
    PHI_STOP,
    PSI_STOP,
    TO_NOMINAL,
    TRU_DPHI,
    TRU_DPSI,
    TRU_PHI,
    TRU_PSI,
    TRUTH_STATES,
)
from pipeline.plants.ce150.integration import as_arrays, check_lock, check_steps, integrate
from pipeline.plants.ce150.laws import dead_zone, friction, rotor_torque

__all__ = ["CE150TruthParams", "CE150Truth"]


@dataclass(frozen=True)
class CE150TruthParams:
    """Parameters of the virtual rig's truth (ce150_reference.md sections 3 and 10). All torques N·m.

    Base model: the Humusoft manual values of ce150_reference.md section 2, with the perturbations a real
    rig shows where ce150_reference.md says it differs (balancing weight changes tau_g, quirk 7.6;
    "modified" plant, 7.6; friction is more than viscous, 7.5). Rig effects: ce150_reference.md section
    10's list. Values marked GUESS are engineering choices sized so that the nominal model's
    10-step prediction error on this truth is of the order of the seed paper's gray-box figures
    (docs/plants.md, benchmarks/plant_mismatch.py); they are not measured on a CE 150.
    """

    # -- Humusoft 9-state form (ce150_reference.md §2, §3.5) -------------------------------------------
    #: main rotor quadratic term [N·m/MU²] (ce150_reference.md §2: 0.105; GUESS +5 %: "modified" rig)
    a1: float = 0.11025
    #: main rotor linear term [N·m/MU] (ce150_reference.md §2)
    b1: float = 0.00936
    #: tail rotor quadratic term [N·m/MU²] (ce150_reference.md §2: 0.033; GUESS -20 %: weaker tail)
    a2: float = 0.0264
    #: tail rotor linear term [N·m/MU] (ce150_reference.md §2)
    b2: float = 0.0294
    #: elevation inertia [kg·m²] (ce150_reference.md §2)
    I: float = 0.00437  # noqa: E741 - the symbol of ce150_reference.md
    #: elevation viscous damping [N·m·s/rad] (ce150_reference.md §2)
    B_psi: float = 0.00184
    #: azimuth inertia at psi = 0 (body horizontal) [kg·m²] (ce150_reference.md §2: 0.00414; GUESS +10 %)
    I_phi: float = 0.004554
    #: azimuth viscous damping [N·m·s/rad] (ce150_reference.md §2: 0.00869; GUESS -30 %)
    B_phi: float = 0.006083
    #: main motor time constant, 1/(T1 s+1)² [s]. GUESS 0.15: ce150_reference.md §2 gives 0.3, with which
    #: (and a one-sample delay) the elevation above horizontal cannot be stabilised at Ts = 0.05 s
    #: by the stand-in controller; the real rig is controlled there at that Ts (seed §3.1)
    T1: float = 0.15
    #: tail motor time constant, 1/(T2 s+1)² [s] (ce150_reference.md §2)
    T2: float = 0.25
    #: reaction gain [N·m/MU] (ce150_reference.md §2)
    K_r: float = 0.00162
    #: reaction lead-lag zero time constant [s] (ce150_reference.md §2)
    T0r: float = 2.7
    #: reaction lead-lag pole time constant [s] (ce150_reference.md §2)
    Tpr: float = 0.75
    #: gyroscopic gain [N·m·s/(rad·MU)] (ce150_reference.md §2; negative flips the unchecked spin sign)
    K_gy: float = 0.015
    #: gravity torque amplitude [N·m] (ce150_reference.md §2: 0.0383; GUESS +20 %: balancing weight
    #: position and the "modified" rig, quirk 7.6; the truth hovers at u_m ~ 0.61 instead of 0.561)
    tau_g: float = 0.04596
    #: what drives the gyroscopic term and the reaction filter: the (dead-zoned) motor input as
    #: in the Humusoft model ("input", ce150_reference.md §3.3-3.4, quirk 7.2) or the rotor speed ("speed")
    coupling_source: Literal["input", "speed"] = "input"

    # -- rig effects (ce150_reference.md §10) ----------------------------------------------------------
    #: fraction of I_phi that is the body arm's, varying as cos² psi:
    #: I_phi(psi) = I_phi (1 - f sin² psi); also gives the centrifugal/Coriolis terms. GUESS
    #: (ce150_reference.md §10: "azimuth dynamics highly dependent on the elevation", seed 000 §3.1)
    inertia_elev_fraction: float = 0.5
    #: weight of cos psi in the tail rotor's azimuth lever arm: (1 - w) + w cos psi. GUESS
    #: (geometry: the tail thrust is horizontal, its arm about the vertical axis is l cos psi)
    tail_arm_cos_weight: float = 1.0
    #: weight of cos psi in the reaction torque about the vertical axis. GUESS (geometry)
    reaction_cos_weight: float = 1.0
    #: azimuth cable stiffness [N·m/rad]. GUESS (ce150_reference.md §4: 1e-4..1e-3 scale; §10 tried
    #: 0.002-0.004; the TRMS cable is 0.011-0.016, §9.2). The main source of azimuth mismatch
    k_cable: float = 0.008
    #: azimuth angle at which the cable is relaxed [rad]. GUESS
    cable_zero: float = 0.0
    #: elevation Coulomb friction [N·m]. GUESS (ce150_reference.md quirk 7.5: ~1e-4, "severe stiction" on a
    #: similar rig; §10 tried 2.8e-4..5.6e-4; here ~2 % of tau_g)
    coulomb_psi: float = 8.0e-4
    #: elevation static (breakaway) friction [N·m]. GUESS (stiction, ce150_reference.md quirk 7.5)
    stiction_psi: float = 1.2e-3
    #: azimuth Coulomb friction [N·m]. GUESS (ce150_reference.md §10 tried 4e-4..8e-4)
    coulomb_phi: float = 1.2e-3
    #: azimuth static friction [N·m]. GUESS
    stiction_phi: float = 1.8e-3
    #: Stribeck velocity: stiction decays as exp(-(v/v_s)²) [rad/s]. GUESS
    stribeck_velocity: float = 0.02
    #: friction smoothing velocity, sign(v) ~ tanh(v/v_eps) [rad/s] (numerics: RK4 at 5 ms
    #: stays stable for v_eps >~ 4e-4). GUESS
    friction_velocity: float = 1.0e-3
    #: main motor dead zone [MU]: drive = sign(u) max(|u| - d, 0) / (1 - d). GUESS (DC motor
    #: breakaway; ce150_reference.md §4 found no published static characteristic)
    dead_zone_m: float = 0.02
    #: tail motor dead zone [MU]. GUESS
    dead_zone_t: float = 0.01
    #: main rotor reverse-thrust ratio (torque for w < 0 is scaled by it). GUESS (asymmetric
    #: propeller, ce150_reference.md §10; cf. TRMS k_thp/k_thn, §9.2)
    reverse_thrust_m: float = 0.6
    #: tail rotor reverse-thrust ratio. GUESS
    reverse_thrust_t: float = 0.6
    #: balancing weight's centre-of-gravity offset angle: gravity torque tau_g cos(psi + delta)
    #: [rad]. GUESS (ce150_reference.md quirk 7.6: "possibly adds a cos-term")
    cog_offset: float = 0.1

    # -- hardware: sensors, actuators, timing ------------------------------------------------
    #: elevation encoder counts per revolution. GUESS (IRC resolution not published here)
    counts_per_rev_psi: int = 4096
    #: azimuth encoder counts per revolution. GUESS
    counts_per_rev_phi: int = 4096
    #: count read at psi = 0; None = counts_per_rev_psi // 8, i.e. the encoder was zeroed at
    #: power-up resting on the lower stop (-45 deg). GUESS
    psi_zero_count: int | None = None
    #: count read at phi = 0 (azimuth zeroed at power-up at phi = 0). GUESS
    phi_zero_count: int = 0
    #: encoder reading noise std [counts] (vibration, jitter; added before quantisation). GUESS
    noise_counts_psi: float = 0.5
    #: azimuth encoder reading noise std [counts]. GUESS
    noise_counts_phi: float = 0.5
    #: transport delay from command to motor [samples of Ts]. GUESS (USB/STM32 loop)
    delay_samples: int = 1
    #: input saturation [MU] (ce150_reference.md §6: [-1, 1] for both motors)
    u_m_low: float = -1.0
    u_m_high: float = 1.0
    u_t_low: float = -1.0
    u_t_high: float = 1.0
    #: stops [rad] (ce150_reference.md §1, §6)
    psi_low: float = -PSI_STOP
    psi_high: float = PSI_STOP
    phi_low: float = -PHI_STOP
    phi_high: float = PHI_STOP
    #: largest RK4 substep [s]; step() raises its substep count to respect it (ce150_reference.md §6:
    #: dt <= 0.005-0.01 s; the friction smoothing needs <= ~0.005 s)
    max_substep_s: float = 0.005

    def __post_init__(self) -> None:
        w = type(self).__name__
        check_positive(
            w, a1=self.a1, a2=self.a2, I=self.I, I_phi=self.I_phi, T1=self.T1, T2=self.T2,
            Tpr=self.Tpr, tau_g=self.tau_g, stribeck_velocity=self.stribeck_velocity,
            friction_velocity=self.friction_velocity, max_substep_s=self.max_substep_s,
        )
        for name in (
            "b1", "b2", "B_psi", "B_phi", "K_r", "T0r", "k_cable", "coulomb_psi", "stiction_psi",
            "coulomb_phi", "stiction_phi", "noise_counts_psi", "noise_counts_phi",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"{w}.{name}: expected a finite number >= 0, got {value!r}")
        if not math.isfinite(self.K_gy):
            raise ConfigError(f"{w}.K_gy: expected a finite number, got {self.K_gy!r}")
        if self.stiction_psi < self.coulomb_psi:
            raise ConfigError(
                f"{w}.stiction_psi: expected >= coulomb_psi ({self.coulomb_psi}), got {self.stiction_psi}"
            )
        if self.stiction_phi < self.coulomb_phi:
            raise ConfigError(
                f"{w}.stiction_phi: expected >= coulomb_phi ({self.coulomb_phi}), got {self.stiction_phi}"
            )
        for name in ("inertia_elev_fraction", "tail_arm_cos_weight", "reaction_cos_weight"):
            check_range(w, name, getattr(self, name), 0.0, 1.0)
        check_range(w, "reverse_thrust_m", self.reverse_thrust_m, 0.0, 1.0)
        check_range(w, "reverse_thrust_t", self.reverse_thrust_t, 0.0, 1.0)
        check_range(w, "dead_zone_m", self.dead_zone_m, 0.0, 0.5)
        check_range(w, "dead_zone_t", self.dead_zone_t, 0.0, 0.5)
        check_range(w, "cog_offset", self.cog_offset, -0.5, 0.5)
        check_range(w, "cable_zero", self.cable_zero, -math.pi, math.pi)
        for name in ("counts_per_rev_psi", "counts_per_rev_phi"):
            if getattr(self, name) < 8:
                raise ConfigError(f"{w}.{name}: expected an integer >= 8, got {getattr(self, name)}")
        if self.delay_samples < 0:
            raise ConfigError(f"{w}.delay_samples: expected an integer >= 0, got {self.delay_samples}")
        check_range(w, "u_m_low", self.u_m_low, -1.0, 0.0)
        check_range(w, "u_m_high", self.u_m_high, 0.0, 1.0)
        check_range(w, "u_t_low", self.u_t_low, -1.0, 0.0)
        check_range(w, "u_t_high", self.u_t_high, 0.0, 1.0)
        check_range(w, "psi_low", self.psi_low, -math.pi / 2, 0.0)
        check_range(w, "psi_high", self.psi_high, 0.0, math.pi / 2)
        check_range(w, "phi_low", self.phi_low, -math.pi, 0.0)
        check_range(w, "phi_high", self.phi_high, 0.0, math.pi)

    @property
    def psi_zero(self) -> int:
        """The count read at psi = 0 (``psi_zero_count`` resolved)."""
        return self.counts_per_rev_psi // 8 if self.psi_zero_count is None else self.psi_zero_count

    @classmethod
    def humusoft(cls) -> CE150TruthParams:
        """The plain 9-state Humusoft form (ce150_reference.md §2-3): no perturbations, no rig effects,
        ideal sensors, no delay. Useful as a reference and in tests."""
        return cls(
            a1=0.105, a2=0.033, I_phi=0.00414, B_phi=0.00869, tau_g=0.0383, T1=0.3,
            inertia_elev_fraction=0.0, tail_arm_cos_weight=0.0, reaction_cos_weight=0.0,
            k_cable=0.0, coulomb_psi=0.0, stiction_psi=0.0, coulomb_phi=0.0, stiction_phi=0.0,
            dead_zone_m=0.0, dead_zone_t=0.0, reverse_thrust_m=1.0, reverse_thrust_t=1.0,
            cog_offset=0.0, noise_counts_psi=0.0, noise_counts_phi=0.0, delay_samples=0,
        )


class CE150Truth:
    """The virtual rig's CE 150 truth: Humusoft 9-state form + rig effects, implements ``Plant``.

    Equations (psi_TUKE; ``v_i`` = saturated, dead-zoned motor drive; ce150_reference.md §3.5 and §10)::

        w1'' = (v1 - w1 - 2 T1 w1') / T1²            w2'' = (v2 - w2 - 2 T2 w2') / T2²
        z'   = (c - z) / Tpr                         c = v1 ("input") or w1 ("speed")
        tau_r = K_r [(T0r/Tpr) c + (1 - T0r/Tpr) z] * ((1 - w_r) + w_r cos psi)
        J(psi) = I_phi (1 - f sin² psi)              (azimuth inertia, f = inertia_elev_fraction)
        I psi''  = tau1(w1) - B_psi psi' - tau_g cos(psi + delta) + K_gy sin psi phi' c
                   - F_psi(psi') - f I_phi sin psi cos psi phi'²
        J phi''  = tau2(w2) ((1 - w_t) + w_t cos psi) - B_phi phi' - tau_r - k_cable (phi - phi_c)
                   - F_phi(phi') + 2 f I_phi sin psi cos psi psi' phi'

    with ``tau_i(w) = a_i w|w| + b_i w`` (reverse thrust scaled by ``reverse_thrust_*``) and the
    smooth Coulomb/Stribeck friction ``F(v) = (F_c + (F_s - F_c) exp(-(v/v_s)²)) tanh(v/v_eps)``.
    States ``(omega_1, domega_1, omega_2, domega_2, z, psi, dpsi, phi, dphi)``
    [MU, MU/s, MU, MU/s, MU, rad, rad/s, rad, rad/s]. Sensors, delay: see :class:`TruthRig`.
    """

    name = "ce150_truth"
    states = TRUTH_STATES
    inputs = INPUTS
    outputs = OUTPUTS

    def __init__(self, params: CE150TruthParams = CE150TruthParams()) -> None:
        if not isinstance(params, CE150TruthParams):
            raise PlantError(f"CE150Truth: expected CE150TruthParams, got {type(params).__name__}")
        self.params = params

    def __repr__(self) -> str:
        return f"CE150Truth({self.params!r})"

    def saturate(self, u: np.ndarray) -> np.ndarray:
        """The input clipped to the hardware range ``[u_*_low, u_*_high]`` (..., 2) [MU]."""
        p = self.params
        u = np.asarray(u, dtype=float)
        return np.stack(
            [np.clip(u[..., 0], p.u_m_low, p.u_m_high), np.clip(u[..., 1], p.u_t_low, p.u_t_high)],
            axis=-1,
        )

    def derivatives(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``dx/dt`` (..., 9) for ``x`` (..., 9), ``u`` (..., 2) [MU]; leading dims broadcast."""
        x, u = as_arrays(x, u, 9, 2, "CE150Truth.derivatives")
        d = self._rhs(NumpyMath, tuple(x[..., i] for i in range(9)), u[..., 0], u[..., 1])
        return np.stack(np.broadcast_arrays(*d), axis=-1)

    def _rhs(self, xp: Backend, x: tuple, u_m, u_t) -> tuple:
        """The dynamics once, for either backend (``xp``: arrays or Python floats)."""
        p = self.params
        v1 = dead_zone(xp.clip(u_m, p.u_m_low, p.u_m_high), p.dead_zone_m, xp)
        v2 = dead_zone(xp.clip(u_t, p.u_t_low, p.u_t_high), p.dead_zone_t, xp)
        w1, dw1, w2, dw2, z, psi, dpsi, phi, dphi = x
        ddw1 = (v1 - w1 - 2.0 * p.T1 * dw1) / (p.T1 * p.T1)
        ddw2 = (v2 - w2 - 2.0 * p.T2 * dw2) / (p.T2 * p.T2)
        c = v1 if p.coupling_source == "input" else w1
        dz = (c - z) / p.Tpr
        s, co = xp.sin(psi), xp.cos(psi)
        ratio = p.T0r / p.Tpr
        w_r = p.reaction_cos_weight
        tau_r = p.K_r * (ratio * c + (1.0 - ratio) * z) * (1.0 - w_r + w_r * co)
        f_i = p.inertia_elev_fraction * p.I_phi
        sc = s * co
        ddpsi = (
            rotor_torque(w1, p.a1, p.b1, p.reverse_thrust_m, xp)
            - p.B_psi * dpsi
            - p.tau_g * xp.cos(psi + p.cog_offset)
            + p.K_gy * s * dphi * c
            - friction(dpsi, p.coulomb_psi, p.stiction_psi, p.stribeck_velocity, p.friction_velocity, xp)
            - f_i * sc * dphi * dphi
        ) / p.I
        inertia_phi = p.I_phi - f_i * s * s
        ddphi = (
            rotor_torque(w2, p.a2, p.b2, p.reverse_thrust_t, xp)
            * (1.0 - p.tail_arm_cos_weight + p.tail_arm_cos_weight * co)
            - p.B_phi * dphi
            - tau_r
            - p.k_cable * (phi - p.cable_zero)
            - friction(dphi, p.coulomb_phi, p.stiction_phi, p.stribeck_velocity, p.friction_velocity, xp)
            + 2.0 * f_i * sc * dpsi * dphi
        ) / inertia_phi
        return dw1, ddw1, dw2, ddw2, dz, dpsi, ddpsi, dphi, ddphi

    def output(self, x: np.ndarray) -> np.ndarray:
        """True ``(psi, phi)`` (..., 2) [rad], noise-free (the encoders live in TruthRig)."""
        x = np.asarray(x, dtype=float)
        return x[..., [TRU_PSI, TRU_PHI]]

    def step(
        self,
        x: np.ndarray,
        u: np.ndarray,
        ts: float,
        substeps: int = 10,
        lock_psi: float | None = None,
        lock_phi: float | None = None,
    ) -> np.ndarray:
        """State after ``ts`` s, ``u`` held; RK4 with ``max(substeps, ceil(ts/max_substep_s))``
        substeps, stops (or locks) applied after each. ``lock_psi`` / ``lock_phi`` [rad] hold
        that axis at the angle with zero velocity; None = free."""
        x, u = as_arrays(x, u, 9, 2, "CE150Truth.step")
        check_steps(ts, substeps, "CE150Truth.step")
        p = self.params
        check_lock(lock_psi, p.psi_low, p.psi_high, "psi", "CE150Truth.step")
        check_lock(lock_phi, p.phi_low, p.phi_high, "phi", "CE150Truth.step")
        n = max(int(substeps), math.ceil(ts / p.max_substep_s - 1e-9))
        axes = (
            (TRU_PSI, TRU_DPSI, p.psi_low, p.psi_high, lock_psi),
            (TRU_PHI, TRU_DPHI, p.phi_low, p.phi_high, lock_phi),
        )
        return integrate(self.derivatives, x, u, float(ts), n, axes, self._rhs)

    def initial_state(self) -> np.ndarray:
        """Resting on the lower elevation stop, rotors stopped (ce150_reference.md §2, §6)."""
        x = np.zeros(9)
        x[TRU_PSI] = self.params.psi_low
        return x

    @staticmethod
    def to_nominal_state(x9: np.ndarray) -> np.ndarray:
        """Truth (..., 9) -> nominal (..., 6): ``(omega_1, psi, dpsi, omega_2, dphi, phi)``.

        The motor accelerations and the reaction filter state have no nominal counterpart and
        are dropped.
        """
        x9 = np.asarray(x9, dtype=float)
        if x9.ndim == 0 or x9.shape[-1] != 9:
            raise PlantError(f"CE150Truth.to_nominal_state: expected (..., 9), got {x9.shape}")
        return x9[..., TO_NOMINAL]

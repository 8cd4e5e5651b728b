"""The Humusoft CE 150 helicopter: nominal gray-box model, 9-state truth and simulated rig.

Conventions (TU Košice, seed paper 000 section 3; docs/ce150_reference.md sections 1, 4, 6)
-------------------------------------------------------------------------------------------
- Elevation ``psi`` [rad]: 0 = horizontal, positive = main-rotor side up, mechanical stops at
  ±45 deg = ±pi/4 (Humusoft psi = psi_TUKE + pi/2). Azimuth ``phi`` [rad], stops at ±130 deg.
- Inputs ``u_m`` (main motor), ``u_t`` (tail motor) in machine units MU, saturated to [-1, 1].
- Rotor speeds in MU (the motors have unit static gain, so omega = u in steady state; ce150_reference.md
  section 1 and quirk 7.7). Torques in N·m, inertias in kg·m², time in s.
- Sampling period ``TS = 0.05`` s (seed paper, section 3.1 A3).

Models
------
:class:`CE150Nominal` (parameters :class:`CE150Params`) is the project's nominal gray-box model,
ce150_reference.md section 4: states ``(omega_m, psi, dpsi, omega_t, dphi, phi)``, first-order motors,
sign-symmetric rotor law ``a w|w| + b w`` (quirk 7.1), reaction torque ``K_r (w_m + T_d w_m')``.
It has a closed-form equilibrium (ce150_reference.md 5.1) and analytic Jacobians (for the EKF).

:class:`CE150Truth` (parameters :class:`CE150TruthParams`) is the plant inside the virtual rig:
the 9-state Humusoft form of ce150_reference.md section 3.5 rewritten in psi_TUKE, with its own
(perturbed) parameters plus the rig effects of ce150_reference.md section 10 that the nominal model leaves
out. States ``(omega_1, domega_1, omega_2, domega_2, z, psi, dpsi, phi, dphi)``;
:meth:`CE150Truth.to_nominal_state` maps them onto the nominal 6-state vector.

:class:`TruthRig` is the simulated hardware, one call per sample: input saturation, transport
delay, integration over one Ts, mechanical locks, quantised noisy encoder counts. Deterministic
for a given seed.

Every parameter names its source (a ce150_reference.md section) or is marked **GUESS**; docs/plants.md
lists them all. Errors: :class:`~pipeline.errors.ConfigError` for bad parameters,
:class:`~pipeline.plants.base.PlantError` for bad arguments (shapes, axes, angles).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np

from pipeline.errors import ConfigError
from pipeline.plants.base import (
    PlantError,
    Signal,
    check_positive,
    check_range,
    rk4_step,
)

__all__ = [
    "TS",
    "PSI_STOP",
    "PHI_STOP",
    "NOMINAL_STATES",
    "TRUTH_STATES",
    "INPUTS",
    "OUTPUTS",
    "CE150Params",
    "CE150Nominal",
    "CE150TruthParams",
    "CE150Truth",
    "TruthRig",
]

#: Sampling period of the seed paper's experiments [s] (000 section 3.1, A3).
TS = 0.05
#: Elevation stop [rad]: ±45 deg in the TU Košice convention (ce150_reference.md sections 1, 6).
PSI_STOP = math.pi / 4
#: Azimuth stop [rad]: ±130 deg (ce150_reference.md sections 1, 6).
PHI_STOP = math.radians(130.0)

INPUTS: tuple[Signal, ...] = (
    Signal("u_m", "MU", -1.0, 1.0),
    Signal("u_t", "MU", -1.0, 1.0),
)
OUTPUTS: tuple[Signal, ...] = (
    Signal("psi", "rad", -PSI_STOP, PSI_STOP),
    Signal("phi", "rad", -PHI_STOP, PHI_STOP),
)
NOMINAL_STATES: tuple[Signal, ...] = (
    Signal("omega_m", "MU"),
    Signal("psi", "rad", -PSI_STOP, PSI_STOP),
    Signal("dpsi", "rad/s"),
    Signal("omega_t", "MU"),
    Signal("dphi", "rad/s"),
    Signal("phi", "rad", -PHI_STOP, PHI_STOP),
)
#: Names of the nominal state, the inputs and the outputs, in order: the ``x_<state>``, input and
#: output columns of the datasets.
STATE_NAMES: tuple[str, ...] = tuple(s.name for s in NOMINAL_STATES)
INPUT_NAMES: tuple[str, ...] = tuple(s.name for s in INPUTS)
OUTPUT_NAMES: tuple[str, ...] = tuple(s.name for s in OUTPUTS)
TRUTH_STATES: tuple[Signal, ...] = (
    Signal("omega_1", "MU"),
    Signal("domega_1", "MU/s"),
    Signal("omega_2", "MU"),
    Signal("domega_2", "MU/s"),
    Signal("z", "MU"),
    Signal("psi", "rad", -PSI_STOP, PSI_STOP),
    Signal("dpsi", "rad/s"),
    Signal("phi", "rad", -PHI_STOP, PHI_STOP),
    Signal("dphi", "rad/s"),
)

# Index of (angle, rate) per axis in each state vector.
_NOM_PSI, _NOM_DPSI, _NOM_PHI, _NOM_DPHI = 1, 2, 5, 4
_TRU_PSI, _TRU_DPSI, _TRU_PHI, _TRU_DPHI = 5, 6, 7, 8
#: Nominal state k is truth state _TO_NOMINAL[k].
_TO_NOMINAL = np.array([0, 5, 6, 2, 8, 7])


# --------------------------------------------------------------------------------------------
# shared helpers
# --------------------------------------------------------------------------------------------


def _as_arrays(x: np.ndarray, u: np.ndarray, n: int, m: int, who: str) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.ndim == 0 or x.shape[-1] != n:
        raise PlantError(f"{who}: expected a state of shape (..., {n}), got {x.shape}")
    if u.ndim == 0 or u.shape[-1] != m:
        raise PlantError(f"{who}: expected an input of shape (..., {m}), got {u.shape}")
    return x, u


class _NumpyMath:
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


class _ScalarMath:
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


def _rotor_torque(w: np.ndarray, a: float, b: float, reverse_ratio: float = 1.0, xp=_NumpyMath) -> np.ndarray:
    """Static rotor characteristic ``a w|w| + b w`` [N·m] (sign-symmetric, ce150_reference.md quirk 7.1);
    torques for ``w < 0`` are scaled by ``reverse_ratio`` (asymmetric propeller)."""
    tau = (a * xp.abs(w) + b) * w
    if reverse_ratio != 1.0:
        tau = xp.where(w < 0.0, reverse_ratio * tau, tau)
    return tau


def _inverse_rotor(tau: np.ndarray | float, a: float, b: float) -> np.ndarray:
    """The speed ``w`` with ``a w|w| + b w = tau`` (odd, monotone, closed form)."""
    tau = np.asarray(tau, dtype=float)
    mag = (-b + np.sqrt(b * b + 4.0 * a * np.abs(tau))) / (2.0 * a)
    return np.sign(tau) * mag


def _check_steps(ts: float, substeps: int, who: str) -> None:
    if not (isinstance(ts, (int, float)) and math.isfinite(ts) and ts > 0):
        raise PlantError(f"{who}: ts: expected a finite number > 0 s, got {ts!r}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise PlantError(f"{who}: substeps: expected an integer >= 1, got {substeps!r}")


def _apply_stop(x: np.ndarray, ia: int, iv: int, low: float, high: float) -> None:
    """Inelastic stop, in place: clamp the angle, zero the velocity that points outward."""
    a = x[..., ia]
    v = x[..., iv]
    hi = a >= high
    lo = a <= low
    if np.any(hi) or np.any(lo):
        x[..., ia] = np.clip(a, low, high)
        x[..., iv] = np.where((hi & (v > 0.0)) | (lo & (v < 0.0)), 0.0, v)


def _check_lock(angle: float | None, low: float, high: float, axis: str, who: str) -> None:
    if angle is None:
        return
    if not (isinstance(angle, (int, float, np.floating)) and low <= angle <= high):
        raise PlantError(
            f"{who}: lock_{axis}: expected an angle in [{low:.4f}, {high:.4f}] rad or None, "
            f"got {angle!r}"
        )


def _integrate_scalar(
    rhs, x: np.ndarray, u: np.ndarray, ts: float, substeps: int,
    axes: tuple[tuple[int, int, float, float, float | None], ...],
) -> np.ndarray:
    """:func:`_integrate` for one state (x (n,), u (2,)) in Python floats: same RK4, same stops."""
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
        d = list(rhs(_ScalarMath, state, um, ut))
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


def _integrate(
    f, x: np.ndarray, u: np.ndarray, ts: float, substeps: int,
    axes: tuple[tuple[int, int, float, float, float | None], ...],
    rhs=None,
) -> np.ndarray:
    """RK4 over ``ts`` in ``substeps`` steps; after each, stops then locks per axis.

    ``axes``: (angle index, rate index, low stop, high stop, lock angle or None). With ``rhs``
    (the backend-generic dynamics), a single state is integrated in Python floats.
    """
    if rhs is not None and x.ndim == 1 and u.ndim == 1:
        return _integrate_scalar(rhs, x, u, ts, substeps, axes)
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
                _apply_stop(x, ia, iv, low, high)
            else:
                x[..., ia] = lock
                x[..., iv] = 0.0
    return x


# --------------------------------------------------------------------------------------------
# nominal model
# --------------------------------------------------------------------------------------------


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
        x, u = _as_arrays(x, u, 6, 2, "CE150Nominal.derivatives")
        d = self._rhs(_NumpyMath, tuple(x[..., i] for i in range(6)), u[..., 0], u[..., 1])
        return np.stack(np.broadcast_arrays(*d), axis=-1)

    def _rhs(self, xp, x: tuple, u_m, u_t) -> tuple:
        """The dynamics once, for either backend (``xp``: arrays or Python floats)."""
        p = self.params
        um = xp.clip(u_m, -1.0, 1.0)
        ut = xp.clip(u_t, -1.0, 1.0)
        wm, psi, dpsi, wt, dphi, phi = x
        dwm = (um - wm) / p.T_M
        ddpsi = (
            _rotor_torque(wm, p.a1, p.b1, 1.0, xp) - p.B_psi * dpsi - p.tau_g * xp.cos(psi)
            + p.K_gy * xp.sin(psi) * dphi * wm
        ) / p.I
        dwt = (ut - wt) / p.T_T
        ddphi = (
            _rotor_torque(wt, p.a2, p.b2, 1.0, xp) - p.B_phi * dphi - p.K_r * (wm + p.T_d * dwm)
            - p.k_c * phi
        ) / p.I_phi
        return dwm, dpsi, ddpsi, dwt, ddphi, dphi

    def output(self, x: np.ndarray) -> np.ndarray:
        """``(psi, phi)`` (..., 2) [rad]."""
        x = np.asarray(x, dtype=float)
        return x[..., [_NOM_PSI, _NOM_PHI]]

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
        x, u = _as_arrays(x, u, 6, 2, "CE150Nominal.step")
        _check_steps(ts, substeps, "CE150Nominal.step")
        p = self.params
        _check_lock(lock_psi, p.psi_low, p.psi_high, "psi", "CE150Nominal.step")
        _check_lock(lock_phi, p.phi_low, p.phi_high, "phi", "CE150Nominal.step")
        axes = (
            (_NOM_PSI, _NOM_DPSI, p.psi_low, p.psi_high, lock_psi),
            (_NOM_PHI, _NOM_DPHI, p.phi_low, p.phi_high, lock_phi),
        )
        return _integrate(self.derivatives, x, u, float(ts), int(substeps), axes, self._rhs)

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
        out = _inverse_rotor(p.tau_g * np.cos(np.asarray(psi, dtype=float)), p.a1, p.b1)
        return float(out) if out.ndim == 0 else out

    def u_t_star(self, u_m: np.ndarray | float) -> np.ndarray | float:
        """Tail input [MU] whose torque cancels the steady reaction ``K_r u_m`` (ce150_reference.md 5.1).

        Solves ``a2 u|u| + b2 u = K_r u_m``. Vectorised; a float for a scalar argument.
        """
        p = self.params
        out = _inverse_rotor(p.K_r * np.asarray(u_m, dtype=float), p.a2, p.b2)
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
        x, u = _as_arrays(x, u, 6, 2, "CE150Nominal.jacobians")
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


# --------------------------------------------------------------------------------------------
# truth
# --------------------------------------------------------------------------------------------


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


def _friction(v: np.ndarray, coulomb: float, stiction: float, v_s: float, v_eps: float, xp=_NumpyMath) -> np.ndarray:
    """Smooth Coulomb + Stribeck friction torque [N·m] opposing velocity ``v`` [rad/s]."""
    if stiction == 0.0 and coulomb == 0.0:
        return xp.zeros_like(v)
    level = coulomb + (stiction - coulomb) * xp.exp(-((v / v_s) ** 2))
    return level * xp.tanh(v / v_eps)


def _dead_zone(u: np.ndarray, d: float, xp=_NumpyMath) -> np.ndarray:
    if d == 0.0:
        return u
    return xp.sign(u) * xp.maximum(xp.abs(u) - d, 0.0) / (1.0 - d)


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
        x, u = _as_arrays(x, u, 9, 2, "CE150Truth.derivatives")
        d = self._rhs(_NumpyMath, tuple(x[..., i] for i in range(9)), u[..., 0], u[..., 1])
        return np.stack(np.broadcast_arrays(*d), axis=-1)

    def _rhs(self, xp, x: tuple, u_m, u_t) -> tuple:
        """The dynamics once, for either backend (``xp``: arrays or Python floats)."""
        p = self.params
        v1 = _dead_zone(xp.clip(u_m, p.u_m_low, p.u_m_high), p.dead_zone_m, xp)
        v2 = _dead_zone(xp.clip(u_t, p.u_t_low, p.u_t_high), p.dead_zone_t, xp)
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
            _rotor_torque(w1, p.a1, p.b1, p.reverse_thrust_m, xp)
            - p.B_psi * dpsi
            - p.tau_g * xp.cos(psi + p.cog_offset)
            + p.K_gy * s * dphi * c
            - _friction(dpsi, p.coulomb_psi, p.stiction_psi, p.stribeck_velocity, p.friction_velocity, xp)
            - f_i * sc * dphi * dphi
        ) / p.I
        inertia_phi = p.I_phi - f_i * s * s
        ddphi = (
            _rotor_torque(w2, p.a2, p.b2, p.reverse_thrust_t, xp)
            * (1.0 - p.tail_arm_cos_weight + p.tail_arm_cos_weight * co)
            - p.B_phi * dphi
            - tau_r
            - p.k_cable * (phi - p.cable_zero)
            - _friction(dphi, p.coulomb_phi, p.stiction_phi, p.stribeck_velocity, p.friction_velocity, xp)
            + 2.0 * f_i * sc * dpsi * dphi
        ) / inertia_phi
        return dw1, ddw1, dw2, ddw2, dz, dpsi, ddpsi, dphi, ddphi

    def output(self, x: np.ndarray) -> np.ndarray:
        """True ``(psi, phi)`` (..., 2) [rad], noise-free (the encoders live in TruthRig)."""
        x = np.asarray(x, dtype=float)
        return x[..., [_TRU_PSI, _TRU_PHI]]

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
        x, u = _as_arrays(x, u, 9, 2, "CE150Truth.step")
        _check_steps(ts, substeps, "CE150Truth.step")
        p = self.params
        _check_lock(lock_psi, p.psi_low, p.psi_high, "psi", "CE150Truth.step")
        _check_lock(lock_phi, p.phi_low, p.phi_high, "phi", "CE150Truth.step")
        n = max(int(substeps), math.ceil(ts / p.max_substep_s - 1e-9))
        axes = (
            (_TRU_PSI, _TRU_DPSI, p.psi_low, p.psi_high, lock_psi),
            (_TRU_PHI, _TRU_DPHI, p.phi_low, p.phi_high, lock_phi),
        )
        return _integrate(self.derivatives, x, u, float(ts), n, axes, self._rhs)

    def initial_state(self) -> np.ndarray:
        """Resting on the lower elevation stop, rotors stopped (ce150_reference.md §2, §6)."""
        x = np.zeros(9)
        x[_TRU_PSI] = self.params.psi_low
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
        return x9[..., _TO_NOMINAL]


# --------------------------------------------------------------------------------------------
# simulated hardware
# --------------------------------------------------------------------------------------------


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
        _check_steps(ts, 1, "TruthRig")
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
            x[_TRU_PSI] = float(psi0)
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
        _check_lock(angle, low, high, axis, "TruthRig.lock")
        self._locks[axis] = None if angle is None else float(angle)
        self._hold_locks()

    def _hold_locks(self) -> None:
        for axis, (ia, iv) in (("psi", (_TRU_PSI, _TRU_DPSI)), ("phi", (_TRU_PHI, _TRU_DPHI))):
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
        c_psi = p.psi_zero + int(round(self._x[_TRU_PSI] * self._scale_psi + n_psi))
        c_phi = p.phi_zero_count + int(round(self._x[_TRU_PHI] * self._scale_phi + n_phi))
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
        psi, phi = self._x[_TRU_PSI], self._x[_TRU_PHI]
        return (
            bool(psi <= p.psi_low or psi >= p.psi_high),
            bool(phi <= p.phi_low or phi >= p.phi_high),
        )

"""The Westland Lynx in hover: the linear 8-state model, in SI units, and its exact discretisation.

Contract
--------
Source: S. Skogestad and I. Postlethwaite, *Multivariable Feedback Control: Analysis and Design*,
2nd ed., Wiley, 2005, helicopter case study (the Westland Lynx hover model of DRA Bedford). The
book's matrices are transcribed below (``_A_BOOK``, ``_B_BOOK``, ``_C_BOOK``, imperial) and
converted once, here, to SI:

- **States** (:data:`STATES`, in order): ``theta`` pitch attitude [rad], ``phi`` roll attitude
  [rad], ``p`` roll rate, ``q`` pitch rate, ``r`` yaw rate [rad/s] (the book's xi), ``vx``,
  ``vy``, ``vz`` body-axis velocities [m/s] (x forward, y right, z down). All are perturbations
  from the hover trim.
- **Inputs** (:data:`INPUTS`): main-rotor collective, longitudinal cyclic, lateral cyclic,
  tail-rotor collective, blade-pitch perturbations; the book states no unit and radians are
  *presumed* (see docs/hover.md, "Units").
- **Outputs** (:data:`OUTPUTS`, the book's C): ``h_dot`` heave (climb) velocity [m/s, up],
  ``theta``, ``phi`` [rad], ``psi_dot`` heading rate, ``p``, ``q`` [rad/s].

Unit conversion: the book's velocities are in ft/s. With ``x_SI = T x_book``,
``T = diag(1, 1, 1, 1, 1, k, k, k)``, ``k = 0.3048`` m/ft, the SI model is
``A = T A_book T^-1``, ``B = T B_book``, ``C = T_y C_book T^-1`` (``T_y`` scales the ``h_dot``
output by ``k``): the velocity rows are multiplied by ``k``, the velocity columns divided by it.
A similarity transform, so the eigenvalues are the book's.

Functions:

- :func:`zoh` ``(a, b, ts) -> (ad, bd)``: exact zero-order-hold discretisation of
  ``dx/dt = a x + b u`` (``scipy.linalg.expm`` of the augmented matrix ``[[a, b], [0, 0]] ts``).
- :func:`with_actuator_lag` ``(a, b, tau) -> (a_lag, b_lag)``: a first-order lag
  ``d delta/dt = (u - delta) / tau`` on each input with ``tau > 0``; the lag states (the actual
  blade pitch of those inputs) are appended to the state in input order; inputs with ``tau = 0``
  act directly. The input of the result is the actuator *command*.
- :func:`discretise` ``(ts, actuator_tau=None) -> (ad, bd)``: the two above on the Lynx model.
- :func:`sas_gain` ``(...) -> K (4, 8)``: the stability augmentation law
  ``command = pilot + K x`` (rate and attitude feedback on the cyclics, optional yaw damper).
- :class:`LynxHover`: the model behind the project's :class:`~pipeline.plants.base.Plant`
  protocol (RK4 ``step``, as every plant).

The module arrays are read-only. Errors: :class:`~pipeline.plants.base.PlantError` for bad
arguments (a non-positive ``ts``, a negative ``tau``, wrong shapes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import scipy.linalg

from pipeline.plants.base import PlantError, Signal, rk4_step

__all__ = [
    "FT",
    "STATES",
    "INPUTS",
    "OUTPUTS",
    "STATE_NAMES",
    "INPUT_NAMES",
    "LYNX_A",
    "LYNX_B",
    "LYNX_C",
    "GRAVITY_COLUMNS",
    "zoh",
    "with_actuator_lag",
    "discretise",
    "sas_gain",
    "LynxHover",
]

#: metres per foot (exact, by definition of the international foot)
FT = 0.3048

STATES: tuple[Signal, ...] = (
    Signal("theta", "rad"),
    Signal("phi", "rad"),
    Signal("p", "rad/s"),
    Signal("q", "rad/s"),
    Signal("r", "rad/s"),
    Signal("vx", "m/s"),
    Signal("vy", "m/s"),
    Signal("vz", "m/s"),
)
#: unit: the book gives none; radians are presumed (docs/hover.md, "Units")
INPUTS: tuple[Signal, ...] = (
    Signal("collective", "rad"),
    Signal("lon_cyclic", "rad"),
    Signal("lat_cyclic", "rad"),
    Signal("tail_collective", "rad"),
)
OUTPUTS: tuple[Signal, ...] = (
    Signal("h_dot", "m/s"),
    Signal("theta", "rad"),
    Signal("phi", "rad"),
    Signal("psi_dot", "rad/s"),
    Signal("p", "rad/s"),
    Signal("q", "rad/s"),
)
STATE_NAMES: tuple[str, ...] = tuple(s.name for s in STATES)
INPUT_NAMES: tuple[str, ...] = tuple(s.name for s in INPUTS)

# --- the book's model (Skogestad & Postlethwaite 2005, helicopter case study), imperial --------
# States theta, phi [rad], p, q, xi [rad/s], vx, vy, vz [ft/s]; inputs: collective, longitudinal
# cyclic, lateral cyclic, tail-rotor collective; outputs: H_dot [ft/s], theta, phi, psi_dot, p, q.
_A_BOOK = np.array([
    # theta        phi           p             q             xi            vx            vy            vz
    [0.0,          0.0,          0.0,          0.99857378,   0.05338427,   0.0,          0.0,          0.0],
    [0.0,          0.0,          1.0,          -0.00318222,  0.05952466,   0.0,          0.0,          0.0],
    [0.0,          0.0,          -11.57049561, -2.54463768,  -0.06360263,  0.10678053,   -0.09491867,  0.00710757],
    [0.0,          0.0,          0.43935657,   -1.99818230,  0.0,          0.01665188,   0.01846205,   -0.00118747],
    [0.0,          0.0,          -2.04089546,  -0.45899916,  -0.73502779,  0.01925576,   -0.00459562,  0.00212036],
    [-32.10360718, 0.0,          -0.50335503,  2.29785919,   0.0,          -0.02121581,  -0.02116792,  0.01581159],
    [0.10216117,   32.05783081,  -2.34721756,  -0.50361156,  0.83494759,   0.02122657,   -0.03787974,  0.00035400],
    [-1.91097260,  1.71382904,   -0.00400543,  -0.05741120,  0.0,          0.01398963,   -0.00090675,  -0.29051352],
])
_B_BOOK = np.array([
    # collective   lon. cyclic   lat. cyclic   tail rotor
    [0.0,          0.0,          0.0,          0.0],
    [0.0,          0.0,          0.0,          0.0],
    [0.12433505,   0.08278584,   -2.75247765,  -0.01788877],
    [-0.03635892,  0.47509527,   0.01429074,   0.0],
    [0.30449152,   0.01495802,   -0.49651837,  -0.20674193],
    [0.28773546,   -0.54450607,  -0.01637936,  0.0],
    [-0.01907349,  0.01636744,   -0.54453611,  0.23484230],
    [-4.82063293,  -0.00038147,  0.0,          0.0],
])
_C_BOOK = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0595, 0.05329, -0.9968],   # H_dot [ft/s]
    [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],              # theta
    [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],              # phi
    [0.0, 0.0, 0.0, -0.05348, 1.0, 0.0, 0.0, 0.0],         # psi_dot
    [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],              # p
    [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0],              # q
])

# --- SI: x_SI = T x_book (velocities ft/s -> m/s), y_SI = T_y y_book (H_dot ft/s -> m/s) ---------
_T = np.diag([1.0, 1.0, 1.0, 1.0, 1.0, FT, FT, FT])
_T_INV = np.diag([1.0, 1.0, 1.0, 1.0, 1.0, 1.0 / FT, 1.0 / FT, 1.0 / FT])
_T_Y = np.diag([FT, 1.0, 1.0, 1.0, 1.0, 1.0])


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a


#: A (8, 8) [1/s and the SI units of STATES], B (8, 4) [state units/s per input unit], C (6, 8)
LYNX_A = _frozen(_T @ _A_BOOK @ _T_INV)
LYNX_B = _frozen(_T @ _B_BOOK)
LYNX_C = _frozen(_T_Y @ _C_BOOK @ _T_INV)

#: the columns (theta, phi) of the velocity rows (vx, vy, vz) of LYNX_A are the linearised
#: components of gravity in body axes [m/s^2 per rad]; what remains of dv/dt is the specific force
#: an accelerometer at the centre of gravity measures (hover: no trim-velocity cross terms)
GRAVITY_COLUMNS = (0, 1)

_VEL = slice(5, 8)
_N, _M = len(STATES), len(INPUTS)
_INPUT_AXIS = {"collective": 0, "lon_cyclic": 1, "lat_cyclic": 2, "tail_collective": 3}


def _check_ts(ts: float, where: str) -> float:
    try:
        ts = float(ts)
    except (TypeError, ValueError):
        raise PlantError(f"{where}: ts: expected a number of seconds, got {ts!r}") from None
    if not (math.isfinite(ts) and ts > 0):
        raise PlantError(f"{where}: ts: expected a finite number of seconds > 0, got {ts!r}")
    return ts


def _check_system(a: np.ndarray, b: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise PlantError(f"{where}: a: expected a square matrix (n, n), got shape {a.shape}")
    if b.ndim != 2 or b.shape[0] != a.shape[0]:
        raise PlantError(f"{where}: b: expected shape ({a.shape[0]}, m), got {b.shape}")
    return a, b


def zoh(a: np.ndarray, b: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: ``x[k+1] = ad x[k] + bd u[k]`` with ``u`` held on
    ``[k ts, (k+1) ts)``; ``ad = e^(a ts)``, ``bd = int_0^ts e^(a s) ds b``, both read from
    ``expm([[a, b], [0, 0]] ts)``. ``a`` (n, n), ``b`` (n, m), ``ts`` [s] > 0."""
    ts = _check_ts(ts, "zoh")
    a, b = _check_system(a, b, "zoh")
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a
    aug[:n, n:] = b
    e = scipy.linalg.expm(aug * ts)
    return e[:n, :n], e[:n, n:]


def _taus(tau: float | Sequence[float] | None, m: int, where: str) -> np.ndarray:
    if tau is None:
        return np.zeros(m)
    taus = np.atleast_1d(np.asarray(tau, dtype=float))
    if taus.size == 1:
        taus = np.full(m, float(taus[0]))
    if taus.shape != (m,):
        raise PlantError(f"{where}: actuator_tau: expected one value or {m} (one per input), got {taus.size}")
    bad = [i for i, t in enumerate(taus) if not (math.isfinite(t) and t >= 0)]
    if bad:
        raise PlantError(f"{where}: actuator_tau[{bad[0]}]: expected a finite time constant >= 0 s, "
                         f"got {taus[bad[0]]!r}")
    return taus


def with_actuator_lag(a: np.ndarray, b: np.ndarray,
                      tau: float | Sequence[float] | None) -> tuple[np.ndarray, np.ndarray]:
    """``(a, b)`` with a first-order lag ``d delta_i/dt = (u_i - delta_i) / tau_i`` on each input
    with ``tau_i > 0`` [s] (one value for all inputs, or one per input; None or 0 = no lag).

    The lag states follow the ``n`` original ones, in input order; the new input ``u`` is the
    actuator command. Returns ``(a_lag (n + l, n + l), b_lag (n + l, m))``.
    """
    a, b = _check_system(a, b, "with_actuator_lag")
    n, m = b.shape
    taus = _taus(tau, m, "with_actuator_lag")
    lagged = [i for i in range(m) if taus[i] > 0]
    n_l = len(lagged)
    a_lag = np.zeros((n + n_l, n + n_l))
    b_lag = np.zeros((n + n_l, m))
    a_lag[:n, :n] = a
    b_lag[:n, :] = b
    for j, i in enumerate(lagged):
        a_lag[:n, n + j] = b[:, i]      # the blade pitch is the lag state ...
        b_lag[:n, i] = 0.0              # ... not the command
        a_lag[n + j, n + j] = -1.0 / taus[i]
        b_lag[n + j, i] = 1.0 / taus[i]
    return a_lag, b_lag


def discretise(ts: float, actuator_tau: float | Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The open-loop Lynx model (no SAS) at ``ts`` [s] by exact ZOH, with an optional actuator
    lag ``actuator_tau`` [s] per input (:func:`with_actuator_lag`). Returns ``(ad, bd)``,
    ``(8 + l, 8 + l)`` and ``(8 + l, 4)``; ``l`` = the number of lagged inputs."""
    return zoh(*with_actuator_lag(LYNX_A, LYNX_B, actuator_tau), ts)


def sas_gain(k_p: float, k_phi: float, k_q: float, k_theta: float, k_r: float = 0.0) -> np.ndarray:
    """The stability augmentation law ``command = pilot + K x``; returns ``K`` (4, 8).

    Lateral cyclic: roll rate ``k_p`` [rad per rad/s] and roll attitude ``k_phi`` [rad/rad];
    longitudinal cyclic: pitch rate ``k_q`` and pitch attitude ``k_theta``; tail-rotor
    collective: yaw rate ``k_r`` (a yaw damper; 0 = none). Each loop opposes the motion of its own
    axis: its sign is minus that of the control derivative (``L_lat`` < 0, ``M_lon`` > 0,
    ``N_tail`` < 0 in :data:`LYNX_B`), so positive gains always stabilise. Gains must be >= 0.
    """
    gains = {"k_p": k_p, "k_phi": k_phi, "k_q": k_q, "k_theta": k_theta, "k_r": k_r}
    for name, value in gains.items():
        if not (math.isfinite(value) and value >= 0):
            raise PlantError(f"sas_gain: {name}: expected a finite gain >= 0, got {value!r}")
    k = np.zeros((_M, _N))
    lat, lon, tail = _INPUT_AXIS["lat_cyclic"], _INPUT_AXIS["lon_cyclic"], _INPUT_AXIS["tail_collective"]
    th, ph, p, q, r = (STATE_NAMES.index(s) for s in ("theta", "phi", "p", "q", "r"))
    s_lat, s_lon, s_tail = np.sign(LYNX_B[p, lat]), np.sign(LYNX_B[q, lon]), np.sign(LYNX_B[r, tail])
    k[lat, p], k[lat, ph] = -s_lat * k_p, -s_lat * k_phi
    k[lon, q], k[lon, th] = -s_lon * k_q, -s_lon * k_theta
    k[tail, r] = -s_tail * k_r
    return k


class LynxHover:
    """The open-loop Lynx hover model behind :class:`~pipeline.plants.base.Plant`.

    ``dx/dt = LYNX_A x + LYNX_B u``, ``y = LYNX_C x``; signals :data:`STATES`, :data:`INPUTS`,
    :data:`OUTPUTS` (unbounded: a linear model saturates nothing). ``step`` integrates with fixed
    RK4 substeps like every plant; :func:`discretise` is the exact ZOH of the same model.
    """

    name = "lynx_hover"
    states = STATES
    inputs = INPUTS
    outputs = OUTPUTS

    def __repr__(self) -> str:
        return "LynxHover()"

    @staticmethod
    def _arrays(x: np.ndarray, u: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        if x.ndim == 0 or x.shape[-1] != _N:
            raise PlantError(f"{where}: x: expected shape (..., {_N}), got {x.shape}")
        if u.ndim == 0 or u.shape[-1] != _M:
            raise PlantError(f"{where}: u: expected shape (..., {_M}), got {u.shape}")
        return x, u

    def derivatives(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``dx/dt`` (..., 8) for ``x`` (..., 8), ``u`` (..., 4); leading dimensions broadcast."""
        x, u = self._arrays(x, u, "LynxHover.derivatives")
        return x @ LYNX_A.T + u @ LYNX_B.T

    def output(self, x: np.ndarray) -> np.ndarray:
        """``y = C x`` (..., 6): ``h_dot`` [m/s], ``theta``, ``phi`` [rad], ``psi_dot``, ``p``, ``q`` [rad/s]."""
        x = np.asarray(x, dtype=float)
        if x.ndim == 0 or x.shape[-1] != _N:
            raise PlantError(f"LynxHover.output: x: expected shape (..., {_N}), got {x.shape}")
        return x @ LYNX_C.T

    def step(self, x: np.ndarray, u: np.ndarray, ts: float, substeps: int = 10) -> np.ndarray:
        """State after ``ts`` s with ``u`` held: ``substeps`` RK4 steps (no stops: none exist)."""
        ts = _check_ts(ts, "LynxHover.step")
        if int(substeps) < 1:
            raise PlantError(f"LynxHover.step: substeps: expected an integer >= 1, got {substeps!r}")
        x, u = self._arrays(x, u, "LynxHover.step")
        dt = ts / int(substeps)
        for _ in range(int(substeps)):
            x = rk4_step(self.derivatives, x, u, dt)
        return x

    def initial_state(self) -> np.ndarray:
        """The hover trim: every perturbation zero, shape (8,)."""
        return np.zeros(_N)

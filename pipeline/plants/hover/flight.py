"""Flight tests of the simulated Lynx in hover: the seed protocol's experiments and their simulation.

Contract
--------
The experiments (:data:`DESIGNS`, name -> :class:`Design`) follow Suresh et al., "Neural networks
based identification of helicopter dynamics using flight data" (seed paper 001, section 3.1):
from trim, +-5 % steps of the longitudinal cyclic (``lon_step_p5``, ``lon_step_m5``) and of the
lateral cyclic (``lat_step_p5``, ``lat_step_m5``) for training (role ``train``), 5 % doublets
of each (``lon_doublet``, ``lat_doublet``) for validation (role ``test``), and ``trim`` (no input,
role ``trim``). Not in the seed's protocol: 3 % doublets (``lon_doublet_3``, ``lat_doublet_3``,
role ``val``), validation records for a tuning run that must not look at the test doublets. Timing, in samples of ``ts`` (``k0 = round(1 s / ts)``, ``k1 = round(2 s / ts)``,
``k2 = round(3 s / ts)``): a step is applied from sample ``k0`` (1 s) and held to the end; a
doublet is +5 % on ``[k0, k1)`` (1 s to 2 s), -5 % on ``[k1, k2)`` (2 s to 3 s), then trim again.

:func:`simulate` ``(design_name, params, seed) -> FlightRecord`` flies one experiment on the Lynx
hover model (:mod:`pipeline.plants.hover.model`) with the :class:`HoverParams` (actuator lag,
stability augmentation, turbulence, sensor noise) and records it like the seed's flight data
recorder: ``params.samples`` samples (6 s at 26 Hz = 156), sample ``k`` at ``t = k ts``. The
pilot's controls are held over each sample (zero-order hold); the simulation is the exact ZOH of
the linear closed loop, so it has no integration error. Deterministic given ``seed``
(``numpy.random.default_rng(seed)``: first the gusts' (N, 3) standard normals, then the sensors'
(N, 10), whatever the intensities, so one seed gives the same draws for every parameter set).

Recorded channels (:data:`CHANNELS`, SI, perturbations from trim, body axes x forward, y right,
z down): ``p``, ``q``, ``r`` [rad/s]; ``theta``, ``phi`` [rad]; ``ax``, ``ay``, ``az`` [m/s^2],
the specific force at the centre of gravity (the model's ``dv/dt`` less its linearised gravity
terms, i.e. the aerodynamic and rotor force per unit mass; :data:`~pipeline.plants.hover.model.GRAVITY_COLUMNS`);
``u_fwd`` [m/s], the forward (body x) velocity relative to the ground; ``h`` [m], the altitude
change, the integral of the book's heave-velocity output ``h_dot``. Sideslip is *not* recorded: at
hover the trim airspeed is zero, so ``beta = atan(v / u)`` is undefined (and air-data vanes are
useless in the rotor downwash). Controls (:data:`CONTROLS`): the pilot's positions ``d_beta``
(longitudinal cyclic), ``d_alpha`` (lateral cyclic), ``d_delta`` (collective), ``d_pedal``
(tail-rotor collective), each in % of its travel (``*_pct``) and in rad (``*_rad``), noise-free;
the SAS acts in series, so the blade pitch is the pilot's plus the SAS's.

Errors: :class:`~pipeline.errors.ConfigError` for bad parameters (:class:`HoverParams`),
:class:`~pipeline.plants.base.PlantError` for bad arguments (an unknown design, a bad seed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from pipeline.errors import ConfigError
from pipeline.plants.base import PlantError, Signal, check_positive
from pipeline.plants.hover.model import (
    GRAVITY_COLUMNS,
    INPUT_NAMES,
    LYNX_A,
    LYNX_B,
    LYNX_C,
    STATE_NAMES,
    sas_gain,
    with_actuator_lag,
    zoh,
)

__all__ = [
    "HoverParams",
    "Design",
    "DESIGNS",
    "ROLES",
    "CHANNELS",
    "CONTROLS",
    "Control",
    "FlightRecord",
    "HoverSystem",
    "flight_system",
    "simulate",
]

ROLES = ("trim", "train", "val", "test")


@dataclass(frozen=True)
class HoverParams:
    """Parameters of the simulated flight tests (defaults and their reasons: docs/hover.md).

    Loaded strictly with :func:`pipeline.plants.base.load_params`, written with
    :func:`~pipeline.plants.base.dump_params`. Control units are the model's input unit
    ("rad", presumed; docs/hover.md, "Units").
    """

    # -- recorder ------------------------------------------------------------------------------
    #: sampling period [s] (seed paper section 3.1: 26 Hz)
    ts: float = 1.0 / 26.0
    #: record length [s] (seed paper section 3.1: 6 s); must be a whole number of samples
    duration: float = 6.0
    # -- controls --------------------------------------------------------------------------------
    #: full travel of each cyclic that 100 % means [rad]. GUESS: sized so that a 5 % step gives
    #: 3-6 deg of attitude in 6 s (docs/hover.md); no published Lynx travel is used
    cyclic_travel: float = 12.0
    #: full travel of the collective [rad]. GUESS (only converts % to rad; no experiment moves it)
    collective_travel: float = 12.0
    #: full travel of the pedals (tail-rotor collective) [rad]. GUESS (as collective_travel)
    pedal_travel: float = 12.0
    #: first-order lag of every blade-pitch actuator [s]; 0 = none. GUESS (servo bandwidth ~ 3 Hz)
    actuator_tau: float = 0.05
    # -- stability augmentation (in series with the pilot; model.sas_gain) ------------------------
    #: SAS engaged. The bare model has an unstable hover oscillation (+0.234 +- 0.551j 1/s)
    sas: bool = True
    #: roll-rate gain on the lateral cyclic [rad per rad/s]. GUESS (the bare roll damping, -11.6 1/s, is ample)
    sas_kp: float = 0.3
    #: roll-attitude gain on the lateral cyclic [rad/rad]. GUESS (closed-loop eigenvalues: docs/hover.md)
    sas_kphi: float = 5.0
    #: pitch-rate gain on the longitudinal cyclic [rad per rad/s]. GUESS (pitch mode damping ratio ~0.6)
    sas_kq: float = 2.0
    #: pitch-attitude gain on the longitudinal cyclic [rad/rad]. GUESS (pitch mode ~2.3 rad/s)
    sas_ktheta: float = 12.0
    #: yaw-rate gain on the tail-rotor collective [rad per rad/s]; 0 = no yaw damper. GUESS
    sas_kr: float = 1.0
    # -- turbulence: first-order Gauss-Markov wind, entering through the velocity derivatives --------
    #: gust std along body x [m/s]: calm air, as the seed's flight test ("calm wind conditions",
    #: seed 001 section 3.1); docs/hover.md gives the fit the true model itself reaches at other levels
    gust_std_u: float = 0.1
    #: gust std along body y [m/s] (calm air)
    gust_std_v: float = 0.1
    #: gust std along body z [m/s] (calm air)
    gust_std_w: float = 0.05
    #: gust correlation time [s]. GUESS (at hover no airspeed turns a length scale into a time)
    gust_tau: float = 2.0
    # -- sensor noise (white, Gaussian, std per recorded channel) --------------------------------
    #: rate gyros [rad/s]. GUESS (flight-test grade, ~0.17 deg/s)
    noise_p: float = 0.003
    noise_q: float = 0.003
    noise_r: float = 0.003
    #: attitudes [rad]. GUESS (vertical gyro, ~0.11 deg)
    noise_theta: float = 0.002
    noise_phi: float = 0.002
    #: accelerometers [m/s^2]. GUESS (~5 mg)
    noise_ax: float = 0.05
    noise_ay: float = 0.05
    noise_az: float = 0.05
    #: forward ground speed [m/s]. GUESS (Doppler / GNSS velocity)
    noise_u_fwd: float = 0.1
    #: barometric altitude [m]. GUESS
    noise_h: float = 0.5

    def __post_init__(self) -> None:
        w = type(self).__name__
        check_positive(w, ts=self.ts, duration=self.duration, cyclic_travel=self.cyclic_travel,
                       collective_travel=self.collective_travel, pedal_travel=self.pedal_travel,
                       gust_tau=self.gust_tau)
        n = round(self.duration / self.ts)
        if n < 2 or abs(n * self.ts - self.duration) > 1e-9 * max(1.0, self.duration):
            raise ConfigError(f"{w}.duration: expected a whole number (>= 2) of samples of ts = {self.ts!r} s, "
                              f"got {self.duration!r} s = {self.duration / self.ts!r} samples")
        if n > 10_000_000:
            raise ConfigError(f"{w}.duration: expected at most 1e7 samples, got {n}")
        names = ["actuator_tau", "sas_kp", "sas_kphi", "sas_kq", "sas_ktheta", "sas_kr",
                 "gust_std_u", "gust_std_v", "gust_std_w", *(f"noise_{c.name}" for c in CHANNELS)]
        for name in names:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"{w}.{name}: expected a finite number >= 0, got {value!r}")

    @property
    def samples(self) -> int:
        """Samples per record, ``duration / ts`` (156 by default)."""
        return round(self.duration / self.ts)

    @property
    def travel(self) -> np.ndarray:
        """Full travel per model input (collective, lon. cyclic, lat. cyclic, tail rotor) [rad], (4,)."""
        return np.array([self.collective_travel, self.cyclic_travel, self.cyclic_travel, self.pedal_travel])

    @property
    def noise_std(self) -> np.ndarray:
        """Sensor noise std per recorded channel, in :data:`CHANNELS` order, (10,)."""
        return np.array([getattr(self, f"noise_{c.name}") for c in CHANNELS])

    @property
    def gust_std(self) -> np.ndarray:
        """Gust std along body x, y, z [m/s], (3,)."""
        return np.array([self.gust_std_u, self.gust_std_v, self.gust_std_w])


#: the recorded channels, in recorder order (SI units; see the module docstring)
CHANNELS: tuple[Signal, ...] = (
    Signal("p", "rad/s"),
    Signal("q", "rad/s"),
    Signal("r", "rad/s"),
    Signal("theta", "rad"),
    Signal("phi", "rad"),
    Signal("ax", "m/s^2"),
    Signal("ay", "m/s^2"),
    Signal("az", "m/s^2"),
    Signal("u_fwd", "m/s"),
    Signal("h", "m"),
)


@dataclass(frozen=True)
class Control:
    """One recorded control: the seed's name (``d_beta``...), the model input it moves, a label."""

    name: str
    input: str
    label: str


#: the recorded controls, in the seed's order (D_beta, D_alpha, D_delta, pedal)
CONTROLS: tuple[Control, ...] = (
    Control("d_beta", "lon_cyclic", "longitudinal cyclic"),
    Control("d_alpha", "lat_cyclic", "lateral cyclic"),
    Control("d_delta", "collective", "collective"),
    Control("d_pedal", "tail_collective", "pedal (tail-rotor collective)"),
)


@dataclass(frozen=True)
class Design:
    """One experiment: a pilot input schedule on one control (or none, ``trim``).

    ``kind``: ``trim`` (no input), ``step`` (``amplitude_pct`` from ``start_s`` to the end) or
    ``doublet`` (``+amplitude_pct`` for ``pulse_s``, then ``-amplitude_pct`` for ``pulse_s``,
    from ``start_s``; then trim). Switching instants are rounded to the sample grid.
    """

    name: str
    role: Literal["trim", "train", "val", "test"]
    kind: Literal["trim", "step", "doublet"]
    control: str | None = None
    amplitude_pct: float = 0.0
    start_s: float = 1.0
    pulse_s: float = 1.0
    description: str = ""

    def __post_init__(self) -> None:
        w = f"Design {self.name!r}"
        if self.role not in ROLES:
            raise ConfigError(f"{w}.role: expected one of {list(ROLES)}, got {self.role!r}")
        if self.kind not in ("trim", "step", "doublet"):
            raise ConfigError(f"{w}.kind: expected one of ['trim', 'step', 'doublet'], got {self.kind!r}")
        names = [c.name for c in CONTROLS]
        if self.kind != "trim" and self.control not in names:
            raise ConfigError(f"{w}.control: expected one of {names}, got {self.control!r}")
        if not (math.isfinite(self.amplitude_pct) and abs(self.amplitude_pct) <= 100.0):
            raise ConfigError(f"{w}.amplitude_pct: expected a value in [-100, 100], got {self.amplitude_pct!r}")
        check_positive(w, pulse_s=self.pulse_s)
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise ConfigError(f"{w}.start_s: expected a finite time >= 0 s, got {self.start_s!r}")

    def schedule(self, ts: float, n: int) -> np.ndarray:
        """The pilot's controls (n, 4) in % of travel, columns in model input order."""
        u = np.zeros((n, len(INPUT_NAMES)))
        if self.kind == "trim" or self.control is None:
            return u
        col = INPUT_NAMES.index(next(c.input for c in CONTROLS if c.name == self.control))
        k0 = round(self.start_s / ts)
        if self.kind == "step":
            u[k0:, col] = self.amplitude_pct
        else:
            k1 = round((self.start_s + self.pulse_s) / ts)
            k2 = round((self.start_s + 2.0 * self.pulse_s) / ts)
            u[k0:k1, col] = self.amplitude_pct
            u[k1:k2, col] = -self.amplitude_pct
        return u


def _designs() -> dict[str, Design]:
    out = {"trim": Design("trim", "trim", "trim", description="no input: the trimmed hover")}
    for axis, control in (("lon", "d_beta"), ("lat", "d_alpha")):
        label = next(c.label for c in CONTROLS if c.name == control)
        for sign, tag in ((5.0, "p5"), (-5.0, "m5")):
            out[f"{axis}_step_{tag}"] = Design(
                f"{axis}_step_{tag}", "train", "step", control, sign,
                description=f"{sign:+.0f} % {label} step at 1 s, held to the end")
        out[f"{axis}_doublet"] = Design(
            f"{axis}_doublet", "test", "doublet", control, 5.0,
            description=f"5 % {label} doublet: +5 % from 1 s to 2 s, -5 % from 2 s to 3 s, then trim")
        out[f"{axis}_doublet_3"] = Design(
            f"{axis}_doublet_3", "val", "doublet", control, 3.0,
            description=f"3 % {label} doublet (not in the seed's protocol: a validation record for tuning), "
                        f"+3 % from 1 s to 2 s, -3 % from 2 s to 3 s, then trim")
    return out


#: the seed protocol's experiments, name -> design
DESIGNS: dict[str, Design] = _designs()


@dataclass(eq=False)
class HoverSystem:
    """The flight simulator's linear closed loop at ``ts`` (see :func:`flight_system`).

    State ``z`` (:attr:`state_names`): the 8 model states, the actuator lag states (one per input
    when ``actuator_tau > 0``: the actual blade pitch), and ``h`` [m] last. Input ``w``: the
    pilot's 4 controls [rad] then the wind along body x, y, z [m/s]. ``dz/dt = a z + b w``,
    ``z[k+1] = ad z[k] + bd w[k]`` (exact ZOH); specific force ``(ax, ay, az) = c_acc z + d_acc w``.
    """

    ts: float
    a: np.ndarray
    b: np.ndarray
    ad: np.ndarray
    bd: np.ndarray
    c_acc: np.ndarray
    d_acc: np.ndarray
    state_names: tuple[str, ...]

    def spectral_radius(self) -> float:
        """max |eigenvalue| of ``ad`` without ``h`` (a pure integrator, eigenvalue 1, that feeds
        nothing back): below 1 means the motion is stable."""
        return float(np.max(np.abs(np.linalg.eigvals(self.ad[:-1, :-1]))))


def flight_system(params: HoverParams) -> HoverSystem:
    """The closed loop of ``params``: Lynx model, actuator lag, SAS in series, wind, altitude.

    The wind ``g`` enters through the velocity derivatives (the rotor and fuselage feel the air
    velocity ``v - g``): ``dx/dt = A x + B delta - A[:, v] g``. With the SAS the actuator command
    is ``pilot + K x`` (:func:`~pipeline.plants.hover.model.sas_gain`). ``dh/dt`` is the book's
    ``h_dot`` output (ground-relative).
    """
    if not isinstance(params, HoverParams):
        raise PlantError(f"flight_system: expected HoverParams, got {type(params).__name__}")
    a_lag, b_lag = with_actuator_lag(LYNX_A, LYNX_B, params.actuator_tau)
    n, m = LYNX_A.shape[0], LYNX_B.shape[1]
    nl = a_lag.shape[0] - n
    k = sas_gain(params.sas_kp, params.sas_kphi, params.sas_kq, params.sas_ktheta, params.sas_kr) \
        if params.sas else np.zeros((m, n))
    nz = n + nl + 1
    a = np.zeros((nz, nz))
    b = np.zeros((nz, m + 3))
    a[:n + nl, :n + nl] = a_lag
    a[:n + nl, :n] += b_lag @ k                      # command = pilot + K x
    b[:n + nl, :m] = b_lag
    b[:n, m:] = -LYNX_A[:, 5:8]                      # wind: air velocity = v - g
    a[-1, :n] = LYNX_C[0]                            # dh/dt = h_dot
    ad, bd = zoh(a, b, params.ts)
    c_acc = a[5:8].copy()
    c_acc[:, list(GRAVITY_COLUMNS)] = 0.0            # specific force = dv/dt - gravity terms
    d_acc = b[5:8].copy()
    lag_names = tuple(f"delta_{INPUT_NAMES[i]}" for i in range(m) if params.actuator_tau > 0)
    return HoverSystem(params.ts, a, b, ad, bd, c_acc, d_acc, (*STATE_NAMES, *lag_names, "h"))


@dataclass(eq=False)
class FlightRecord:
    """One recorded flight test (what the flight data recorder holds, plus the truth in simulation).

    ``t`` (N,) [s] = ``k ts``; ``controls``: ``<control>_pct`` [% of travel] and ``<control>_rad``
    [rad] for each of :data:`CONTROLS`, (N,) each; ``channels``: each of :data:`CHANNELS` (N,),
    sensor noise included; ``truth``: the same channels without sensor noise (None when read
    from a file); ``states``: the true model states (N, 8) in SI (None when read from a file).
    """

    name: str
    role: str
    t: np.ndarray
    controls: dict[str, np.ndarray]
    channels: dict[str, np.ndarray]
    ts: float
    seed: int
    params: HoverParams
    truth: dict[str, np.ndarray] | None = None
    states: np.ndarray | None = field(default=None, repr=False)

    @property
    def samples(self) -> int:
        return len(self.t)


def _check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise PlantError(f"simulate: seed: expected an integer >= 0, got {seed!r}")
    return int(seed)


def _gusts(params: HoverParams, e: np.ndarray) -> np.ndarray:
    """First-order Gauss-Markov wind (N, 3) [m/s], stationary from the first sample, exact at ts:
    ``g[k+1] = a g[k] + std sqrt(1 - a^2) e[k+1]``, ``a = exp(-ts / gust_tau)``."""
    decay = math.exp(-params.ts / params.gust_tau)
    drive = math.sqrt(1.0 - decay * decay)
    std = params.gust_std
    g = np.empty_like(e)
    g[0] = std * e[0]
    for k in range(1, len(e)):
        g[k] = decay * g[k - 1] + drive * std * e[k]
    return g


def simulate(design_name: str, params: HoverParams | None = None, seed: int = 0) -> FlightRecord:
    """Fly the experiment ``design_name`` (a key of :data:`DESIGNS`) with ``params`` (default
    :class:`HoverParams`) and ``seed``; returns its :class:`FlightRecord` (module docstring)."""
    if design_name not in DESIGNS:
        raise PlantError(f"simulate: design {design_name!r}: unknown; expected one of {sorted(DESIGNS)}")
    params = HoverParams() if params is None else params
    seed = _check_seed(seed)
    design = DESIGNS[design_name]
    system = flight_system(params)
    n, ts = params.samples, params.ts
    pct = design.schedule(ts, n)                                     # (N, 4) [%]
    u = pct / 100.0 * params.travel                                  # (N, 4) [rad]
    rng = np.random.default_rng(seed)
    e_gust = rng.standard_normal((n, 3))
    e_sensor = rng.standard_normal((n, len(CHANNELS)))
    w = np.hstack([u, _gusts(params, e_gust)])                       # (N, 7)
    z = np.zeros((n, system.ad.shape[0]))                            # trim
    for k in range(n - 1):
        z[k + 1] = system.ad @ z[k] + system.bd @ w[k]
    x = z[:, :8]
    acc = z @ system.c_acc.T + w @ system.d_acc.T                    # (N, 3) [m/s^2]
    idx = {name: i for i, name in enumerate(STATE_NAMES)}
    truth = {
        "p": x[:, idx["p"]], "q": x[:, idx["q"]], "r": x[:, idx["r"]],
        "theta": x[:, idx["theta"]], "phi": x[:, idx["phi"]],
        "ax": acc[:, 0], "ay": acc[:, 1], "az": acc[:, 2],
        "u_fwd": x[:, idx["vx"]], "h": z[:, -1],
    }
    truth = {c.name: np.ascontiguousarray(truth[c.name]) for c in CHANNELS}
    noise = e_sensor * params.noise_std
    channels = {c.name: truth[c.name] + noise[:, i] for i, c in enumerate(CHANNELS)}
    controls: dict[str, np.ndarray] = {}
    for c in CONTROLS:
        col = INPUT_NAMES.index(c.input)
        controls[f"{c.name}_pct"] = np.ascontiguousarray(pct[:, col])
        controls[f"{c.name}_rad"] = np.ascontiguousarray(u[:, col])
    t = np.arange(n) * ts
    return FlightRecord(design.name, design.role, t, controls, channels, ts, seed, params, truth, x.copy())

"""The ``design`` section of params.yaml: :class:`DesignParams`, the controllers designed from a model.

Contract: the fields are the section's keys (:func:`pipeline.config.load_section`); the defaults
equal params.yaml's (tests/test_config.py). Values are checked on construction: a bad value is a
:class:`~pipeline.errors.ConfigError` naming ``design.<key>``, the expected and the actual value.
Weights and noise levels are per state (``omega_m, psi, dpsi, omega_t, dphi, phi``), per output
(``psi, phi``) or per input (``u_m, u_t``) of the CE 150 model, in that order (docs/control.md).
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

from pipeline.errors import ConfigError

__all__ = ["DesignParams", "LoopParams", "PolynomialParams", "LQIParams", "EKFParams", "MPCParams", "BlackBoxWeights",
           "EvaluateParams", "EvaluateSizes"]

NX, NU, NY = 6, 2, 2


def _need(ok: bool, key: str, expected: str, got: object) -> None:
    if not ok:
        raise ConfigError(f"design.{key}: expected {expected}, got {got!r}")


def _vector(values: tuple[float, ...], n: int, key: str, *, low: float = 0.0, positive: bool = False) -> None:
    _need(len(values) == n, key, f"{n} numbers", list(values))
    for i, v in enumerate(values):
        ok = math.isfinite(v) and (v > low if positive else v >= low) and v <= 1e9
        _need(ok, f"{key}[{i}]", f"a finite number {'>' if positive else '>='} {low:g} and <= 1e9", v)


@dataclasses.dataclass(frozen=True)
class LoopParams:
    """One polynomial loop's closed-loop poles: a dominant pair and the rest at ``extra``; and its
    reference-rate feedforward."""

    omega_n: float       # rad/s, the dominant pair's natural frequency
    zeta: float          # its damping
    extra: float         # z-plane position of the other poles, in [0, 1)
    #: added to the loop's input: rate_ff * (r(k) - r(k-1)) / Ts [input unit per output unit/s];
    #: 0: none (the seed's law; docs/control.md)
    rate_ff: float = 0.0

    def check(self, key: str) -> None:
        _need(math.isfinite(self.omega_n) and 0 < self.omega_n <= 60, f"{key}.omega_n", "a number in (0, 60] rad/s",
              self.omega_n)
        _need(math.isfinite(self.zeta) and 0 < self.zeta <= 10, f"{key}.zeta", "a number in (0, 10]", self.zeta)
        _need(math.isfinite(self.extra) and 0 <= self.extra < 1, f"{key}.extra", "a number in [0, 1)", self.extra)
        _need(math.isfinite(self.rate_ff) and abs(self.rate_ff) <= 10, f"{key}.rate_ff", "a number in [-10, 10]",
              self.rate_ff)


@dataclasses.dataclass(frozen=True)
class PolynomialParams:
    psi: LoopParams = LoopParams(5.0, 0.9, 0.7)   # elevation loop: psi by u_m
    phi: LoopParams = LoopParams(1.0, 0.9, 0.7)   # azimuth loop: phi by u_t
    cancel_tol: float = 0.05                      # pole-zero pairs closer than this cancel (minreal)
    #: where eq. 13's feedforward u_ff is evaluated: reference (the elevation reference; chosen on
    #: validation references, docs/control.md) | measured (the measured elevation, as the seed)
    feedforward_at: str = "reference"


@dataclasses.dataclass(frozen=True)
class LQIParams:
    q: tuple[float, ...] = (0.1, 30.0, 1.0, 0.1, 1.0, 30.0, 200.0, 200.0)  # 6 states, then 2 error integrals
    r: tuple[float, ...] = (1.0, 1.0)


@dataclasses.dataclass(frozen=True)
class EKFParams:
    q_std: tuple[float, ...] = (0.02, 0.001, 0.04, 0.02, 0.04, 0.001)  # as reconstruct.q_std
    r_std: tuple[float, ...] = (0.000886, 0.000886)                     # as reconstruct.r_std_rig
    p0_std: tuple[float, ...] = (0.3, 0.02, 0.1, 0.3, 0.1, 0.02)


@dataclasses.dataclass(frozen=True)
class MPCParams:
    horizon: int = 10                        # n_p (seed 000: 10)
    q: tuple[float, ...] = (100.0, 100.0)    # output error weights psi, phi (Q_MPC)
    r: tuple[float, ...] = (1.0, 1.0)        # input weights on u - u_ff(psi_ref) (R_MPC)
    r_du: tuple[float, ...] = (1.0, 1.0)     # input-increment weights
    #: DDP iterations per sample; 1: the real-time iteration (one Gauss-Newton step from the shifted
    #: previous solution; docs/control.md, MPC) that the deployed float32 C reproduces to 1e-4
    max_iter: int = 1
    terminal: str = "riccati"                # riccati: the infinite-horizon cost-to-go as terminal cost | none
    #: offset-free tracking [1/s] per output: the MPC follows ref + ki * (the error's integral), input j's
    #: integral held while it is at a bound (docs/control.md, MPC); 0: none (the seed's MPC)
    ki: tuple[float, ...] = (0.5, 0.0)
    backend: str = "auto"                    # auto: C where the model has a C form (nnss), else NumPy | c | numpy


@dataclasses.dataclass(frozen=True)
class BlackBoxWeights:
    """``design.black_box``: the trained model's own polynomial, LQI and MPC sections (its designs need
    other poles and gentler weights than the gray box's: docs/control.md); a key not given takes the
    section's default below, not ``design.polynomial``'s, ``design.lqi``'s or ``design.mpc``'s."""

    #: the elevation's poles (6.5 rad/s, 0.7) and its reference-rate feedforward (-0.03 MU per rad/s), chosen
    #: together on the virtual rig with validation references (seeds 1-4, default and perturbed truth)
    polynomial: PolynomialParams = PolynomialParams(psi=LoopParams(6.5, 0.7, 0.7, rate_ff=-0.03))

    lqi: LQIParams = LQIParams(q=(0.1, 30.0, 1.0, 0.1, 5.0, 30.0, 500.0, 50.0), r=(5.0, 5.0))
    #: the Newton pass converges in 3-4 iterations; phi's weight 5 (was 20) keeps the perturbed truth on a
    #: fast azimuth ramp (validation seed 2), ki 0.25 its offset-free integral (docs/control.md)
    mpc: MPCParams = MPCParams(q=(20.0, 5.0), max_iter=20, ki=(0.25, 0.0))


def _check_polynomial(pp: PolynomialParams, key: str) -> None:
    pp.psi.check(f"{key}.psi")
    pp.phi.check(f"{key}.phi")
    _need(math.isfinite(pp.cancel_tol) and 0 <= pp.cancel_tol < 0.5, f"{key}.cancel_tol", "a number in [0, 0.5)",
          pp.cancel_tol)
    _need(pp.feedforward_at in ("reference", "measured"), f"{key}.feedforward_at", "reference or measured",
          pp.feedforward_at)


def _check_lqi(lqi: LQIParams, key: str) -> None:
    _vector(lqi.q, NX + NY, f"{key}.q")
    _vector(lqi.r, NU, f"{key}.r", positive=True)


def _check_mpc(m: MPCParams, key: str) -> None:
    _need(isinstance(m.horizon, int) and 1 <= m.horizon <= 200, f"{key}.horizon", "an int in [1, 200]", m.horizon)
    _vector(m.q, NY, f"{key}.q")
    _vector(m.r, NU, f"{key}.r")
    _vector(m.r_du, NU, f"{key}.r_du")
    _vector(m.ki, NY, f"{key}.ki")
    _need(isinstance(m.max_iter, int) and 1 <= m.max_iter <= 1000, f"{key}.max_iter", "an int in [1, 1000]",
          m.max_iter)
    _need(m.terminal in ("riccati", "none"), f"{key}.terminal", "riccati or none", m.terminal)
    _need(m.backend in ("auto", "c", "numpy"), f"{key}.backend", "auto, c or numpy", m.backend)


@dataclasses.dataclass(frozen=True)
class DesignParams:
    """The ``design`` section of params.yaml."""

    SECTION: ClassVar[str] = "design"

    grid: tuple[float, ...] = (-0.5, -0.3, -0.1, 0.1, 0.3, 0.5)   # operating points: elevation psi [rad]
    zero_states: tuple[str, ...] = ("dpsi", "dphi", "phi")       # held at 0 at an operating point
    q_op: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)     # seed eq. 2's residual weights per state
    u_low: tuple[float, ...] = (-1.0, -1.0)
    u_high: tuple[float, ...] = (1.0, 1.0)
    #: the loop's input delay in samples beyond the zero-order hold, designed for (docs/control.md):
    #: the host-in-the-loop protocol's one sample (docs/protocol.md 7.8) + the gray box's identified input delay
    delay_samples: int = 3
    polynomial: PolynomialParams = PolynomialParams()
    lqi: LQIParams = LQIParams()
    ekf: EKFParams = EKFParams()
    mpc: MPCParams = MPCParams()
    black_box: BlackBoxWeights = BlackBoxWeights()
    evaluate: "EvaluateParams" = dataclasses.field(default_factory=lambda: EvaluateParams())

    def __post_init__(self) -> None:
        g = self.grid
        _need(1 <= len(g) <= 50 and all(math.isfinite(v) and -1.5 <= v <= 1.5 for v in g)
              and list(g) == sorted(set(g)), "grid", "1 to 50 ascending distinct angles in [-1.5, 1.5] rad", list(g))
        names = ("omega_m", "psi", "dpsi", "omega_t", "dphi", "phi")
        for i, s in enumerate(self.zero_states):
            _need(s in names and s != "psi", f"zero_states[{i}]", f"a state among {list(names[2:])} or omega_*", s)
        _vector(self.q_op, NX, "q_op", positive=True)
        _need(len(self.u_low) == NU and len(self.u_high) == NU, "u_low", f"{NU} lower and {NU} upper bounds",
              [list(self.u_low), list(self.u_high)])
        for i, (lo, hi) in enumerate(zip(self.u_low, self.u_high)):
            _need(math.isfinite(hi) and abs(hi) <= 1e3, f"u_high[{i}]", "a finite bound in [-1000, 1000]", hi)
            _need(math.isfinite(lo) and -1e3 <= lo < hi, f"u_low[{i}]", f"a bound in [-1000, u_high[{i}] = {hi!r})", lo)
        _need(isinstance(self.delay_samples, int) and not isinstance(self.delay_samples, bool)
              and 0 <= self.delay_samples <= 10, "delay_samples", "an integer number of samples in [0, 10]",
              self.delay_samples)
        _check_polynomial(self.polynomial, "polynomial")
        _check_lqi(self.lqi, "lqi")
        _vector(self.ekf.q_std, NX, "ekf.q_std", positive=True)
        _vector(self.ekf.r_std, NY, "ekf.r_std", positive=True)
        _vector(self.ekf.p0_std, NX, "ekf.p0_std", positive=True)
        _check_mpc(self.mpc, "mpc")
        _check_polynomial(self.black_box.polynomial, "black_box.polynomial")
        _check_lqi(self.black_box.lqi, "black_box.lqi")
        _check_mpc(self.black_box.mpc, "black_box.mpc")

    def for_source(self, source: str) -> "DesignParams":
        """The params a design from ``source`` uses: ``black_box`` takes ``design.black_box``'s
        polynomial, LQI and MPC sections; ``gray_box`` (and any other) these as they are."""
        if source != "black_box":
            return self
        bb = self.black_box
        return dataclasses.replace(self, polynomial=bb.polynomial, lqi=bb.lqi, mpc=bb.mpc)


@dataclasses.dataclass(frozen=True)
class EvaluateSizes:
    duration_s: float    # seconds of reference per controller

    def check(self, where: str) -> None:
        _need_eval(math.isfinite(self.duration_s) and 1.0 <= self.duration_s <= 3600, f"{where}.duration_s",
                   "a number of seconds in [1, 3600]", self.duration_s)


def _need_eval(ok: bool, key: str, expected: str, got: object) -> None:
    if not ok:
        raise ConfigError(f"design.evaluate.{key}: expected {expected}, got {got!r}")


@dataclasses.dataclass(frozen=True)
class EvaluateParams:
    """``design.evaluate`` in params.yaml: the closed-loop runs of the designed controllers (the
    ``evaluate`` stage; its sizes per profile)."""

    seed: int = 0                                   # the reference trajectory's and the noise's seed
    psi_range: tuple[float, float] = (-0.4, 0.4)    # elevation reference levels [rad]
    phi_range: tuple[float, float] = (-1.0, 1.0)    # azimuth reference levels [rad]
    noise_std: tuple[float, float] = (0.000886, 0.000886)   # measurement noise on psi, phi [rad]
    #: seconds the loop runs on the reference's first value before the scored trajectory (lift-off
    #: from the rig's lower stop, the filter's start); recorded, not in the figures
    settle_s: float = 10.0
    #: the first seconds of the settling: the elevation reference ramps from the rest on the lower stop
    #: (-PSI_STOP) to the reference's first value (a step from rest loses the trained model's LQI and
    #: MPC, docs/control.md); 0: the settling holds the first value from the start
    liftoff_s: float = 5.0
    #: the perturbed truth of the rig column: rig.truth's fields multiplied by these factors (the
    #: validation study's "parametric" truth: inertias +20 %, damping -20 %, main rotor -20 %, tail +20 %);
    #: empty: no perturbed column
    perturbed_scale: dict[str, float] = dataclasses.field(default_factory=lambda: {
        "I": 1.2, "I_phi": 1.2, "B_psi": 0.8, "B_phi": 0.8, "a1": 0.8, "b1": 0.8, "a2": 1.2, "b2": 1.2})
    #: controllers also run on the rig in real time (sim-rig --speed 1: late commands are deadline misses)
    realtime: tuple[str, ...] = ("mpc",)
    #: controllers also run deployed: their image uploaded to the virtual rig and run onboard (mode 4)
    deployed: tuple[str, ...] = ("polynomial", "lqi", "mpc")
    sizes: dict[str, EvaluateSizes] = dataclasses.field(default_factory=lambda: {
        "quick": EvaluateSizes(30.0), "standard": EvaluateSizes(60.0), "paper": EvaluateSizes(300.0)})

    def __post_init__(self) -> None:
        _need_eval(isinstance(self.seed, int) and 0 <= self.seed <= 2**32 - 1, "seed", f"an int in [0, {2**32 - 1}]",
                   self.seed)
        for key, (lo, hi), lim in (("psi_range", self.psi_range, 1.2), ("phi_range", self.phi_range, 2.5)):
            _need_eval(math.isfinite(lo) and math.isfinite(hi) and -lim <= lo < hi <= lim, key,
                       f"two angles low < high within [-{lim}, {lim}] rad", [lo, hi])
        _need_eval(isinstance(self.settle_s, (int, float)) and not isinstance(self.settle_s, bool)
                   and math.isfinite(self.settle_s) and 0 <= self.settle_s <= 600, "settle_s",
                   "a number of seconds in [0, 600]", self.settle_s)
        _need_eval(isinstance(self.liftoff_s, (int, float)) and not isinstance(self.liftoff_s, bool)
                   and math.isfinite(self.liftoff_s) and 0 <= self.liftoff_s <= self.settle_s, "liftoff_s",
                   f"a number of seconds in [0, settle_s = {self.settle_s}]", self.liftoff_s)
        for i, v in enumerate(self.noise_std):
            _need_eval(math.isfinite(v) and 0 <= v <= 0.1, f"noise_std[{i}]", "a std in [0, 0.1] rad", v)
        from pipeline.plants.ce150 import CE150TruthParams

        numeric = {f.name for f in dataclasses.fields(CE150TruthParams) if f.type in ("float", float)}
        for name, factor in self.perturbed_scale.items():
            _need_eval(name in numeric, f"perturbed_scale.{name}", "a float field of the truth (docs/plants.md)", name)
            _need_eval(isinstance(factor, (int, float)) and math.isfinite(factor) and 0 < factor <= 10,
                       f"perturbed_scale.{name}", "a factor in (0, 10]", factor)
        for key in ("realtime", "deployed"):  # lists of controllers
            v = getattr(self, key)
            _need_eval(isinstance(v, (list, tuple)) and all(c in ("polynomial", "lqi", "mpc") for c in v)
                       and len(set(v)) == len(v), key, "a list of distinct controllers out of polynomial, lqi, mpc", v)
            object.__setattr__(self, key, tuple(v))
        for profile, sizes in self.sizes.items():
            sizes.check(f"sizes.{profile}")

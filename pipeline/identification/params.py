"""The ``identify`` section of params.yaml: :class:`IdentifyParams`, the gray-box identification.

Contract: the fields are the section's keys (read by :func:`pipeline.config.load_section`); the
defaults equal params.yaml's (tests/test_config.py). Values are checked on construction: a value
out of range is a :class:`~pipeline.errors.ConfigError` naming ``identify.<key>``, the expected
and the actual value.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

from pipeline.errors import ConfigError

__all__ = ["IdentifyParams", "IdentifySizes", "FITTABLE", "LINEAR_SCALE", "START_STATES"]

#: The parameters of :class:`~pipeline.plants.ce150.CE150Params` that may be fitted: positive
#: ones (each is fitted as its logarithm) and :data:`LINEAR_SCALE`'s. The inertias ``I`` and ``I_phi`` are not: from the
#: angles only the torques over the inertias are identifiable, so the inertias stay at the
#: datasheet's and the torque coefficients absorb the rest.
FITTABLE = ("a1", "b1", "B_psi", "tau_g", "K_gy", "T_M", "a2", "b2", "B_phi", "K_r", "T_d", "T_T", "k_c")
#: Parameters whose datasheet value is 0 (no log): fitted as ``value / scale`` in ``[0, bound_factor]``
#: (``k_c``: the azimuth cable stiffness, none in the Humusoft model; 0.01 N·m/rad is about a
#: quarter of the gravity torque per radian).
LINEAR_SCALE = {"k_c": 0.01}
#: Where each window's start state comes from: fitted with the parameters (``estimate``: from the
#: forward EKF's state as the first guess), the forward EKF run with the model being fitted
#: (``filter``: causal, as the validation's predictor starts; biased, docs/identification.md) or
#: the ``x_*`` columns of the reconstruct stage (``smoother``: the RTS smoother with the
#: datasheet model, which has seen the window's own samples).
START_STATES = ("estimate", "filter", "smoother")


def _need(ok: bool, key: str, expected: str, got: object) -> None:
    if not ok:
        raise ConfigError(f"identify.{key}: expected {expected}, got {got!r}")


@dataclasses.dataclass(frozen=True)
class IdentifySizes:
    windows: int   # multi-step windows of the train split in the fit (a seeded subset); val likewise
    max_nfev: int  # residual evaluations per start (scipy.optimize.least_squares)

    def check(self, where: str) -> None:
        _need(self.windows >= 10, f"{where}.windows", "an int >= 10", self.windows)
        _need(self.max_nfev >= 1, f"{where}.max_nfev", "an int >= 1", self.max_nfev)


@dataclasses.dataclass(frozen=True)
class IdentifyParams:
    """The ``identify`` section of params.yaml."""

    SECTION: ClassVar[str] = "identify"

    parameters: tuple[str, ...] = FITTABLE
    horizon: int = 20            # samples of each multi-step (output-error) window: 1 s at Ts 0.05 s
    stride: int = 5              # a window start every 5 samples
    starts: int = 3              # the datasheet values and starts - 1 seeded random ones
    spread: float = 0.5          # random starts: datasheet x exp(U(-spread, spread)) per parameter
    bound_factor: float = 10.0   # each parameter within [datasheet / f, datasheet x f]
    substeps: int = 2            # RK4 steps per sample in the fit (validation uses 10; docs/identification.md)
    input_delay: int = 2         # samples from a logged input to the model's motors (docs/identification.md)
    start: str = "estimate"      # window start states: fitted with the parameters, "filter" (causal EKF) or "smoother" (x_*)
    filter_rounds: int = 2       # start = filter: filter with the datasheet model, fit; refilter with the fit, refit; ...
    burn_in_s: float = 2.0       # estimate / filter: no window starts in a piece's first 2 s (the filter settles)
    seed: int = 0
    sizes: dict[str, IdentifySizes] = dataclasses.field(default_factory=lambda: {
        "quick": IdentifySizes(400, 30), "standard": IdentifySizes(1200, 60), "paper": IdentifySizes(4000, 200)})

    def __post_init__(self) -> None:
        _need(len(self.parameters) >= 1 and len(set(self.parameters)) == len(self.parameters), "parameters",
              f"distinct names among {list(FITTABLE)}", list(self.parameters))
        for i, name in enumerate(self.parameters):
            _need(name in FITTABLE, f"parameters[{i}]", f"one of {list(FITTABLE)}", name)
        _need(1 <= self.horizon <= 1000, "horizon", "an int in [1, 1000] (samples)", self.horizon)
        _need(self.stride >= 1, "stride", "an int >= 1", self.stride)
        _need(1 <= self.starts <= 100, "starts", "an int in [1, 100]", self.starts)
        _need(math.isfinite(self.spread) and 0 <= self.spread <= 3, "spread", "a number in [0, 3]", self.spread)
        _need(math.isfinite(self.bound_factor) and 1 < self.bound_factor <= 1000, "bound_factor",
              "a number in (1, 1000]", self.bound_factor)
        _need(self.spread < math.log(self.bound_factor), "spread",
              f"a spread inside the bounds: < ln(bound_factor) = {math.log(self.bound_factor):.3g}", self.spread)
        _need(1 <= self.substeps <= 100, "substeps", "an int in [1, 100]", self.substeps)
        _need(0 <= self.input_delay <= 10, "input_delay", "an int in [0, 10] (samples)", self.input_delay)
        _need(self.start in START_STATES, "start", f"one of {list(START_STATES)}", self.start)
        _need(1 <= self.filter_rounds <= 10, "filter_rounds", "an int in [1, 10]", self.filter_rounds)
        _need(math.isfinite(self.burn_in_s) and 0 <= self.burn_in_s <= 600, "burn_in_s", "seconds in [0, 600]",
              self.burn_in_s)
        _need(0 <= self.seed <= 2**32 - 1, "seed", f"an int in [0, {2**32 - 1}]", self.seed)
        for profile, sizes in self.sizes.items():
            sizes.check(f"sizes.{profile}")

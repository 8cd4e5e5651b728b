"""The ``validate`` section of params.yaml: :class:`ValidateParams`, and seed 000's Table 2.

Contract: the dataclass's fields are the section's keys, checked on construction (a
:class:`~pipeline.errors.ConfigError` naming the key, expected and actual value).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Literal

from pipeline.config import check_choices
from pipeline.errors import ConfigError

__all__ = ["ValidateParams", "SEED_TABLE_2"]

#: Seed 000, Table 2: 10-step-ahead MSE on the real CE 150 [rad^2].
SEED_TABLE_2 = {"black_box": {"psi": 0.011128, "phi": 0.083265}, "gray_box": {"psi": 0.097460, "phi": 0.121542}}


@dataclass(frozen=True)
class ValidateParams:
    """The ``validate`` section of params.yaml."""

    SECTION: ClassVar[str] = "validate"

    n_step: int = 10            # seed 000: 10-step-ahead prediction
    stride: int = 1             # a predictor start at every sample
    source: Literal["rig", "generated"] = "rig"
    split: Literal["train", "val", "test"] = "test"
    truth: bool = True          # also the virtual rig's truth (the best achievable), rig source only
    start: Literal["filter", "smoother"] = "filter"  # every predictor's start state: causal EKF of the gray box, or the RTS smoother's
    burn_in_s: float = 2.0      # start = filter: no prediction starts in a piece's first 2 s (the filter settles)

    def __post_init__(self) -> None:
        check_choices(self, "validate")
        if not (math.isfinite(self.burn_in_s) and 0 <= self.burn_in_s <= 600):
            raise ConfigError(f"validate.burn_in_s: expected seconds in [0, 600], got {self.burn_in_s}")
        for name in ("n_step", "stride"):
            if getattr(self, name) < 1:
                raise ConfigError(f"validate.{name}: expected an int >= 1, got {getattr(self, name)}")

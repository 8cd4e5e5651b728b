"""The ``record`` and ``rig`` sections of params.yaml: the experiments recorded on the virtual rig.

Contract: the fields are the sections' keys (read by :func:`pipeline.config.load_section`); the
defaults equal params.yaml's (tests/test_config.py). Values are checked on construction: a value
out of range (NaN and inf included) is a :class:`~pipeline.errors.ConfigError` naming the key's
path (``record.sizes.quick.duration_s.elevation: expected ..., got -1.0``), the expected and the
actual value. Whether the experiments resolve to designs, and each has a duration, is the stage's
check (it needs the design files).
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

from pipeline.errors import ConfigError

__all__ = ["RecordParams", "RecordSizes", "RigParams"]

#: Seeds are integers in [0, 2**32 - 1] in every section (NumPy refuses negative ones).
SEED_MAX = 2**32 - 1
#: At most a day of rig time per segment (the logger plans a segment's references in memory).
MAX_DURATION_S = 86_400.0


@dataclasses.dataclass(frozen=True)
class RecordSizes:
    duration_s: dict[str, float]  # experiment name -> seconds of rig time per segment

    def check(self, where: str) -> None:
        """Raise :class:`ConfigError` naming ``<where>.duration_s.<experiment>`` for a value out of range."""
        for name, seconds in self.duration_s.items():
            if not (math.isfinite(seconds) and 0 < seconds <= MAX_DURATION_S):
                raise ConfigError(f"{where}.duration_s.{name}: expected a finite number of seconds in "
                                  f"(0, {MAX_DURATION_S:g}], got {seconds!r}")


@dataclasses.dataclass(frozen=True)
class RecordParams:
    """The three experiments on the virtual rig (``record`` stage; seed paper 000, A2/A3)."""

    SECTION: ClassVar[str] = "record"

    experiments: tuple[str, ...] = ("interactions", "elevation", "azimuth")
    seed: int = 0
    sizes: dict[str, RecordSizes] = dataclasses.field(default_factory=lambda: {
        "quick": RecordSizes({"interactions": 120.0, "elevation": 60.0, "azimuth": 30.0}),
        "standard": RecordSizes({"interactions": 600.0, "elevation": 300.0, "azimuth": 120.0}),
        "paper": RecordSizes({"interactions": 1200.0, "elevation": 600.0, "azimuth": 240.0})})

    def __post_init__(self) -> None:
        if not self.experiments:
            raise ConfigError("record.experiments: expected at least one design name or design file, got []")
        for i, name in enumerate(self.experiments):
            if not name.strip():
                raise ConfigError(f"record.experiments[{i}]: expected a design name or design file, got {name!r}")
        if not 0 <= self.seed <= SEED_MAX:
            raise ConfigError(f"record.seed: expected an integer in [0, {SEED_MAX}], got {self.seed!r}")
        for profile, sizes in self.sizes.items():
            sizes.check(f"record.sizes.{profile}")


@dataclasses.dataclass(frozen=True)
class RigParams:
    """The virtual rig (``rig`` section): ``truth`` is a truth-parameter YAML, null = the default."""

    SECTION: ClassVar[str] = "rig"

    truth: str | None = None

    def __post_init__(self) -> None:
        if self.truth is not None and not self.truth.strip():
            raise ConfigError(f"rig.truth: expected a truth-parameter YAML file or null, got {self.truth!r}")

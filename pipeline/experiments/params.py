"""The ``generate`` section of params.yaml: :class:`GenerateParams`, the gray-box data generator.

Contract: the fields are the section's keys (read by :func:`pipeline.config.load_section`); the
defaults equal params.yaml's (tests/test_config.py). Values are checked on construction: a value
out of range (NaN and inf included) is a :class:`~pipeline.errors.ConfigError` naming the key's
path (``generate.sizes.quick.logs: expected an integer in [1, 1000], got 0``), the expected and
the actual value. Whether the design names resolve is the stage's check (it needs the files).
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

from pipeline.errors import ConfigError

__all__ = ["GenerateParams", "GenerateSizes"]

#: Seeds of every section are integers in [0, 2**32 - 1]: NumPy's SeedSequence refuses negative
#: seeds, torch refuses seeds of 64 bits and more; one range for all keeps a seed portable.
SEED_MAX = 2**32 - 1
#: The generated logs per design: their file names count them with three digits (gen_<design>_NNN).
MAX_LOGS = 1000
#: At most a day of simulated time per log segment (the samples of a segment are held in memory).
MAX_DURATION_S = 86_400.0
#: White noise std on the recorded angles [deg]: beyond 10 deg the data no longer shows the rig.
MAX_NOISE_STD_DEG = 10.0
#: Encoder resolution: the counts of one turn must fit the logs' int32 ``enc_psi`` / ``enc_phi``.
MAX_COUNTS_PER_REV = 2**31 - 1


def _need(ok: bool, key: str, expected: str, got: object) -> None:
    if not ok:
        raise ConfigError(f"{key}: expected {expected}, got {got!r}")


@dataclasses.dataclass(frozen=True)
class GenerateSizes:
    logs: int  # logs per design
    duration_s: float  # simulated seconds per segment

    def check(self, where: str) -> None:
        """Raise :class:`ConfigError` naming ``<where>.<key>`` for a value out of range."""
        _need(1 <= self.logs <= MAX_LOGS, f"{where}.logs", f"an integer in [1, {MAX_LOGS}]", self.logs)
        _need(math.isfinite(self.duration_s) and 0 < self.duration_s <= MAX_DURATION_S, f"{where}.duration_s",
              f"a finite number of seconds in (0, {MAX_DURATION_S:g}]", self.duration_s)


@dataclasses.dataclass(frozen=True)
class GenerateParams:
    """The gray-box data generator (``generate`` stage; seed paper 000, submodule A1)."""

    SECTION: ClassVar[str] = "generate"

    #: built-in design names or design YAML paths; seed 000's experiments 1-3 by default
    designs: tuple[str, ...] = ("interactions", "elevation", "azimuth")
    seed: int = 100
    noise_std_deg: tuple[float, float] = (0.3, 0.6)  # white noise on the measured (psi, phi)
    counts_per_rev: int = 4096  # the encoder resolution written with generated samples
    sizes: dict[str, GenerateSizes] = dataclasses.field(default_factory=lambda: {
        "quick": GenerateSizes(1, 120.0), "standard": GenerateSizes(3, 600.0), "paper": GenerateSizes(10, 1200.0)})

    def __post_init__(self) -> None:
        w = "generate"
        _need(len(self.designs) >= 1, f"{w}.designs", "at least one design name or design file", list(self.designs))
        for i, name in enumerate(self.designs):
            _need(bool(name.strip()), f"{w}.designs[{i}]", "a design name or design file", name)
        _need(0 <= self.seed <= SEED_MAX, f"{w}.seed", f"an integer in [0, {SEED_MAX}]", self.seed)
        for i, std in enumerate(self.noise_std_deg):
            _need(math.isfinite(std) and 0 <= std <= MAX_NOISE_STD_DEG, f"{w}.noise_std_deg[{i}]",
                  f"a finite std in [0, {MAX_NOISE_STD_DEG:g}] deg", std)
        _need(1 <= self.counts_per_rev <= MAX_COUNTS_PER_REV, f"{w}.counts_per_rev",
              f"an integer in [1, {MAX_COUNTS_PER_REV}] (counts of one turn fit the int32 encoder fields)",
              self.counts_per_rev)
        for profile, sizes in self.sizes.items():
            sizes.check(f"{w}.sizes.{profile}")

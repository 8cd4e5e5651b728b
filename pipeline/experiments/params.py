"""The ``generate`` section of params.yaml: :class:`GenerateParams`, the gray-box data generator.

Contract: the fields are the section's keys (read by :func:`pipeline.config.load_section`); the
defaults equal params.yaml's (tests/test_config.py).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

__all__ = ["GenerateParams", "GenerateSizes"]


@dataclasses.dataclass(frozen=True)
class GenerateSizes:
    logs: int
    duration_s: float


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

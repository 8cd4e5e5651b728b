"""The ``record`` and ``rig`` sections of params.yaml: the experiments recorded on the virtual rig.

Contract: the fields are the sections' keys (read by :func:`pipeline.config.load_section`); the
defaults equal params.yaml's (tests/test_config.py).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

__all__ = ["RecordParams", "RecordSizes", "RigParams"]


@dataclasses.dataclass(frozen=True)
class RecordSizes:
    duration_s: dict[str, float]  # experiment name -> seconds of rig time per segment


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


@dataclasses.dataclass(frozen=True)
class RigParams:
    """The virtual rig (``rig`` section): ``truth`` is a truth-parameter YAML, null = the default."""

    SECTION: ClassVar[str] = "rig"

    truth: str | None = None

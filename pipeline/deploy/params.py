"""The ``deploy`` section of params.yaml: :class:`DeployParams`, the controller bundle of the deploy stage.

Contract: the fields are the section's keys (read by :func:`pipeline.config.load_section`); the
defaults equal params.yaml's (tests/test_config.py). Values are checked on construction: a value out
of range is a :class:`~pipeline.errors.ConfigError` naming ``deploy.<key>``, the expected and the
actual value.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar, Literal

from pipeline.config import check_choices
from pipeline.errors import ConfigError

__all__ = ["DeployParams", "Thresholds", "SOURCES"]

SOURCES = ("black_box", "gray_box")


def _need(ok: bool, key: str, expected: str, got: object) -> None:
    if not ok:
        raise ConfigError(f"deploy.{key}: expected {expected}, got {got!r}")


def _int(value: object, key: str, low: int, high: int) -> None:
    _need(isinstance(value, int) and not isinstance(value, bool) and low <= value <= high, key,
          f"an integer in [{low}, {high}]", value)


def _real(value: object, key: str, high: float) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and 0 < value <= high
    _need(ok, key, f"a number in (0, {high:g}]", value)


@dataclasses.dataclass(frozen=True)
class Thresholds:
    """The most a shipped controller may miss by on the virtual rig (``control.json``'s ``rig`` column of
    its design) before ``rigtwin deploy`` refuses it without ``--force``."""

    mse_psi: float = 2.5e-3   # rad^2; the seed's real CE 150 figures (Tables 3-5) are 4.2e-4 .. 2.3e-3
    mse_phi: float = 2.0e-2   # rad^2; the seed's: 1.5e-2 .. 1.7e-2


@dataclasses.dataclass(frozen=True)
class DeployParams:
    SECTION: ClassVar[str] = "deploy"

    source: Literal["black_box", "gray_box"] = "gray_box"  # whose designs ship (docs/deploy.md: why not the black box here)
    steps: int = 2400            # samples of each controller's closed-loop test vectors (>= 2000)
    seed: int = 2                # the test vectors' reference and noise (not the evaluation's)
    model_points: int = 256      # seeded (x, u) points of the model's one-step test vectors
    max_rel_error: float = 1e-4  # the float32 C's largest error on the test vectors, relative to each signal's range
    thresholds: Thresholds = Thresholds()

    def __post_init__(self) -> None:
        check_choices(self, "deploy")
        _int(self.steps, "steps", 2000, 1_000_000)
        _int(self.seed, "seed", 0, 2**32 - 1)
        _int(self.model_points, "model_points", 1, 1_000_000)
        _real(self.max_rel_error, "max_rel_error", 1.0)
        _real(self.thresholds.mse_psi, "thresholds.mse_psi", 100.0)
        _real(self.thresholds.mse_phi, "thresholds.mse_phi", 100.0)

"""The ``train`` section of params.yaml: :class:`TrainParams` (read by the ``train`` stage).

Contract: the dataclass's fields are the section's keys (an unknown key is a
:class:`~pipeline.errors.ConfigError` naming it, :func:`pipeline.config.load_section`); the
defaults are the seed's (seed 000: one hidden layer of 132 sigmoid neurons, early stopping after 5
epochs without improvement); ``sizes`` holds the epochs per profile. Values are checked on
construction (``integrated``, ``blind`` and ``input_delay`` depart from the seed: chosen on the rig
val split for the design, docs/training.md): a value out of range (NaN and inf included) is a ConfigError naming the key's path
(``train.sizes.quick.epochs_pretrain: expected an int >= 1, got 0``), expected and actual value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from pipeline.config import check_choices
from pipeline.errors import ConfigError

__all__ = ["TrainParams", "TrainSizes", "DEFAULT_STRUCTURES"]

#: Structures of the families other than ``nnss`` (whose structure is ``hidden``/``activation``/
#: ``increments``): the constructor's keyword arguments. Seed 001's N1/N2 and 3-10-2 MNN, seed
#: 002's two 32-unit tanh layers, a 32-unit GRU.
DEFAULT_STRUCTURES: dict[str, dict[str, Any]] = {
    "narx": {"n_u_past": 2, "n_y_past": 4, "hidden": [20], "activation": "sigmoid"},
    "mnn": {"hidden": 10, "n_out_memory": 2, "activation": "sigmoid"},
    "rnn_ff": {"hidden": [32, 32], "activation": "tanh", "substeps": 1},
    "rnn": {"cell": "gru", "hidden": 32},
}


#: The largest ``train.input_delay`` [samples] (0.5 s at the CE 150's 50 ms).
MAX_INPUT_DELAY = 10

#: The widest hidden layer ``train.hidden`` may ask for (the seed's best: 132; Table 1: 200).
MAX_WIDTH = 4096


def _need(ok: bool, key: str, expected: str, got: object) -> None:
    if not ok:
        raise ConfigError(f"{key}: expected {expected}, got {got!r}")


@dataclass(frozen=True)
class TrainSizes:
    epochs_pretrain: int
    epochs_finetune: int

    def check(self, where: str) -> None:
        """Raise :class:`ConfigError` naming ``<where>.<key>`` for a value out of range."""
        for name in ("epochs_pretrain", "epochs_finetune"):
            _need(getattr(self, name) >= 1, f"{where}.{name}", "an int >= 1", getattr(self, name))


@dataclass(frozen=True)
class TrainParams:
    """The ``train`` section of params.yaml."""

    SECTION: ClassVar[str] = "train"

    family: Literal["mnn", "narx", "nnss", "rnn", "rnn_ff"] = "nnss"  # pipeline.models.FAMILIES
    hidden: tuple[int, ...] = (132,)  # seed 000: one hidden layer of 132 neurons ...
    activation: Literal["sigmoid", "tanh"] = "sigmoid"  # ... with sigmoid activations
    increments: bool = False
    #: nnss: state -> the velocity it integrates (the seed: phi only; psi too makes a steady state exact, docs/training.md)
    integrated: dict[str, str] = field(default_factory=lambda: {"phi": "dphi", "psi": "dpsi"})
    blind: tuple[str, ...] | None = ()  # nnss: integrated states the net does not see (None: those outside the trig layer)
    input_delay: int = 2  # samples from a logged rig input to the input the model takes (the fine-tuning's data)
    loss: Literal["one_step", "multi_step"] = "one_step"
    loss_finetune: Literal["one_step", "multi_step"] | None = "multi_step"  # the fine-tuning's loss (None: as ``loss``)
    horizon: int = 10
    lr_pretrain: float = 1e-3
    lr_finetune: float = 3e-4
    batch_size: int = 256
    patience: int = 5  # epochs without improvement before early stopping (seed 000: 5; chosen on val, docs/training.md)
    window: int = 50  # samples per training sequence (windows never cross runs or splits)
    seed: int = 0
    device: Literal["cpu", "cuda", "auto"] = "auto"
    init: Literal["params", "tuned"] = "params"  # params: build from hidden/activation; tuned: start from models/tuned.json (nnss)
    threads: int = 1  # tiny networks: more threads are slower (docs/training.md, Threads)
    prior_std: float | None = None  # seed 002 eq. 9 prior on rnn_ff's physics gains (None: off)
    loss_weights: Literal["none", "inverse_variance"] = "none"  # seed 000 C1: MSE weighted by 1/var of each state
    structure: dict[str, dict[str, Any]] = field(default_factory=lambda: dict(DEFAULT_STRUCTURES))
    sizes: dict[str, TrainSizes] = field(default_factory=lambda: {
        "quick": TrainSizes(20, 20), "standard": TrainSizes(200, 200), "paper": TrainSizes(800, 800)})

    def __post_init__(self) -> None:
        check_choices(self, "train")
        _need(1 <= len(self.hidden) <= 3 and all(1 <= n <= MAX_WIDTH for n in self.hidden), "train.hidden",
              f"1 to 3 layer widths in [1, {MAX_WIDTH}]", list(self.hidden))
        for name in ("lr_pretrain", "lr_finetune"):
            _need(math.isfinite(getattr(self, name)) and getattr(self, name) > 0, f"train.{name}",
                  "a finite number > 0", getattr(self, name))
        for name, low in (("window", 2), ("batch_size", 1), ("patience", 1), ("threads", 1)):
            _need(getattr(self, name) >= low, f"train.{name}", f"an int >= {low}", getattr(self, name))
        _need(1 <= self.horizon < self.window, "train.horizon",
              f"an int in [1, train.window - 1] = [1, {self.window - 1}]", self.horizon)
        _need(0 <= self.seed <= 2**32 - 1, "train.seed", f"an int in [0, {2**32 - 1}] (every section's seed range)",
              self.seed)
        _need(self.prior_std is None or (math.isfinite(self.prior_std) and self.prior_std > 0), "train.prior_std",
              "a finite number > 0 or null", self.prior_std)
        _need(0 <= self.input_delay <= MAX_INPUT_DELAY, "train.input_delay",
              f"an int in [0, {MAX_INPUT_DELAY}] (samples)", self.input_delay)
        _need(isinstance(self.integrated, dict) and all(isinstance(k, str) and isinstance(v, str)
                                                        for k, v in self.integrated.items()),
              "train.integrated", "a mapping state -> the velocity state it integrates", self.integrated)
        for profile, sizes in self.sizes.items():
            sizes.check(f"train.sizes.{profile}")

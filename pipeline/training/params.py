"""The ``train`` section of params.yaml: :class:`TrainParams` (read by the ``train`` stage).

Contract: the dataclass's fields are the section's keys (an unknown key is a
:class:`~pipeline.errors.ConfigError` naming it, :func:`pipeline.config.load_section`); the
defaults are the seed's (seed 000: one hidden layer of 132 sigmoid neurons, early stopping after 5
epochs without improvement); ``sizes`` holds the epochs per profile.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from pipeline.config import check_choices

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


@dataclass(frozen=True)
class TrainSizes:
    epochs_pretrain: int
    epochs_finetune: int


@dataclass(frozen=True)
class TrainParams:
    """The ``train`` section of params.yaml."""

    SECTION: ClassVar[str] = "train"

    family: Literal["mnn", "narx", "nnss", "rnn", "rnn_ff"] = "nnss"  # pipeline.models.FAMILIES
    hidden: tuple[int, ...] = (132,)  # seed 000: one hidden layer of 132 neurons ...
    activation: Literal["sigmoid", "tanh"] = "sigmoid"  # ... with sigmoid activations
    increments: bool = False
    loss: Literal["one_step", "multi_step"] = "one_step"
    loss_finetune: Literal["one_step", "multi_step"] | None = "multi_step"  # the fine-tuning's loss (None: as ``loss``)
    horizon: int = 10
    lr_pretrain: float = 1e-3
    lr_finetune: float = 3e-4
    batch_size: int = 256
    patience: int = 10  # epochs without improvement before early stopping (seed 000: 5; docs/training.md)
    window: int = 50  # samples per training sequence (windows never cross runs or splits)
    seed: int = 0
    device: Literal["cpu", "cuda", "auto"] = "auto"
    init: Literal["params", "tuned"] = "params"  # params: build from hidden/activation; tuned: start from models/tuned.json (nnss)
    threads: int = 1  # tiny networks: more threads are slower (docs/training.md, Threads)
    prior_std: float | None = None  # seed 002 eq. 9 prior on rnn_ff's physics gains (None: off)
    structure: dict[str, dict[str, Any]] = field(default_factory=lambda: dict(DEFAULT_STRUCTURES))
    sizes: dict[str, TrainSizes] = field(default_factory=lambda: {
        "quick": TrainSizes(20, 20), "standard": TrainSizes(200, 200), "paper": TrainSizes(800, 800)})

    def __post_init__(self) -> None:
        check_choices(self, "train")

"""The seed's training recipe as one call: pretrain on generated data, fine-tune on rig data.

Contract: :func:`train_twin` reads the four splits ``SPLITS/{generated,rig}/{train,val}.parquet``
(the reconstructed states ``x_*`` and the applied inputs), builds the model of ``train.family``
— or, with ``train.init: tuned`` and the tune stage's ``tuned.json``, starts from the tuned nnss
structure and its pretrained weights and pretrains on the tuned training set's experiments only
(seed 000's C2 step continued) — and trains it with early stopping on each validation split
(seed 000, C2/C3; :func:`pipeline.training.engine.pretrain_then_finetune`), each family through
its training view (:mod:`pipeline.training.views`). Epoch curves go to the given logger (dvclive).
Returns the trained model (cpu) and the metrics (docs/reference.md, ``reports/metrics/train.json``);
writes nothing else. Bad params are a :class:`~pipeline.errors.ConfigError`, a missing split or a
bad ``tuned.json`` a :class:`~pipeline.training.errors.TrainingError`, each naming the file.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

from pipeline.errors import ConfigError
from pipeline.plants.ce150 import INPUT_NAMES as INPUTS
from pipeline.plants.ce150 import OUTPUT_NAMES as OUTPUTS
from pipeline.plants.ce150 import STATE_NAMES as STATES
from pipeline.training.errors import TrainingError
from pipeline.training.params import DEFAULT_STRUCTURES, TrainParams, TrainSizes

__all__ = ["TrainOutcome", "family_structure", "read_tuned", "train_twin"]


@dataclasses.dataclass(frozen=True, eq=False)
class TrainOutcome:
    model: Any                  # the trained DynamicalModel, on the cpu
    metrics: dict[str, Any]


def family_structure(p: TrainParams, params_path: Path | str) -> dict[str, Any]:
    """The constructor arguments of ``p.family``: nnss from hidden/activation/increments, the
    others from ``train.structure.<family>`` (unknown keys are the model's to reject)."""
    if p.family == "nnss":
        return {"hidden": list(p.hidden), "activation": p.activation, "increments": p.increments,
                "integrated": dict(p.integrated), "blind": None if p.blind is None else list(p.blind)}
    if p.family not in p.structure:
        raise ConfigError(f"{params_path}: train.structure: no entry for family {p.family!r}; "
                          f"expected a mapping of its constructor arguments, e.g. {DEFAULT_STRUCTURES.get(p.family)}")
    return dict(p.structure[p.family])


def read_tuned(path: Path) -> dict[str, Any]:
    """The tune stage's ``tuned.json`` (checked: a mapping with a list of ``experiments``)."""
    if not path.is_file():
        raise TrainingError(f"train: {path}: no such file (run the tune stage, or set train.init: params)")
    try:
        tuned = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise TrainingError(f"train: {path}: not JSON: {e}") from None
    if not isinstance(tuned, dict) or not isinstance(tuned.get("experiments"), list):
        raise TrainingError(f"train: {path}: experiments: expected a list of experiment names")
    return tuned


def train_twin(p: TrainParams, sizes: TrainSizes, splits: Path, *, tuned_path: Path | None = None,
               log: Any = None, progress: bool = False, params_path: Path | str = "params.yaml") -> TrainOutcome:
    """Train the twin of ``p`` on the splits under ``splits`` (module docstring)."""
    import polars as pl

    from pipeline.datasets.dataset import Dataset
    from pipeline.models.io import model_from_json
    from pipeline.training.data import LOCKED_AXES, TrainData
    from pipeline.training.engine import TrainConfig, pretrain_then_finetune
    from pipeline.training.views import build_for_data, training_view, unwrap

    tuned = read_tuned(tuned_path) if p.init == "tuned" and p.family == "nnss" and tuned_path is not None else None
    only = tuned["experiments"] if tuned else None
    cols = [f"x_{s}" for s in STATES]

    def data(source: str, split: str) -> TrainData:
        path = splits / source / f"{split}.parquet"
        if not path.is_file():
            raise TrainingError(f"train: {path}: no such split (run the split stage first)")
        ds = Dataset.read_parquet(path)
        if only is not None and source == "generated":
            ds = ds.filter(pl.col("experiment").is_in(only))
            if len(ds) == 0:
                raise TrainingError(f"train: {path}: no rows of the tuned training set's experiments {only}")
        td = TrainData.from_dataset(ds, cols, INPUTS, length=p.window, locks=LOCKED_AXES,
                                    input_delay=p.input_delay if source == "rig" else 0)
        return dataclasses.replace(td, states=STATES)  # x_psi -> psi: the models' state names

    gen_train, gen_val = data("generated", "train"), data("generated", "val")
    rig_train, rig_val = data("rig", "train"), data("rig", "val")
    if tuned is not None:
        model = model_from_json(tuned, where=str(tuned_path))
    else:
        model = build_for_data(p.family, family_structure(p, params_path), gen_train, OUTPUTS, seed=p.seed)
    views = [training_view(model, d) for d in (gen_train, gen_val, rig_train, rig_val)]
    net, loss, fine_loss = views[0].model, p.loss, p.loss_finetune or p.loss
    for key, value in (("loss", loss), ("loss_finetune", fine_loss)):
        if views[0].needs_multi_step and value != "multi_step":
            raise ConfigError(f"{params_path}: train.{key}: family {p.family!r} has unmeasured memory states and "
                              f"trains only with 'multi_step' (truncated simulation), got {value!r}")
    weights: Any = views[0].weights
    if p.loss_weights == "inverse_variance":  # seed 000 C1: 1/var of each target state, per phase's data
        if weights is not None:
            raise ConfigError(f"{params_path}: train.loss_weights: family {p.family!r} weights its loss itself "
                              f"(its training view keeps only the newest outputs); expected 'none', got 'inverse_variance'")
        weights = "inverse_variance"
    common = dict(batch_size=p.batch_size, loss=loss, horizon=p.horizon, patience=p.patience, seed=p.seed,
                  device=p.device, threads=p.threads, weights=weights, prior_std=p.prior_std)
    cfg_pre = TrainConfig(epochs=sizes.epochs_pretrain, lr=p.lr_pretrain, **common)
    cfg_fine = TrainConfig(epochs=sizes.epochs_finetune, lr=p.lr_finetune, **(common | {"loss": fine_loss}))
    t0 = time.perf_counter()
    res = pretrain_then_finetune(net, *(v.data for v in views), cfg_pre, cfg_fine, log=log, progress=progress)
    seconds = time.perf_counter() - t0
    model = unwrap(net).to("cpu")
    model.input_delay = p.input_delay
    phase = {name: {"epochs": r.epochs_run, "best_epoch": r.best_epoch, "stopped_early": r.stopped_early,
                    "initial_val_loss": r.initial_val_loss, "best_val_loss": r.best_val_loss,
                    "final_train_loss": r.history["train_loss"][-1]}
             for name, r in (("pretrain", res.pretrain), ("finetune", res.finetune))}
    metrics = {"family": p.family, "epochs_pretrain": res.pretrain.epochs_run,
               "epochs_finetune": res.finetune.epochs_run,
               "stopped_early": res.pretrain.stopped_early or res.finetune.stopped_early,
               "val_loss": res.finetune.best_val_loss, "seconds": round(seconds, 2),
               "parameters": model.parameter_counts(), **phase,
               "init": "tuned" if tuned is not None else "params",
               "structure": model.structure(),
               "train_params": dataclasses.asdict(p) | {"sizes": dataclasses.asdict(sizes)}}
    return TrainOutcome(model=model, metrics=metrics)


"""Stage ``train``: pretrain on generated data, fine-tune on rig data (seed paper 000, C2/C3).

``python -m pipeline.stages.train PARAMS SPLITS_DIR MODEL_DIR METRICS_JSON LIVE_DIR [--tuned TUNED_JSON]``

With ``train.init: tuned`` and ``--tuned`` (the ``tune`` stage's ``models/tuned.json``), the
``nnss`` model starts from the tuned structure and its pretrained weights, and pretraining goes
on (with early stopping) on the tuned training set's experiments only — the seed's C2 step
continued — before the fine-tuning; ``train.init: params`` (or another family) builds the model
from params.yaml.

Builds the model of ``train.family`` (any of :data:`pipeline.models.FAMILIES`; default the
seed's best ``nnss`` structure, one hidden layer of 132 sigmoid neurons; the other families'
structures are ``train.structure.<family>``) with its normalisation fitted on the generated
training split, trains it on ``SPLITS_DIR/generated/{train,val}.parquet`` (the reconstructed
states ``x_*`` and the applied inputs), then fine-tunes the best pretrained weights on
``SPLITS_DIR/rig/{train,val}.parquet``, with early stopping on each validation split. Each
family meets the data through its training view (:mod:`pipeline.training.views`: delay lines
for ``narx``, measured states only for ``mnn``/``rnn``, which train with the multi-step loss).
Writes the model folder (config.json, weights.safetensors, metrics.json;
:mod:`pipeline.models.io`), ``METRICS_JSON`` (docs/reference.md: family, epochs_pretrain,
epochs_finetune, stopped_early, val_loss, and per phase the best epoch and losses) and the
dvclive curves under ``LIVE_DIR``. Epochs come from ``train.sizes[profile]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

from pipeline.atomic import write_json
from pipeline.config import load_profile, load_section, sizes_for
from pipeline.errors import ConfigError, RigtwinError
from pipeline.plants.ce150 import INPUT_NAMES as INPUTS
from pipeline.plants.ce150 import OUTPUT_NAMES as OUTPUTS
from pipeline.plants.ce150 import STATE_NAMES as STATES
from pipeline.stages.common import run_stage
from pipeline.training.params import DEFAULT_STRUCTURES, TrainParams


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.stages.train", description=__doc__.splitlines()[0])
    ap.add_argument("params", type=Path)
    ap.add_argument("splits", type=Path)
    ap.add_argument("model_dir", type=Path)
    ap.add_argument("metrics", type=Path)
    ap.add_argument("live_dir", type=Path)
    ap.add_argument("--tuned", type=Path, default=None, help="the tune stage's models/tuned.json")
    args = ap.parse_args(argv)

    def body() -> None:
        import polars as pl
        from dvclive import Live

        from pipeline.datasets.dataset import Dataset
        from pipeline.models import FAMILIES, save_model
        from pipeline.models.io import model_from_json
        from pipeline.training.data import LOCKED_AXES, TrainData
        from pipeline.training.engine import TrainConfig, pretrain_then_finetune
        from pipeline.training.views import build_for_data, training_view, unwrap

        p: TrainParams = load_section(args.params, "train")
        if p.family not in FAMILIES:
            raise ConfigError(f"{args.params}: train.family: expected one of {sorted(FAMILIES)}, got {p.family!r}")
        if p.init not in ("tuned", "params"):
            raise ConfigError(f"{args.params}: train.init: expected 'tuned' or 'params', got {p.init!r}")
        sizes = sizes_for(p.sizes, load_profile(args.params), f"{args.params}: train")
        cols = [f"x_{s}" for s in STATES]
        tuned = None
        if p.init == "tuned" and p.family == "nnss" and args.tuned is not None:
            if not args.tuned.is_file():
                raise RigtwinError(f"train: {args.tuned}: no such file (run the tune stage, or set train.init: params)")
            try:
                tuned = json.loads(args.tuned.read_text())
            except json.JSONDecodeError as e:
                raise RigtwinError(f"train: {args.tuned}: not JSON: {e}") from None
            if not isinstance(tuned, dict) or not isinstance(tuned.get("experiments"), list):
                raise RigtwinError(f"train: {args.tuned}: experiments: expected a list of experiment names")
        only = tuned["experiments"] if tuned else None

        def data(source: str, split: str) -> TrainData:
            path = args.splits / source / f"{split}.parquet"
            if not path.is_file():
                raise RigtwinError(f"train: {path}: no such split (run the split stage first)")
            ds = Dataset.read_parquet(path)
            if only is not None and source == "generated":
                ds = ds.filter(pl.col("experiment").is_in(only))
                if len(ds) == 0:
                    raise RigtwinError(f"train: {path}: no rows of the tuned training set's experiments {only}")
            td = TrainData.from_dataset(ds, cols, INPUTS, length=p.window, locks=LOCKED_AXES)
            return dataclasses.replace(td, states=STATES)  # x_psi -> psi: the models' state names

        gen_train, gen_val = data("generated", "train"), data("generated", "val")
        rig_train, rig_val = data("rig", "train"), data("rig", "val")
        if tuned is not None:
            model = model_from_json(tuned, where=str(args.tuned))
        else:
            model = build_for_data(p.family, family_structure(p, args.params), gen_train, OUTPUTS, seed=p.seed)
        views = [training_view(model, d) for d in (gen_train, gen_val, rig_train, rig_val)]
        net, loss, fine_loss = views[0].model, p.loss, p.loss_finetune or p.loss
        for key, value in (("loss", loss), ("loss_finetune", fine_loss)):
            if views[0].needs_multi_step and value != "multi_step":
                raise ConfigError(f"{args.params}: train.{key}: family {p.family!r} has unmeasured memory states and "
                                  f"trains only with 'multi_step' (truncated simulation), got {value!r}")
        common = dict(batch_size=p.batch_size, loss=loss, horizon=p.horizon, patience=p.patience, seed=p.seed,
                      device=p.device, threads=p.threads, weights=views[0].weights, prior_std=p.prior_std)
        cfg_pre = TrainConfig(epochs=sizes.epochs_pretrain, lr=p.lr_pretrain, **common)
        cfg_fine = TrainConfig(epochs=sizes.epochs_finetune, lr=p.lr_finetune, **(common | {"loss": fine_loss}))
        t0 = time.perf_counter()
        with Live(str(args.live_dir), dvcyaml=None, save_dvc_exp=False) as live:
            res = pretrain_then_finetune(net, *(v.data for v in views), cfg_pre, cfg_fine,
                                         log=live, progress=sys.stderr.isatty())
        seconds = time.perf_counter() - t0
        model = unwrap(net)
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
        save_model(model.to("cpu"), args.model_dir, metrics=metrics)
        write_json(args.metrics, metrics)
        print(f"train: {p.family} pretrain {res.pretrain.epochs_run} epochs (val {res.pretrain.best_val_loss:.3e}), "
              f"fine-tune {res.finetune.epochs_run} epochs (val {res.finetune.best_val_loss:.3e}) in {seconds:.1f} s "
              f"-> {args.model_dir}")

    return run_stage("train", body)


def family_structure(p: TrainParams, params_path: Path) -> dict[str, Any]:
    """The constructor arguments of ``p.family``: nnss from hidden/activation/increments, the
    others from ``train.structure.<family>`` (unknown keys are the model's to reject)."""
    if p.family == "nnss":
        return {"hidden": list(p.hidden), "activation": p.activation, "increments": p.increments}
    if p.family not in p.structure:
        raise ConfigError(f"{params_path}: train.structure: no entry for family {p.family!r}; "
                          f"expected a mapping of its constructor arguments, e.g. {DEFAULT_STRUCTURES.get(p.family)}")
    return dict(p.structure[p.family])


if __name__ == "__main__":
    sys.exit(main())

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
dvclive curves under ``LIVE_DIR``. Epochs come from ``train.sizes[profile]``. The work is
:func:`pipeline.training.recipe.train_twin`; the model folder's metrics.json holds no timing (so
the same inputs give the same bytes), ``METRICS_JSON`` does. Progress goes to stderr: a bar on a
terminal, else a line at most every 5 s per phase (epoch, train/val loss, best so far, ETA;
:mod:`pipeline.training.engine`).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.atomic import write_json
from pipeline.config import load_sized
from pipeline.stages.common import stage_main
from pipeline.training.params import TrainParams

#: Fields of the metrics that measure time: kept out of the model folder.
TIMING = ("seconds",)


@dataclass(frozen=True)
class Paths:
    splits: Path
    model_dir: Path
    metrics: Path
    live_dir: Path
    tuned: Path | None = field(default=None, metadata={"help": "the tune stage's models/tuned.json"})


def run(params: Path, paths: Paths) -> None:
    from dvclive import Live

    from pipeline.models import save_model
    from pipeline.training.recipe import train_twin

    p, sizes = load_sized(params, TrainParams)
    with Live(str(paths.live_dir), dvcyaml=None, save_dvc_exp=False) as live:
        out = train_twin(p, sizes, paths.splits, tuned_path=paths.tuned, log=live, progress=True,
                         params_path=params)
    m = out.metrics
    save_model(out.model, paths.model_dir, metrics={k: v for k, v in m.items() if k not in TIMING})
    write_json(paths.metrics, m)
    print(f"train: {p.family} pretrain {m['epochs_pretrain']} epochs (val {m['pretrain']['best_val_loss']:.3e}), "
          f"fine-tune {m['epochs_finetune']} epochs (val {m['finetune']['best_val_loss']:.3e}) in {m['seconds']:.1f} s "
          f"-> {paths.model_dir}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("train", __doc__, run, Paths, argv, log_progress=True)


if __name__ == "__main__":
    sys.exit(main())

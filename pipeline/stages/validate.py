"""Stage ``validate``: the n-step-ahead predictor of the trained model vs the gray-box model
(seed paper 000, section 3.4, Figures 13-15, Table 2).

``python -m pipeline.stages.validate PARAMS SPLITS_DIR MODEL_DIR METRICS_JSON OUT_DIR``

On ``SPLITS_DIR/<validate.source>/<validate.split>.parquet`` (default: the rig's test split),
from every start ``k0`` (every ``validate.stride`` samples) the trained model of ``MODEL_DIR``
(the black box), the gray box — identified by the ``identify`` stage (``--graybox``), with the
datasheet model as a second row — and, on the virtual rig, its truth (``rig.truth``) predict
``validate.n_step`` steps on the measured inputs from the causal forward-EKF state of the gray
box (``validate.start: filter``; the RTS-smoothed start as a second result); a locked axis's
windows do not count for that axis, and the errors are also given per experiment
(:func:`pipeline.validation.evaluate.evaluate`). Writes ``METRICS_JSON`` (docs/reference.md: ``n_step``, ``units``,
``mse`` per model and angle at ``n_step``, ``mse_by_horizon``, ``samples``; also the gray/black
ratios beside the seed's and whether ours reach them), ``OUT_DIR/traces.parquet`` (the longest
piece: measured angles and each model's ``n_step``-ahead prediction of them, Figure 15) and
``OUT_DIR/horizon.csv`` (error vs horizon, a DVC plot).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.atomic import atomic_dir, write_json
from pipeline.config import load_section
from pipeline.errors import RigtwinError
from pipeline.rig.params import RigParams
from pipeline.stages.common import stage_main
from pipeline.validation.params import ValidateParams


@dataclass(frozen=True)
class Paths:
    splits: Path
    model_dir: Path
    metrics: Path
    out_dir: Path
    graybox: Path | None = field(default=None, metadata={"help": "the identify stage's models/graybox folder "
                                                                 "(default: the datasheet gray box only)"})


def run(params: Path, paths: Paths) -> None:
    import time

    from pipeline.datasets.dataset import Dataset
    from pipeline.models import load_model
    from pipeline.plants.base import load_params
    from pipeline.plants.ce150 import CE150TruthParams
    from pipeline.validation.evaluate import evaluate

    p, rig = load_section(params, ValidateParams), load_section(params, RigParams)
    path = paths.splits / p.source / f"{p.split}.parquet"
    if not path.is_file():
        raise RigtwinError(f"validate: {path}: no such split (run the split stage first)")
    if not (paths.model_dir / "config.json").is_file():
        raise RigtwinError(f"validate: {paths.model_dir}: no trained model (run the train stage first)")
    t0 = time.perf_counter()
    model, ds = load_model(paths.model_dir), Dataset.read_parquet(path)
    truth = None
    if p.truth and p.source == "rig":
        truth = CE150TruthParams() if rig.truth is None else load_params(CE150TruthParams, rig.truth, "truth")
    gray, delay = None, 0
    if paths.graybox is not None:
        from pipeline.identification import load_graybox, load_graybox_delay

        gray, delay = load_graybox(paths.graybox), load_graybox_delay(paths.graybox)
    from pipeline.estimation.ekf import ReconstructParams

    result = evaluate(model, ds, p, truth, where=f"validate: {path}", gray_box=gray,
                      filter_params=load_section(params, ReconstructParams), gray_box_delay=delay)
    metrics = result.metrics | {"seconds": round(time.perf_counter() - t0, 2)}
    with atomic_dir(paths.out_dir) as tmp:
        result.traces.write_parquet(tmp / "traces.parquet")
        result.horizon.write_csv(tmp / "horizon.csv")
    write_json(paths.metrics, metrics)
    mse, ratio, seed = metrics["mse"], metrics["ratio_gray_to_black"], metrics["seed_ratio_gray_to_black"]
    line = ", ".join(f"{k} psi {v['psi']:.3e} phi {v['phi']:.3e}" for k, v in mse.items())
    print(f"validate: {p.n_step}-step MSE on {path} ({metrics['samples']} starts) [rad^2]: {line}; gray/black "
          f"psi {ratio['psi']:.1f}x (seed {seed['psi']:.2f}x), phi {ratio['phi']:.1f}x (seed {seed['phi']:.2f}x)")


def main(argv: list[str] | None = None) -> int:
    return stage_main("validate", __doc__, run, Paths, argv)


if __name__ == "__main__":
    sys.exit(main())

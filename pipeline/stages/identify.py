"""Stage ``identify``: the nominal CE 150 gray box's physical parameters, fitted to the rig's train split.

``python -m pipeline.stages.identify PARAMS SPLITS_DIR GRAYBOX_DIR METRICS_JSON``

Reads ``SPLITS_DIR/rig/train.parquet`` (the fit) and ``SPLITS_DIR/rig/val.parquet`` (the choice
among the starts) — never a test split — and minimises the multi-step output error of
:class:`~pipeline.plants.ce150.CE150Nominal` over ``identify.parameters``
(:func:`pipeline.identification.identify`; docs/identification.md), each window starting from the
forward EKF of the model being fitted (the reconstruct section's noise settings). Writes
``GRAYBOX_DIR/graybox.json`` (every parameter; the fitted ones with their standard error, the
datasheet value and the bounds) and ``METRICS_JSON`` (docs/reference.md: the parameters, the
output error per split and experiment for the datasheet and the identified model, the starts).
Sizes (windows, evaluations per start) come from ``identify.sizes[profile]``. A line per start
on stderr.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.atomic import write_json
from pipeline.config import load_section, load_sized
from pipeline.errors import RigtwinError
from pipeline.identification.params import IdentifyParams
from pipeline.stages.common import stage_main


@dataclass(frozen=True)
class Paths:
    splits: Path
    graybox_dir: Path
    metrics: Path


def run(params: Path, paths: Paths) -> None:
    from pipeline.datasets.dataset import Dataset
    from pipeline.estimation.ekf import ReconstructParams
    from pipeline.identification import identify, save_graybox

    p, sizes = load_sized(params, IdentifyParams)
    split = {}
    for name in ("train", "val"):
        path = paths.splits / "rig" / f"{name}.parquet"
        if not path.is_file():
            raise RigtwinError(f"identify: {path}: no such split (run the split stage first)")
        split[name] = Dataset.read_parquet(path)
    result = identify(split["train"], split["val"], p, sizes, filter_params=load_section(params, ReconstructParams))
    save_graybox(result, paths.graybox_dir)
    write_json(paths.metrics, result.metrics)
    m = result.metrics
    fit = m["fit_by_split"]["val"]

    def mse(v: float | None) -> str:  # None: no window of the val split has that axis free
        return "n/a" if v is None else f"{v:.3e}"

    print(f"identify: {len(p.parameters)} parameters from {m['windows']['train']} train windows of {p.horizon} "
          f"samples in {m['seconds']:.1f} s; val output error [rad^2] psi "
          f"{mse(fit['datasheet']['all']['psi'])} -> {mse(fit['identified']['all']['psi'])}, phi "
          f"{mse(fit['datasheet']['all']['phi'])} -> {mse(fit['identified']['all']['phi'])} "
          f"(datasheet -> identified){'; at a bound: ' + ', '.join(m['at_bound']) if m['at_bound'] else ''} "
          f"-> {paths.graybox_dir}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("identify", __doc__, run, Paths, argv, log_progress=True)


if __name__ == "__main__":
    sys.exit(main())

"""Stage ``sysid_train`` (benchmarks case): every (benchmark, family, seed) of the profile.

``python -m pipeline.stages.sysid_train PARAMS DATA_DIR SPLIT_JSON OUT_DIR``

:func:`pipeline.sysid.case.train_models`: the simulation-loss training of :mod:`pipeline.sysid.fit` on the
training part, the best weights on the validation record, on one process per usable CPU (one thread each).
Writes ``OUT_DIR/<benchmark>/<family>/seed<k>/`` (config.json, weights.safetensors, fit.json) and
``OUT_DIR/timing.json``. Progress on stderr (a line per model and at most every 10 s per model).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.stages.common import stage_main
from pipeline.sysid.case import train_models
from pipeline.sysid.params import load_case_params


@dataclass(frozen=True)
class Paths:
    data_dir: Path
    split: Path
    out_dir: Path


def run(params: Path, paths: Paths) -> None:
    p, sizes = load_case_params(params)
    results = train_models(p, sizes, paths.data_dir, paths.split, paths.out_dir)
    total = sum(r["seconds"] for r in results)
    print(f"sysid_train: {len(results)} models, {total:.0f} s of training -> {paths.out_dir}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("sysid_train", __doc__, run, Paths, argv, log_progress=True)


if __name__ == "__main__":
    sys.exit(main())

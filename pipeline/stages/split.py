"""Stage ``split``: train/val/test datasets per source, by segment (seed paper 000, A4).

``python -m pipeline.stages.split PARAMS STATES_DIR OUT_DIR``

Reads the reconstructed tables, splits each source (``generated``, ``rig``) by experiment and
segment with guard bands (:func:`pipeline.datasets.split.split_tables`; never by shuffled
samples), and writes ``OUT_DIR/{generated,rig}/{train,val,test}.parquet`` and
``OUT_DIR/manifest.json`` (rows, experiments, sha256 of each file, the source logs' hashes).
Tables of other sources (``external``, from ``ingest.map``) are not split here.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.config import load_section
from pipeline.datasets.dataset import Dataset
from pipeline.datasets.split import SplitParams, split_sources, write_splits
from pipeline.stages.common import stage_main


@dataclass(frozen=True)
class Paths:
    states: Path
    out_dir: Path


def run(params: Path, paths: Paths) -> None:
    datasets = [Dataset.read_parquet(f) for f in sorted(paths.states.glob("*.parquet"))]
    result, hashes = split_sources(datasets, load_section(params, SplitParams), where=str(paths.states))
    manifest = write_splits(result, paths.out_dir, hashes)
    for src, splits in manifest["splits"].items():
        rows = ", ".join(f"{name} {info['rows']}" for name, info in splits.items())
        print(f"split: {src}: {rows}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("split", __doc__, run, Paths, argv)


if __name__ == "__main__":
    sys.exit(main())

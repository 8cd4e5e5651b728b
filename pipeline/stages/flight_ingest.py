"""Stage ``flight_ingest`` (flight case): the networks' records from the recorder files and the PX4 log.

``python -m pipeline.stages.flight_ingest PARAMS HOVER_DIR PX4_DIR OUT_DIR``

:func:`pipeline.flight.case.ingest`: N1/N2 inputs and outputs per record (hover: per experiment;
PX4: the log on one grid in consecutive windows, train/val/test in time order), ``records.npz``
and ``data.json``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.flight.case import ingest
from pipeline.flight.params import load_flight_params
from pipeline.stages.common import stage_main


@dataclass(frozen=True)
class Paths:
    hover_dir: Path
    px4_dir: Path
    out_dir: Path


def run(params: Path, paths: Paths) -> None:
    p, sizes = load_flight_params(params)
    doc = ingest(p, sizes, paths.hover_dir, paths.px4_dir, paths.out_dir)
    print(f"flight_ingest: sources {sorted(doc['sources'])} -> {paths.out_dir}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("flight_ingest", __doc__, run, Paths, argv)


if __name__ == "__main__":
    sys.exit(main())

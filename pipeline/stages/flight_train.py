"""Stage ``flight_train`` (flight case): every (source, network, family, seed) of the profile.

``python -m pipeline.stages.flight_train PARAMS DATA_DIR OUT_DIR [--tuned TUNED_JSON]``

:func:`pipeline.flight.case.train_all`: seed 001's networks trained on their training records, on
one process per usable CPU; ``OUT_DIR/SOURCE/NET/FAMILY/seedK/`` and ``OUT_DIR/timing.json``. With
``--tuned`` (flight_tune's document) the tuned settings replace the seed's where the search ran.
Progress on stderr.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.flight.case import train_all
from pipeline.flight.params import load_flight_params
from pipeline.stages.common import stage_main


@dataclass(frozen=True)
class Paths:
    data_dir: Path
    out_dir: Path
    tuned: Path | None = None


def run(params: Path, paths: Paths) -> None:
    p, sizes = load_flight_params(params)
    results = train_all(p, sizes, paths.data_dir, paths.out_dir, tuned=paths.tuned)
    print(f"flight_train: {len(results)} networks, {sum(r['seconds'] for r in results):.0f} s of training "
          f"-> {paths.out_dir}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("flight_train", __doc__, run, Paths, argv, log_progress=True)


if __name__ == "__main__":
    sys.exit(main())

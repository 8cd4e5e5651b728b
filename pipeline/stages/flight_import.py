"""Stage ``flight_import`` (flight case): the PX4 flight log to MCAP.

``python -m pipeline.stages.flight_import PARAMS OUT_DIR``

:func:`pipeline.flight.case.import_px4`: the configured log verified by its SHA-256 and imported
(``rigtwin logs import --format ulog``'s library function) to ``OUT_DIR/log.mcap`` with ``manifest.json``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.flight.case import import_px4
from pipeline.flight.params import load_flight_params
from pipeline.stages.common import stage_main


@dataclass(frozen=True)
class Paths:
    out_dir: Path


def run(params: Path, paths: Paths) -> None:
    p, sizes = load_flight_params(params)
    m = import_px4(p, sizes, paths.out_dir)
    what = m.get("skipped") or f"{m['log']}: {len(m['streams'])} streams"
    print(f"flight_import: {what} -> {paths.out_dir}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("flight_import", __doc__, run, Paths, argv)


if __name__ == "__main__":
    sys.exit(main())

"""Stage ``flight_generate`` (flight case): the simulated helicopter's flight data recorder files.

``python -m pipeline.stages.flight_generate PARAMS OUT_DIR``

:func:`pipeline.flight.case.generate_hover`: seed 001's experiments (+-5 % cyclic steps, 5 %
doublets) on the Lynx hover model, one MCAP per experiment and ``manifest.json``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.flight.case import generate_hover
from pipeline.flight.params import load_flight_params
from pipeline.stages.common import stage_main


@dataclass(frozen=True)
class Paths:
    out_dir: Path


def run(params: Path, paths: Paths) -> None:
    p, sizes = load_flight_params(params)
    m = generate_hover(p, sizes, paths.out_dir)
    print(f"flight_generate: {len(m['records'])} recorder files -> {paths.out_dir}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("flight_generate", __doc__, run, Paths, argv)


if __name__ == "__main__":
    sys.exit(main())

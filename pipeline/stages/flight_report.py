"""Stage ``flight_report`` (flight case): ``reports/flight.html``.

``python -m pipeline.stages.flight_report METRICS_JSON PREDICTIONS_NPZ DATA_JSON OUT_HTML``

:func:`pipeline.flight.report.build_flight_report`: the Table-2 analogue beside seed 001's figures
and the measured against predicted test responses.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.flight.report import build_flight_report
from pipeline.stages.common import stage_main


@dataclass(frozen=True)
class Paths:
    metrics: Path
    predictions: Path
    data: Path
    out: Path


def run(paths: Paths) -> None:
    page = build_flight_report(paths.metrics, paths.predictions, paths.data, paths.out)
    print(f"flight_report: {page} ({page.stat().st_size / 1024:.0f} KiB)")


def main(argv: list[str] | None = None) -> int:
    return stage_main("flight_report", __doc__, run, Paths, argv, params=False)


if __name__ == "__main__":
    sys.exit(main())

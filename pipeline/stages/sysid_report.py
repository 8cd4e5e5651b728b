"""Stage ``sysid_report`` (benchmarks case): ``reports/benchmarks.html``.

``python -m pipeline.stages.sysid_report RESULTS_JSON PREDICTIONS_NPZ OUT_HTML``

:func:`pipeline.sysid.report.build_benchmarks_report`: per test set, our families beside the
published baselines and the state of the art, and measured against simulated output.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.stages.common import stage_main
from pipeline.sysid.report import build_benchmarks_report


@dataclass(frozen=True)
class Paths:
    results: Path
    predictions: Path
    out: Path


def run(paths: Paths) -> None:
    page = build_benchmarks_report(paths.results, paths.predictions, paths.out)
    print(f"sysid_report: {page} ({page.stat().st_size / 1024:.0f} KiB)")


def main(argv: list[str] | None = None) -> int:
    return stage_main("sysid_report", __doc__, run, Paths, argv, params=False)


if __name__ == "__main__":
    sys.exit(main())

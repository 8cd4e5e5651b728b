"""Stage ``report``: the validation report of the project, one self-contained HTML page.

``python -m pipeline.stages.report ROOT OUT_HTML``

Reads every input the report knows (:data:`pipeline.reports.sources.PATHS`, relative to ROOT:
the metrics under ``reports/metrics/``, ``datasets/manifest.json``, ``datasets/states/``, the
dvclive curves, the tuning results and validation traces) and writes ``OUT_HTML`` atomically
(:func:`pipeline.reports.build_report`). An absent input marks its section "not run"; a malformed
one is an error naming the file and the field (exit status 1). docs/report.md describes the page.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.stages.common import stage_main


@dataclass(frozen=True)
class Paths:
    root: Path = field(metadata={"help": "the project folder (its inputs are read relative to it)"})
    out: Path = field(metadata={"help": "the HTML page to write"})


def run(paths: Paths) -> None:
    from pipeline.reports import build_report

    print(f"report: {build_report(paths.root, paths.out).summary()}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("report", __doc__, run, Paths, argv, params=False)


if __name__ == "__main__":
    sys.exit(main())

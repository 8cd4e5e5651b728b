"""Stage ``report``: the validation report of the project, one self-contained HTML page.

``python -m pipeline.stages.report ROOT OUT_HTML``

Reads every input the report knows (:data:`pipeline.reports.sources.PATHS`, relative to ROOT:
the metrics under ``reports/metrics/``, ``datasets/manifest.json``, ``datasets/states/``, the
dvclive curves, the tuning results and validation traces) and writes ``OUT_HTML`` atomically
(:func:`pipeline.reports.build_report`). An absent input marks its section "not run"; a malformed
one is an error naming the file and the field (exit status 1). docs/report.md describes the page.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.stages.common import run_stage


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.stages.report", description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path, help="the project folder (its inputs are read relative to it)")
    ap.add_argument("out", type=Path, help="the HTML page to write")
    args = ap.parse_args(argv)

    def body() -> None:
        from pipeline.reports import build_report

        result = build_report(args.root, args.out)
        print(f"report: {result.summary()}")

    return run_stage("report", body)


if __name__ == "__main__":
    sys.exit(main())

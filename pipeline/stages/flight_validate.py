"""Stage ``flight_validate`` (flight case): ``reports/metrics/flight.json`` and the test predictions.

``python -m pipeline.stages.flight_validate PARAMS DATA_DIR MODELS_DIR METRICS_JSON PREDICTIONS_NPZ``

:func:`pipeline.flight.case.validate_all`: each network on its training and test records, free
run and one step; weights, errors, fits and training time per family (mean over seeds).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.flight.case import validate_all
from pipeline.flight.params import load_flight_params
from pipeline.stages.common import stage_main


@dataclass(frozen=True)
class Paths:
    data_dir: Path
    models_dir: Path
    metrics: Path
    predictions: Path


def run(params: Path, paths: Paths) -> None:
    p, sizes = load_flight_params(params)
    doc = validate_all(p, sizes, paths.data_dir, paths.models_dir, paths.metrics, paths.predictions)
    for src, nets in doc.items():
        for net, fams in nets.items():
            line = ", ".join(f"{fam} fit {' / '.join('-' if v is None else f'{v:.1f}' for v in m['fit_percent'].values())} %"
                             for fam, m in fams.items())
            print(f"flight_validate: {src} {net}: {line}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("flight_validate", __doc__, run, Paths, argv)


if __name__ == "__main__":
    sys.exit(main())

"""Stage ``flight_tune`` (flight case): the search on request over the networks' hidden sizes and learning rates.

``python -m pipeline.stages.flight_tune PARAMS DATA_DIR OUT_JSON``

:func:`pipeline.flight.case.tune_all`: with ``flight.tune.enabled``, every grid point trained once and
scored on the validation records, the best per network; otherwise ``{"enabled": false}`` at once
(the seed's Table 1 settings are then used).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.flight.case import tune_all
from pipeline.flight.params import load_flight_params
from pipeline.stages.common import stage_main


@dataclass(frozen=True)
class Paths:
    data_dir: Path
    out: Path


def run(params: Path, paths: Paths) -> None:
    p, sizes = load_flight_params(params)
    doc = tune_all(p, sizes, paths.data_dir, paths.out)
    if not doc["enabled"]:
        print(f"flight_tune: not requested (flight.tune.enabled: false) -> {paths.out}")
        return
    for src, nets in doc["choices"].items():
        for net, fams in nets.items():
            line = ", ".join(f"{fam} hidden {c['structure']['hidden']} lr {c['lr']} (val NRMSE {c['val_nrmse']:.3g})"
                             for fam, c in fams.items())
            print(f"flight_tune: {src} {net}: {line}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("flight_tune", __doc__, run, Paths, argv, log_progress=True)


if __name__ == "__main__":
    sys.exit(main())

"""Stage ``sysid_evaluate`` (benchmarks case): simulation RMSE on the official test sets.

``python -m pipeline.stages.sysid_evaluate PARAMS DATA_DIR MODELS_DIR OUT_JSON PREDICTIONS_NPZ [--peers PEERS_JSON]``

:func:`pipeline.sysid.evaluate.evaluate_models`: only ``u`` and ``y[:n_init]`` of a test record are given to
a model, RMSE over ``y[n_init:]`` in the benchmark's unit; mean and spread over the seeds beside the
published baselines and, with ``--peers`` (benchmarks/sysid_peers.py ``--json-out``, committed), the
peers' figures at an equal training budget (``reports/benchmarks.json``), and the predictions for the report.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.stages.common import stage_main
from pipeline.sysid.evaluate import evaluate_models
from pipeline.sysid.catalog import NEURAL_BASELINES
from pipeline.sysid.params import load_case_params


@dataclass(frozen=True)
class Paths:
    data_dir: Path
    models_dir: Path
    out: Path
    predictions: Path
    peers: Path | None = field(default=None, metadata={"help": "benchmarks/sysid_peers.py's --json-out file"})


def run(params: Path, paths: Paths) -> None:
    p, sizes = load_case_params(params)
    doc = evaluate_models(p, sizes, paths.data_dir, paths.models_dir, paths.out, paths.predictions, paths.peers)
    for test, entry in doc.items():
        ours = ", ".join(f"{f} {v['mean']:.4g} +- {v['std']:.2g}" if v["mean"] is not None
                         else f"{f} diverged on {v['diverged']} of {len(v['seeds'])} seeds" for f, v in entry["ours"].items())
        best_neural = min(float(entry["published"][k]) for k in NEURAL_BASELINES)
        print(f"sysid_evaluate: {test}: {ours} {entry['unit']} (best published neural baseline "
              f"{best_neural:.4g}, state of the art {entry['published']['sota']})")


def main(argv: list[str] | None = None) -> int:
    return stage_main("sysid_evaluate", __doc__, run, Paths, argv, log_progress=True)


if __name__ == "__main__":
    sys.exit(main())

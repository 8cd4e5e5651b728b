"""Stage ``reconstruct``: full CE 150 state trajectories by EKF + RTS smoothing (seed 000, A4).

``python -m pipeline.stages.reconstruct PARAMS INTERIM_DIR OUT_DIR METRICS_JSON``

For every ingested table with the CE 150 columns (``psi``, ``phi``, ``u_m``, ``u_t``), each
contiguous run is reconstructed with the nominal gray-box model
(:func:`pipeline.estimation.tables.reconstruct_tables`: all runs of all logs in one vectorised
pass). The table gains the smoothed state ``x_<state>``, its standard deviations ``std_<state>``
and the full smoothed covariance ``cov`` (row-major 6x6), and is written to
``OUT_DIR/<same name>.parquet``. Tables of other plants (``ingest.map`` logs) are copied as they
are. ``METRICS_JSON`` (docs/reference.md): RMSE per state of filter and smoother on generated data
(where ``/sim/state`` gives the truth), the NIS mean and its expectation on generated data,
the same NIS figures on rig data (``nis_rig_mean``: model mismatch shows here), and the
throughput ``samples_per_s`` of filter + smoother.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.atomic import atomic_dir, write_json
from pipeline.config import load_section
from pipeline.datasets.dataset import Dataset
from pipeline.errors import RigtwinError
from pipeline.estimation.ekf import ReconstructParams
from pipeline.estimation.tables import reconstruct_tables
from pipeline.stages.common import stage_main


@dataclass(frozen=True)
class Paths:
    interim: Path
    out_dir: Path
    metrics: Path


def run(params: Path, paths: Paths) -> None:
    p = load_section(params, ReconstructParams)
    files = sorted(paths.interim.glob("*.parquet"))
    if not files:
        raise RigtwinError(f"reconstruct: no ingested tables in {paths.interim}")
    result = reconstruct_tables([Dataset.read_parquet(f) for f in files], p)
    with atomic_dir(paths.out_dir) as out:
        for f, d in zip(files, result.datasets, strict=True):
            d.to_parquet(out / f.name)
    write_json(paths.metrics, result.metrics)
    m = result.metrics
    print(f"reconstruct: {result.runs} runs, {m['samples']} samples in {m['seconds']:.2f} s "
          f"({m['samples_per_s']} samples/s) -> {paths.out_dir}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("reconstruct", __doc__, run, Paths, argv)


if __name__ == "__main__":
    sys.exit(main())

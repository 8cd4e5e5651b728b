"""Stage ``ingest``: every MCAP log -> one table on its Ts grid (seed paper 000, A4 input).

``python -m pipeline.stages.ingest PARAMS OUT_DIR METRICS_JSON LOG_DIR [LOG_DIR ...]``

Each ``*.mcap`` under the log folders becomes ``OUT_DIR/<key>.parquet`` (key: the folder's name
and the path inside it, e.g. ``raw.virtual.interactions``) via
:func:`pipeline.datasets.ingest.ingest_log` (docs/datasets.md: columns, gap policy, ``ingest.map``
for logs of other tools). ``METRICS_JSON`` gets ``{key: {samples, gaps, interpolated, dropped,
...}}`` (docs/reference.md, ``reports/metrics/ingest.json``). A log that cannot be ingested stops the
stage with one line naming the file and the field; nothing is left half-written.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from pipeline.atomic import atomic_dir, write_json
from pipeline.config import load_section
from pipeline.datasets.ingest import IngestParams, ingest_log
from pipeline.errors import RigtwinError
from pipeline.logs.discovery import find_logs, log_key
from pipeline.stages.common import stage_main


@dataclass(frozen=True)
class Paths:
    out_dir: Path
    metrics: Path
    log_dirs: list[Path]


def run(params: Path, paths: Paths) -> None:
    p = load_section(params, IngestParams)
    logs = find_logs(paths.log_dirs)
    if not logs:
        raise RigtwinError(f"ingest: no *.mcap logs under {', '.join(map(str, paths.log_dirs))}")
    metrics: dict[str, dict] = {}
    t0 = time.perf_counter()
    with atomic_dir(paths.out_dir) as out:
        for root, path in logs:
            key = log_key(root, path)
            res = ingest_log(path, p, log=key)
            res.dataset().to_parquet(out / f"{key}.parquet")
            metrics[key] = {**res.metrics, "source": res.source, "experiment": res.experiment, "ts": res.ts}
            m = res.metrics
            print(f"ingest: {path} -> {key}.parquet: {m['samples']} samples, {m['gaps']} gaps, "
                  f"{m['interpolated']} interpolated, {m['dropped']} dropped", flush=True)
    write_json(paths.metrics, metrics)
    print(f"ingest: {len(logs)} logs in {time.perf_counter() - t0:.1f} s -> {paths.out_dir}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("ingest", __doc__, run, Paths, argv)


if __name__ == "__main__":
    sys.exit(main())

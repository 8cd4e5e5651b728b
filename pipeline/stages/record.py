"""Stage ``record``: the seed paper's three experiments on the virtual rig (000, A2/A3).

``python -m pipeline.stages.record PARAMS OUT_DIR``

Starts ``rigtwin sim-rig --speed 0`` (as fast as the logger keeps up) as a separate process
behind a real pseudo-terminal, with the truth of ``rig.truth`` (null = the default truth) and
seed ``record.seed``, then records each experiment of ``record.experiments`` through the real
logger into ``OUT_DIR/<experiment>.mcap`` — exactly what ``rigtwin log`` does on the real rig.
Durations come from ``record.sizes[profile]``. A real rig's logs are added beside these with
``dvc add`` instead (README).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from pipeline.config import (
    LogsParams,
    RecordParams,
    RigParams,
    load_profile,
    load_section,
    sizes_for,
)
from pipeline.errors import ConfigError
from pipeline.experiments.designs import load_design
from pipeline.rig.logger import record
from pipeline.rig.process import start_sim_rig, stop_sim_rig
from pipeline.stages.common import run_stage

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.stages.record", description=__doc__.splitlines()[0])
    ap.add_argument("params", type=Path)
    ap.add_argument("out_dir", type=Path)
    args = ap.parse_args(argv)

    def body() -> None:
        rec: RecordParams = load_section(args.params, "record")
        rig: RigParams = load_section(args.params, "rig")
        logs: LogsParams = load_section(args.params, "logs")
        profile = load_profile(args.params)
        sizes = sizes_for(rec.sizes, profile, f"{args.params}: record")
        if rig.truth is not None and not Path(rig.truth).is_file():
            raise ConfigError(f"{args.params}: rig.truth: no such file {rig.truth!r}")
        designs = [load_design(name) for name in rec.experiments]
        missing = [d.name for d, _ in designs if d.name not in sizes.duration_s]
        if missing:
            raise ConfigError(f"{args.params}: record.sizes.{profile}.duration_s: no duration for {missing[0]!r}")
        args.out_dir.mkdir(parents=True, exist_ok=True)
        proc, port = start_sim_rig(rec.seed, rig.truth)
        try:
            for design, text in designs:
                t0 = time.perf_counter()
                out = args.out_dir / f"{design.name}.mcap"
                stats = record(port, design, text, out, duration_s=sizes.duration_s[design.name], logs=logs,
                               install_signals=False)
                print(f"record: {out}: {stats.samples} samples in {time.perf_counter() - t0:.1f} s "
                      f"({stats.frames_lost} frames lost, {stats.crc_errors} CRC errors)", flush=True)
        finally:
            stop_sim_rig(proc)

    return run_stage("record", body)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())

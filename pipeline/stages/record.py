"""Stage ``record``: the seed paper's three experiments on the virtual rig (000, A2/A3).

``python -m pipeline.stages.record PARAMS OUT_DIR``

Starts ``rigtwin sim-rig --speed 0`` (as fast as the logger keeps up) as a separate process
behind a real pseudo-terminal, with the truth of ``rig.truth`` (null = the default truth) and
seed ``record.seed``, then records each experiment of ``record.experiments`` through the real
logger into ``OUT_DIR/<experiment>.mcap`` — exactly what ``rigtwin log`` does on the real rig.
Durations come from ``record.sizes[profile]``. Every value (the designs, their durations, the
truth file) is checked before ``OUT_DIR`` is made: a bad one writes nothing. A real rig's logs
are added beside these with ``dvc add`` instead (README).
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from pipeline.config import load_profile, load_section, load_sized
from pipeline.errors import ConfigError
from pipeline.experiments.designs import Design, load_design
from pipeline.logs.params import LogsParams
from pipeline.plants.base import load_params
from pipeline.plants.ce150 import CE150TruthParams
from pipeline.rig.logger import record
from pipeline.rig.params import RecordParams, RigParams
from pipeline.rig.process import start_sim_rig, stop_sim_rig
from pipeline.stages.common import stage_main

__all__ = ["Paths", "main", "run"]


@dataclass(frozen=True)
class Paths:
    out_dir: Path


def _designs(params: Path, rec: RecordParams, durations: dict[str, float]) -> list[tuple[Design, str]]:
    """Every design of ``record.experiments``, checked before anything is written: it loads, its
    name (the log's file name) is not another's, it has a duration giving at least 2 samples."""
    out: list[tuple[Design, str]] = []
    where = f"{params}: record.sizes.{load_profile(params)}.duration_s"
    for i, name in enumerate(rec.experiments):
        try:
            design, text = load_design(name)
        except ConfigError as exc:
            raise ConfigError(f"{params}: record.experiments[{i}]: {exc}") from None
        if any(d.name == design.name for d, _ in out):
            raise ConfigError(f"{params}: record.experiments[{i}]: expected a design whose name is not another's "
                              f"(file name <name>.mcap), got {name!r}, named {design.name!r}")
        if design.name not in durations:
            raise ConfigError(f"{where}: no duration for {design.name!r}")
        if dataclasses.replace(design, duration_s=durations[design.name]).samples_per_segment < 2:
            raise ConfigError(f"{where}.{design.name}: expected at least 2 samples (ts {design.ts:g} s), "
                              f"got {durations[design.name]!r}")
        out.append((design, text))
    return out


def run(params: Path, paths: Paths) -> None:
    rec, sizes = load_sized(params, RecordParams)
    rig, logs = load_section(params, RigParams), load_section(params, LogsParams)
    if rig.truth is not None:  # the sim-rig process reads it: read it here first
        if not Path(rig.truth).is_file():
            raise ConfigError(f"{params}: rig.truth: no such file {rig.truth!r}")
        try:
            load_params(CE150TruthParams, rig.truth, "truth")
        except ConfigError as exc:
            raise ConfigError(f"{params}: rig.truth: {exc}") from None
    designs = _designs(params, rec, sizes.duration_s)
    paths.out_dir.mkdir(parents=True, exist_ok=True)
    proc, port = start_sim_rig(rec.seed, rig.truth)
    try:
        for design, text in designs:
            t0 = time.perf_counter()
            out = paths.out_dir / f"{design.name}.mcap"
            stats = record(port, design, text, out, duration_s=sizes.duration_s[design.name], logs=logs,
                           install_signals=False, force=True)  # the stage owns OUT_DIR (DVC empties it)
            print(f"record: {out}: {stats.samples} samples in {time.perf_counter() - t0:.1f} s "
                  f"({stats.frames_lost} frames lost, {stats.crc_errors} CRC errors)", flush=True)
    finally:
        stop_sim_rig(proc)


def main(argv: list[str] | None = None) -> int:
    return stage_main("record", __doc__, run, Paths, argv)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())

"""Stage ``sysid_import`` (benchmarks case): the profile's benchmarks -> MCAP records.

``python -m pipeline.stages.sysid_import PARAMS OUT_DIR``

Reads every file of the profile's benchmarks from ``benchmarks.data`` (null: ``$RIGTWIN_DATA/sysid``),
verified against the catalogue's SHA-256, through the official loader's split
(:func:`pipeline.sysid.case.import_benchmarks`), and writes ``OUT_DIR/<benchmark>/<record>.mcap`` and
``OUT_DIR/manifest.json``. A missing or different file is one line naming it and where it comes from.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.stages.common import stage_main
from pipeline.sysid.case import import_benchmarks
from pipeline.sysid.params import load_case_params


@dataclass(frozen=True)
class Paths:
    out_dir: Path


def run(params: Path, paths: Paths) -> None:
    p, sizes = load_case_params(params)
    manifest = import_benchmarks(p, sizes, paths.out_dir)
    for name, entry in manifest["benchmarks"].items():
        recs = ", ".join(f"{k} {v['samples']}" for k, v in entry["records"].items())
        print(f"sysid_import: {name}: {recs} -> {paths.out_dir / name}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("sysid_import", __doc__, run, Paths, argv, log_progress=True)


if __name__ == "__main__":
    sys.exit(main())

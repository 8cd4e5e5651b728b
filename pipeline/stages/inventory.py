"""Stage ``inventory``: check every MCAP log under a folder before anything ingests it.

``python -m pipeline.stages.inventory LOGS_DIR OUT_JSON``

Writes ``OUT_JSON`` (atomically): ``{"logs": {RELPATH: <rigtwin logs info --json object>},
"messages": total, "problems": {RELPATH: [...]}}``. With ``--check`` (the default in dvc.yaml)
every chunk is CRC-checked. Exits 1, naming the file, when a log is not an MCAP file at all;
damaged-but-readable logs are reported, not fatal (ingest decides what to do with them).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.atomic import write_json
from pipeline.logs.info import inventory
from pipeline.stages.common import stage_main


@dataclass(frozen=True)
class Paths:
    logs_dir: Path
    out: Path
    no_check: bool = field(default=False, metadata={"help": "trust indexes, skip CRC checks"})


def run(paths: Paths) -> None:
    result = inventory(paths.logs_dir, check=not paths.no_check)
    write_json(paths.out, result)
    print(f"inventory: {len(result['logs'])} logs, {result['messages']} messages, "
          f"{len(result['problems'])} with problems -> {paths.out}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("inventory", __doc__, run, Paths, argv, params=False)


if __name__ == "__main__":
    sys.exit(main())

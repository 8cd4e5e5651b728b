"""Stage ``inventory``: check every MCAP log under a folder before anything ingests it.

``python -m pipeline.stages.inventory LOGS_DIR OUT_JSON``

Writes ``OUT_JSON`` (atomically): ``{"logs": {RELPATH: <rigtwin logs info --json object>},
"messages": total, "problems": {RELPATH: [...]}}``. With ``--check`` (the default in dvc.yaml)
every chunk is CRC-checked. Exits 1, naming the file, when a log is not an MCAP file at all;
damaged-but-readable logs are reported, not fatal (ingest decides what to do with them).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.atomic import write_json
from pipeline.errors import RigtwinError
from pipeline.logs.info import log_info
from pipeline.stages.common import run_stage


def inventory(logs_dir: Path, check: bool = True) -> dict:
    logs: dict[str, dict] = {}
    for path in sorted(logs_dir.rglob("*.mcap")):
        info = log_info(path, check=check)
        info["path"] = str(path.relative_to(logs_dir))
        logs[info["path"]] = info
    return {
        "logs": logs,
        "messages": sum(i["messages"] for i in logs.values()),
        "problems": {k: v["problems"] for k, v in logs.items() if v["problems"]},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.stages.inventory", description=__doc__.splitlines()[0])
    ap.add_argument("logs_dir", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--no-check", dest="check", action="store_false", help="trust indexes, skip CRC checks")
    args = ap.parse_args(argv)

    def body() -> None:
        if not args.logs_dir.is_dir():
            raise RigtwinError(f"{args.logs_dir}: not a folder")
        result = inventory(args.logs_dir, args.check)
        write_json(args.out, result)
        print(f"inventory: {len(result['logs'])} logs, {result['messages']} messages, "
              f"{len(result['problems'])} with problems -> {args.out}")

    return run_stage("inventory", body)


if __name__ == "__main__":
    sys.exit(main())

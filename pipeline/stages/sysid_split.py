"""Stage ``sysid_split`` (benchmarks case): the official split, validation carved from the training record.

``python -m pipeline.stages.sysid_split PARAMS DATA_DIR SPLIT_JSON``

:func:`pipeline.sysid.case.make_split`: the end of each training record (``benchmarks.setup.<b>.val_fraction``)
becomes the validation record; the test sets are the loader's, untouched.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.stages.common import stage_main
from pipeline.sysid.case import make_split
from pipeline.sysid.params import load_case_params


@dataclass(frozen=True)
class Paths:
    data_dir: Path
    split: Path


def run(params: Path, paths: Paths) -> None:
    p, _ = load_case_params(params)
    doc = make_split(p, paths.data_dir, paths.split)
    for name, entry in doc["benchmarks"].items():
        parts = "; ".join(f"{t['record']} train {t['train']}, val {t['val']}" for t in entry["train"])
        print(f"sysid_split: {name}: {parts}; tests {', '.join(entry['tests'])}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("sysid_split", __doc__, run, Paths, argv, log_progress=True)


if __name__ == "__main__":
    sys.exit(main())

"""Helpers shared by the stage entry points: log discovery, one-line errors (files: :mod:`pipeline.atomic`)."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path

from pipeline.errors import RigtwinError

__all__ = ["find_logs", "log_key", "run_stage"]


def find_logs(dirs: list[Path]) -> list[tuple[Path, Path]]:
    """Every ``*.mcap`` under ``dirs`` as (base, path), sorted; ``.part`` files are skipped.

    ``base`` is the folders' common parent, so that :func:`log_key` names are unique across them.
    """
    for root in dirs:
        if not root.is_dir():
            raise RigtwinError(f"{root}: not a folder of logs")
    absolute = [d.resolve() for d in dirs]
    base = Path(os.path.commonpath(absolute)) if len(dirs) > 1 else absolute[0].parent
    return [(base, p.resolve()) for root in dirs for p in sorted(root.rglob("*.mcap"))]


def log_key(base: Path, path: Path) -> str:
    """A unique, file-name-safe name of a log: ``raw.virtual.interactions`` for
    ``datasets/raw/virtual/interactions.mcap`` with base ``datasets``."""
    return ".".join(path.relative_to(base).with_suffix("").parts)


def run_stage(name: str, fn: Callable[[], None]) -> int:
    """Run a stage body: rigtwin errors become one line on stderr and exit status 1."""
    try:
        fn()
    except RigtwinError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 1
    return 0

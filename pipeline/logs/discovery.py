"""Finding the MCAP logs of a set of folders, and naming each uniquely.

Contract: :func:`find_logs` returns every finished ``*.mcap`` under the folders (``.part`` files
of a recording in progress are never returned), sorted, each with the folders' common parent;
:func:`log_key` turns a log's path below that parent into a file-name-safe, unique name.
"""

from __future__ import annotations

import os
from pathlib import Path

from pipeline.errors import RigtwinError

__all__ = ["find_logs", "log_key"]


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

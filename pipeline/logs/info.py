"""``rigtwin logs info``: what an MCAP file holds, and what is wrong with it.

:func:`log_info` returns the object of docs/reference.md::

    {"path", "messages", "start_ns", "end_ns", "chunks", "indexed", "profile", "library",
     "channels": [{"topic", "schema_name", "schema_encoding", "message_encoding", "messages"}],
     "metadata": [names], "attachments": [names], "problems": [strings]}

For an indexed file (intact summary that indexes every chunk) the counts come from the summary
without decompressing anything (``check=True`` scans anyway); otherwise every chunk is decompressed and walked (``indexed``
false) and damaged chunks are reported in ``problems`` rather than raised. ``start_ns`` and
``end_ns`` are the first and last message log times (null when there are no messages).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import RigtwinError
from pipeline.logs.container import LogFile, open_log

__all__ = ["inventory", "log_info"]


def _log_times(buf: Any, offsets: np.ndarray) -> np.ndarray:
    """Log times of the Message records at ``offsets`` (vectorised gather of 8 bytes each)."""
    raw = np.frombuffer(buf, dtype=np.uint8)
    idx = (offsets + 15)[:, None] + np.arange(8)
    return np.ascontiguousarray(raw[idx]).view("<u8")[:, 0]


def _scan_counts(log: LogFile) -> tuple[dict[int, int], int | None, int | None]:
    counts: dict[int, int] = {}
    start = end = None
    for block in log.blocks():
        for cid, offs in block.offsets.items():
            counts[cid] = counts.get(cid, 0) + len(offs)
            times = _log_times(block.buf, offs)
            lo, hi = int(times.min()), int(times.max())
            start = lo if start is None else min(start, lo)
            end = hi if end is None else max(end, hi)
    return counts, start, end


def _indexed_counts(log: LogFile) -> tuple[dict[int, int], int | None, int | None] | None:
    stats = log.statistics
    if stats is None:
        return None
    counts = dict(stats.channel_message_counts)
    if sum(counts.values()) != stats.message_count:
        return None
    if stats.message_count == 0:
        return counts, None, None
    return counts, stats.message_start_time, stats.message_end_time


def log_info(path: str | os.PathLike[str], *, check: bool = False) -> dict[str, Any]:
    """Describe the MCAP file at ``path`` (see the module docstring).

    With ``check`` every chunk is decompressed and CRC-checked even when the file is indexed
    (counts then come from the scan, and damaged chunks appear in ``problems``).
    """
    with open_log(path, skip_bad_chunks=True) as log:
        if log.indexed:
            log.scan_all()  # learns schemas/channels the summary does not repeat (a no-op if it does)
        result = _indexed_counts(log) if log.indexed and not check else None
        indexed = log.indexed and (check or result is not None)
        if result is None:
            result = _scan_counts(log)
        counts, start, end = result
        channels = []
        for cid in sorted(log.channels):
            ch = log.channels[cid]
            schema = log.schemas.get(ch.schema_id)
            channels.append({
                "id": cid,
                "topic": ch.topic,
                "schema_name": schema.name if schema else "",
                "schema_encoding": schema.encoding if schema else "",
                "message_encoding": ch.message_encoding,
                "messages": int(counts.get(cid, 0)),
            })
        orphans = sorted(set(counts) - set(log.channels))
        problems = list(log.problems)
        if orphans:
            lost = sum(counts[c] for c in orphans)
            problems.append(f"{lost} messages on channel ids {orphans} that are never defined")
        for ch in channels:
            if log.channels[ch["id"]].schema_id and not ch["schema_name"]:
                problems.append(f"topic {ch['topic']}: schema id {log.channels[ch['id']].schema_id} is never defined")
        return {
            "path": str(Path(path)),
            "messages": int(sum(counts.values())),
            "start_ns": start,
            "end_ns": end,
            "chunks": len(log.chunks),
            "indexed": indexed,
            "profile": log.profile,
            "library": log.library,
            "channels": channels,
            "metadata": [name for name, _ in log.metadata],
            "attachments": [a.name for a in log.attachments],
            "problems": list(dict.fromkeys(problems)),
        }


def inventory(logs_dir: Path, check: bool = True) -> dict[str, Any]:
    """:func:`log_info` of every ``*.mcap`` under ``logs_dir``: ``{"logs": {RELPATH: info},
    "messages": total, "problems": {RELPATH: [...]}}`` (RELPATH relative to ``logs_dir``)."""
    if not logs_dir.is_dir():
        raise RigtwinError(f"{logs_dir}: not a folder")
    logs: dict[str, dict[str, Any]] = {}
    for path in sorted(logs_dir.rglob("*.mcap")):
        info = log_info(path, check=check)
        info["path"] = str(path.relative_to(logs_dir))
        logs[info["path"]] = info
    return {
        "logs": logs,
        "messages": sum(i["messages"] for i in logs.values()),
        "problems": {k: v["problems"] for k, v in logs.items() if v["problems"]},
    }

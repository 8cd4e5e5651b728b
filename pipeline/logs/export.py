"""``rigtwin logs export``: MCAP topics to parquet, written atomically.

:func:`export_parquet` writes one parquet file per topic into a folder (file name from the
topic: ``/rig/sample`` -> ``rig.sample.parquet``), or a single parquet file when exactly one topic
is chosen and the output path ends in ``.parquet``. Every file is written to a temporary name
and renamed, so an interrupted export leaves no half-written parquet. Column units (fixed-layout
streams) and the source file go into the parquet key-value metadata (``rigtwin.units``,
``rigtwin.source``, ``rigtwin.topic``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import polars as pl

from pipeline.atomic import atomic_file
from pipeline.errors import LogWriteError, UnknownTopicError
from pipeline.logs.conventions import topic_file_stem
from pipeline.logs.reader import LogData, TopicData, read_log

__all__ = ["export_parquet", "write_parquet_atomic"]


def write_parquet_atomic(frame: pl.DataFrame, path: Path, metadata: dict[str, str] | None = None) -> None:
    """Write ``frame`` to ``path`` atomically (:func:`pipeline.atomic.atomic_file`); an OS error is a
    :class:`LogWriteError` naming the file."""
    try:
        with atomic_file(path, "wb") as fh:
            frame.write_parquet(fh, metadata=metadata)
    except OSError as exc:
        raise LogWriteError(path, f"cannot write parquet: {exc.strerror or exc}") from None


def _kv(data: LogData, td: TopicData) -> dict[str, str]:
    return {
        "rigtwin.source": str(data.path),
        "rigtwin.topic": td.topic,
        "rigtwin.schema": td.schema_name,
        "rigtwin.units": json.dumps(td.units),
    }


def export_parquet(src: str | os.PathLike[str], out: str | os.PathLike[str],
                   topics: Sequence[str] | None = None) -> dict[str, Path]:
    """Export topics of ``src`` to parquet under ``out``; returns topic -> written path."""
    out = Path(out)
    data = read_log(src, topics=list(topics) if topics else None)
    single = out.suffix == ".parquet"
    if single and len(data.topics) != 1:
        raise UnknownTopicError(
            src, f"output {out} is one parquet file, so name exactly one topic with --topic "
            f"(the log has {len(data.topics)}: {sorted(data.topics)})",
        )
    written: dict[str, Path] = {}
    stems: dict[str, str] = {}
    for topic, td in data.topics.items():
        if single:
            target = out
        else:
            stem = topic_file_stem(topic)
            if stem in stems:
                stem = f"{stem}.{len(stems)}"
            stems[stem] = topic
            target = out / f"{stem}.parquet"
        write_parquet_atomic(td.frame, target, _kv(data, td))
        written[topic] = target
    return written

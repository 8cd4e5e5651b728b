"""``rigtwin logs export``: MCAP topics to parquet, written atomically.

:func:`export_parquet` writes one parquet file per topic into a folder (file name from the
topic: ``/rig/sample`` -> ``rig.sample.parquet``), or a single parquet file when exactly one topic
is chosen and the output path ends in ``.parquet``. Every file is written to a temporary name
and renamed, so an interrupted export leaves no half-written parquet. Column units (fixed-layout
streams) and the source file go into the parquet key-value metadata (``rigtwin.units``,
``rigtwin.source``, ``rigtwin.topic``).

:func:`export_log` is the CLI's variant: a truncated or damaged file exports its readable
messages (bad chunks skipped) and the :class:`ExportResult` says what could not be read
(:func:`pipeline.logs.recovery.count_loss`: a lossy result is the CLI's exit status 3). A file
that the reader reports no problem with is not read twice; a damaged one is walked a second time
to count what is missing.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import polars as pl

from pipeline.atomic import atomic_file
from pipeline.errors import LogWriteError, UnknownTopicError
from pipeline.logs.conventions import topic_file_stem
from pipeline.logs.container import open_log
from pipeline.logs.reader import LogData, TopicData, read_log, topic_channels
from pipeline.logs.recovery import Loss, count_loss

__all__ = ["ExportResult", "export_log", "export_parquet", "write_parquet_atomic"]


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_log` wrote (topic -> parquet path), the messages in it, and the loss."""

    written: dict[str, Path]
    messages: int
    loss: Loss
    problems: tuple[str, ...]

    def summary(self, src: str | os.PathLike[str]) -> str:
        return f"{src}: exported {self.messages} messages; {self.loss.describe('could not be read')}"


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
    """Export topics of ``src`` to parquet under ``out``; returns topic -> written path.

    A corrupt chunk raises :class:`~pipeline.errors.CorruptChunkError` (:func:`export_log` skips it)."""
    return _write(read_log(src, topics=list(topics) if topics else None), src, Path(out))


def export_log(src: str | os.PathLike[str], out: str | os.PathLike[str],
               topics: Sequence[str] | None = None) -> ExportResult:
    """Export the readable messages of ``src`` (bad chunks skipped) and count what is missing."""
    data = read_log(src, topics=list(topics) if topics else None, skip_bad_chunks=True)
    written = _write(data, src, Path(out))
    read = sum(td.frame.height for td in data.topics.values())
    loss = Loss(0)
    if data.problems or not data.indexed:
        with open_log(src, skip_bad_chunks=True) as log:
            located: dict[int, int] = {}
            for block in log.blocks():  # decompresses every chunk: the bad ones become known
                for cid, offs in block.offsets.items():
                    located[cid] = located.get(cid, 0) + len(offs)
            if topics:
                channels = [c.id for t in topics for c in topic_channels(log).get(t, [])]
                loss = count_loss(log, read, channels)
            else:  # messages on a channel that is never defined cannot be exported either
                loss = count_loss(log, read, unusable=sum(n for c, n in located.items() if c not in log.channels))
    return ExportResult(written, read, loss, tuple(data.problems))


def _write(data: LogData, src: str | os.PathLike[str], out: Path) -> dict[str, Path]:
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

"""Salvage a damaged MCAP file into a fully indexed one (``rigtwin logs recover``).

:func:`recover` walks the damaged file linearly (never trusting its summary), keeps every message
of every complete chunk with a good CRC (and every complete top-level message), together with the
schemas, channels, metadata records and attachments it finds, and writes them to a new, fully
indexed file (a temporary file beside ``OUT``, renamed to ``OUT`` when done: :mod:`pipeline.atomic`).
The header's profile and library are preserved. ``OUT`` is never the input, not even a link to it
(:class:`~pipeline.errors.OutputError` before anything is read).

Loss accounting (:func:`count_loss`, :class:`Loss`; ``rigtwin logs export`` uses it too):
``messages`` counts the messages known to be gone — from the file's own Statistics when its
summary survived, else from the MessageIndex records of skipped chunks and the complete message
records inside a cut-off or corrupt chunk (zstd and lz4 streams are decoded as far as they go).
``uncounted`` says where more may be gone that nobody can count: a data section cut before its
end (with the bytes that could not be used), a bad chunk whose records could not all be walked.
A result is lossy when either is non-empty, and its summary says so: ``recovered N messages
(M lost)``, ``(at least M lost: ...)`` or ``(an unknown number lost: ...)``. The CLI exit codes
follow the official MCAP CLI: 0 nothing lost, 3 some lost, 1 nothing recoverable.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable, Collection
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, Writer

from pipeline.atomic import atomic_path, check_output
from pipeline.errors import LogWriteError
from pipeline.logs.container import ChunkRef, LogFile, Op, open_log

__all__ = ["Loss", "RecoveryResult", "count_loss", "recover"]


@dataclass(frozen=True)
class Loss:
    """What of a log could not be read: ``messages`` known to be gone, and ``uncounted``: why
    more may be gone (module docstring)."""

    messages: int
    uncounted: tuple[str, ...] = ()

    @property
    def lossy(self) -> bool:
        return self.messages > 0 or bool(self.uncounted)

    def count(self) -> str:
        """``"12"``, ``"at least 12"`` or ``"an unknown number"``."""
        if not self.uncounted:
            return str(self.messages)
        return f"at least {self.messages}" if self.messages else "an unknown number"

    def describe(self, verb: str = "lost") -> str:
        """``"12 lost"``, ``"at least 12 lost: the file is cut at byte ..."``."""
        detail = "; ".join(self.uncounted)
        return f"{self.count()} {verb}" + (f": {detail}" if detail else "")


@dataclass(frozen=True)
class RecoveryResult:
    """Outcome of :func:`recover`."""

    recovered: int
    loss: Loss
    problems: tuple[str, ...]

    @property
    def lost(self) -> int:
        """Messages known to be lost (more may be: :attr:`Loss.uncounted`)."""
        return self.loss.messages

    @property
    def lossy(self) -> bool:
        return self.loss.lossy

    @property
    def exit_code(self) -> int:
        """0: nothing lost; 3: some lost; 1: nothing recoverable (official MCAP CLI)."""
        if self.recovered == 0 and self.lossy:
            return 1
        return 3 if self.lossy else 0

    def summary(self) -> str:
        return f"recovered {self.recovered} messages ({self.loss.describe()})"


def _partial_records(chunk: ChunkRef, data: memoryview, keep: Callable[[int], bool]) -> tuple[int, bool]:
    """Complete Message records (of the channels ``keep`` accepts) in the decodable prefix of a
    damaged chunk body, and whether the whole body could be decoded and walked."""
    try:
        if chunk.compression == "zstd":
            import zstandard

            raw = zstandard.ZstdDecompressor().decompressobj().decompress(bytes(data))
        elif chunk.compression == "lz4":
            import lz4.frame

            raw = lz4.frame.LZ4FrameDecompressor().decompress(bytes(data))
        else:
            raw = bytes(data)
    except Exception:  # noqa: BLE001 - a damaged stream: count what came out before the damage
        return 0, False
    n, pos = 0, 0
    while pos + 9 <= len(raw):
        opcode, length = struct.unpack_from("<BQ", raw, pos)
        if pos + 9 + length > len(raw):
            break
        if opcode == Op.MESSAGE and length >= 2 and keep(struct.unpack_from("<H", raw, pos + 9)[0]):
            n += 1
        pos += 9 + length
    return n, pos == len(raw) == chunk.uncompressed_size


def _cut_chunk(log: LogFile) -> ChunkRef | None:
    """The chunk record that the cut fell into, if the file was cut inside one."""
    pos = log.truncated_at
    if pos is None or pos + 9 > log.size:
        return None
    opcode, length = struct.unpack_from("<BQ", log.buf, pos)
    if opcode != Op.CHUNK:
        return None
    head = pos + 9
    try:
        usize = struct.unpack_from("<Q", log.buf, head + 16)[0]
        crc = struct.unpack_from("<I", log.buf, head + 24)[0]
        clen = struct.unpack_from("<I", log.buf, head + 28)[0]
        compression = bytes(log.buf[head + 32 : head + 32 + clen]).decode()
        body = head + 32 + clen + 8
    except (struct.error, UnicodeDecodeError):
        return None
    if body > log.size:
        return None
    return ChunkRef(pos, length + 9, 0, 0, usize, crc, compression, memoryview(log.buf)[body:])


def count_loss(log: LogFile, read: int, channels: Collection[int] | None = None, unusable: int = 0) -> Loss:
    """What of ``log`` could not be read, once its blocks have been walked (so that its bad chunks
    are known; open it with ``skip_bad_chunks=True``).

    ``read``: messages of ``channels`` (default: every channel) that were read; ``unusable``:
    messages that were located but could not be used (e.g. on a channel that is never defined).
    """
    keep: Callable[[int], bool] = (lambda cid: True) if channels is None else set(channels).__contains__
    counted, uncounted = unusable, []
    by_offset = {c.offset: c for c in log.chunks}
    for off in log.bad_chunks:
        chunk = by_offset[off]
        if chunk.message_indexes:
            counted += sum(struct.unpack_from("<I", log.buf, pos + 11)[0] // 16
                           for cid, (pos, _) in chunk.message_indexes.items() if keep(cid))
            continue
        n, whole = _partial_records(chunk, chunk.data, keep)
        counted += n
        if not whole:
            uncounted.append(f"chunk at byte offset {off} ({chunk.length} bytes) is unreadable past its first {n} messages")
    cut = _cut_chunk(log)
    if cut is not None:
        counted += _partial_records(cut, cut.data, keep)[0]
    if log.truncated_at is not None and not log.has_data_end:
        rest = log.size - log.truncated_at
        uncounted.append(f"the file is cut at byte {log.truncated_at}, its last {rest} bytes unreadable" if rest
                         else f"the file ends at byte {log.size} before its data section does")
    known = 0
    if log.statistics is not None:
        stats = log.statistics
        known = stats.message_count if channels is None else sum(stats.channel_message_counts.get(c, 0) for c in channels)
    return Loss(max(counted, known - read), tuple(uncounted))


def _write(log: LogFile, messages: list[tuple[int, int, int, int, bytes]], dst: Path, compression: str) -> int:
    """Write the schemas, channels, ``messages``, metadata and attachments of ``log`` to ``dst``
    (atomically); returns the messages written (those whose channel and schema are known)."""
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
    with atomic_path(dst) as part, open(part, "wb") as f:
        w = Writer(f, compression=comp)
        w.start(profile=log.profile, library=log.library or "rigtwin recover")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for cid in sorted(log.channels):
            ch = log.channels[cid]
            sid = 0
            if ch.schema_id:
                rec = log.schemas.get(ch.schema_id)
                if rec is None:
                    continue
                if rec.id not in schema_ids:
                    schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                sid = schema_ids[rec.id]
            channel_ids[cid] = w.register_channel(ch.topic, ch.message_encoding, sid, ch.metadata)
        recovered = 0
        for cid, seq, log_time, pub_time, data in messages:
            new = channel_ids.get(cid)
            if new is None:
                continue
            w.add_message(new, log_time, data, pub_time, seq)
            recovered += 1
        for name, values in log.metadata:
            w.add_metadata(name, values)
        for a in log.attachments:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        w.finish()
        f.flush()
    return recovered


def recover(src: str | os.PathLike[str], dst: str | os.PathLike[str], *,
            compression: str = "zstd") -> RecoveryResult:
    """Rewrite what can be read of ``src`` into an indexed file at ``dst`` (never ``src`` itself)."""
    dst = check_output(dst, force=True, inputs=(src,))
    with open_log(src, skip_bad_chunks=True) as log:
        log.indexed = False  # a recovery never trusts the summary
        messages = list(log.iter_messages())
        try:
            recovered = _write(log, messages, dst, compression)
        except OSError as exc:
            raise LogWriteError(dst, f"cannot write the recovered file: {exc.strerror or exc}") from None
        # messages whose channel (or schema) is gone are unusable
        loss = count_loss(log, recovered, unusable=len(messages) - recovered)
        problems = tuple(dict.fromkeys(log.problems))
    return RecoveryResult(recovered, loss, problems)

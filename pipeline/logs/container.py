"""Low-level MCAP container access: record walk, chunks, message locations, salvage.

This module knows the MCAP *container* (records, chunks, indexes) and nothing about message
encodings. It is the one place that touches raw bytes; both readers (the generic decoders in
:mod:`pipeline.logs.reader` and the columnar fast path in :mod:`pipeline.logs.fastpath`) get
their messages from it as *blocks*: a buffer (a decompressed chunk, or the file itself for
messages outside chunks) plus, per channel, a numpy array of the byte offsets of that channel's
Message records in the buffer, in file order.

Contract
- :func:`open_log` maps the file read-only and walks its top-level records once (cheap: chunk
  bodies are skipped, not decompressed). It never raises on a damaged *tail*: a file cut at any
  byte (a killed writer) yields every record before the cut, and the cut is reported in
  :attr:`LogFile.problems`. It raises :class:`~pipeline.errors.NotMcapError` for a file that
  does not start with the MCAP magic, :class:`~pipeline.errors.LogNotFoundError` /
  :class:`~pipeline.errors.LogReadError` when it cannot be opened.
- The summary section (when the footer is intact) is used only if it indexes every chunk; then
  ``indexed`` is true, counts come from its Statistics and message locations from the
  MessageIndex records. Otherwise every chunk is decompressed and walked ("linear scan").
- Chunks whose CRC does not match, or that fail to decompress, raise
  :class:`~pipeline.errors.CorruptChunkError` naming the chunk's byte offset, unless the caller
  passes ``skip_bad_chunks=True``; then the chunk is skipped and reported in ``problems``.
- Times are integer nanoseconds (uint64), as in the file.
"""

from __future__ import annotations

import collections
import itertools
import mmap
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import CorruptChunkError, LogNotFoundError, LogReadError, NotMcapError

__all__ = [
    "MAGIC",
    "Op",
    "SchemaRec",
    "ChannelRec",
    "ChunkRef",
    "Block",
    "LogFile",
    "open_log",
    "MESSAGE_HEADER_SIZE",
]

MAGIC = b"\x89MCAP0\r\n"
#: opcode (1) + record length (8) + channel id (2) + sequence (4) + log time (8) + publish time (8)
MESSAGE_HEADER_SIZE = 31


class Op:
    """MCAP record opcodes (spec: https://mcap.dev/spec)."""

    HEADER = 0x01
    FOOTER = 0x02
    SCHEMA = 0x03
    CHANNEL = 0x04
    MESSAGE = 0x05
    CHUNK = 0x06
    MESSAGE_INDEX = 0x07
    CHUNK_INDEX = 0x08
    ATTACHMENT = 0x09
    ATTACHMENT_INDEX = 0x0A
    STATISTICS = 0x0B
    METADATA = 0x0C
    METADATA_INDEX = 0x0D
    SUMMARY_OFFSET = 0x0E
    DATA_END = 0x0F


_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


def _whole_messages(raw: np.ndarray, offsets: np.ndarray, cid: int) -> bool:
    """Whether a whole Message record of channel ``cid`` starts at every offset (all within ``raw``)."""
    head = raw[(offsets[:, None] + np.arange(MESSAGE_HEADER_SIZE - 20))]  # opcode, length, channel id
    lengths = np.ascontiguousarray(head[:, 1:9]).view("<u8")[:, 0]
    channels = np.ascontiguousarray(head[:, 9:11]).view("<u2")[:, 0]
    return bool(np.all(head[:, 0] == Op.MESSAGE) and np.all(lengths >= MESSAGE_HEADER_SIZE - 9)
                and np.all(lengths <= (raw.size - 9 - offsets).astype(np.uint64)) and np.all(channels == cid))


class _Short(Exception):
    """A record's content ended before its fields did (a corrupt length)."""


class _Cursor:
    """Reads little-endian MCAP primitives from ``buf[pos:end]``."""

    __slots__ = ("buf", "pos", "end")

    def __init__(self, buf: Any, pos: int, end: int) -> None:
        self.buf, self.pos, self.end = buf, pos, end

    def _take(self, n: int) -> int:
        p = self.pos
        if p + n > self.end:
            raise _Short
        self.pos = p + n
        return p

    def u16(self) -> int:
        return struct.unpack_from("<H", self.buf, self._take(2))[0]

    def u32(self) -> int:
        return struct.unpack_from("<I", self.buf, self._take(4))[0]

    def u64(self) -> int:
        return struct.unpack_from("<Q", self.buf, self._take(8))[0]

    def raw(self, n: int) -> memoryview:
        p = self._take(n)
        return memoryview(self.buf)[p : p + n]

    def string(self) -> str:
        n = self.u32()
        return bytes(self.raw(n)).decode("utf-8", errors="replace")

    def bytes32(self) -> bytes:
        return bytes(self.raw(self.u32()))

    def string_map(self) -> dict[str, str]:
        n = self.u32()
        stop = self.pos + n
        if stop > self.end:
            raise _Short
        out: dict[str, str] = {}
        while self.pos < stop:
            k = self.string()
            out[k] = self.string()
        return out


@dataclass(frozen=True)
class SchemaRec:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class ChannelRec:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class ChunkRef:
    """A complete Chunk record in the file (its body is not decompressed until asked)."""

    offset: int  # byte offset of the record's opcode in the file
    length: int  # whole record length, opcode and length field included
    message_start_time: int
    message_end_time: int
    uncompressed_size: int
    uncompressed_crc: int
    compression: str
    data: memoryview = field(repr=False)
    #: channel id -> (offset, length) of its MessageIndex record, from the records after the chunk
    message_indexes: dict[int, tuple[int, int]] = field(default_factory=dict)


@dataclass
class Block:
    """Messages of one chunk (or of the top level): a buffer and per-channel record offsets."""

    buf: Any  # bytes-like; Message records start at the offsets below
    offsets: dict[int, np.ndarray]  # channel id -> int64 offsets, file order
    chunk_offset: int | None  # the chunk's byte offset in the file, None for top-level messages


@dataclass
class Statistics:
    message_count: int
    schema_count: int
    channel_count: int
    attachment_count: int
    metadata_count: int
    chunk_count: int
    message_start_time: int
    message_end_time: int
    channel_message_counts: dict[int, int]


@dataclass
class Attachment:
    name: str
    media_type: str
    log_time: int
    create_time: int
    data: bytes = field(repr=False)


@dataclass
class ChunkIndex:
    chunk_start_offset: int
    chunk_length: int
    message_index_offsets: dict[int, int]


class LogFile:
    """An opened MCAP file. Use :func:`open_log`; close it (or use ``with``) when done."""

    def __init__(self, path: Path, buf: Any, mm: mmap.mmap | None, skip_bad_chunks: bool,
                 threads: int = 1) -> None:
        self.threads = max(1, threads)
        self.path = path
        self.buf = buf
        self._mmap = mm
        self.skip_bad_chunks = skip_bad_chunks
        self.size = len(buf)
        self.profile = ""
        self.library = ""
        self.schemas: dict[int, SchemaRec] = {}
        self.channels: dict[int, ChannelRec] = {}
        self.chunks: list[ChunkRef] = []
        self.metadata: list[tuple[str, dict[str, str]]] = []
        self.attachments: list[Attachment] = []
        self.statistics: Statistics | None = None
        self.chunk_indexes: list[ChunkIndex] = []
        self.top_level_messages: dict[int, list[int]] = {}
        self.problems: list[str] = []
        self.has_footer = False
        self.has_summary = False
        self.has_data_end = False
        self.truncated_at: int | None = None  # offset of the first byte that could not be used
        self.bad_chunks: list[int] = []
        self._walked_chunks: dict[int, tuple[bytes, dict[int, np.ndarray]]] = {}
        self._walk()
        self.indexed = self._check_indexed()

    # --- context management ----------------------------------------------------------------
    def close(self) -> None:
        self._walked_chunks.clear()
        self.buf = b""
        if self._mmap is not None:
            try:
                self._mmap.close()
            except BufferError:  # a caller still holds a view; the GC closes it later
                pass
            self._mmap = None

    def __enter__(self) -> LogFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- the top-level walk ----------------------------------------------------------------
    def _walk(self) -> None:
        buf, size = self.buf, self.size
        pos = len(MAGIC)
        in_summary = False
        last_chunk: ChunkRef | None = None
        while True:
            if pos + 9 > size:
                if pos < size or not self.has_footer:
                    self._truncated(pos, "the file ends inside a record header" if pos < size else "the file ends without a footer")
                return
            opcode, length = _REC.unpack_from(buf, pos)
            start, end = pos + 9, pos + 9 + length
            if end > size:
                what = "a chunk" if opcode == Op.CHUNK else f"a record (opcode 0x{opcode:02x})"
                self._truncated(pos, f"{what} at byte offset {pos} is incomplete ({length} bytes declared, {size - start} present)")
                return
            cur = _Cursor(buf, start, end)
            try:
                if opcode == Op.CHUNK:
                    last_chunk = self._read_chunk(cur, pos, end - pos)
                    self.chunks.append(last_chunk)
                elif opcode == Op.MESSAGE_INDEX:
                    cid, entries = cur.u16(), cur.u32()
                    if entries % 16 or entries > end - cur.pos:
                        self.problems.append(f"message index at byte offset {pos} is malformed: {entries} bytes of "
                                             f"entries declared, {end - cur.pos} present; its chunk is walked instead")
                    elif last_chunk is not None:
                        last_chunk.message_indexes[cid] = (pos, end - pos)
                elif opcode == Op.MESSAGE:
                    if length < MESSAGE_HEADER_SIZE - 9:
                        self.problems.append(f"message at byte offset {pos} is malformed: {length} bytes, expected "
                                             f">= {MESSAGE_HEADER_SIZE - 9}; skipped")
                    else:
                        self.top_level_messages.setdefault(cur.u16(), []).append(pos)
                    last_chunk = None
                elif opcode == Op.SCHEMA:
                    self._add_schema(cur)
                elif opcode == Op.CHANNEL:
                    self._add_channel(cur)
                elif opcode == Op.HEADER:
                    self.profile = cur.string()
                    self.library = cur.string()
                elif opcode == Op.METADATA and not in_summary:
                    name = cur.string()
                    self.metadata.append((name, cur.string_map()))
                elif opcode == Op.ATTACHMENT and not in_summary:
                    log_time, create_time = cur.u64(), cur.u64()
                    name, media_type = cur.string(), cur.string()
                    data = bytes(cur.raw(cur.u64()))
                    self.attachments.append(Attachment(name, media_type, log_time, create_time, data))
                elif opcode == Op.DATA_END:
                    self.has_data_end = True
                    in_summary = True
                    last_chunk = None
                elif opcode == Op.STATISTICS:
                    self.statistics = self._read_statistics(cur)
                    self.has_summary = True
                elif opcode == Op.CHUNK_INDEX:
                    self.chunk_indexes.append(self._read_chunk_index(cur))
                    self.has_summary = True
                elif opcode == Op.FOOTER:
                    self.has_footer = True
                    if buf[end : end + len(MAGIC)] != MAGIC:
                        self.problems.append(f"no closing magic after the footer at byte offset {pos}")
                    return
            except _Short:
                self._truncated(pos, f"record (opcode 0x{opcode:02x}) at byte offset {pos} is malformed: its fields run past its length")
                return
            pos = end

    def _truncated(self, pos: int, why: str) -> None:
        self.truncated_at = pos
        self.problems.append(f"truncated at byte {pos} of {self.size}: {why}; everything before it is kept")

    def _add_schema(self, cur: _Cursor) -> None:
        sid = cur.u16()
        name, encoding = cur.string(), cur.string()
        data = cur.bytes32()
        self.schemas.setdefault(sid, SchemaRec(sid, name, encoding, data))

    def _add_channel(self, cur: _Cursor) -> None:
        cid, sid = cur.u16(), cur.u16()
        topic, enc = cur.string(), cur.string()
        self.channels.setdefault(cid, ChannelRec(cid, sid, topic, enc, cur.string_map()))

    @staticmethod
    def _read_chunk(cur: _Cursor, offset: int, length: int) -> ChunkRef:
        start, end = cur.u64(), cur.u64()
        usize, crc = cur.u64(), cur.u32()
        compression = cur.string()
        data = cur.raw(cur.u64())
        return ChunkRef(offset, length, start, end, usize, crc, compression, data)

    @staticmethod
    def _read_statistics(cur: _Cursor) -> Statistics:
        vals = (cur.u64(), cur.u16(), cur.u32(), cur.u32(), cur.u32(), cur.u32(), cur.u64(), cur.u64())
        n = cur.u32()
        stop = cur.pos + n
        counts: dict[int, int] = {}
        while cur.pos < stop:
            cid = cur.u16()
            counts[cid] = cur.u64()
        return Statistics(*vals, channel_message_counts=counts)

    @staticmethod
    def _read_chunk_index(cur: _Cursor) -> ChunkIndex:
        cur.u64(), cur.u64()
        chunk_start, chunk_length = cur.u64(), cur.u64()
        n = cur.u32()
        stop = cur.pos + n
        offsets: dict[int, int] = {}
        while cur.pos < stop:
            cid = cur.u16()
            offsets[cid] = cur.u64()
        return ChunkIndex(chunk_start, chunk_length, offsets)

    def _check_indexed(self) -> bool:
        """True when the summary indexes every chunk and every message in a chunk."""
        if not (self.has_footer and self.has_summary):
            return False
        by_offset = {ci.chunk_start_offset: ci for ci in self.chunk_indexes}
        if len(by_offset) != len(self.chunks):
            return False
        for chunk in self.chunks:
            ci = by_offset.get(chunk.offset)
            if ci is None or set(ci.message_index_offsets) != set(chunk.message_indexes):
                return False
            if not ci.message_index_offsets and self._chunk_has_messages(chunk):
                return False  # a chunk with messages but no MessageIndex records
        if self.statistics is not None and self.statistics.chunk_count != len(self.chunks):
            return False
        return True

    def _chunk_has_messages(self, chunk: ChunkRef) -> bool:
        """Whether a chunk without MessageIndex records holds messages anyway.

        Its time range only tells when it is non-zero (messages may well be logged at time 0),
        so otherwise the chunk (normally a small one with only Schema/Channel records) is walked.
        """
        if chunk.message_start_time != 0 or chunk.message_end_time != 0:
            return True
        try:
            data = self.decompress(chunk)
        except CorruptChunkError:
            return True  # unreadable: leave it to the linear scan, which reports it
        return data is None or bool(self.walk_chunk(chunk, data))

    # --- chunk bodies ----------------------------------------------------------------------
    @staticmethod
    def _inflate(chunk: ChunkRef, validate_crc: bool) -> bytes | memoryview | str:
        """The chunk's records, or a string saying why they cannot be had (no side effects).

        Runs in worker threads: zstandard, lz4 and zlib.crc32 release the GIL on large buffers.
        """
        try:
            if chunk.compression == "zstd":
                import zstandard

                data: bytes | memoryview = zstandard.ZstdDecompressor().decompress(
                    chunk.data, max_output_size=chunk.uncompressed_size
                )
            elif chunk.compression == "lz4":
                import lz4.frame

                data = lz4.frame.decompress(chunk.data)
            elif chunk.compression == "":
                data = chunk.data
            else:
                return f"unsupported compression {chunk.compression!r} (expected zstd, lz4 or none)"
        except Exception as exc:  # noqa: BLE001 - zstandard.ZstdError, RuntimeError from lz4
            return f"{chunk.compression} decompression failed: {exc}"
        if len(data) != chunk.uncompressed_size:
            return f"uncompressed size expected {chunk.uncompressed_size} bytes, got {len(data)}"
        if validate_crc and chunk.uncompressed_crc != 0:
            crc = zlib.crc32(data)
            if crc != chunk.uncompressed_crc:
                return f"CRC mismatch: expected 0x{chunk.uncompressed_crc:08x}, got 0x{crc:08x}"
        return data

    def decompress(self, chunk: ChunkRef, validate_crc: bool = True) -> bytes | memoryview | None:
        """The chunk's records; None when it is bad and ``skip_bad_chunks`` is set."""
        data = self._inflate(chunk, validate_crc)
        return self._bad_chunk(chunk, data) if isinstance(data, str) else data

    def _inflated(self, chunks: list[ChunkRef]) -> Iterator[tuple[ChunkRef, bytes | memoryview | None]]:
        """Decompress ``chunks`` in order, ``threads`` at a time with a bounded read-ahead.

        Yields one ``(chunk, data)`` per chunk, ``data`` None for a skipped bad chunk.
        """
        if self.threads <= 1 or len(chunks) < 4:
            for chunk in chunks:
                yield chunk, self.decompress(chunk)
            return
        from concurrent.futures import ThreadPoolExecutor

        window = 2 * self.threads
        with ThreadPoolExecutor(self.threads, thread_name_prefix="mcap-inflate") as pool:
            pending: collections.deque = collections.deque()
            it = iter(chunks)
            for chunk in itertools.islice(it, window):
                pending.append((chunk, pool.submit(self._inflate, chunk, True)))
            while pending:
                chunk, fut = pending.popleft()
                nxt = next(it, None)
                if nxt is not None:
                    pending.append((nxt, pool.submit(self._inflate, nxt, True)))
                data = fut.result()
                yield chunk, (self._bad_chunk(chunk, data) if isinstance(data, str) else data)

    def _bad_chunk(self, chunk: ChunkRef, why: str) -> None:
        if not self.skip_bad_chunks:
            raise CorruptChunkError(self.path, chunk.offset, why)
        if chunk.offset not in self.bad_chunks:
            self.bad_chunks.append(chunk.offset)
            self.problems.append(f"chunk at byte offset {chunk.offset} skipped: {why}")
        return None

    def walk_chunk(self, chunk: ChunkRef, data: Any) -> dict[int, np.ndarray]:
        """Walk a decompressed chunk's records: learn its schemas/channels, locate messages."""
        offsets: dict[int, list[int]] = {}
        pos, size = 0, len(data)
        unpack = _REC.unpack_from
        while pos + 9 <= size:
            opcode, length = unpack(data, pos)
            end = pos + 9 + length
            if end > size:
                break
            if opcode == Op.MESSAGE:
                if length >= 22:
                    offsets.setdefault(struct.unpack_from("<H", data, pos + 9)[0], []).append(pos)
            elif opcode in (Op.SCHEMA, Op.CHANNEL):
                try:
                    (self._add_schema if opcode == Op.SCHEMA else self._add_channel)(_Cursor(data, pos + 9, end))
                except _Short:
                    pass
            pos = end
        if pos != size:
            self.problems.append(f"chunk at byte offset {chunk.offset}: its records end {size - pos} bytes early")
        return {cid: np.asarray(v, dtype=np.int64) for cid, v in offsets.items()}

    def _indexed_offsets(self, chunk: ChunkRef, data: Any) -> dict[int, np.ndarray] | None:
        """Per channel, the offsets the chunk's MessageIndex records give, in file order; None when
        one of them does not point at a whole Message record of its channel in ``data``."""
        raw = np.frombuffer(data, dtype=np.uint8)
        out: dict[int, np.ndarray] = {}
        for cid, (pos, _length) in chunk.message_indexes.items():
            n = struct.unpack_from("<I", self.buf, pos + 11)[0] // 16
            pairs = np.frombuffer(self.buf, dtype="<u8", count=2 * n, offset=pos + 15)
            offs = pairs[1::2]
            if n and int(offs.max()) > raw.size - MESSAGE_HEADER_SIZE:
                return None
            offs = offs.astype(np.int64)
            if n > 1 and np.any(np.diff(offs) < 0):
                offs = np.sort(offs)  # MessageIndex is in log-time order; we want file order
            if n and not _whole_messages(raw, offs, cid):
                return None
            out[cid] = offs
        return out

    def indexed_count(self, channel_ids: Iterable[int]) -> int | None:
        """Messages of these channels per the MessageIndex records (None when not indexed)."""
        if not self.indexed:
            return None
        wanted = set(channel_ids)
        total = sum(len(v) for cid, v in self.top_level_messages.items() if cid in wanted)
        for chunk in self.chunks:
            for cid, (pos, _length) in chunk.message_indexes.items():
                if cid in wanted:
                    total += struct.unpack_from("<I", self.buf, pos + 11)[0] // 16
        return total

    def blocks(self, channel_ids: Iterable[int] | None = None) -> Iterator[Block]:
        """Blocks of messages in file order (top-level messages first-come, then chunks).

        With ``channel_ids``, chunks that hold none of those channels (by their index) are not
        decompressed.
        """
        wanted = None if channel_ids is None else set(channel_ids)
        if self.top_level_messages:
            offs = {
                cid: np.asarray(v, dtype=np.int64)
                for cid, v in self.top_level_messages.items()
                if wanted is None or cid in wanted
            }
            if offs:
                yield Block(self.buf, offs, None)
        todo: list[ChunkRef] = []
        for chunk in self.chunks:
            if chunk.offset not in self._walked_chunks and self._uses_index(chunk):
                if wanted is not None and not (wanted & set(chunk.message_indexes)):
                    continue  # the index says: nothing we want in here
            todo.append(chunk)
        cached = {c.offset for c in todo if c.offset in self._walked_chunks}
        inflated = self._inflated([c for c in todo if c.offset not in cached])  # same order
        for chunk in todo:
            if chunk.offset in cached:
                data, offs = self._walked_chunks[chunk.offset]
            else:
                _, data = next(inflated)
                if data is None:
                    continue  # a bad chunk, skipped and reported
                offs = self._indexed_offsets(chunk, data) if self._uses_index(chunk) else None
                if offs is None:
                    if self._uses_index(chunk):
                        self.problems.append(f"chunk at byte offset {chunk.offset}: its message index does not "
                                             "match its records; the chunk was walked instead")
                    offs = self.walk_chunk(chunk, data)
                    if len(self.chunks) <= 64:
                        self._walked_chunks[chunk.offset] = (data, offs)
            sel = {cid: o for cid, o in offs.items() if (wanted is None or cid in wanted) and len(o)}
            if sel:
                yield Block(data, sel, chunk.offset)

    def _uses_index(self, chunk: ChunkRef) -> bool:
        return self.indexed and all(cid in self.channels for cid in chunk.message_indexes)

    def scan_all(self) -> None:
        """Decompress and walk every chunk once (finds schemas/channels defined only in chunks).

        Skipped when the file is indexed and the summary already defines every channel the
        chunks index and every schema those channels use.
        """
        if self.indexed and self._definitions_complete():
            return
        for chunk in self.chunks:
            if chunk.offset in self._walked_chunks:
                continue
            data = self.decompress(chunk)
            if data is None:
                continue
            offs = self.walk_chunk(chunk, data)
            if len(self.chunks) <= 64:
                self._walked_chunks[chunk.offset] = (data, offs)

    def _definitions_complete(self) -> bool:
        if not all(cid in self.channels for c in self.chunks for cid in c.message_indexes):
            return False
        return all(ch.schema_id == 0 or ch.schema_id in self.schemas for ch in self.channels.values())

    # --- per-message access (generic path, recovery) ----------------------------------------
    @staticmethod
    def message_at(buf: Any, offset: int) -> tuple[int, int, int, int, bytes]:
        """(channel id, sequence, log time, publish time, data) of the Message record at offset."""
        length = struct.unpack_from("<Q", buf, offset + 1)[0]
        cid, seq, log_time, pub_time = _MSG.unpack_from(buf, offset + 9)
        return cid, seq, log_time, pub_time, bytes(buf[offset + MESSAGE_HEADER_SIZE : offset + 9 + length])

    def iter_messages(self) -> Iterator[tuple[int, int, int, int, bytes]]:
        """Every readable message in file order: (channel id, sequence, log, publish, data)."""
        for block in self.blocks():
            order = sorted((int(o), cid) for cid, offs in block.offsets.items() for o in offs)
            for off, _ in order:
                yield self.message_at(block.buf, off)


def default_threads() -> int:
    """Decompression threads: the CPUs this process may use, at most 4."""
    try:
        return max(1, min(4, len(os.sched_getaffinity(0))))
    except (AttributeError, OSError):
        return max(1, min(4, os.cpu_count() or 1))


def open_log(path: str | os.PathLike[str], *, skip_bad_chunks: bool = False,
             threads: int | None = None) -> LogFile:
    """Open an MCAP file for reading (see the module docstring for the contract).

    ``threads``: chunks are decompressed (and CRC-checked) this many at a time (default
    :func:`default_threads`); results are always consumed in file order.
    """
    p = Path(path)
    try:
        f = open(p, "rb")
    except FileNotFoundError:
        raise LogNotFoundError(p, "no such file") from None
    except IsADirectoryError:
        raise LogReadError(p, "is a directory, expected an MCAP file") from None
    except OSError as exc:
        raise LogReadError(p, f"cannot open: {exc.strerror or exc}") from None
    with f:
        try:
            size = os.fstat(f.fileno()).st_size
            head = f.read(len(MAGIC))
        except OSError as exc:
            raise LogReadError(p, f"cannot read: {exc.strerror or exc}") from None
        if head != MAGIC:
            got = head.hex(" ") if head else "an empty file"
            raise NotMcapError(
                p, f"not an MCAP file: expected magic 89 4d 43 41 50 30 0d 0a, got {got}"
            )
        try:
            mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except (OSError, ValueError):
            f.seek(0)
            mm = None
        buf: Any = memoryview(mm) if mm is not None else f.read()
        del size
    return LogFile(p, buf, mm, skip_bad_chunks, default_threads() if threads is None else threads)

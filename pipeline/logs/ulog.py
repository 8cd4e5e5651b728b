"""``rigtwin logs import --format ulog``: PX4 flight logs (ULog) -> MCAP with rigtwin's conventions.

Contract
--------
:func:`import_ulog` parses a ULog file with ``pyulog`` and writes one MCAP file (docs/formats.md,
"PX4 flight logs"):

- Streams: every uORB topic instance with data, ``(name, multi_id)``, becomes one fixed-layout
  stream (``ros2msg`` + ``cdr``) on ``/px4/<name>`` (``/px4/<name>_<multi_id>`` for
  ``multi_id > 0``), schema ``px4_msgs/msg/<CamelCaseName>`` (``actuator_controls_0`` ->
  ``ActuatorControls0``). Its fields are the numeric fields pyulog gives, in the log's order and
  with pyulog's dtype (ULog ``bool`` and ``char`` are ``int8`` there, and so here), so the values
  read back equal pyulog's arrays bit for bit. Names are made ROS 2 field names with
  :func:`~pipeline.logs.importer.ros2_field_name` (``control[0]`` -> ``control_0``,
  ``heartbeats[0].timestamp`` -> ``heartbeats_0_timestamp``); padding fields (``_padding0[..]``,
  also inside nested types) are dropped. Units: only ``timestamp`` and ``timestamp_sample``
  (PX4: microseconds since boot) get one, ``us``; no other unit is guessed. The channel metadata
  keeps the uORB name, the multi_id and, per field, the original name and ULog type
  (``ulog_fields``).
- Time: ``log_time_ns = timestamp * 1000`` — PX4's time since boot, not epoch time. Messages are
  written in the log's order. A topic whose timestamps decrease somewhere is still written in
  that order (MCAP allows it; rigtwin's reader returns it sorted by log time, stable) and is
  counted in :attr:`UlogImportResult.out_of_order`.
- Metadata records: ``ulog`` (source file name, sha256 of its bytes, pyulog version, file
  version, start and last timestamp, duration, every ``info`` entry as ``info.<key>``, the
  multi-part infos as ``info_multiple.<key>`` JSON, dropouts, changed parameters, the imported
  topics, what was skipped, corruption and truncation); ``ulog_parameters`` (the initial
  parameters, ``repr`` of each value); ``ulog_messages`` when the log has console messages (key
  ``messages``: a JSON list of ``{timestamp_us, level, text}``, tagged ones with ``tag``).
- ``topics`` selects uORB names (every instance of each); a name the log has no data for is an
  :class:`~pipeline.errors.UnknownTopicError` listing the names it has.
- Errors, each one line naming the file: a missing file (:class:`~pipeline.errors.LogNotFoundError`),
  a folder or unreadable file (:class:`~pipeline.errors.LogReadError`), a file without the ULog
  magic bytes (:class:`NotUlogError`, checked before pyulog sees it: expected and actual bytes),
  a ULog pyulog cannot parse or one without any topic data (:class:`~pipeline.errors.LogError`),
  an existing output without ``force`` (:class:`~pipeline.errors.OutputExistsError`).
- Damaged logs: pyulog reads up to a cut and skips corrupt messages. The import then writes what
  was read and says so: :attr:`UlogImportResult.truncated_at` is the byte offset of the message
  that runs past the end of the file (found by walking the message headers), ``corrupt`` is
  pyulog's corruption flag, ``problems`` the sentences to show (``partial`` is true for either).
- Output: written atomically (``OUT.part`` renamed on success, removed on any failure, Ctrl-C
  included), and reproducibly (``LogWriter(..., reproducible=True)``: the same input gives a
  byte-identical file). Every check runs before the output is opened.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import logging
import os
import re
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.atomic import check_output
from pipeline.errors import LogError, LogNotFoundError, LogReadError, UnknownTopicError
from pipeline.logs.conventions import FixedLayout, fixed_stream
from pipeline.logs.importer import ros2_field_name
from pipeline.logs.writer import LogWriter

__all__ = ["ULOG_MAGIC", "TOPIC_PREFIX", "UlogImportResult", "NotUlogError", "import_ulog", "mcap_topic",
           "schema_name"]

log = logging.getLogger(__name__)

#: The first 7 bytes of every ULog file ("ULog" 0x01 0x12 0x35); byte 7 is the file version,
#: bytes 8-15 the start timestamp (uint64 microseconds).
ULOG_MAGIC = b"ULog\x01\x12\x35"
#: MCAP topic prefix of the imported uORB topics.
TOPIC_PREFIX = "/px4/"
_MAGIC_TEXT = r"ULog\x01\x12\x35 (hex 55 4c 6f 67 01 12 35)"
_HEADER_SIZE = 16
_SCHEMA_PACKAGE = "px4_msgs"
_US_FIELDS = ("timestamp", "timestamp_sample")  # PX4: microseconds since boot
_MAX_TIMESTAMP_US = (2**64 - 1) // 1000  # log_time_ns must fit uint64
_DTYPES = {("f", 8): "float64", ("f", 4): "float32", ("i", 8): "int64", ("u", 8): "uint64", ("i", 4): "int32",
           ("u", 4): "uint32", ("i", 2): "int16", ("u", 2): "uint16", ("i", 1): "int8", ("u", 1): "uint8"}


class NotUlogError(LogError, ValueError):
    """The file does not start with the ULog magic bytes."""


@dataclass(frozen=True)
class UlogImportResult:
    """What :func:`import_ulog` wrote.

    ``streams``: MCAP topic -> messages written, in the order written. ``skipped``: uORB topic
    instances not imported, each ``"<name>[_<multi_id>]: <why>"``. ``duration_s``: the ULog's
    duration, last timestamp minus the header's start timestamp (what pyulog's ``ulog_info``
    reports). ``out_of_order``: MCAP topic -> how many messages have a smaller timestamp than the
    one before them. ``truncated_at``: byte offset of the message cut by the end of the file, or
    None. ``corrupt``: pyulog skipped corrupt data. ``problems``: one sentence per issue.
    """

    path: Path
    source: Path
    sha256: str
    streams: dict[str, int]
    skipped: list[str] = field(default_factory=list)
    duration_s: float = 0.0
    out_of_order: dict[str, int] = field(default_factory=dict)
    truncated_at: int | None = None
    corrupt: bool = False
    problems: list[str] = field(default_factory=list)

    @property
    def messages(self) -> int:
        return sum(self.streams.values())

    @property
    def partial(self) -> bool:
        """True when the log is damaged and only its readable part was imported."""
        return self.truncated_at is not None or self.corrupt

    def summary(self) -> str:
        """One line: streams, messages, duration, where."""
        return (f"imported {len(self.streams)} streams, {self.messages} messages, {self.duration_s:.1f} s of ULog "
                f"({self.source.name}) into {self.path}")


@dataclass(frozen=True)
class _Stream:
    """One uORB topic instance, ready to write."""

    name: str
    multi_id: int
    topic: str
    layout: FixedLayout
    times_ns: np.ndarray  # uint64
    columns: dict[str, np.ndarray]
    fields: dict[str, tuple[str, str]]  # field name -> (name in the ULog, ULog type)


def mcap_topic(name: str, multi_id: int = 0) -> str:
    """The MCAP topic of a uORB topic instance: ``/px4/<name>``, ``/px4/<name>_<multi_id>`` if > 0."""
    return f"{TOPIC_PREFIX}{name}" + (f"_{multi_id}" if multi_id else "")


def schema_name(name: str) -> str:
    """The schema name of a uORB topic: ``actuator_controls_0`` -> ``px4_msgs/msg/ActuatorControls0``."""
    camel = "".join(part[:1].upper() + part[1:] for part in re.split(r"[^A-Za-z0-9]+", name) if part)
    if not camel[:1].isalpha():
        camel = f"Px4{camel}"
    return f"{_SCHEMA_PACKAGE}/msg/{camel}"


def _label(name: str, multi_id: int) -> str:
    return name + (f"_{multi_id}" if multi_id else "")


def _read_source(src: Path) -> bytes:
    if not src.exists():
        raise LogNotFoundError(src, "no such file")
    if src.is_dir():
        raise LogReadError(src, "is a folder, expected a ULog file")
    try:
        return src.read_bytes()
    except OSError as exc:
        raise LogReadError(src, f"cannot read: {exc.strerror or exc}") from None


def _check_magic(src: Path, raw: bytes) -> None:
    if raw[:len(ULOG_MAGIC)] == ULOG_MAGIC and len(raw) >= _HEADER_SIZE:
        return
    got = f"{raw[:_HEADER_SIZE]!r}" if raw else "an empty file"
    if raw[:len(ULOG_MAGIC)] == ULOG_MAGIC:
        raise NotUlogError(src, f"not a ULog file: the header is {_HEADER_SIZE} bytes, the file has {len(raw)}")
    raise NotUlogError(src, f"not a ULog file: expected the magic bytes {_MAGIC_TEXT}, got {got}")


def _parse(src: Path) -> tuple[Any, list[str]]:
    """pyulog's ULog of ``src`` and the lines pyulog printed while parsing (it prints its warnings).

    pyulog gets the path, not the bytes in an ``io.BytesIO``: on a corrupt header it seeks back
    past the start of the data, which a real file refuses (an error) but a BytesIO clamps to 0, so
    pyulog would parse the file header again, forever.
    """
    from pyulog import ULog

    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed):
            ulog = ULog(str(src))
    except Exception as exc:  # noqa: BLE001 - pyulog raises ULogException, struct.error, KeyError, ...
        raise LogError(src, f"cannot parse as a ULog (pyulog {version('pyulog')}): {type(exc).__name__}: {exc}") \
            from None
    lines = [line.strip() for line in printed.getvalue().splitlines() if line.strip()]
    for line in lines:
        log.warning("%s: pyulog: %s", src, line)
    return ulog, lines


def _cut_at(raw: bytes) -> int | None:
    """Offset of the message that runs past the end of ``raw`` (a truncated file), else None.

    Walks the 3-byte message headers (uint16 size, uint8 type) from the end of the file header;
    stops without a verdict at a header pyulog would call corrupt (type or size 0).
    """
    pos, end = _HEADER_SIZE, len(raw)
    unpack = struct.Struct("<HB").unpack_from
    while pos + 3 <= end:
        size, kind = unpack(raw, pos)
        if size == 0 or kind == 0:
            return None
        if pos + 3 + size > end:
            return pos
        pos += 3 + size
    return pos if pos < end else None


def _is_padding(name: str) -> bool:
    return any(part.startswith("_padding") for part in name.split("."))


def _stream(data: Any) -> _Stream | str:
    """The stream of one pyulog ``ULog.Data``, or why it cannot be imported."""
    label = _label(data.name, data.multi_id)
    if "timestamp" not in data.data:
        return f"{label}: no timestamp field"
    stamp = data.data["timestamp"]
    if stamp.dtype.kind not in "ui":
        return f"{label}: timestamp is {stamp.dtype}, expected an integer number of microseconds"
    if len(stamp) and (int(stamp.max()) > _MAX_TIMESTAMP_US or int(stamp.min()) < 0):
        return f"{label}: a timestamp is beyond uint64 nanoseconds ({int(stamp.max())} us)"
    specs, columns, fields = [], {}, {}
    for fd in data.field_data:
        if _is_padding(fd.field_name):
            continue
        name = ros2_field_name(fd.field_name)
        if name in fields:
            return f"{label}: fields {fields[name][0]!r} and {fd.field_name!r} both become field {name!r}"
        arr = data.data[fd.field_name]
        dtype = _DTYPES.get((arr.dtype.kind, arr.dtype.itemsize))
        if dtype is None:  # not a primitive the conventions know: float64 (pyulog gives none today)
            arr, dtype = arr.astype(np.float64), "float64"
        unit = "us" if fd.field_name.rsplit(".", 1)[-1] in _US_FIELDS else ""
        specs.append((name, dtype, unit))
        columns[name] = arr
        fields[name] = (fd.field_name, fd.type_str)
    layout = fixed_stream(schema_name(data.name), specs)
    times = stamp.astype(np.uint64) * np.uint64(1000)
    return _Stream(data.name, data.multi_id, mcap_topic(data.name, data.multi_id), layout, times, columns, fields)


def _value_str(value: object) -> str:
    """An info value as a string: text as it is, numbers as ``repr``, raw bytes as hex."""
    if isinstance(value, str):
        return value
    if isinstance(value, (bytes, bytearray)):
        return bytes(value).hex()
    return repr(value)


def _info_multiple(parts: list[list[object]]) -> str:
    """A multi-part info (``boot_console_output``, perf counters): JSON list, one entry per message."""
    out = ["".join(p) if all(isinstance(x, str) for x in p) else [_value_str(x) for x in p] for p in parts]
    return json.dumps(out)


def _console_messages(ulog: Any) -> list[dict[str, object]]:
    msgs: list[dict[str, object]] = [
        {"timestamp_us": int(m.timestamp), "level": m.log_level_str(), "text": m.message} for m in ulog.logged_messages
    ]
    for tag, tagged in ulog.logged_messages_tagged.items():
        msgs += [{"timestamp_us": int(m.timestamp), "level": m.log_level_str(), "text": m.message, "tag": int(tag)}
                 for m in tagged]
    return msgs


def _select(src: Path, ulog: Any, topics: Sequence[str] | None) -> list[Any]:
    datasets = list(ulog.data_list)  # sorted by (name, multi_id) by pyulog
    if topics is None:
        return datasets
    if isinstance(topics, str):
        raise TypeError(f"topics: expected a sequence of uORB topic names, got the str {topics!r}")
    if not topics:
        raise LogError(src, "topics: expected at least one uORB topic name (None imports all)")
    available = sorted({d.name for d in datasets})
    for name in topics:
        if name not in available:
            raise UnknownTopicError(src, f"no uORB topic {name!r} with data in the log; topics: {', '.join(available)}")
    wanted = set(topics)
    return [d for d in datasets if d.name in wanted]


def import_ulog(src: str | os.PathLike[str], out: str | os.PathLike[str], *, topics: Sequence[str] | None = None,
                force: bool = False) -> UlogImportResult:
    """Convert the ULog ``src`` to the MCAP file ``out`` (see the module docstring)."""
    src = Path(src)
    out_path = check_output(out, force=force, inputs=(src,))
    raw = _read_source(src)
    _check_magic(src, raw)
    sha256 = hashlib.sha256(raw).hexdigest()
    ulog, printed = _parse(src)
    selected = _select(src, ulog, topics)
    streams, skipped = [], []
    for data in selected:
        s = _stream(data)
        if isinstance(s, str):
            skipped.append(s)
        else:
            streams.append(s)
    cut = _cut_at(raw)
    corrupt = bool(ulog.file_corruption)
    if not streams:
        why = f" (the file ends inside a message at byte {cut})" if cut is not None else ""
        raise LogError(src, f"no uORB topic with data to import{why}" + (f"; skipped: {skipped}" if skipped else ""))
    out_of_order = {}
    for s in streams:
        t = s.times_ns
        n = int(np.count_nonzero(t[1:] < t[:-1]))
        if n:
            out_of_order[s.topic] = n
    problems = []
    if cut is not None:
        problems.append(f"truncated: the message at byte {cut} runs past the end of the file ({len(raw)} bytes); "
                        "imported what comes before it")
    if corrupt:
        said = f" (pyulog: {'; '.join(printed)})" if printed else ""
        problems.append(f"corrupt data: pyulog skipped what it could not read{said}")
    elif printed:
        problems.append(f"pyulog: {'; '.join(printed)}")
    problems += [f"{topic}: {n} messages with a timestamp smaller than the one before (kept in file order)"
                 for topic, n in out_of_order.items()]
    problems += [f"skipped {s}" for s in skipped]
    duration_s = (int(ulog.last_timestamp) - int(ulog.start_timestamp)) / 1e6
    meta = {
        "format": "ulog", "source": src.name, "sha256": sha256, "pyulog_version": version("pyulog"),
        "file_version": str(raw[len(ULOG_MAGIC)]),
        "start_timestamp_us": str(struct.unpack_from("<Q", raw, 8)[0]),
        "last_timestamp_us": str(int(ulog.last_timestamp)), "duration_s": repr(duration_s),
        **{f"info.{k}": _value_str(v) for k, v in ulog.msg_info_dict.items()},
        **{f"info_multiple.{k}": _info_multiple(v) for k, v in ulog.msg_info_multiple_dict.items()},
        "dropouts": str(len(ulog.dropouts)),
        "dropouts_total_ms": str(sum(int(d.duration) for d in ulog.dropouts)),
        "changed_parameters": json.dumps([[int(t), n, repr(v)] for t, n, v in ulog.changed_parameters]),
        "topics": json.dumps([s.topic for s in streams]), "skipped": json.dumps(skipped),
        "file_corruption": "true" if corrupt else "false",
        "truncated_at_byte": "" if cut is None else str(cut),
        "out_of_order": json.dumps(out_of_order),
    }
    params = {str(k): repr(v) for k, v in ulog.initial_parameters.items()}
    console = _console_messages(ulog)
    writer = LogWriter(out_path, reproducible=True)
    try:
        writer.add_metadata("ulog", meta)
        writer.add_metadata("ulog_parameters", params)
        if console:
            writer.add_metadata("ulog_messages", {"messages": json.dumps(console)})
        for s in streams:
            cid = writer.add_fixed_stream(s.topic, s.layout, {
                "ulog_name": s.name, "ulog_multi_id": str(s.multi_id),
                "ulog_fields": json.dumps({k: list(v) for k, v in s.fields.items()}, separators=(",", ":")),
            })
            writer.write_fixed(cid, s.layout, s.times_ns, s.columns)
    except BaseException:  # never a half output: the .part goes, an existing OUT stays as it was
        with contextlib.suppress(Exception):
            writer.close(rename=False)
        writer.part_path.unlink(missing_ok=True)
        raise
    writer.close()
    for p in problems:
        log.info("%s: %s", src, p)
    return UlogImportResult(out_path, src, sha256, {s.topic: len(s.times_ns) for s in streams}, skipped, duration_s,
                            out_of_order, cut, corrupt, problems)

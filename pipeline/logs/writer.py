"""Crash-safe MCAP writer with rigtwin's conventions.

:class:`LogWriter` writes ``NAME.mcap.part`` and renames it to ``NAME.mcap`` only on a clean
:meth:`~LogWriter.close`. Messages are buffered in chunks (zstd by default) and the open chunk is
flushed to the file at least every ``flush_interval_s`` seconds — by the writing thread when it
writes, and by a background timer when it does not — so a process killed with SIGKILL loses at
most the last flush interval: :func:`pipeline.logs.recovery.recover` (``rigtwin logs recover``)
gets every message up to the last flush back from the ``.part`` file. ``fsync_interval_s``
additionally forces the data to the disk (against power loss), at a cost in throughput.

Every file gets the header profile :data:`~pipeline.logs.conventions.PROFILE`, a library string
with rigtwin's and mcap's versions, and a ``rigtwin`` metadata record (format version, host,
user, git revision, creation time); callers add their own metadata records (experiment, plant,
device) and attachments (the experiment file).

``reproducible=True`` is for simulated logs (the generator): the file's bytes then depend only on
what the caller writes, so the same inputs give the same file. The ``rigtwin`` record keeps only
``format_version`` and ``rigtwin_version`` (no host, platform, python, user, git revision or
creation time), an attachment's create time is its log time (which the caller must give), and
chunks are cut by ``chunk_size`` alone: there is no time-driven flush and no timer thread (a
flush at a host-clock instant would move the chunk boundaries), so a killed writer loses the
open chunk, up to ``chunk_size`` bytes of messages, rather than ``flush_interval_s``; explicit
:meth:`~LogWriter.flush` calls still flush. Recordings of a real rig keep the default.

Thread safety: all public methods take one lock, so a logger thread may write while the timer
flushes. Times are integer nanoseconds.
"""

from __future__ import annotations

import getpass
import logging
import os
import platform
import subprocess
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Literal

import numpy as np
from mcap.writer import CompressionType, Writer

from pipeline.errors import LogWriteError, SchemaError
from pipeline.logs.conventions import (
    FORMAT_VERSION,
    PROFILE,
    FixedLayout,
    JsonStream,
    library_string,
)

__all__ = ["LogWriter", "provenance_metadata", "Compression", "STALE_PART"]

log = logging.getLogger(__name__)

Compression = Literal["zstd", "lz4", "none"]
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


def _git_revision(cwd: Path) -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=5, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def provenance_metadata(cwd: Path | None = None, *, reproducible: bool = False) -> dict[str, str]:
    """The ``rigtwin`` metadata record: format version, versions, host, user, git, time; with
    ``reproducible``, only what the code determines (format version, rigtwin version)."""
    from pipeline import __version__

    if reproducible:
        return {"format_version": FORMAT_VERSION, "rigtwin_version": __version__}
    try:
        user = getpass.getuser()
    except (KeyError, OSError):
        user = "unknown"
    return {
        "format_version": FORMAT_VERSION,
        "rigtwin_version": __version__,
        "host": platform.node(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "user": user,
        "git_revision": _git_revision(cwd or Path.cwd()),
        "created_ns": str(time.time_ns()),
    }


#: Why an existing ``NAME.mcap.part`` is not replaced (``exclusive=True``; the logger checks it
#: before it opens the port, too).
STALE_PART = ("exists: the recording of another logger, running or stopped (`rigtwin logs recover` salvages it); "
              "remove it or pass --force")

class LogWriter:
    """Write one MCAP log; see the module docstring for the crash-safety contract.

    >>> from pipeline.logs.conventions import fixed_stream
    >>> layout = fixed_stream("rigtwin_msgs/msg/Angles", [("psi", "float64", "rad")])
    >>> with LogWriter(tmp / "a.mcap") as w:                      # doctest: +SKIP
    ...     ch = w.add_fixed_stream("/rig/angles", layout)
    ...     w.write(ch, 1_000_000, layout.encode(psi=0.1))
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        compression: Compression = "zstd",
        chunk_size: int = 1024 * 1024,
        flush_interval_s: float = 1.0,
        fsync_interval_s: float | None = None,
        profile: str = PROFILE,
        provenance: bool = True,
        reproducible: bool = False,
        exclusive: bool = False,
    ) -> None:
        if compression not in _COMPRESSION:
            raise SchemaError(f"compression: expected one of {sorted(_COMPRESSION)}, got {compression!r}")
        if not flush_interval_s > 0:
            raise SchemaError(f"flush_interval_s: expected > 0, got {flush_interval_s}")
        self.path = Path(path)
        self.part_path = self.path.with_name(self.path.name + ".part")
        self.flush_interval_s = float(flush_interval_s)
        self.fsync_interval_s = fsync_interval_s
        self.reproducible = bool(reproducible)
        self._lock = threading.RLock()
        self._closed = False
        self._dirty = False
        self._topics: dict[str, int] = {}
        self.messages_written = 0
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.part_path, "xb" if exclusive else "wb")
        except FileExistsError:
            raise LogWriteError(self.part_path, STALE_PART) from None
        except OSError as exc:
            raise LogWriteError(self.part_path, f"cannot create: {exc.strerror or exc}") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression])
        self._writer.start(profile=profile, library=library_string())
        if provenance:
            self._writer.add_metadata("rigtwin", provenance_metadata(self.path.parent.resolve(),
                                                                     reproducible=self.reproducible))
        self._last_flush = self._last_fsync = time.monotonic()
        self._flush_locked(force=True)  # the header reaches the disk at once
        self._stop = threading.Event()
        self._timer: threading.Thread | None = None
        if not self.reproducible:  # a timer flush would cut the chunks at host-clock instants
            self._timer = threading.Thread(target=self._flush_loop, name=f"mcap-flush:{self.path.name}", daemon=True)
            self._timer.start()

    # --- declarations -------------------------------------------------------------------
    def add_fixed_stream(self, topic: str, layout: FixedLayout, metadata: Mapping[str, str] | None = None) -> int:
        """Register a fixed-layout (ros2msg + cdr) topic; returns its channel id."""
        with self._lock:
            self._check_topic(topic)
            sid = self._writer.register_schema(layout.schema_name, "ros2msg", layout.ros2msg().encode())
            meta = {**layout.channel_metadata(), **(metadata or {})}
            cid = self._writer.register_channel(topic, "cdr", sid, meta)
            self._topics[topic] = cid
            return cid

    def add_json_stream(self, topic: str, stream: JsonStream, metadata: Mapping[str, str] | None = None) -> int:
        """Register a JSON (jsonschema + json) topic; returns its channel id."""
        with self._lock:
            self._check_topic(topic)
            sid = self._writer.register_schema(stream.schema_name, "jsonschema", stream.schema_bytes())
            cid = self._writer.register_channel(topic, "json", sid, dict(metadata or {}))
            self._topics[topic] = cid
            return cid

    def add_channel(self, topic: str, message_encoding: str, schema_name: str = "", schema_encoding: str = "",
                    schema_data: bytes = b"", metadata: Mapping[str, str] | None = None) -> int:
        """Register any other channel (``schema_name=""`` for a schemaless one)."""
        with self._lock:
            self._check_topic(topic)
            sid = self._writer.register_schema(schema_name, schema_encoding, schema_data) if schema_name else 0
            cid = self._writer.register_channel(topic, message_encoding, sid, dict(metadata or {}))
            self._topics[topic] = cid
            return cid

    def _check_topic(self, topic: str) -> None:
        if self._closed:
            raise LogWriteError(self.path, "the writer is closed")
        if not topic or topic in self._topics:
            raise SchemaError(f"{self.path}: topic {topic!r} is empty or already registered")

    # --- data ---------------------------------------------------------------------------
    def write(self, channel_id: int, log_time_ns: int, data: bytes, publish_time_ns: int | None = None,
              sequence: int = 0) -> None:
        """Write one message."""
        with self._lock:
            if self._closed:
                raise LogWriteError(self.path, "the writer is closed")
            self._writer.add_message(
                channel_id, int(log_time_ns), data,
                int(log_time_ns if publish_time_ns is None else publish_time_ns), sequence,
            )
            self.messages_written += 1
            self._dirty = True
            self._maybe_flush()

    def write_fixed(self, channel_id: int, layout: FixedLayout, log_time_ns: Sequence[int] | np.ndarray,
                    columns: Mapping[str, Sequence[float] | np.ndarray], *, first_sequence: int = 0) -> None:
        """Write many fixed-layout messages at once (payloads packed with numpy)."""
        payloads = layout.pack(columns)
        times = np.asarray(log_time_ns, dtype=np.uint64)
        if len(times) != len(payloads):
            raise SchemaError(f"{self.path}: {len(times)} log times for {len(payloads)} messages")
        raw = payloads.tobytes()
        size = layout.payload_size
        with self._lock:
            if self._closed:
                raise LogWriteError(self.path, "the writer is closed")
            add = self._writer.add_message
            for i, t in enumerate(times.tolist()):
                add(channel_id, t, raw[i * size:(i + 1) * size], t, first_sequence + i)
                if i & 1023 == 1023:
                    self._dirty = True
                    self._maybe_flush()
            self.messages_written += len(times)
            self._dirty = True
            self._maybe_flush()

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        """A metadata record (experiment, plant, device, ...); values must be strings."""
        bad = [k for k, v in values.items() if not isinstance(v, str) or not isinstance(k, str)]
        if bad:
            raise SchemaError(f"metadata {name!r}: key {bad[0]!r}: expected str keys and values")
        with self._lock:
            self._writer.add_metadata(name, dict(values))
            self._dirty = True

    def add_attachment(self, name: str, data: bytes, media_type: str = "application/octet-stream",
                       log_time_ns: int | None = None) -> None:
        """Attach a file (e.g. the experiment design). Create time: now, or ``log_time_ns`` in a
        reproducible log (which needs ``log_time_ns``); log time: ``log_time_ns``, default now."""
        if self.reproducible:
            if log_time_ns is None:
                raise SchemaError(f"{self.path}: attachment {name!r}: a reproducible log needs its log_time_ns "
                                  "(the host clock would make the file differ run to run)")
            create = log = int(log_time_ns)
        else:
            create = time.time_ns()
            log = create if log_time_ns is None else int(log_time_ns)
        with self._lock:
            self._writer.add_attachment(create, log, name, media_type, data)
            self._dirty = True

    # --- durability ---------------------------------------------------------------------
    def _maybe_flush(self) -> None:
        if not self.reproducible and time.monotonic() - self._last_flush >= self.flush_interval_s:
            self._flush_locked()

    def _flush_locked(self, force: bool = False) -> None:
        if self._dirty or force:
            self._writer.flush()  # closes the open chunk, writes it and its indexes, flushes
            self._dirty = False
        now = time.monotonic()
        self._last_flush = now
        if self.fsync_interval_s is not None and now - self._last_fsync >= self.fsync_interval_s:
            os.fsync(self._file.fileno())
            self._last_fsync = now

    def flush(self) -> None:
        """Write the open chunk to the file now."""
        with self._lock:
            if not self._closed:
                self._flush_locked(force=True)

    def _flush_loop(self) -> None:
        step = min(self.flush_interval_s / 4, 0.25)
        while not self._stop.wait(step):
            with self._lock:
                if self._closed:
                    return
                if time.monotonic() - self._last_flush >= self.flush_interval_s:
                    try:
                        self._flush_locked()
                    except (OSError, ValueError):  # the file went away: close() reports it
                        return

    # --- finish -------------------------------------------------------------------------
    def close(self, *, rename: bool = True) -> Path:
        """Finish the file (summary, footer), fsync, and rename ``.part`` to the final name.

        With ``rename=False`` the finished, valid file stays at ``.part`` (used when the writing
        code failed, so that a half-done log is never mistaken for a complete one).
        """
        with self._lock:
            if self._closed:
                return self.path if rename else self.part_path
            self._closed = True
            self._stop.set()
            try:
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
                self._file.close()
                if rename:
                    os.replace(self.part_path, self.path)
            except OSError as exc:
                raise LogWriteError(self.path, f"cannot finish the log: {exc.strerror or exc}") from None
        if self._timer is not None and self._timer is not threading.current_thread():
            self._timer.join(timeout=1.0)
        return self.path if rename else self.part_path

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        # Ctrl-C ends a recording normally; any other exception leaves a valid ``.part``.
        clean = exc_type is None or issubclass(exc_type, KeyboardInterrupt)
        final = self.close(rename=clean)
        if not clean:
            log.warning("log left unfinished at %s after %s", final, exc_type.__name__ if exc_type else "")

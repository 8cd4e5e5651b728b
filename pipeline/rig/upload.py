"""Parameter upload to the rig and reading back what it runs (docs/protocol.md 7.6).

Contract:

* :func:`upload` — open ``port``, handshake, send ``blob`` as a parameter upload of ``kind``
  (ParamBegin, ParamChunk of at most :data:`~pipeline.rig.protocol.MAX_CHUNK` bytes each after the
  previous one's Ack, ParamEnd; every command retransmitted on a lost answer, as the logger's
  requests), then read back the device's active parameters (ParamQuery -> ParamStatus) and
  compare length, CRC-32 and digest (``expect_digest``; for kind 1 the image's) with what was sent.
  Returns :class:`UploadResult`. A device without the kind's capability, a Nack (its detail names
  the field of a refused image), a read-back that differs, a lost link or a stop (Ctrl-C, SIGTERM)
  raise :class:`UploadError` saying the device keeps the parameters it ran before (it switches only
  after an acknowledged ParamEnd), so running the upload again is the remedy. ``progress(i, n)`` is
  called after each acknowledged chunk.
* :func:`query` — the device's active parameters of ``kind`` (:class:`~pipeline.rig.protocol.ParamStatus`;
  a Nack or no answer is a :class:`~pipeline.rig.logger.LoggerError`).
"""

from __future__ import annotations

import hashlib
import secrets
import signal
import threading
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from pipeline.logs.params import LogsParams
from pipeline.rig import protocol as p
from pipeline.rig.link import LinkLost, SerialLink
from pipeline.rig.logger import LoggerError, _Session, _Stop

__all__ = ["UploadError", "UploadResult", "upload", "query"]

_CAPABILITY = {0: p.Capability.PARAM_GAINS, 1: p.Capability.PARAM_BUNDLE, 2: p.Capability.PARAM_PLANT}


class UploadError(LoggerError):
    """The upload did not complete; the device keeps what it ran before."""


@dataclass(frozen=True)
class UploadResult:
    """An acknowledged upload and the device's read-back of it."""

    port: str
    kind: int
    length: int
    crc32: int
    digest: str
    flags: int
    label: str
    chunks: int
    seconds: float
    device_id: str


class _UploadSession(_Session):
    """The logger's link, handshake and requests, without a recording."""

    def __init__(self, port: str, baud: int) -> None:
        self._init_link(port, baud, Path("unused"), LogsParams(), None, False)


def _open(port: str, baud: int) -> _UploadSession:
    session = _UploadSession(port, baud)
    session.link = SerialLink(port, baud)
    session.info = session.handshake()
    return session


def query(port: str, kind: int = 1, *, baud: int = 921_600) -> p.ParamStatus:
    """The device's active parameters of ``kind`` (module docstring)."""
    session = _open(port, baud)
    try:
        return session.param_status(kind)
    finally:
        session.link.release()


def upload(port: str, blob: bytes, *, kind: int = 1, expect_digest: str | None = None, baud: int = 921_600,
           progress: Callable[[int, int], None] | None = None, install_signals: bool = True) -> UploadResult:
    """Upload ``blob`` to the device at ``port`` and read it back (module docstring)."""
    blob = bytes(blob)
    if not blob:
        raise UploadError(f"{port}: nothing to upload (0 bytes)")
    t0 = time.monotonic()
    session: _UploadSession | None = None
    previous = None
    keeps = "the device keeps the parameters it ran before; run the upload again"
    try:
        session = _UploadSession(port, baud)
        if install_signals and threading.current_thread() is threading.main_thread():
            previous = signal.signal(signal.SIGTERM, lambda *_: session.stop_requested.set())
        session.link = SerialLink(port, baud)
        session.info = info = session.handshake()
        need = _CAPABILITY.get(kind)
        if need is None or not info.capabilities & need:
            raise UploadError(f"{port}: the device ({info.device_id}) does not accept uploads of kind {kind} "
                              f"(DeviceInfo.capabilities {info.capabilities:#x}, expected the bit {int(need or 0)})")
        upload_id = secrets.randbits(16) or 1
        crc = zlib.crc32(blob)
        session.request(p.ParamBegin(upload_id=upload_id, kind=kind, total_len=len(blob), crc32=crc), "the upload")
        n = (len(blob) + p.MAX_CHUNK - 1) // p.MAX_CHUNK
        for i in range(n):
            off = i * p.MAX_CHUNK
            session.request(p.ParamChunk(upload_id=upload_id, offset=off, data=blob[off:off + p.MAX_CHUNK]),
                            f"chunk {i + 1} of {n} of the upload")
            if progress is not None:
                progress(i + 1, n)
        session.request(p.ParamEnd(upload_id=upload_id), "the uploaded parameters")
        status = session.param_status(kind)
    except (_Stop, KeyboardInterrupt):
        raise UploadError(f"{port}: the upload was stopped by the user; {keeps}") from None
    except LinkLost as exc:
        raise UploadError(f"{exc}: the upload was interrupted; {keeps}") from None
    except UploadError:
        raise
    except LoggerError as exc:
        raise UploadError(f"{exc}; {keeps}") from None
    finally:
        if session is not None and session.link is not None:
            session.link.release()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    digest = status.digest.hex()
    # kind 1: the image's digest sits in its header (bytes 32..63, docs/deploy.md); others: SHA-256 of the blob
    want = expect_digest or (blob[32:64].hex() if kind == 1 else hashlib.sha256(blob).hexdigest())
    if not status.loaded or status.length != len(blob) or status.crc32 != crc or digest != want:
        raise UploadError(f"{port}: read-back: expected the uploaded {len(blob)} bytes (crc32 {crc:#010x}, digest "
                          f"{want[:16]}), the device reports loaded={status.loaded} {status.length} bytes (crc32 "
                          f"{status.crc32:#010x}, digest {digest[:16]})")
    return UploadResult(port=port, kind=kind, length=status.length, crc32=status.crc32, digest=digest,
                        flags=status.flags, label=status.label, chunks=n, seconds=time.monotonic() - t0,
                        device_id=info.device_id)

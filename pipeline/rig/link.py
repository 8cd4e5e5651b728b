"""The host's serial link to the rig (pyserial), with clear errors and reconnects.

:class:`SerialLink` opens a port (a real ``/dev/ttyACM0`` or the virtual rig's pty), writes
frames, and reads whatever bytes have arrived. A missing or unopenable port raises
:class:`LinkError` naming the port and the reason. A port that goes away while open (a cable
pull, the virtual rig's ``--drop-after``) raises :class:`LinkLost`; :meth:`SerialLink.reopen`
then retries with exponential backoff until it opens again, the deadline passes or the caller's
``stop`` event is set (:class:`LinkInterrupted`, within one poll of 0.1 s).

One logger per port: a link holds an exclusive lock on the port **as named** for its whole life
(reopens included) and one on the **device** it resolves to (the real path behind a symlink) while
it has it open — advisory ``flock`` s on lock files named after those paths, holding the owner's
pid, and ``flock`` on the port itself (pyserial's ``exclusive``) — so a second link on the same
port, by the same name or another, fails at once with :class:`PortInUseError` ("PORT is in use
(pid N)") and never touches the port. While a lost port is awaited the device lock is dropped and
taken again for whatever the name resolves to when it comes back: a pseudo-terminal's number is
reused by the next one opened, and a link waiting for its rig must not lock another rig's pty.
"""

from __future__ import annotations

import fcntl
import hashlib
import logging
import os
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import serial

from pipeline.errors import RigtwinError

__all__ = ["LinkError", "LinkInterrupted", "LinkLost", "PortInUseError", "SerialLink", "lock_dir"]

log = logging.getLogger(__name__)


class LinkError(RigtwinError, OSError):
    """The serial port cannot be opened or used."""


class LinkLost(LinkError):
    """The port went away while open (disconnect)."""


class LinkInterrupted(LinkError):
    """Waiting for the port was interrupted by the caller's stop event (Ctrl-C, SIGTERM)."""


class PortInUseError(LinkError):
    """Another process holds the port's lock."""


#: pyserial URL schemes: ports that are no device file (no existence check, no lock)
_URL_SCHEMES = ("socket://", "loop://", "rfc2217://")


def lock_dir() -> Path:
    """Where port locks live: ``$RIGTWIN_LOCK_DIR``, else ``$XDG_RUNTIME_DIR/rigtwin``, else the
    temp folder's ``rigtwin-locks``."""
    if os.environ.get("RIGTWIN_LOCK_DIR"):
        return Path(os.environ["RIGTWIN_LOCK_DIR"])
    if os.environ.get("XDG_RUNTIME_DIR"):
        return Path(os.environ["XDG_RUNTIME_DIR"]) / "rigtwin"
    return Path(tempfile.gettempdir()) / "rigtwin-locks"


class _PortLock:
    """An exclusive advisory lock on a lock file named after ``path`` (``port``: for the message)."""

    def __init__(self, port: str, path: str) -> None:
        folder = lock_dir()
        folder.mkdir(parents=True, exist_ok=True)
        name = hashlib.sha256(path.encode()).hexdigest()[:16]
        self.path = folder / f"{Path(path).name}-{name}.lock"
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(self.fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(self.fd)
            raise PortInUseError(f"{port}: the port is in use (pid {holder}); one logger per port") from None
        os.ftruncate(self.fd, 0)
        os.pwrite(self.fd, f"{os.getpid()}\n".encode(), 0)

    def release(self) -> None:
        if self.fd >= 0:
            os.ftruncate(self.fd, 0)
            os.close(self.fd)  # closing drops the flock
            self.fd = -1


class SerialLink:
    """A serial port to the rig. ``read()`` returns the bytes available (b"" after ``timeout_s``)."""

    def __init__(self, port: str, baud: int = 921_600, timeout_s: float = 0.02) -> None:
        self.port = port
        self.baud = baud
        self.timeout_s = timeout_s
        self._ser: serial.Serial | None = None
        self.local = not port.startswith(_URL_SCHEMES)  # a device path (not a pyserial URL): locked
        if self.local and not os.path.exists(port):
            raise LinkError(f"{port}: no such serial port")
        self._lock = _PortLock(port, os.path.abspath(port)) if self.local else None
        self._device_lock: _PortLock | None = None
        try:
            self.open()
        except BaseException:
            self.release()
            raise

    def _lock_device(self) -> None:
        """The lock on the device the port's name resolves to now (none when that is the name itself)."""
        real = os.path.realpath(self.port)
        if self._device_lock is None and real != os.path.abspath(self.port):
            self._device_lock = _PortLock(self.port, real)

    def _unlock_device(self) -> None:
        if self._device_lock is not None:
            self._device_lock.release()
            self._device_lock = None

    def open(self) -> None:
        if self.local and not os.path.exists(self.port):
            raise LinkError(f"{self.port}: no such serial port")
        if self.local:
            self._lock_device()
        try:
            self._ser = serial.serial_for_url(self.port, baudrate=self.baud, timeout=self.timeout_s,
                                              write_timeout=2.0, exclusive=True if self.local else None)
        except (serial.SerialException, OSError, ValueError) as exc:
            self._unlock_device()
            if "exclusively lock" in str(exc):
                raise PortInUseError(f"{self.port}: the port is in use by another process; one logger per port") from None
            raise LinkError(f"{self.port}: cannot open the serial port: {exc}") from None

    def close(self) -> None:
        """Close the port (the port lock stays: :meth:`reopen` may follow; :meth:`release` ends it)."""
        if self._ser is not None:
            try:
                self._ser.close()
            except (serial.SerialException, OSError):
                pass
            self._ser = None

    def release(self) -> None:
        """Close the port and drop the port locks."""
        self.close()
        self._unlock_device()
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    @property
    def is_open(self) -> bool:
        return self._ser is not None and self._ser.is_open

    def read(self) -> bytes:
        if self._ser is None:
            raise LinkLost(f"{self.port}: the port is closed")
        try:
            waiting = self._ser.in_waiting
            return self._ser.read(waiting or 1)
        except (serial.SerialException, OSError) as exc:
            self.close()
            raise LinkLost(f"{self.port}: disconnected: {exc}") from None

    def write(self, data: bytes) -> None:
        if self._ser is None:
            raise LinkLost(f"{self.port}: the port is closed")
        try:
            self._ser.write(data)
        except (serial.SerialException, OSError) as exc:
            self.close()
            raise LinkLost(f"{self.port}: disconnected while writing: {exc}") from None

    def reopen(self, deadline_s: float = 30.0, first_delay_s: float = 0.05, max_delay_s: float = 1.0, *,
               stop: threading.Event | None = None, attempt: Callable[[int], None] | None = None) -> int:
        """Retry opening with exponential backoff; returns the number of attempts.

        ``attempt(n)`` is called before each attempt. Raises :class:`LinkError` when the port has
        not come back within ``deadline_s``, :class:`LinkInterrupted` as soon as ``stop`` is set.
        The device lock is dropped while waiting (module docstring); a name that resolves to a device
        another link holds counts as not back yet.
        """
        self.close()
        self._unlock_device()
        delay, attempts, start = first_delay_s, 0, time.monotonic()
        while True:
            if stop is not None and stop.is_set():
                raise LinkInterrupted(f"{self.port}: stopped while waiting for the rig")
            attempts += 1
            if attempt is not None:
                attempt(attempts)
            try:
                self.open()
                return attempts
            except LinkError as exc:  # PortInUseError too: the name points at a device another link owns
                if time.monotonic() - start + delay > deadline_s:
                    raise LinkError(f"{self.port}: did not come back within {deadline_s:g} s ({exc})") from None
                log.info("reconnect attempt %d failed: %s", attempts, exc)
            if stop is not None:
                stop.wait(delay)
            else:
                time.sleep(delay)
            delay = min(max_delay_s, delay * 2)

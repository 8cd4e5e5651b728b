"""The real PX4 flight logs the flight case knows, with their SHA-256 (verified before use).

Contract: :data:`LOGS` maps a file name to :class:`KnownLog` (SHA-256, size, what it is, origin
and licence). :func:`locate_log` resolves the ``px4.log`` parameter — ``null`` means
``$RIGTWIN_DATA/ulog/sample_log_small.ulg`` (seed 001's flight-data user: issue 19), a relative
path is taken from the working directory — checks the file's SHA-256 against the configured one or
the catalog's, and returns the path and the digest. A missing file, an unset ``RIGTWIN_DATA`` or a
different file is a :class:`FlightDataError` of one line saying which file, where it was looked
for and where it comes from. A log the catalog does not know needs an explicit ``px4.sha256``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from pipeline.datasets.dataset import file_sha256
from pipeline.errors import RigtwinError

__all__ = ["KnownLog", "LOGS", "DEFAULT_LOG", "FlightDataError", "locate_log"]

_ORIGIN = "PX4 pyulog repository, test/ folder (https://github.com/PX4/pyulog), BSD-3-Clause"


class FlightDataError(RigtwinError, ValueError):
    """A flight log or recorder file that is missing, differs from its expected digest, or cannot be used."""


@dataclass(frozen=True)
class KnownLog:
    sha256: str
    size: int
    what: str
    origin: str = _ORIGIN


LOGS: dict[str, KnownLog] = {
    "sample_log_small.ulg": KnownLog(
        "68d1020f688109f027dba08d2950247cc0ae34aaefdcf37e4a7d60838f3e1aa3", 921631,
        "PX4 on a CubeOrange (STM32H7): 6.5 s of logged topics, armed on the ground, ~1.1 s off the ground"),
    "sample.ulg": KnownLog(
        "81952e6059bc095717e7911c010e07f85749d6b04d332a5ffc51575a3fd0a558", 4053364,
        "PX4 on AUAV-X2.1: 69 s, disarmed, the vehicle moved by hand (rates up to 2.7 rad/s)"),
    "sample_px4_events.ulg": KnownLog(
        "4b43a23a7b7f649004facba5c7835d800bbc8cc13e71cbc96678d971451e3d7e", 1563146,
        "PX4 software-in-the-loop: 31 s, take-off and ~11 s in the air; vehicle_torque_setpoint"),
}
DEFAULT_LOG = "sample_log_small.ulg"



def locate_log(log: str | None, sha256: str | None) -> tuple[Path, str]:
    """``(path, sha256)`` of the configured PX4 log, verified (module docstring)."""
    if log is None:
        data = os.environ.get("RIGTWIN_DATA")
        if not data:
            raise FlightDataError(f"RIGTWIN_DATA is not set: expected the reference-data folder whose ulog/ holds "
                                  f"{DEFAULT_LOG} ({_ORIGIN}); or set flight.px4.log in cases/flight/params.yaml")
        path = Path(data) / "ulog" / DEFAULT_LOG
    else:
        path = Path(log)
    if not path.is_file():
        raise FlightDataError(f"{path}: file not found: expected the PX4 log {path.name}"
                              + (f" ({_ORIGIN})" if path.name in LOGS else ""))
    want = sha256 or (LOGS[path.name].sha256 if path.name in LOGS else None)
    if want is None:
        raise FlightDataError(f"{path}: sha256: expected flight.px4.sha256 for a log the catalog does not know "
                              f"(known: {sorted(LOGS)}), got null")
    got = file_sha256(path)
    if got != want:
        raise FlightDataError(f"{path}: sha256: expected {want}, got {got}")
    return path, got

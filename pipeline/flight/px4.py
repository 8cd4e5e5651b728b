"""Seed 001's N1/N2 channels from a PX4 flight log imported to MCAP (``rigtwin logs import --format ulog``).

Contract
--------
:func:`px4_channels` reads, from the MCAP that :func:`pipeline.logs.ulog.import_ulog` wrote, the
commanded roll and pitch torques (``actuator_controls_0.control_0/1``, normalised [-1, 1], or
``vehicle_torque_setpoint.xyz_0/1`` in logs of PX4 >= 1.14, which no longer log
``actuator_controls_0``), the body rates p, q [rad/s] (``vehicle_angular_velocity.xyz_0/1``, else
``sensor_combined.gyro_rad_0/1``), the roll and pitch attitudes [rad] from ``vehicle_attitude``'s
quaternion (``q_0..q_3`` = w, x, y, z; roll = atan2(2(wx + yz), 1 - 2(x^2 + y^2)), pitch =
asin(2(wy - zx))) and the land detector's ``landed`` flag, each at its own logged rate.

It puts them on **one grid** of ``rate_hz`` over the span every channel covers: each grid value is
the mean of the logged samples within half a grid period either side (a box filter against
aliasing), or the linear interpolation of the neighbours where a bin holds none (counted in
``interpolated``). ``landed`` is the last value logged at or before each grid time (1 before
the first). The result is a :class:`FlightLog`: ``t`` (s from the first grid point), the channel
arrays, ``in_air`` (bool per sample), the topics used, and the log's own span.

:func:`flight_windows` cuts the grid into consecutive windows of ``window_s`` (never shuffled,
never overlapping) and labels each with its flight state (``air``: every sample in air,
``ground``: none, ``mixed``); :func:`excitation` says how much each channel moves (std, and the
std of its sample-to-sample differences as a noise floor), so a report can state whether the log
identifies anything at all.

A topic or field the log lacks is a :class:`~pipeline.flight.catalog.FlightDataError` naming the file, the
topic and what was looked for.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from pipeline.flight.catalog import FlightDataError
from pipeline.logs.reader import read_log

__all__ = ["FlightLog", "px4_channels", "flight_windows", "excitation", "CHANNELS"]

#: Channel name -> unit on the common grid.
CHANNELS = {"roll_cmd": "1", "pitch_cmd": "1", "p": "rad/s", "q": "rad/s", "phi": "rad", "theta": "rad"}

_INPUTS = (("/px4/actuator_controls_0", "control_0", "control_1"),
           ("/px4/vehicle_torque_setpoint", "xyz_0", "xyz_1"))
_RATES = (("/px4/vehicle_angular_velocity", "xyz_0", "xyz_1"),
          ("/px4/sensor_combined", "gyro_rad_0", "gyro_rad_1"))
_ATTITUDE = "/px4/vehicle_attitude"
_LAND = "/px4/vehicle_land_detected"


@dataclass
class FlightLog:
    """The N1/N2 channels of a PX4 log on one grid (module docstring)."""

    source: str
    rate_hz: float
    t: np.ndarray
    channels: dict[str, np.ndarray]
    in_air: np.ndarray
    topics: dict[str, str] = field(default_factory=dict)     # role -> topic.field used
    interpolated: dict[str, int] = field(default_factory=dict)
    span_s: tuple[float, float] = (0.0, 0.0)                  # the grid's span in the log's clock (s since boot)


def _series(frames: dict, where: str, candidates: tuple[tuple[str, str, str], ...], role: str
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    for topic, a, b in candidates:
        if topic in frames:
            df = frames[topic]
            missing = [f for f in (a, b) if f not in df.columns]
            if missing:
                raise FlightDataError(f"{where}: {topic}: field {missing[0]!r}: expected it for the {role}, got fields "
                               f"{sorted(df.columns)}")
            t = df["log_time_ns"].to_numpy().astype(np.int64)
            return t, df[a].to_numpy().astype(float), df[b].to_numpy().astype(float), f"{topic}.{a},{b}"
    raise FlightDataError(f"{where}: topics: expected one of {[c[0] for c in candidates]} for the {role}, got none "
                   f"(import the log with those topics)")


def _binned(t: np.ndarray, v: np.ndarray, grid: np.ndarray, half: int) -> tuple[np.ndarray, int]:
    """Bin means of ``v`` (times ``t`` ns, increasing: :func:`~pipeline.logs.reader.read_log` returns every
    frame sorted by log time) within ``grid +- half`` ns; empty bins interpolated."""
    lo = np.searchsorted(t, grid - half, side="left")
    hi = np.searchsorted(t, grid + half, side="left")
    csum = np.concatenate([[0.0], np.cumsum(v)])
    n = hi - lo
    out = np.empty(len(grid))
    full = n > 0
    out[full] = (csum[hi[full]] - csum[lo[full]]) / n[full]
    if not full.all():
        out[~full] = np.interp(grid[~full].astype(float), t.astype(float), v)
    return out, int((~full).sum())


def px4_channels(path: str | os.PathLike, rate_hz: float = 50.0) -> FlightLog:
    """The channels of the imported PX4 log at ``path`` on a ``rate_hz`` grid (module docstring)."""
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
        raise FlightDataError(f"rate_hz: expected a number > 0, got {rate_hz!r}")
    log = read_log(path)
    where = str(log.path)
    wanted = {c[0] for c in (*_INPUTS, *_RATES)} | {_ATTITUDE, _LAND}
    frames = {tp: log.frame(tp) for tp in log.topics if tp in wanted}
    tu, roll_cmd, pitch_cmd, used_u = _series(frames, where, _INPUTS, "roll/pitch torque commands")
    tr, p, q, used_r = _series(frames, where, _RATES, "body rates")
    if _ATTITUDE not in frames:
        raise FlightDataError(f"{where}: topics: expected {_ATTITUDE} for the attitude, got none")
    att = frames[_ATTITUDE]
    missing = [f for f in ("q_0", "q_1", "q_2", "q_3") if f not in att.columns]
    if missing:
        raise FlightDataError(f"{where}: {_ATTITUDE}: field {missing[0]!r}: expected the quaternion q_0..q_3, got "
                       f"{sorted(att.columns)}")
    ta = att["log_time_ns"].to_numpy().astype(np.int64)
    w, x, y, z = (att[f"q_{i}"].to_numpy().astype(float) for i in range(4))
    phi = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    start = max(tu.min(), tr.min(), ta.min())
    stop = min(tu.max(), tr.max(), ta.max())
    step = int(round(1e9 / rate_hz))
    if stop - start < 2 * step:
        raise FlightDataError(f"{where}: the commands, rates and attitude overlap for {(stop - start) / 1e9:.3f} s: expected "
                       f"at least two grid periods of {1 / rate_hz:.4g} s")
    grid = np.arange(start, stop + 1, step, dtype=np.int64)
    half = step // 2
    chans, interp = {}, {}
    for name, (tt, vv) in {"roll_cmd": (tu, roll_cmd), "pitch_cmd": (tu, pitch_cmd), "p": (tr, p), "q": (tr, q),
                           "phi": (ta, phi), "theta": (ta, theta)}.items():
        chans[name], interp[name] = _binned(tt, vv, grid, half)
    if _LAND in frames and "landed" in frames[_LAND].columns:
        tl = frames[_LAND]["log_time_ns"].to_numpy().astype(np.int64)
        landed = frames[_LAND]["landed"].to_numpy().astype(int)
        idx = np.searchsorted(tl, grid, side="right") - 1
        in_air = np.where(idx >= 0, landed[np.clip(idx, 0, None)] == 0, False)
        used_l = f"{_LAND}.landed"
    else:
        in_air = np.zeros(len(grid), dtype=bool)
        used_l = "none (no land detector: every sample counted as ground)"
    return FlightLog(where, float(rate_hz), (grid - grid[0]) / 1e9, chans, in_air,
                     {"commands": used_u, "rates": used_r, "attitude": f"{_ATTITUDE}.q_0..q_3", "landed": used_l},
                     interp, (start / 1e9, stop / 1e9))


def flight_windows(flight: FlightLog, window_s: float) -> list[dict]:
    """Consecutive windows ``{"start", "stop", "state"}`` (sample indices, stop exclusive; module docstring)."""
    n = int(round(window_s * flight.rate_hz))
    if n < 2:
        raise FlightDataError(f"window_s: expected at least two samples per window at {flight.rate_hz} Hz, got {window_s!r}")
    out = []
    for k in range(0, len(flight.t) - n + 1, n):
        air = flight.in_air[k : k + n]
        out.append({"start": k, "stop": k + n, "state": "air" if air.all() else "ground" if not air.any() else "mixed"})
    if not out:
        raise FlightDataError(f"{flight.source}: {len(flight.t)} grid samples ({len(flight.t) / flight.rate_hz:.2f} s): "
                       f"expected at least one window of {window_s} s")
    return out


def excitation(flight: FlightLog) -> dict[str, dict[str, float]]:
    """Per channel: ``std`` over the grid and ``diff_std`` (std of the sample-to-sample change)."""
    return {name: {"std": float(np.std(v)), "diff_std": float(np.std(np.diff(v)))}
            for name, v in flight.channels.items()}

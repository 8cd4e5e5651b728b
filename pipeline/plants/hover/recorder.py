"""The flight data recorder (FDR): one flight test as one MCAP file, and back (docs/hover.md, docs/formats.md).

Contract
--------
:func:`write_fdr` ``(record, path, *, force=False) -> Path`` writes a
:class:`~pipeline.plants.hover.flight.FlightRecord` with rigtwin's conventions:

- one fixed-layout stream :data:`TOPIC` (``/fdr/sample``, schema :data:`SCHEMA`
  ``rigtwin_msgs/msg/FlightSample``): ``t`` [s], the recorded channels
  (:data:`~pipeline.plants.hover.flight.CHANNELS`, SI) and every control in % and rad, all
  float64, units in the schema; message ``k`` has ``log_time_ns = round(k * ts * 1e9)``;
- one metadata record ``flight``: ``fdr_version``, ``plant`` (``lynx_hover``), ``source`` (the
  model's citation), ``experiment``, ``role``, ``description``, ``ts`` (``repr``), ``samples``,
  ``seed``, ``params`` (the :class:`~pipeline.plants.hover.flight.HoverParams` as YAML,
  :func:`~pipeline.plants.base.dump_params`) and ``units`` (JSON, field -> unit).

The write is reproducible (``LogWriter(..., reproducible=True)``: the same record gives the same
bytes) and atomic (``NAME.mcap.part`` renamed on a clean close); an existing ``path`` is refused
(:class:`~pipeline.errors.OutputExistsError`) unless ``force``, before anything is written.

:func:`read_fdr` ``(path) -> FlightRecord`` reads it back: samples bit-identical, ``truth`` and
``states`` None (a recorder holds no truth). A file that is not an FDR record (no ``flight``
metadata, another plant, no :data:`TOPIC`, another schema or fields, unreadable params) or whose
stamps or ``t`` are off the ``k * ts`` grid raises :class:`FlightRecordError`: one line naming
the file and the field. Errors of the MCAP layer (no such file, not MCAP, a corrupt chunk) are
:class:`~pipeline.errors.LogError` s from :func:`pipeline.logs.reader.read_log`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import yaml

from pipeline.atomic import check_output
from pipeline.errors import ConfigError, LogError
from pipeline.logs.conventions import fixed_stream
from pipeline.logs.reader import read_log
from pipeline.logs.writer import LogWriter
from pipeline.plants.base import dump_params, load_params
from pipeline.plants.hover.flight import CHANNELS, CONTROLS, DESIGNS, FlightRecord, HoverParams

__all__ = ["TOPIC", "SCHEMA", "PLANT", "SOURCE", "FDR_VERSION", "LAYOUT", "FlightRecordError", "write_fdr", "read_fdr"]

TOPIC = "/fdr/sample"
SCHEMA = "rigtwin_msgs/msg/FlightSample"
PLANT = "lynx_hover"
FDR_VERSION = "1"
SOURCE = ("Westland Lynx hover, linear 8-state model (DRA Bedford) from S. Skogestad and I. Postlethwaite, "
          "Multivariable Feedback Control: Analysis and Design, 2nd ed., Wiley, 2005, helicopter case study; "
          "converted to SI (velocities ft/s -> m/s)")

_CONTROL_FIELDS = tuple((f"{c.name}_{kind}", unit) for c in CONTROLS for kind, unit in (("pct", "%"), ("rad", "rad")))

#: the ``/fdr/sample`` layout: t, the channels, the controls (% and rad), float64
LAYOUT = fixed_stream(SCHEMA, [("t", "float64", "s"), *((c.name, "float64", c.unit) for c in CHANNELS),
                               *((name, "float64", unit) for name, unit in _CONTROL_FIELDS)])


class FlightRecordError(LogError, ValueError):
    """A file that is not a flight data record, or whose samples are off its ``ts`` grid."""


def _stamps(n: int, ts: float) -> np.ndarray:
    return np.round(np.arange(n) * ts * 1e9).astype(np.int64)


def _metadata(record: FlightRecord) -> dict[str, str]:
    design = DESIGNS.get(record.name)
    return {
        "fdr_version": FDR_VERSION, "plant": PLANT, "source": SOURCE, "experiment": record.name,
        "role": record.role, "description": design.description if design else "", "ts": repr(float(record.ts)),
        "samples": str(record.samples), "seed": str(int(record.seed)), "params": dump_params(record.params),
        "units": json.dumps(LAYOUT.units, separators=(",", ":")),
    }


def _columns(record: FlightRecord, where: str) -> dict[str, np.ndarray]:
    n = record.samples
    columns = {"t": np.asarray(record.t, dtype=float)}
    for name in (c.name for c in CHANNELS):
        if name not in record.channels:
            raise FlightRecordError(where, f"channel {name!r}: missing from the record; "
                                           f"expected {[c.name for c in CHANNELS]}")
        columns[name] = np.asarray(record.channels[name], dtype=float)
    for name, _ in _CONTROL_FIELDS:
        if name not in record.controls:
            raise FlightRecordError(where, f"control {name!r}: missing from the record; "
                                           f"expected {[f for f, _ in _CONTROL_FIELDS]}")
        columns[name] = np.asarray(record.controls[name], dtype=float)
    bad = [k for k, v in columns.items() if v.shape != (n,)]
    if bad:
        raise FlightRecordError(where, f"{bad[0]}: expected shape ({n},) like t, got {columns[bad[0]].shape}")
    return columns


def write_fdr(record: FlightRecord, path: str | os.PathLike, *, force: bool = False) -> Path:
    """``record`` as an FDR MCAP file at ``path`` (module docstring); returns the path written."""
    out = check_output(path, force=force)
    columns = _columns(record, str(out))
    times = _stamps(record.samples, record.ts)
    if record.samples > 1 and not np.all(np.diff(times) > 0):
        raise FlightRecordError(out, f"ts: expected a sampling time that gives increasing nanosecond stamps, "
                                     f"got {record.ts!r}")
    with LogWriter(out, reproducible=True) as w:
        cid = w.add_fixed_stream(TOPIC, LAYOUT)
        w.add_metadata("flight", _metadata(record))
        w.write_fixed(cid, LAYOUT, times.astype(np.uint64), columns)
    return out


def read_fdr(path: str | os.PathLike) -> FlightRecord:
    """The :class:`FlightRecord` stored in ``path`` by :func:`write_fdr` (``truth``, ``states`` None)."""
    log = read_log(path)
    where = log.path
    meta = dict(next((m for name, m in log.metadata if name == "flight"), {}))
    if not meta:
        raise FlightRecordError(where, f"metadata 'flight': expected a flight data record, got none "
                                       f"(metadata: {[n for n, _ in log.metadata]})")
    if meta.get("plant") != PLANT:
        raise FlightRecordError(where, f"metadata flight.plant: expected {PLANT!r}, got {meta.get('plant')!r}")
    if meta.get("fdr_version") != FDR_VERSION:
        raise FlightRecordError(where, f"metadata flight.fdr_version: expected {FDR_VERSION!r}, "
                                       f"got {meta.get('fdr_version')!r}")
    values = {}
    for key, conv in (("ts", float), ("samples", int), ("seed", int)):
        try:
            values[key] = conv(meta[key])
        except KeyError:
            raise FlightRecordError(where, f"metadata flight.{key}: missing") from None
        except ValueError:
            raise FlightRecordError(where, f"metadata flight.{key}: expected {conv.__name__}, "
                                           f"got {meta[key]!r}") from None
    ts, samples, seed = values["ts"], values["samples"], values["seed"]
    if not (np.isfinite(ts) and ts > 0) or samples < 0:
        raise FlightRecordError(where, f"metadata flight: expected ts > 0 and samples >= 0, "
                                       f"got ts={ts!r}, samples={samples}")
    try:
        params = load_params(HoverParams, yaml.safe_load(meta.get("params", "")) or {}, "params")
    except (ConfigError, yaml.YAMLError) as exc:
        raise FlightRecordError(where, f"metadata flight.{' '.join(str(exc).split())}") from None
    if TOPIC not in log.topics:
        raise FlightRecordError(where, f"topic {TOPIC}: missing; topics: {sorted(log.topics) or 'none'}")
    topic = log.topics[TOPIC]
    if topic.schema_name != SCHEMA:
        raise FlightRecordError(where, f"topic {TOPIC}: schema: expected {SCHEMA}, got {topic.schema_name or 'none'}")
    frame = log.frame(TOPIC)
    missing = [name for name in LAYOUT.names if name not in frame.columns]
    if missing:
        raise FlightRecordError(where, f"topic {TOPIC}: field {missing[0]!r}: missing; expected {list(LAYOUT.names)}")
    if frame.height != samples:
        raise FlightRecordError(where, f"topic {TOPIC}: expected {samples} messages (metadata flight.samples), "
                                       f"got {frame.height}")
    stamps = frame["log_time_ns"].to_numpy().astype(np.int64)
    want = _stamps(samples, ts)
    if not np.array_equal(stamps, want):
        k = int(np.argmax(stamps != want))
        raise FlightRecordError(where, f"topic {TOPIC}: message {k}: log_time_ns: expected {want[k]} (k * ts), "
                                       f"got {stamps[k]}")
    t = frame["t"].to_numpy().astype(float)
    t_want = np.arange(samples) * ts
    if not np.array_equal(t, t_want):
        k = int(np.argmax(t != t_want))
        raise FlightRecordError(where, f"topic {TOPIC}: message {k}: field t: expected {t_want[k]!r} s (k * ts), "
                                       f"got {t[k]!r}")
    channels = {c.name: frame[c.name].to_numpy().astype(float) for c in CHANNELS}
    controls = {name: frame[name].to_numpy().astype(float) for name, _ in _CONTROL_FIELDS}
    return FlightRecord(meta.get("experiment", ""), meta.get("role", ""), t, controls, channels, ts, seed, params)

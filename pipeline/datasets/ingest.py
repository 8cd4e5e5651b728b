"""Ingest: one MCAP log -> one table on its Ts grid (schema and policies: docs/datasets.md).

:func:`ingest_log` reads a log and returns an :class:`IngestResult`: the table (one row per
sample index ``k``), the per-log metrics for ``reports/metrics/ingest.json``
(``{samples, gaps, interpolated, dropped}`` plus details) and the metadata a
:class:`~pipeline.datasets.dataset.Dataset` needs (:meth:`IngestResult.dataset`).

Two kinds of log:

* **rigtwin logs** (the logger, the generator, closed-loop runs): ``/rig/sample`` with the
  device's sample index ``k`` per segment, ``/rig/event`` (gaps, disconnects, reconnects) and,
  from simulators, ``/sim/state`` (the true state, which becomes the ``true_*`` columns). Ts comes
  from the metadata (``experiment.ts``, ``device.ts_us``: they must agree) and is checked against
  the samples' ``device_time``. Rig angles are recomputed from the encoder counts with the
  ``device`` record (``counts_per_rev_*``, ``*_zero_count``); for every source the logged angles
  must match the counts within ``encoder_tol_counts``. Generated logs keep their logged
  (continuous, noisy) angles.
* **other tools' logs** (ROS 2 bags, flight logs): an ``ingest.map`` entry whose glob matches the
  file name (first match, in order) names the Ts, the experiment and, for every target column, a
  ``TOPIC:field.path`` (``field[i]`` picks an array element). Fields are resampled onto the grid
  from their ``log_time_ns`` (:func:`pipeline.signals.resample`): linearly, inputs held.

Gaps (:func:`pipeline.signals.plan_gaps`): a stretch of at most ``max_interp_samples`` missing
samples inside a run is filled (angles and references linear, inputs and lock flags held,
``quality = "interpolated"``); a longer one, a reconnect, or a new segment ends the run and its
samples are *dropped*. Nothing is ever invented across a run boundary.

Errors: :class:`~pipeline.datasets.errors.DatasetError` naming the file and the field — a log
without the expected topics or metadata, an inconsistent Ts, NaNs in measured values, encoder
counts that disagree with the angles, an experiment without samples. Unreadable files raise the
log layer's :class:`~pipeline.errors.LogError`.
"""

from __future__ import annotations

import fnmatch
import math
import re
from dataclasses import dataclass, field
from typing import ClassVar
from pathlib import Path
import numpy as np
import polars as pl

from pipeline.datasets.dataset import Dataset, Provenance, SourceLog, file_sha256, source_path
from pipeline.datasets.errors import DatasetError
from pipeline.errors import ConfigError, UnknownTopicError
from pipeline.logs.reader import LogData, read_log
from pipeline.rig import streams as s
from pipeline.rig.protocol import SampleFlags
from pipeline.signals import counts_to_rad, plan_gaps, resample

__all__ = ["IngestMap", "IngestParams", "IngestResult", "ingest_log", "SOURCES", "RIG_UNITS", "KEY_COLUMNS"]

#: experiment.source in the metadata -> the table's ``source``.
SOURCES = {"rig": "rig", "generator": "generated", "generated": "generated"}
#: The columns every ingested table starts with (then the signals, then ``quality``).
KEY_COLUMNS = ("log", "source", "experiment", "segment", "run", "k", "t")
_RESERVED = (*KEY_COLUMNS, "quality")
_RIG_FIELDS = ("k", "segment", "flags", "device_time", "psi", "phi", "enc_psi", "enc_phi", "u_m", "u_t",
               "psi_ref", "phi_ref")
_MEASURED = ("device_time", "psi", "phi", "u_m", "u_t", "psi_ref", "phi_ref")
_LINEAR = ("psi", "phi", "psi_ref", "phi_ref")
_HELD = ("u_m", "u_t")
_TRUE = ("omega_m", "psi", "dpsi", "omega_t", "dphi", "phi")
#: Units of the rig table's columns (from the stream declarations).
RIG_UNITS = {"k": "sample", "t": "s", **{c: s.SAMPLE.units[c] for c in (*_LINEAR, *_HELD)},
             **{f"true_{c}": s.SIM_STATE.units[c] for c in _TRUE}}
_FIELD_RE = re.compile(r"^(?P<topic>[^:]+):(?P<field>[^:\[\]]+)(?:\[(?P<index>\d+)\])?$")


@dataclass(frozen=True)
class IngestMap:
    """How to read a log of another tool (``ingest.map`` entry): Ts, experiment name, and for each
    target column a ``"TOPIC:field.path"`` (``"TOPIC:field[i]"`` for an array element).
    ``inputs``: target columns that are inputs (held between samples); the others are outputs
    (linear). ``units``: target column -> unit."""

    ts: float
    experiment: str
    columns: dict[str, str]
    inputs: tuple[str, ...] = ()
    units: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.ts) and self.ts > 0):
            raise ConfigError(f"ingest.map: ts: expected a sampling time > 0 s, got {self.ts}")
        if not self.experiment.strip():
            raise ConfigError("ingest.map: experiment: expected a name, got an empty string")
        if not self.columns:
            raise ConfigError("ingest.map: columns: expected at least one 'target: TOPIC:field' entry")
        for target, ref in self.columns.items():
            if target in _RESERVED:
                raise ConfigError(f"ingest.map: columns.{target}: the name is reserved for {list(_RESERVED)}")
            if not _FIELD_RE.match(ref):
                raise ConfigError(f"ingest.map: columns.{target}: expected 'TOPIC:field.path', got {ref!r}")
        for what, names in (("inputs", self.inputs), ("units", list(self.units))):
            bad = [c for c in names if c not in self.columns]
            if bad:
                raise ConfigError(f"ingest.map: {what}: {bad[0]!r} is not one of the columns {list(self.columns)}")


@dataclass(frozen=True)
class IngestParams:
    """The ``ingest`` section of params.yaml."""

    SECTION: ClassVar[str] = "ingest"

    max_interp_samples: int = 2  # gaps of at most this many samples are interpolated
    ts_rtol: float = 0.01  # allowed relative difference of the samples' period from the metadata Ts
    encoder_tol_counts: float = 1.0  # allowed |logged angle - angle from the counts|, in counts
    map: dict[str, IngestMap] = field(default_factory=dict)  # file-name glob -> how to read it

    def __post_init__(self) -> None:
        if self.max_interp_samples < 0:
            raise ConfigError(f"ingest.max_interp_samples: expected >= 0, got {self.max_interp_samples}")
        if not (0 < self.ts_rtol < 1):
            raise ConfigError(f"ingest.ts_rtol: expected a fraction in (0, 1), got {self.ts_rtol}")
        if not (math.isfinite(self.encoder_tol_counts) and self.encoder_tol_counts >= 0):
            raise ConfigError(f"ingest.encoder_tol_counts: expected a finite number >= 0, got {self.encoder_tol_counts}")

    def map_for(self, path: str | Path) -> tuple[str, IngestMap] | None:
        """The first ``map`` entry whose glob matches the file name (or, with a ``/``, the path)."""
        p = Path(path)
        for pattern, spec in self.map.items():
            target = p.as_posix() if "/" in pattern else p.name
            if fnmatch.fnmatchcase(target, pattern) or ("/" in pattern and fnmatch.fnmatchcase(target, f"*/{pattern}")):
                return pattern, spec
        return None


@dataclass(frozen=True, eq=False)
class IngestResult:
    """One ingested log: ``table`` (docs/datasets.md), ``metrics`` (``samples``: rows of the table,
    ``gaps``: stretches of missing samples, ``interpolated``: rows filled, ``dropped``: missing
    samples not filled; also ``logged``, ``duplicates``, ``unusable``, ``runs``) and metadata."""

    path: Path
    log: str
    source: str
    experiment: str
    ts: float
    table: pl.DataFrame
    metrics: dict[str, int]
    units: dict[str, str]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    sha256: str
    params: IngestParams

    def dataset(self) -> Dataset:
        """The table as a :class:`Dataset` (ts, units, roles, provenance: this log — its name, its
        path relative to the working directory where it lies below it, its file's sha256 — and the
        params; nothing of the ingest run itself, so the same log gives the same metadata)."""
        source = SourceLog(self.log, source_path(self.path), self.sha256)
        prov = Provenance(sources=(source,)).with_step("ingest", self.params)
        return Dataset(self.table, self.ts, self.units, self.inputs, self.outputs, prov)


def ingest_log(path: str | Path, params: IngestParams | None = None, *, log: str | None = None) -> IngestResult:
    """Ingest one log (see the module docstring). ``log``: the name for the ``log`` column and the
    provenance (default: the file stem; give another when stems repeat across folders)."""
    params = params or IngestParams()
    path = Path(path)
    name = path.stem if log is None else log
    if not name:
        raise DatasetError(f"{path}: log: expected a non-empty name, got {log!r}")
    mapped = params.map_for(path)
    if mapped is not None:
        return _ingest_mapped(path, name, mapped[0], mapped[1], params)
    return _ingest_rig(path, name, params)


# --- rigtwin logs ------------------------------------------------------------------------
def _ingest_rig(path: Path, log: str, params: IngestParams) -> IngestResult:
    data = read_log(path)
    if s.TOPIC_SAMPLE not in data.topics:
        raise DatasetError(f"{path}: no topic {s.TOPIC_SAMPLE} (topics: {sorted(data.topics) or 'none'}); "
                           "a log from another tool needs an ingest.map entry naming its topics and fields")
    meta = _metadata(data)
    exp = meta.get("experiment")
    if exp is None:
        raise DatasetError(f"{path}: no 'experiment' metadata record (records: {sorted(meta) or 'none'})")
    name = exp.get("name", "").strip()
    if not name:
        raise DatasetError(f"{path}: metadata experiment.name: expected a design name, got {exp.get('name')!r}")
    source = SOURCES.get(exp.get("source", ""))
    if source is None:
        raise DatasetError(f"{path}: metadata experiment.source: expected one of {sorted(SOURCES)}, "
                           f"got {exp.get('source')!r}")
    device = meta.get("device", {})
    ts = _metadata_ts(path, exp, device)
    frame = _topic(path, data, s.TOPIC_SAMPLE, _RIG_FIELDS)
    logged = frame.height
    if logged == 0:
        raise DatasetError(f"{path}: empty experiment: {s.TOPIC_SAMPLE} has no samples")
    _check_finite(path, s.TOPIC_SAMPLE, frame, _MEASURED)

    frame = frame.with_columns(pl.col("segment").cast(pl.Int64), pl.col("k").cast(pl.Int64))
    frame = frame.sort(["segment", "k"], maintain_order=True)
    deduped = frame.unique(subset=["segment", "k"], keep="first", maintain_order=True)
    duplicates = frame.height - deduped.height
    flags = deduped["flags"].cast(pl.Int64)
    usable = ((flags & int(SampleFlags.RUNNING)) != 0) & ((flags & int(SampleFlags.FAULT)) == 0)
    frame = deduped.filter(usable)
    unusable = deduped.height - frame.height
    if frame.height == 0:
        raise DatasetError(f"{path}: empty experiment: none of the {logged} samples is usable "
                           "(flags without RUNNING, or with FAULT)")
    _check_period(path, frame, ts, params.ts_rtol)
    psi, phi = _encoder_angles(path, frame, device, params.encoder_tol_counts, use_counts=source == "rig")
    frame = frame.with_columns(pl.Series("psi", psi), pl.Series("phi", phi))

    events = _events(path, data)
    truth = _sim_state(path, data) if s.TOPIC_SIM_STATE in data.topics else None
    parts: list[dict[str, np.ndarray]] = []
    gaps = interpolated = dropped = runs = 0
    seg_col = frame["segment"].to_numpy()
    segments = np.unique(seg_col)
    for seg in segments.tolist():
        rows = frame.filter(pl.col("segment") == seg)
        k = rows["k"].to_numpy()
        times = rows["log_time_ns"].to_numpy().astype(np.int64)
        breaks = np.zeros(len(k), dtype=bool)
        for t_ev in [*events["reconnect"].get(seg, ()), *events["reconnect"].get(-1, ())]:
            after = np.flatnonzero(times >= t_ev)
            if len(after) and after[0] > 0:
                breaks[after[0]] = True
        stop = max(events["gap_end"].get(seg, [0]) + [int(k[-1]) + 1])
        plan = plan_gaps(k, params.max_interp_samples, breaks=breaks, expected_start=0, expected_stop=stop)
        gaps, interpolated, dropped = gaps + plan.gaps, interpolated + plan.interpolated, dropped + plan.dropped
        part = {"segment": np.full(len(plan.k), seg, dtype=np.int32), "run": (plan.run + runs).astype(np.int32),
                "k": plan.k}
        for c in _LINEAR:
            part[c] = plan.linear(rows[c].to_numpy())
        for c in _HELD:
            part[c] = plan.hold(rows[c].to_numpy().astype(np.float64))
        fl = plan.hold(rows["flags"].cast(pl.Int64).to_numpy())
        part["psi_locked"] = (fl & int(SampleFlags.PSI_LOCKED)) != 0
        part["phi_locked"] = (fl & int(SampleFlags.PHI_LOCKED)) != 0
        part["filled"] = plan.filled
        if truth is not None:
            part.update(_truth_for(path, truth, seg, plan.k))
        parts.append(part)
        runs += plan.runs
    for seg, ends in events["gap_end"].items():  # segments with a gap event but no sample at all
        if seg not in set(segments.tolist()):
            starts = events["gap_start"][seg]
            gaps, dropped = gaps + 1, dropped + max(ends) - min(starts)

    cols = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    n = len(cols["k"])
    table = pl.DataFrame({
        "log": pl.Series("log", [log] * n, dtype=pl.Utf8),
        "source": pl.Series("source", [source] * n, dtype=pl.Utf8),
        "experiment": pl.Series("experiment", [name] * n, dtype=pl.Utf8),
        "segment": pl.Series("segment", cols["segment"], dtype=pl.Int32),
        "run": pl.Series("run", cols["run"], dtype=pl.Int32),
        "k": pl.Series("k", cols["k"], dtype=pl.Int64),
        "t": pl.Series("t", cols["k"] * ts, dtype=pl.Float64),
        **{c: pl.Series(c, cols[c], dtype=pl.Float64) for c in ("psi", "phi", "u_m", "u_t", "psi_ref", "phi_ref")},
        "psi_locked": pl.Series("psi_locked", cols["psi_locked"], dtype=pl.Boolean),
        "phi_locked": pl.Series("phi_locked", cols["phi_locked"], dtype=pl.Boolean),
        "quality": pl.Series("quality", np.where(cols["filled"], "interpolated", "ok"), dtype=pl.Utf8),
        **({f"true_{c}": pl.Series(f"true_{c}", cols[f"true_{c}"], dtype=pl.Float64) for c in _TRUE}
           if truth is not None else {}),
    })
    metrics = {"samples": n, "gaps": gaps, "interpolated": interpolated, "dropped": dropped, "logged": logged,
               "duplicates": duplicates, "unusable": unusable, "runs": runs, "segments": len(segments)}
    units = {c: u for c, u in RIG_UNITS.items() if c in table.columns}
    return IngestResult(path, log, source, name, ts, table, metrics, units, ("u_m", "u_t"), ("psi", "phi"),
                        file_sha256(path), params)


def _metadata(data: LogData) -> dict[str, dict[str, str]]:
    out: dict[str, dict[str, str]] = {}
    for name, values in data.metadata:
        out.setdefault(name, dict(values))  # the first record of a name counts
    return out


def _metadata_ts(path: Path, exp: dict[str, str], device: dict[str, str]) -> float:
    ts_exp = ts_dev = None
    if "ts" in exp:
        ts_exp = _number(path, "experiment.ts", exp["ts"])
    if "ts_us" in device:
        ts_dev = _number(path, "device.ts_us", device["ts_us"]) * 1e-6
    if ts_exp is None and ts_dev is None:
        raise DatasetError(f"{path}: no Ts: metadata experiment.ts and device.ts_us are both missing")
    if ts_exp is not None and ts_dev is not None and abs(ts_exp - ts_dev) > 0.5e-6:
        raise DatasetError(f"{path}: metadata experiment.ts = {ts_exp:g} s but device.ts_us = "
                           f"{device['ts_us']} us ({ts_dev:g} s): the Ts of the log is inconsistent")
    ts = ts_exp if ts_exp is not None else ts_dev
    if not ts > 0:
        raise DatasetError(f"{path}: metadata experiment.ts: expected a sampling time > 0 s, got {ts:g}")
    return float(ts)


def _number(path: Path, where: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise DatasetError(f"{path}: metadata {where}: expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise DatasetError(f"{path}: metadata {where}: expected a finite number, got {text!r}")
    return value


def _topic(path: Path, data: LogData, topic: str, fields: tuple[str, ...]) -> pl.DataFrame:
    td = data.topics[topic]
    if td.decoder == "raw":
        why = "; ".join(p for p in data.problems if topic in p) or "unknown encoding"
        raise DatasetError(f"{path}: {topic}: cannot be decoded: {why}")
    missing = [f for f in fields if f not in td.frame.columns]
    if missing:
        raise DatasetError(f"{path}: {topic}.{missing[0]}: no such field (fields: {td.frame.columns[3:]})")
    return td.frame


def _check_finite(path: Path, topic: str, frame: pl.DataFrame, fields: tuple[str, ...]) -> None:
    for name in fields:
        col = frame[name].cast(pl.Float64)
        bad = (~col.is_finite()).fill_null(True)
        if bad.any():
            i = int(bad.arg_true()[0])
            where = f"segment {frame['segment'][i]} k {frame['k'][i]}" if "k" in frame.columns else f"log time {frame['log_time_ns'][i]} ns"
            raise DatasetError(f"{path}: {topic}.{name}: {int(bad.sum())} NaN/inf/missing value(s), "
                               f"the first at {where}: measured values must be finite")


def _check_period(path: Path, frame: pl.DataFrame, ts: float, rtol: float) -> None:
    seg = frame["segment"].to_numpy()
    k = frame["k"].to_numpy()
    t = frame["device_time"].to_numpy()
    same = (np.diff(seg) == 0) & (np.diff(k) > 0)
    if not same.any():
        return  # one sample per segment: nothing to compare
    period = float(np.median((np.diff(t)[same]) / np.diff(k)[same]))
    if not abs(period - ts) <= rtol * ts:
        raise DatasetError(f"{path}: {s.TOPIC_SAMPLE}.device_time: the samples are {period:.6g} s apart "
                           f"(median), expected Ts = {ts:g} s from the metadata (experiment.ts / device.ts_us)")


def _encoder_angles(path: Path, frame: pl.DataFrame, device: dict[str, str], tol_counts: float,
                    use_counts: bool) -> tuple[np.ndarray, np.ndarray]:
    out = []
    for axis in ("psi", "phi"):
        keys = (f"counts_per_rev_{axis}", f"{axis}_zero_count")
        missing = [key for key in keys if key not in device]
        if missing:
            raise DatasetError(f"{path}: metadata device.{missing[0]}: missing; it is needed to convert "
                               f"{s.TOPIC_SAMPLE}.enc_{axis} counts to rad")
        cpr = _number(path, f"device.{keys[0]}", device[keys[0]])
        zero = _number(path, f"device.{keys[1]}", device[keys[1]])
        if cpr <= 0 or cpr != int(cpr) or zero != int(zero):
            raise DatasetError(f"{path}: metadata device.{keys[0]} / {keys[1]}: expected integers (> 0 counts "
                               f"per revolution), got {device[keys[0]]!r} / {device[keys[1]]!r}")
        from_counts = counts_to_rad(frame[f"enc_{axis}"].to_numpy(), int(cpr), int(zero))
        logged = frame[axis].to_numpy()
        dev = np.abs(logged - from_counts) * cpr / (2 * math.pi)
        if dev.size and dev.max() > tol_counts + 1e-9:
            i = int(np.argmax(dev))
            raise DatasetError(
                f"{path}: {s.TOPIC_SAMPLE}.{axis}: the logged angle {logged[i]:.6g} rad differs from enc_{axis} "
                f"= {frame[f'enc_{axis}'][i]} counts ({from_counts[i]:.6g} rad with {int(cpr)} counts/rev, zero "
                f"{int(zero)}) by {dev[i]:.3g} counts at segment {frame['segment'][i]} k {frame['k'][i]}; "
                f"expected at most {tol_counts:g}")
        out.append(from_counts if use_counts else logged.astype(np.float64))
    return out[0], out[1]


def _events(path: Path, data: LogData) -> dict[str, dict[int, list[int]]]:
    """Reconnect log times and gap ranges, per segment."""
    out: dict[str, dict[int, list[int]]] = {"reconnect": {}, "gap_start": {}, "gap_end": {}}
    if s.TOPIC_EVENT not in data.topics:
        return out
    if data.topics[s.TOPIC_EVENT].frame.height == 0:
        return out
    ev = _topic(path, data, s.TOPIC_EVENT, ("kind",))
    get = {c: (ev[c].to_list() if c in ev.columns else [None] * ev.height) for c in ("kind", "k", "segment", "count")}
    times = ev["log_time_ns"].to_list()
    for kind, k, seg, count, t in zip(get["kind"], get["k"], get["segment"], get["count"], times):
        seg = int(seg) if seg is not None else -1
        if kind == "reconnect":
            out["reconnect"].setdefault(seg, []).append(int(t))
        elif kind == "gap" and k is not None and count and k >= 0:
            out["gap_start"].setdefault(seg, []).append(int(k))
            out["gap_end"].setdefault(seg, []).append(int(k) + int(count))
    return out  # segment -1 (an event without a segment) applies to every segment


def _sim_state(path: Path, data: LogData) -> pl.DataFrame:
    frame = _topic(path, data, s.TOPIC_SIM_STATE, ("k", "segment", *_TRUE))
    _check_finite(path, s.TOPIC_SIM_STATE, frame, _TRUE)
    return (frame.with_columns(pl.col("segment").cast(pl.Int64), pl.col("k").cast(pl.Int64))
            .sort(["segment", "k"], maintain_order=True).unique(subset=["segment", "k"], keep="first", maintain_order=True))


def _truth_for(path: Path, truth: pl.DataFrame, seg: int, k: np.ndarray) -> dict[str, np.ndarray]:
    rows = truth.filter(pl.col("segment") == seg)
    if rows.height == 0:
        raise DatasetError(f"{path}: {s.TOPIC_SIM_STATE}: no state for segment {seg}, which has samples")
    tk = rows["k"].to_numpy()
    # the state at each k (the simulator logs every k; a missing one is interpolated linearly)
    return {f"true_{c}": np.interp(k, tk, rows[c].to_numpy()) for c in _TRUE}


# --- other tools' logs ---------------------------------------------------------------------
def _ingest_mapped(path: Path, log: str, pattern: str, spec: IngestMap, params: IngestParams) -> IngestResult:
    where = f"ingest.map[{pattern!r}]"
    refs = {target: _FIELD_RE.match(ref) for target, ref in spec.columns.items()}
    topics = sorted({m["topic"] for m in refs.values()})
    try:
        data = read_log(path, topics)
    except UnknownTopicError as exc:
        raise DatasetError(f"{path}: {where}.columns: {exc.detail}") from None
    period_ns = int(round(spec.ts * 1e9))
    series: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for target, m in refs.items():
        topic, fld, index = m["topic"], m["field"], m["index"]
        td = data.topics[topic]
        if td.decoder == "raw":
            why = "; ".join(p for p in data.problems if topic in p) or "unknown encoding"
            raise DatasetError(f"{path}: {where}.columns.{target}: topic {topic} cannot be decoded: {why}")
        frame = td.frame
        if fld not in frame.columns:
            fields = [c for c in frame.columns if c not in ("log_time_ns", "publish_time_ns", "sequence")]
            raise DatasetError(f"{path}: {where}.columns.{target}: {topic} has no field {fld!r} (fields: {fields})")
        col = frame[fld]
        ref = spec.columns[target]
        if index is not None:
            if not isinstance(col.dtype, (pl.List, pl.Array)):
                raise DatasetError(f"{path}: {where}.columns.{target}: {ref}: {fld} is {col.dtype}, not an array")
            col = col.list.get(int(index), null_on_oob=True)
        if not (col.dtype.is_numeric() or col.dtype == pl.Boolean):
            raise DatasetError(f"{path}: {where}.columns.{target}: {ref}: expected a numeric field, got {col.dtype}")
        values = col.cast(pl.Float64)
        bad = (~values.is_finite()).fill_null(True)
        if bad.any():
            i = int(bad.arg_true()[0])
            raise DatasetError(f"{path}: {where}.columns.{target}: {ref}: {int(bad.sum())} NaN/inf/missing value(s), "
                               f"the first at log time {frame['log_time_ns'][i]} ns: measured values must be finite")
        times = frame["log_time_ns"].cast(pl.Int64).to_numpy()
        v = values.to_numpy()
        keep = np.concatenate([[True], np.diff(times) > 0]) if len(times) else np.zeros(0, dtype=bool)
        if len(times) and not keep.all():  # equal log times: the first message counts
            times, v = times[keep], v[keep]
        if len(times) == 0:
            raise DatasetError(f"{path}: empty experiment: {where}.columns.{target}: {topic} has no messages")
        series[target] = (times, v)
    t0 = max(t[0] for t, _ in series.values())
    t1 = min(t[-1] for t, _ in series.values())
    if t1 < t0:
        raise DatasetError(f"{path}: {where}: the mapped topics do not overlap in time ({topics})")
    n_grid = (t1 - t0) // period_ns + 1
    grid = t0 + np.arange(n_grid, dtype=np.int64) * period_ns
    near = np.ones(n_grid, dtype=bool)
    valid = np.ones(n_grid, dtype=bool)
    out: dict[str, np.ndarray] = {}
    for target, (times, v) in series.items():
        r = resample(times, v, grid, period_ns, params.max_interp_samples,
                     "hold" if target in spec.inputs else "linear")
        out[target], near, valid = r.values, near & r.near, valid & r.valid
    start_run = valid & ~np.concatenate([[False], valid[:-1]])
    run = np.cumsum(start_run) - 1
    missing = ~near
    gaps = int(np.count_nonzero(missing & ~np.concatenate([[False], missing[:-1]])))
    k = np.arange(n_grid, dtype=np.int64)[valid]
    n = len(k)
    if n == 0:
        raise DatasetError(f"{path}: empty experiment: {where}: no grid point has data")
    table = pl.DataFrame({
        "log": pl.Series("log", [log] * n, dtype=pl.Utf8),
        "source": pl.Series("source", ["external"] * n, dtype=pl.Utf8),
        "experiment": pl.Series("experiment", [spec.experiment] * n, dtype=pl.Utf8),
        "segment": pl.Series("segment", np.zeros(n, dtype=np.int32), dtype=pl.Int32),
        "run": pl.Series("run", run[valid].astype(np.int32), dtype=pl.Int32),
        "k": pl.Series("k", k, dtype=pl.Int64),
        "t": pl.Series("t", k * spec.ts, dtype=pl.Float64),
        **{c: pl.Series(c, out[c][valid], dtype=pl.Float64) for c in spec.columns},
        "quality": pl.Series("quality", np.where(near[valid], "ok", "interpolated"), dtype=pl.Utf8),
    })
    metrics = {"samples": n, "gaps": gaps, "interpolated": int(np.count_nonzero(valid & ~near)),
               "dropped": int(np.count_nonzero(~valid)), "logged": sum(data.topics[t].frame.height for t in topics),
               "duplicates": 0, "unusable": 0, "runs": int(run[valid].max()) + 1, "segments": 1}
    units = {"k": "sample", "t": "s", **spec.units}
    outputs = tuple(c for c in spec.columns if c not in spec.inputs)
    return IngestResult(path, log, "external", spec.experiment, float(spec.ts), table, metrics, units,
                        tuple(spec.inputs), outputs, file_sha256(path), params)

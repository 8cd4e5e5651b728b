"""``rigtwin logs import``: time series from CSV or MATLAB files -> MCAP with rigtwin's conventions.

:func:`import_table` reads a table with a time column (seconds by default) and numeric value
columns, and writes one fixed-layout topic (``ros2msg`` + ``cdr``, all float64, docs/formats.md)
whose fields are the columns, plus an ``import`` metadata record (source file, format, sha256,
the original column names) and the source file as an attachment when it is small.

- CSV: a header row with distinct names (a repeated name is an error naming both columns);
  every column but the time column must be numeric (a non-numeric cell is an error naming its
  column, row and text, unless the column is excluded with ``columns``).
- MAT (v5/v7, ``scipy.io.loadmat``; v7.3/HDF5 files are refused with a clear message, a file
  that is no MAT file at all with what its first bytes are): 1-D numeric arrays of the time
  vector's length become fields; an N x M array becomes fields ``name_0 .. name_{M-1}``. Other
  variables are ignored and listed in ``skipped``.

Missing cells (empty CSV cells, NaN values) are an error naming the column and row unless
``missing`` says otherwise: ``"drop"`` drops every row with a missing cell (time included;
:attr:`ImportResult.dropped` counts them), ``"keep-nan"`` keeps NaN values (a missing time is
still an error). Column names are made valid ROS 2 field names (lower case, ``[a-z0-9_]``); two
columns that would become the same field are an error naming both; the mapping is kept in the
metadata. Time must be finite, strictly increasing and fit int64 nanoseconds:
``log_time_ns = round(t * scale) + start_ns``. A table without rows is an error. Every check runs
before the output is opened: a refused import writes nothing.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from pipeline.errors import LogError, SchemaError
from pipeline.logs.conventions import fixed_stream
from pipeline.logs.writer import LogWriter

__all__ = ["ImportResult", "import_table", "ros2_field_name", "MISSING"]

_TIME_SCALE = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0}
ATTACH_LIMIT = 4 * 1024 * 1024
MISSING = ("error", "drop", "keep-nan")
_INT64_LIMIT = 2.0**63  # log times are int64 nanoseconds here (uint64 in the file)


@dataclass(frozen=True)
class ImportResult:
    path: Path
    topic: str
    rows: int
    fields: dict[str, str]  # field name in the log -> original column name
    skipped: list[str] = field(default_factory=list)
    dropped: int = 0  # rows dropped for a missing cell (``missing="drop"``)


@dataclass
class _Table:
    """What a reader found: the time vector, the value columns (float64, NaN where missing) and
    per column a mask of the cells that were empty (CSV) rather than NaN."""

    t: np.ndarray
    values: dict[str, np.ndarray]
    skipped: list[str] = field(default_factory=list)
    empty: dict[str, np.ndarray] = field(default_factory=dict)


def ros2_field_name(name: str) -> str:
    """A valid ROS 2 field name for ``name``: ``Psi [deg]`` -> ``psi_deg``."""
    out = re.sub(r"[^a-z0-9]+", "_", name.strip().lower()).strip("_")
    out = re.sub(r"_+", "_", out)
    if not out or not out[0].isalpha():
        out = f"c_{out}" if out else "c"
    return out


def _csv_header(src: Path) -> list[str]:
    try:
        with open(src, newline="", encoding="utf-8", errors="replace") as fh:
            return next(csv.reader(fh), [])
    except OSError as exc:
        raise LogError(src, f"cannot read: {exc.strerror or exc}") from None


def _read_csv(src: Path, time_column: str, columns: list[str] | None) -> _Table:
    import polars as pl

    header = _csv_header(src)
    if not header:
        raise LogError(src, "empty file: expected a CSV header row and at least one data row")
    seen: dict[str, int] = {}
    for i, name in enumerate(header):
        if name in seen:
            raise LogError(src, f"columns {seen[name] + 1} and {i + 1} are both named {name!r}: expected distinct column names")
        seen[name] = i
    try:  # every cell as text: numbers are parsed below, so an empty cell or NaN is seen as such
        frame = pl.read_csv(src, infer_schema=False)
    except Exception as exc:  # noqa: BLE001 - polars raises several kinds for a bad CSV
        raise LogError(src, f"cannot read as CSV: {exc}") from None
    if time_column not in frame.columns:
        raise LogError(src, f"time column {time_column!r} not found; columns: {frame.columns}")
    wanted = columns or [c for c in frame.columns if c != time_column]
    missing = [c for c in wanted if c not in frame.columns]
    if missing:
        raise LogError(src, f"column {missing[0]!r} not found; columns: {frame.columns}")
    if frame.height == 0:
        raise LogError(src, f"the table has no rows: expected at least one data row after the header {header}")
    table = _Table(np.empty(0), {})
    for name in dict.fromkeys([time_column, *wanted]):
        text = frame[name].str.strip_chars()
        empty = (text.is_null() | (text == "")).to_numpy()
        numbers = text.cast(pl.Float64, strict=False)
        bad = np.flatnonzero(numbers.is_null().to_numpy() & ~empty)
        if bad.size:
            i = int(bad[0])
            raise LogError(src, f"column {name!r}: expected numbers, got {frame[name][i]!r} in row {i}")
        table.values[name] = numbers.fill_null(float("nan")).to_numpy()
        table.empty[name] = empty
    table.t = table.values.pop(time_column)
    return table


_MAT_V5 = "a MAT v5/v7 header (text 'MATLAB 5.0 MAT-file', bytes 126-127 'IM' or 'MI')"


def _not_mat(src: Path) -> LogError | None:
    """The error for a file without a MAT v5/v7 header (None when it has one)."""
    with open(src, "rb") as fh:
        head = fh.read(128)
    if len(head) == 128 and head[126:128] in (b"IM", b"MI"):
        return None
    got = f"{head[:16]!r}" if head else "an empty file"
    return LogError(src, f"not a MATLAB MAT file: expected {_MAT_V5}, got {got}")


def _read_mat(src: Path, time_column: str, columns: list[str] | None) -> _Table:
    import scipy.io

    try:
        data = scipy.io.loadmat(src, squeeze_me=True)
    except NotImplementedError:
        raise LogError(src, "MATLAB v7.3 (HDF5) files are not supported; save with -v7") from None
    except Exception as exc:  # noqa: BLE001 - scipy raises ValueError/TypeError for non-MAT files
        raise _not_mat(src) or LogError(src, f"cannot read as a MATLAB file: {exc}") from None
    variables = {k: v for k, v in data.items() if not k.startswith("__")}
    if time_column not in variables:
        raise LogError(src, f"time variable {time_column!r} not found; variables: {sorted(variables)}")
    t = np.asarray(variables.pop(time_column), dtype=float).ravel()
    if t.size == 0:
        raise LogError(src, f"time variable {time_column!r}: the table has no rows (expected at least one sample)")
    table = _Table(t, {})
    origin: dict[str, str] = {}

    def add(key: str, what: str, column: np.ndarray) -> None:
        if key in table.values:
            raise LogError(src, f"{origin[key]} and {what} both become column {key!r}: expected distinct names")
        origin[key] = what
        table.values[key] = column.astype(float)

    for name in columns or sorted(variables):
        if name not in variables:
            raise LogError(src, f"variable {name!r} not found; variables: {sorted(variables)}")
        arr = np.asarray(variables[name])
        if arr.dtype.kind not in "biuf":
            table.skipped.append(name)
        elif arr.ndim == 1 and len(arr) == len(t):
            add(name, f"variable {name!r}", arr)
        elif arr.ndim == 2 and len(t) in arr.shape:
            arr = arr if arr.shape[0] == len(t) else arr.T
            for j in range(arr.shape[1]):
                add(f"{name}_{j}", f"column {j} of variable {name!r}", arr[:, j])
        else:
            table.skipped.append(name)
    return table


def _missing_cells(src: Path, table: _Table, time_column: str, missing: str) -> int:
    """Apply the ``missing`` policy to ``table`` in place; returns the rows dropped."""
    def what(name: str, i: int) -> str:
        return "empty" if table.empty.get(name, np.zeros(0, bool))[i:i + 1].any() else "NaN"

    t_bad = np.isnan(table.t)
    if missing == "drop":
        rows = t_bad.copy()
        for col in table.values.values():
            rows |= np.isnan(col)
        if rows.any():
            keep = ~rows
            table.t = table.t[keep]
            table.values = {k: v[keep] for k, v in table.values.items()}
            if table.t.size == 0:
                raise LogError(src, f"the table has no rows left after dropping {int(rows.sum())} rows with missing cells")
        return int(rows.sum())
    if t_bad.any():
        i = int(np.argmax(t_bad))
        raise LogError(src, f"time column {time_column!r}: row {i} is {what(time_column, i)}, expected a finite number"
                            " (--missing drop drops such rows)")
    if missing == "error":
        for name, col in table.values.items():
            bad = np.isnan(col)
            if bad.any():
                i = int(np.argmax(bad))
                raise LogError(src, f"column {name!r}: row {i} is {what(name, i)}, expected a number "
                                    "(--missing drop or keep-nan to accept missing cells)")
    return 0


def _log_times(src: Path, t: np.ndarray, time_column: str, time_unit: str, start_ns: int) -> np.ndarray:
    """int64 log times of ``t``; a time that is infinite, not increasing or beyond int64 ns is an error."""
    if not np.all(np.isfinite(t)):
        i = int(np.argmin(np.isfinite(t)))
        raise LogError(src, f"time column {time_column!r}: row {i} is {float(t[i])!r}, expected a finite number")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise LogError(src, f"time column {time_column!r}: expected strictly increasing times, row {i} has {float(t[i])!r} after {float(t[i - 1])!r}")
    ns = t * _TIME_SCALE[time_unit] + float(start_ns)
    over = np.flatnonzero(np.abs(ns) >= _INT64_LIMIT)
    if over.size:
        i = int(over[0])
        limit = (_INT64_LIMIT - float(start_ns)) / _TIME_SCALE[time_unit]
        raise LogError(src, f"time column {time_column!r}: row {i} is {float(t[i])!r} {time_unit}, which overflows "
                            f"int64 nanoseconds: expected times below {limit:.6g} {time_unit}")
    log_times = np.round(t * _TIME_SCALE[time_unit]).astype(np.int64) + int(start_ns)
    if log_times[0] < 0:
        raise LogError(src, f"time column {time_column!r}: negative times need start_ns >= {-int(log_times[0])}")
    return log_times


def _field_names(src: Path, values: dict[str, np.ndarray]) -> dict[str, str]:
    names: dict[str, str] = {}
    for original in values:
        name = ros2_field_name(original)
        if name in names:
            raise LogError(src, f"columns {names[name]!r} and {original!r} both become field {name!r}: expected "
                                "names that stay distinct as ROS 2 field names (rename one, or pick one with --column)")
        names[name] = original
    return names


def import_table(src: str | os.PathLike[str], out: str | os.PathLike[str], fmt: Literal["csv", "mat"], *,
                 time_column: str = "t", time_unit: str = "s", topic: str = "/import/data",
                 schema_name: str = "rigtwin_msgs/msg/Imported", columns: list[str] | None = None,
                 units: dict[str, str] | None = None, start_ns: int = 0, missing: str = "error") -> ImportResult:
    """Convert ``src`` to an MCAP log at ``out`` (see the module docstring)."""
    src = Path(src)
    if not src.is_file():
        raise LogError(src, "no such file")
    if time_unit not in _TIME_SCALE:
        raise SchemaError(f"time unit: expected one of {list(_TIME_SCALE)}, got {time_unit!r}")
    reader = {"csv": _read_csv, "mat": _read_mat}.get(fmt)
    if reader is None:
        raise SchemaError(f"format: expected csv or mat, got {fmt!r}")
    if missing not in MISSING:
        raise SchemaError(f"missing: expected one of {list(MISSING)}, got {missing!r}")
    table = reader(src, time_column, columns)
    if len(table.t) == 0:
        raise LogError(src, "the table has no rows")
    if not table.values:
        raise LogError(src, "no numeric value columns besides the time column")
    dropped = _missing_cells(src, table, time_column, missing)
    t, values, skipped = table.t, table.values, table.skipped
    log_times = _log_times(src, t, time_column, time_unit, start_ns)
    names = _field_names(src, values)
    units = units or {}
    unknown = [u for u in units if u not in values]
    if unknown:
        raise SchemaError(f"unit for {unknown[0]!r}: no such column; columns: {list(values)}")
    layout = fixed_stream(schema_name, [(name, "float64", units.get(orig, "")) for name, orig in names.items()])
    raw = src.read_bytes()
    with LogWriter(out) as w:
        cid = w.add_fixed_stream(topic, layout)
        w.add_metadata("import", {"source": str(src), "format": fmt, "sha256": hashlib.sha256(raw).hexdigest(),
                                  "time_column": time_column, "time_unit": time_unit,
                                  "original_names": json.dumps(names), "skipped": json.dumps(skipped),
                                  "missing": missing, "dropped_rows": str(dropped)})
        if len(raw) <= ATTACH_LIMIT:
            w.add_attachment(src.name, raw, "text/csv" if fmt == "csv" else "application/x-matlab-data")
        w.write_fixed(cid, layout, log_times.astype(np.uint64), {n: values[o] for n, o in names.items()})
    return ImportResult(Path(out), topic, len(t), names, skipped, dropped)

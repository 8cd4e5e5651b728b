"""A dataset: a polars table on one Ts grid plus the metadata that must survive every transform.

:class:`Dataset` wraps a :class:`polars.DataFrame` (one row per sample; the ingest schema is in
docs/datasets.md) and carries

* ``ts`` — the sampling time in s (every row is on the grid ``t = k * ts``);
* ``units`` — column -> unit (``rad``, ``rad/s``, ``MU``, ``s``); columns without a unit are absent;
* ``inputs`` / ``outputs`` — the columns that are the system's inputs and measured outputs;
* ``provenance`` — the source logs with their sha256, the parameters of every step, the steps;
* ``normalisation`` — the statistics the numeric columns were normalised with, or None.

Every method returns a new Dataset with that metadata kept (and a step appended to the
provenance): :meth:`slice`, :meth:`filter`, :meth:`select`, :meth:`normalise`,
:meth:`denormalise`, :meth:`concat`; :meth:`windows` returns a :class:`Windows` result (numpy
arrays plus the same metadata). :meth:`to_parquet` writes atomically (temporary file + rename)
with the metadata as JSON under the parquet key-value key ``rigtwin.dataset``;
:meth:`read_parquet` reads it back.

*Same inputs, same bytes*: the metadata holds nothing of the run itself (no wall-clock time, host
or user), and a source log's path is recorded relative to the working directory when the log lies
below it (:func:`source_path`), so the same logs, parameters and code give byte-identical parquet
files wherever the checkout lies. A source is identified by its file's sha256: two recordings
whose bytes differ (a rig log carries host-clock log times) are different sources, even if their
samples agree.

*Pieces*: consecutive rows with the same ``log``, ``segment``, ``run`` (and ``block``, after a
split) and consecutive ``k`` are one contiguous piece of signal; windows never leave a piece, so
they never cross a run boundary, a dropped gap, a guard band or a split.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from pipeline import __version__
from pipeline.datasets.errors import DatasetError
from pipeline.signals import Normalisation, SignalError

__all__ = ["SourceLog", "Provenance", "Dataset", "Windows", "PIECE_KEYS", "METADATA_KEY", "file_sha256", "infer_ts",
           "jsonable", "source_path"]

#: The parquet key-value metadata key that holds a dataset's metadata (JSON).
METADATA_KEY = "rigtwin.dataset"
FORMAT_VERSION = 1
#: Columns whose change starts a new piece (those present are used), plus a jump in ``k``.
PIECE_KEYS = ("log", "segment", "run", "block")


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON types (dataclasses -> dicts, tuples -> lists, Paths -> str)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        return value.item()
    return value


@dataclass(frozen=True)
class SourceLog:
    """One log a dataset was made from: its name (the ``log`` column), path (:func:`source_path`)
    and the sha256 of the file's bytes."""

    name: str
    path: str = ""
    sha256: str = ""


@dataclass(frozen=True)
class Provenance:
    """Where a dataset comes from: source logs, the parameters of each step, the steps taken."""

    sources: tuple[SourceLog, ...] = ()
    params: Mapping[str, Any] = field(default_factory=dict)  # step name -> its parameters (JSON)
    steps: tuple[str, ...] = ()
    code: Mapping[str, str] = field(default_factory=lambda: {"rigtwin": __version__})

    def with_step(self, step: str, params: Any = None, name: str | None = None) -> Provenance:
        """This provenance plus ``step`` (and its parameters under ``name``, default the step)."""
        new = dict(self.params)
        if params is not None:
            new[name or step] = jsonable(params)
        return dataclasses.replace(self, params=new, steps=(*self.steps, step))

    @staticmethod
    def merge(parts: Sequence[Provenance], step: str) -> Provenance:
        """The provenance of a concatenation: sources united (same name must mean same file),
        parameters united (a step's parameters must agree), ``step`` appended."""
        sources: dict[str, SourceLog] = {}
        params: dict[str, Any] = {}
        code: dict[str, str] = {}
        for p in parts:
            for s in p.sources:
                old = sources.setdefault(s.name, s)
                if old.sha256 and s.sha256 and old.sha256 != s.sha256:
                    raise DatasetError(f"log {s.name!r}: two different files ({old.path} sha256 {old.sha256[:12]}..., "
                                       f"{s.path} sha256 {s.sha256[:12]}...) share the name")
            for k, v in p.params.items():
                if k in params and params[k] != v:
                    raise DatasetError(f"provenance: step {k!r} ran with different parameters in the parts: "
                                       f"{params[k]!r} vs {v!r}")
                params[k] = v
            code.update(p.code)
        common = parts[0].steps if parts else ()
        for p in parts[1:]:
            n = 0
            while n < min(len(common), len(p.steps)) and common[n] == p.steps[n]:
                n += 1
            common = common[:n]
        return Provenance(tuple(sources.values()), params, (*common, step), code)

    def to_dict(self) -> dict[str, Any]:
        return jsonable(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Provenance:
        return cls(
            sources=tuple(SourceLog(**s) for s in data.get("sources", ())),
            params=dict(data.get("params", {})),
            steps=tuple(data.get("steps", ())),
            code=dict(data.get("code", {})),
        )


@dataclass(frozen=True, eq=False)
class Windows:
    """``n``-step windows of a dataset: ``data[i, j, c]`` is column ``columns[c]`` at step ``j``
    of window ``i`` (shape ``(windows, n, columns)``, float64); ``start[i]`` is the row of the
    dataset's frame where window ``i`` begins. The dataset's metadata comes along."""

    data: np.ndarray
    columns: tuple[str, ...]
    ts: float
    start: np.ndarray
    units: Mapping[str, str]
    provenance: Provenance
    normalisation: Normalisation | None

    @property
    def n(self) -> int:
        return int(self.data.shape[1])

    def column(self, name: str) -> np.ndarray:
        """One column of every window: shape ``(windows, n)``."""
        if name not in self.columns:
            raise DatasetError(f"windows: no column {name!r}; columns: {list(self.columns)}")
        return self.data[:, :, self.columns.index(name)]

    def __len__(self) -> int:
        return int(self.data.shape[0])

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        return self.data if dtype is None else self.data.astype(dtype)


@dataclass(frozen=True, eq=False)
class Dataset:
    """A table on one Ts grid with its metadata — see the module docstring."""

    frame: pl.DataFrame
    ts: float
    units: Mapping[str, str] = field(default_factory=dict)
    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    provenance: Provenance = field(default_factory=Provenance)
    normalisation: Normalisation | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.frame, pl.DataFrame):
            raise DatasetError(f"dataset: expected a polars DataFrame, got {type(self.frame).__name__}")
        if not (isinstance(self.ts, (int, float)) and math.isfinite(self.ts) and self.ts > 0):
            raise DatasetError(f"dataset: ts: expected a sampling time > 0 s, got {self.ts!r}")
        object.__setattr__(self, "ts", float(self.ts))
        cols = set(self.frame.columns)
        for what, names in (("units", list(self.units)), ("inputs", self.inputs), ("outputs", self.outputs)):
            missing = [c for c in names if c not in cols]
            if missing:
                raise DatasetError(f"dataset: {what} name column {missing[0]!r}, which the table lacks; "
                                   f"columns: {self.frame.columns}")
        if self.normalisation is not None:
            missing = [c for c in self.normalisation.columns if c not in cols]
            if missing:
                raise DatasetError(f"dataset: the normalisation names column {missing[0]!r}, which the table lacks")
        object.__setattr__(self, "units", dict(self.units))
        object.__setattr__(self, "inputs", tuple(self.inputs))
        object.__setattr__(self, "outputs", tuple(self.outputs))

    # --- construction --------------------------------------------------------------------
    @classmethod
    def from_frame(cls, frame: pl.DataFrame, ts: float | None = None, *, units: Mapping[str, str] | None = None,
                   inputs: Sequence[str] = (), outputs: Sequence[str] = (),
                   provenance: Provenance | None = None) -> Dataset:
        """A dataset from a bare table; ``ts`` defaults to ``t / k`` of its rows (which must agree)."""
        if ts is None:
            ts = infer_ts(frame)
        return cls(frame, ts, dict(units or {}), tuple(inputs), tuple(outputs), provenance or Provenance())

    @classmethod
    def concat(cls, datasets: Sequence[Dataset], step: str = "concat") -> Dataset:
        """The rows of ``datasets`` one after the other (same ts, columns, roles, normalisation)."""
        if not datasets:
            raise DatasetError("concat: expected at least one dataset, got none")
        first = datasets[0]
        for d in datasets[1:]:
            if abs(d.ts - first.ts) > 1e-9 * first.ts:
                raise DatasetError(f"concat: ts differs: {first.ts} s vs {d.ts} s")
            if d.frame.columns != first.frame.columns:
                raise DatasetError(f"concat: columns differ: {first.frame.columns} vs {d.frame.columns}")
            if (d.inputs, d.outputs) != (first.inputs, first.outputs):
                raise DatasetError(f"concat: inputs/outputs differ: {first.inputs}/{first.outputs} vs {d.inputs}/{d.outputs}")
            if (d.normalisation is None) != (first.normalisation is None) or (
                    d.normalisation is not None and d.normalisation.to_dict() != first.normalisation.to_dict()):
                raise DatasetError("concat: the datasets are normalised differently")
        units: dict[str, str] = {}
        for d in datasets:
            for k, v in d.units.items():
                if units.setdefault(k, v) != v:
                    raise DatasetError(f"concat: column {k!r} has unit {units[k]!r} in one part and {v!r} in another")
        try:
            frame = pl.concat([d.frame for d in datasets], how="vertical")
        except (pl.exceptions.SchemaError, pl.exceptions.ShapeError) as exc:
            raise DatasetError(f"concat: the tables do not stack: {exc}") from None
        return cls(frame, first.ts, units, first.inputs, first.outputs,
                   Provenance.merge([d.provenance for d in datasets], step), first.normalisation)

    def derive(self, frame: pl.DataFrame, step: str, params: Any = None, name: str | None = None) -> Dataset:
        """A dataset over ``frame`` (made from this one's) with this one's metadata and ``step`` recorded
        (with ``params`` under ``name``, default the step). Metadata of columns ``frame`` lacks is dropped."""
        cols = set(frame.columns)
        norm = self.normalisation
        if norm is not None and not all(c in cols for c in norm.columns):
            kept = [c for c in norm.columns if c in cols]
            norm = Normalisation({c: norm.mean[c] for c in kept}, {c: norm.std[c] for c in kept}) if kept else None
        return Dataset(frame, self.ts, {k: v for k, v in self.units.items() if k in cols},
                       tuple(c for c in self.inputs if c in cols), tuple(c for c in self.outputs if c in cols),
                       self.provenance.with_step(step, params, name), norm)

    # --- views ---------------------------------------------------------------------------
    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(self.frame.columns)

    def __len__(self) -> int:
        return self.frame.height

    def __repr__(self) -> str:
        return (f"Dataset({self.frame.height} rows x {self.frame.width} columns, ts={self.ts:g} s, "
                f"logs={[s.name for s in self.provenance.sources]}, normalised={self.normalisation is not None})")

    def slice(self, offset: int, length: int | None = None) -> Dataset:
        """Rows ``offset .. offset + length`` (polars semantics)."""
        return self.derive(self.frame.slice(offset, length), f"slice({offset}, {length})")

    def filter(self, *predicates: pl.Expr | Any, **constraints: Any) -> Dataset:
        """Rows matching polars ``predicates`` / ``column=value`` constraints."""
        what = ", ".join([*(str(p) for p in predicates), *(f"{k}={v!r}" for k, v in constraints.items())])
        return self.derive(self.frame.filter(*predicates, **constraints), f"filter({what[:200]})")

    def select(self, columns: Iterable[str]) -> Dataset:
        """Only ``columns`` (in that order)."""
        columns = list(columns)
        missing = [c for c in columns if c not in self.frame.columns]
        if missing:
            raise DatasetError(f"select: no column {missing[0]!r}; columns: {self.frame.columns}")
        return self.derive(self.frame.select(columns), f"select({', '.join(columns)})")

    def piece_ids(self) -> np.ndarray:
        """The contiguous piece (module docstring) of each row: int64, increasing from 0."""
        n = self.frame.height
        if n == 0:
            return np.zeros(0, dtype=np.int64)
        new = np.zeros(n, dtype=bool)
        new[0] = True
        for key in PIECE_KEYS:
            if key in self.frame.columns:
                col = self.frame[key]
                new[1:] |= (col[1:] != col[:-1]).fill_null(True).to_numpy()
        if "k" in self.frame.columns:
            k = self.frame["k"].cast(pl.Int64).to_numpy()
            new[1:] |= np.diff(k) != 1
        return np.cumsum(new) - 1

    def piece_bounds(self) -> list[tuple[int, int]]:
        """``(start, stop)`` row range of each contiguous piece, in order."""
        ids = self.piece_ids()
        if len(ids) == 0:
            return []
        bounds = np.flatnonzero(np.diff(ids)) + 1
        starts = np.concatenate([[0], bounds])
        stops = np.concatenate([bounds, [len(ids)]])
        return [(int(a), int(b)) for a, b in zip(starts, stops)]

    def pieces(self) -> list[Dataset]:
        """The contiguous pieces, one dataset each (e.g. to run a filter over each run)."""
        return [self.derive(self.frame.slice(a, b - a), f"piece({a}, {b - a})") for a, b in self.piece_bounds()]

    def windows(self, n: int, columns: Sequence[str] | None = None, stride: int = 1) -> Windows:
        """Every ``n``-step window (start every ``stride`` rows) inside one piece — never across a
        run boundary, a dropped gap, a guard band or a split. ``columns`` default: inputs + outputs."""
        if n < 1 or stride < 1:
            raise DatasetError(f"windows: expected n >= 1 and stride >= 1, got n={n}, stride={stride}")
        columns = tuple(columns) if columns is not None else (*self.inputs, *self.outputs)
        if not columns:
            raise DatasetError("windows: no columns named and the dataset declares no inputs/outputs")
        missing = [c for c in columns if c not in self.frame.columns]
        if missing:
            raise DatasetError(f"windows: no column {missing[0]!r}; columns: {self.frame.columns}")
        try:
            arr = self.frame.select([pl.col(c).cast(pl.Float64) for c in columns]).to_numpy()
        except pl.exceptions.InvalidOperationError as exc:
            raise DatasetError(f"windows: columns {list(columns)} are not all numeric: {exc}") from None
        ids = self.piece_ids()
        rows = len(ids)
        if rows < n:
            starts = np.zeros(0, dtype=np.int64)
        else:
            cand = np.arange(rows - n + 1, dtype=np.int64)
            cand = cand[ids[cand] == ids[cand + n - 1]]  # pieces are contiguous row ranges
            # the stride counts from each piece's start
            first = np.searchsorted(ids, ids[cand], side="left")
            starts = cand[(cand - first) % stride == 0]
        data = arr[starts[:, None] + np.arange(n)[None, :]] if len(starts) else np.zeros((0, n, len(columns)))
        return Windows(data, columns, self.ts, starts, {c: self.units[c] for c in columns if c in self.units},
                       self.provenance.with_step(f"windows({n}, stride={stride})"), self.normalisation)

    # --- normalisation -------------------------------------------------------------------
    def fit_normalisation(self, columns: Sequence[str] | None = None) -> Normalisation:
        """Mean/std of ``columns`` (default: inputs + outputs) over this dataset's rows."""
        if self.normalisation is not None:
            raise DatasetError("fit_normalisation: the dataset is already normalised; fit on raw data")
        columns = tuple(columns) if columns is not None else (*self.inputs, *self.outputs)
        try:
            return Normalisation.fit(self.frame, columns)
        except SignalError as exc:
            raise DatasetError(str(exc)) from None

    def normalise(self, stats: Normalisation) -> Dataset:
        """``(x - mean) / std`` on the columns of ``stats``; the stats are kept for :meth:`denormalise`."""
        if self.normalisation is not None:
            raise DatasetError("normalise: the dataset is already normalised (denormalise first)")
        try:
            frame = stats.apply(self.frame)
        except SignalError as exc:
            raise DatasetError(str(exc)) from None
        out = self.derive(frame, "normalise", stats.to_dict())
        return dataclasses.replace(out, normalisation=stats)

    def denormalise(self) -> Dataset:
        """Back to physical units."""
        if self.normalisation is None:
            raise DatasetError("denormalise: the dataset is not normalised")
        out = self.derive(self.normalisation.invert(self.frame), "denormalise")
        return dataclasses.replace(out, normalisation=None)

    # --- files ---------------------------------------------------------------------------
    def metadata(self) -> dict[str, Any]:
        """Everything but the rows, as JSON types (what :meth:`to_parquet` stores)."""
        return {
            "format": METADATA_KEY, "version": FORMAT_VERSION, "ts": self.ts, "units": dict(self.units),
            "inputs": list(self.inputs), "outputs": list(self.outputs), "provenance": self.provenance.to_dict(),
            "normalisation": None if self.normalisation is None else self.normalisation.to_dict(),
        }

    def to_parquet(self, path: str | os.PathLike[str]) -> Path:
        """Write the table with its metadata; atomic: a temporary file beside ``path``, then rename."""
        from pipeline.logs.export import write_parquet_atomic

        path = Path(path)
        meta = json.dumps(self.metadata(), sort_keys=True, allow_nan=False)
        write_parquet_atomic(self.frame, path, {METADATA_KEY: meta})
        return path

    @classmethod
    def read_parquet(cls, path: str | os.PathLike[str]) -> Dataset:
        """A dataset written by :meth:`to_parquet`."""
        path = Path(path)
        if not path.is_file():
            raise DatasetError(f"{path}: no such file")
        try:
            kv = pl.read_parquet_metadata(path)
            frame = pl.read_parquet(path)
        except (OSError, pl.exceptions.ComputeError) as exc:
            raise DatasetError(f"{path}: not a readable parquet file: {exc}") from None
        if METADATA_KEY not in kv:
            raise DatasetError(f"{path}: not a rigtwin dataset (no {METADATA_KEY!r} parquet metadata)")
        try:
            meta = json.loads(kv[METADATA_KEY])
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{path}: {METADATA_KEY}: not valid JSON: {exc}") from None
        if meta.get("version") != FORMAT_VERSION:
            raise DatasetError(f"{path}: {METADATA_KEY}.version: expected {FORMAT_VERSION}, got {meta.get('version')!r}")
        norm = meta.get("normalisation")
        return cls(frame, meta["ts"], meta.get("units", {}), tuple(meta.get("inputs", ())),
                   tuple(meta.get("outputs", ())), Provenance.from_dict(meta.get("provenance", {})),
                   None if norm is None else Normalisation.from_dict(norm))


def file_sha256(path: str | os.PathLike[str]) -> str:
    """The sha256 of a file (hex digest)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def source_path(path: str | os.PathLike[str]) -> str:
    """``path`` as a provenance records it (POSIX separators): relative to the working directory
    when the file lies below it — so that the record does not depend on where the checkout is —
    else as given (absolute paths stay absolute)."""
    p = Path(path)
    if p.is_absolute():
        for cwd in dict.fromkeys((Path.cwd(), Path.cwd().resolve())):
            for candidate in dict.fromkeys((p, p.resolve())):
                try:
                    return candidate.relative_to(cwd).as_posix()
                except ValueError:
                    continue
    return p.as_posix()


def infer_ts(frame: pl.DataFrame) -> float:
    """The sampling time of a table with ``t`` (s) and ``k`` columns: ``t / k``, which all rows must share."""
    if "t" not in frame.columns or "k" not in frame.columns:
        raise DatasetError(f"cannot infer ts: the table needs columns 't' and 'k'; columns: {frame.columns}")
    t = frame["t"].cast(pl.Float64).to_numpy()
    k = frame["k"].cast(pl.Float64).to_numpy()
    m = k > 0
    if not m.any():
        raise DatasetError("cannot infer ts: no row with k > 0")
    ratio = t[m] / k[m]
    ts = float(np.median(ratio))
    if not (ts > 0) or np.max(np.abs(ratio - ts)) > 1e-6 * ts:
        raise DatasetError(f"cannot infer ts: t / k is not constant (from {ratio.min():.9g} to {ratio.max():.9g} s)")
    return ts

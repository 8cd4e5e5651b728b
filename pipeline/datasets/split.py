"""Split ingested tables into train / val / test — by time blocks, logs or experiments, never by
shuffled samples (policy: docs/datasets.md).

:func:`split_tables` groups the rows by ``source`` (``generated``, ``rig``, ``external``) and,
per source:

1. cuts the data into *units*: with ``by: segment`` every contiguous piece (a run of one segment
   of one log) is cut into consecutive blocks of about ``block_s`` seconds (``round(length /
   block)`` blocks of equal length, at least one); with ``by: log`` a unit is a whole log, with
   ``by: experiment`` all logs of one experiment;
2. pins the units that ``explicit`` names (experiment names or log names, per split) to their
   split, then deals out the others in a seeded permutation, experiment by experiment
   (stratified: each experiment reaches every split when it has enough units): first one to
   each split that is still empty for that experiment, then each to the split furthest below
   its share of the experiment's samples (``ratios``);
3. with ``by: segment``, drops a guard band of ``guard_s`` seconds (``round(guard_s / ts)``
   samples: half at the end of the earlier block, half at the start of the later) wherever two
   neighbouring blocks of a piece went to different splits, so no sample of one split is within
   ``guard_s`` of a sample of another in the same run.

Each split is a :class:`~pipeline.datasets.dataset.Dataset` with the extra column ``block``
(Int32, the unit's number within its source); ``(log, segment, run, block)`` with consecutive
``k`` is a contiguous piece, and :meth:`Dataset.windows` never leaves one. Deterministic for a
seed. Too little data for the splits raises :class:`~pipeline.datasets.errors.DatasetError`.

:func:`write_splits` writes ``OUT/<source>/<split>.parquet`` (atomic) and ``OUT/manifest.json``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
import polars as pl

from pipeline.atomic import write_text
from pipeline.config import check_choices
from pipeline.datasets.dataset import (
    Dataset,
    Provenance,
    SourceLog,
    file_sha256,
    jsonable,
)
from pipeline.datasets.errors import DatasetError
from pipeline.datasets.ingest import RIG_UNITS
from pipeline.errors import ConfigError

__all__ = ["SOURCES", "SPLITS", "SplitParams", "split_sources", "split_tables", "write_splits"]

SPLITS = ("train", "val", "test")
#: The sources the pipeline splits (tables of other sources, ``external`` from ``ingest.map``, are not split).
SOURCES = ("generated", "rig")
_NEEDED = ("log", "source", "experiment", "k")


@dataclass(frozen=True)
class SplitParams:
    """The ``split`` section of params.yaml."""

    SECTION: ClassVar[str] = "split"

    ratios: tuple[float, float, float] = (0.7, 0.15, 0.15)  # train, val, test share of the samples
    seed: int = 0
    by: Literal["segment", "log", "experiment"] = "segment"
    block_s: float = 30.0  # by: segment — length of the blocks the runs are cut into
    guard_s: float = 1.0  # by: segment — samples dropped where neighbouring blocks change split
    explicit: dict[str, tuple[str, ...]] = field(default_factory=dict)  # split -> experiment/log names pinned to it

    def __post_init__(self) -> None:
        check_choices(self, "split")
        if not 0 <= self.seed <= 2**32 - 1:  # every section's seed range (NumPy refuses negative seeds)
            raise ConfigError(f"split.seed: expected an integer in [0, {2**32 - 1}], got {self.seed}")
        if len(self.ratios) != 3 or any(not (math.isfinite(r) and r >= 0) for r in self.ratios):
            raise ConfigError(f"split.ratios: expected three shares >= 0 (train, val, test), got {list(self.ratios)}")
        if abs(sum(self.ratios) - 1.0) > 1e-6:
            raise ConfigError(f"split.ratios: expected shares summing to 1, got {list(self.ratios)} (sum {sum(self.ratios):g})")
        if not (math.isfinite(self.block_s) and self.block_s > 0):
            raise ConfigError(f"split.block_s: expected > 0 s, got {self.block_s}")
        if not (math.isfinite(self.guard_s) and 0 <= self.guard_s < self.block_s):
            raise ConfigError(f"split.guard_s: expected 0 <= guard_s < block_s ({self.block_s:g} s), got {self.guard_s}")
        unknown = [k for k in self.explicit if k not in SPLITS]
        if unknown:
            raise ConfigError(f"split.explicit.{unknown[0]}: unknown split; expected some of {list(SPLITS)}")
        seen: dict[str, str] = {}
        for split, names in self.explicit.items():
            for name in names:
                if name in seen and seen[name] != split:
                    raise ConfigError(f"split.explicit: {name!r} is pinned to both {seen[name]} and {split}")
                seen[name] = split

    def pinned(self) -> dict[str, str]:
        """Experiment or log name -> the split ``explicit`` pins it to."""
        return {name: split for split, names in self.explicit.items() for name in names}


def split_tables(tables: Sequence[pl.DataFrame | Dataset], params: SplitParams | None = None
                 ) -> dict[str, dict[str, Dataset]]:
    """``{source: {split: Dataset}}`` from ingested (or reconstructed) tables — module docstring.

    A bare DataFrame gets its ts from ``t / k`` and the rig's units.
    """
    params = params or SplitParams()
    if not tables:
        raise DatasetError("split: no tables given")
    parts = [_as_dataset(t, i) for i, t in enumerate(tables)]
    by_source: dict[str, list[Dataset]] = {}
    for d in parts:
        for src in d.frame["source"].unique(maintain_order=True).to_list():
            by_source.setdefault(src, []).append(d.filter(source=src) if d.frame["source"].n_unique() > 1 else d)
    pinned = params.pinned()
    columns = ("experiment",) if params.by == "experiment" else ("experiment", "log")
    known = {v for d in parts for c in columns for v in d.frame[c].unique().to_list()}
    unknown = sorted(n for n in pinned if n not in known)
    if unknown:
        what = "experiment (split.by is experiment)" if params.by == "experiment" else "experiment or log"
        raise DatasetError(f"split.explicit: {unknown[0]!r} names no {what} of the tables (known: {sorted(known)})")
    out: dict[str, dict[str, Dataset]] = {}
    for src in sorted(by_source):
        out[src] = _split_source(src, by_source[src], params, pinned)
    return out


def _as_dataset(table: pl.DataFrame | Dataset, i: int) -> Dataset:
    if isinstance(table, Dataset):
        d = table
    elif isinstance(table, pl.DataFrame):
        cols = table.columns
        logs = table["log"].unique(maintain_order=True).to_list() if "log" in cols else []
        d = Dataset.from_frame(table, units={c: u for c, u in RIG_UNITS.items() if c in cols},
                               inputs=[c for c in ("u_m", "u_t") if c in cols],
                               outputs=[c for c in ("psi", "phi") if c in cols],
                               provenance=Provenance(sources=tuple(SourceLog(str(lg)) for lg in logs)))
    else:
        raise DatasetError(f"split: table {i}: expected a polars DataFrame or a Dataset, got {type(table).__name__}")
    missing = [c for c in _NEEDED if c not in d.frame.columns]
    if missing:
        raise DatasetError(f"split: table {i}: no column {missing[0]!r} (an ingested table has {list(_NEEDED)})")
    if d.frame.height == 0:
        raise DatasetError(f"split: table {i} ({[s.name for s in d.provenance.sources]}) has no rows")
    if d.normalisation is not None:
        raise DatasetError(f"split: table {i} is normalised; split raw tables and normalise with training statistics")
    return d


def _split_source(src: str, parts: list[Dataset], params: SplitParams, pinned: dict[str, str]) -> dict[str, Dataset]:
    logs = [lg for d in parts for lg in d.frame["log"].unique(maintain_order=True).to_list()]
    dup = sorted({lg for lg in logs if logs.count(lg) > 1})
    if dup:
        raise DatasetError(f"split: source {src}: log {dup[0]!r} comes in more than one table")
    whole = Dataset.concat(parts, step=f"concat({src})") if len(parts) > 1 else parts[0]
    order = [c for c in ("log", "segment", "k") if c in whole.frame.columns]
    frame = whole.frame.sort(order, maintain_order=True)
    if "block" in frame.columns:
        frame = frame.drop("block")
    ds = dataclasses.replace(whole, frame=frame)
    ts = ds.ts
    n = frame.height
    pieces = ds.piece_ids()

    # 1. units
    if params.by == "segment":
        block_len = max(1, int(round(params.block_s / ts)))
        bounds = np.flatnonzero(np.diff(pieces)) + 1
        starts, stops = np.concatenate([[0], bounds]), np.concatenate([bounds, [n]])
        unit = np.empty(n, dtype=np.int64)
        next_id = 0
        for a, b in zip(starts.tolist(), stops.tolist()):
            nb = max(1, int(round((b - a) / block_len)))
            edges = a + (np.arange(nb + 1, dtype=np.int64) * (b - a)) // nb  # nb <= b - a: no empty block
            for j in range(nb):
                unit[edges[j]:edges[j + 1]] = next_id + j
            next_id += nb
        kind = f"block(s) of about {params.block_s:g} s"
    else:
        key = frame["log" if params.by == "log" else "experiment"]
        names = sorted(key.unique().to_list())
        unit = key.replace_strict({v: i for i, v in enumerate(names)}, return_dtype=pl.Int64).to_numpy()
        kind = f"{params.by}(s)"
    n_units = int(unit.max()) + 1
    sizes = np.bincount(unit, minlength=n_units)
    logs_col = frame["log"].to_numpy()
    exps_col = frame["experiment"].to_numpy()
    first_row = np.unique(unit, return_index=True)[1]

    # 2. assignment: pinned units first (a log's name before its experiment's)
    assign = np.full(n_units, -1, dtype=np.int64)
    for u in range(n_units):
        r = first_row[u]
        names = (exps_col[r],) if params.by == "experiment" else (logs_col[r], exps_col[r])
        for name in names:
            if name in pinned:
                assign[u] = SPLITS.index(pinned[name])
                break
    ratios = np.array(params.ratios)
    wanted = [i for i in range(3) if ratios[i] > 0]
    rng = np.random.default_rng([params.seed, zlib.crc32(src.encode())])
    free = rng.permutation(np.flatnonzero(assign < 0))
    # stratified by experiment: each experiment's free units are dealt on their own, so that
    # every experiment reaches every split when it has enough units (the tuning search trains
    # on one experiment group and validates on the same group)
    strata = exps_col[first_row] if params.by != "experiment" else np.zeros(n_units, dtype=object)
    for stratum in sorted(set(strata[free].tolist())):
        mine = free[strata[free] == stratum]
        in_stratum = strata == stratum
        got = np.array([sizes[(assign == i) & in_stratum].sum() for i in range(3)], dtype=np.float64)
        targets = ratios * sizes[in_stratum].sum()
        empty = [i for i in wanted if got[i] == 0]
        for i, u in zip(empty, mine[:len(empty)]):
            assign[u] = i
            got[i] += sizes[u]
        for u in mine[len(empty):]:
            i = max(wanted, key=lambda j: (targets[j] - got[j], -j))
            assign[u] = i
            got[i] += sizes[u]
    empty = [i for i in wanted if not (assign == i).any()]
    if empty:
        raise DatasetError(
            f"split: source {src}: too little data for the ratios {list(params.ratios)}: {n} samples "
            f"({n * ts:.1f} s) make {n_units} {kind} ({len(free)} not pinned), but the splits "
            f"{[SPLITS[i] for i in empty]} need one each; lower split.block_s, add data or change split.by")
    split_of = assign[unit]

    # 3. guard bands where neighbouring blocks of a piece change split
    keep = np.ones(n, dtype=bool)
    if params.by == "segment" and params.guard_s > 0:
        g = int(round(params.guard_s / ts))
        g_left, g_right = g // 2, g - g // 2
        change = np.flatnonzero((np.diff(pieces) == 0) & (np.diff(split_of) != 0)) + 1  # first row of the later block
        for r in change.tolist():
            lo = r - 1
            left_start = int(np.searchsorted(unit, unit[lo], side="left"))
            right_stop = int(np.searchsorted(unit, unit[r], side="right"))
            keep[max(left_start, r - g_left):r] = False
            keep[r:min(right_stop, r + g_right)] = False

    # 4. one dataset per split
    full = frame.with_columns(pl.Series("block", unit, dtype=pl.Int32))
    out: dict[str, Dataset] = {}
    for i, name in enumerate(SPLITS):
        rows = full.filter(pl.Series((split_of == i) & keep))
        if ratios[i] > 0 and rows.height == 0:
            raise DatasetError(f"split: source {src}: split {name} is empty after the guard bands "
                               f"(split.guard_s = {params.guard_s:g} s); lower guard_s or block_s, or add data")
        split_ds = ds.derive(rows, f"split:{name}", params, name="split")
        present = set(rows["log"].unique().to_list())
        prov = dataclasses.replace(split_ds.provenance,
                                   sources=tuple(sl for sl in split_ds.provenance.sources if sl.name in present))
        out[name] = dataclasses.replace(split_ds, provenance=prov)
    return out


def split_sources(datasets: Sequence[Dataset], params: SplitParams, where: str = "split"
                  ) -> tuple[dict[str, dict[str, Dataset]], dict[str, str]]:
    """Split the tables of each of :data:`SOURCES` (others are left out); returns the splits and the
    sha256 of every source log (for the manifest). Both sources must be present."""
    datasets = [d for d in datasets if d.frame["source"][0] in SOURCES]
    missing = [s for s in SOURCES if not any(d.frame["source"][0] == s for d in datasets)]
    if missing:
        raise DatasetError(f"split: no {missing[0]!r} tables in {where}; expected both of {list(SOURCES)}")
    result = split_tables(datasets, params)
    hashes = {src.name: src.sha256 for d in datasets for src in d.provenance.sources}
    return {k: v for k, v in result.items() if k in SOURCES}, hashes


def write_splits(result: Mapping[str, Mapping[str, Dataset]], out_dir: str | os.PathLike[str],
                 source_hashes: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Write ``OUT/<source>/<split>.parquet`` and ``OUT/manifest.json``; returns the manifest.

    The manifest: ``splits.<source>.<split>`` = {path (relative to OUT), rows, seconds, ts,
    experiments, logs, sha256 (of the parquet file), sources (the logs and their sha256 from the
    dataset's provenance)}; ``source_logs`` = ``source_hashes`` (log -> sha256; default: the
    logs and hashes the datasets' provenance records); ``params`` = the split parameters.
    """
    out_dir = Path(out_dir)
    if source_hashes is None:
        source_hashes = {sl.name: sl.sha256 for splits in result.values() for ds in splits.values()
                         for sl in ds.provenance.sources}
    manifest: dict[str, Any] = {"version": 1, "splits": {}, "source_logs": dict(sorted(source_hashes.items())),
                                "params": None}
    for src in sorted(result):
        entry: dict[str, Any] = {}
        for name in SPLITS:
            if name not in result[src]:
                raise DatasetError(f"write_splits: source {src}: no {name} split")
            ds = result[src][name]
            rel = f"{src}/{name}.parquet"
            path = ds.to_parquet(out_dir / rel)
            frame = ds.frame
            entry[name] = {
                "path": rel, "rows": frame.height, "seconds": frame.height * ds.ts, "ts": ds.ts,
                "experiments": sorted(frame["experiment"].unique().to_list()) if "experiment" in frame.columns else [],
                "logs": sorted(frame["log"].unique().to_list()) if "log" in frame.columns else [],
                "sha256": file_sha256(path),
                "sources": {s.name: s.sha256 for s in ds.provenance.sources},
            }
            if manifest["params"] is None and "split" in ds.provenance.params:
                manifest["params"] = ds.provenance.params["split"]
        manifest["splits"][src] = entry
    text = json.dumps(jsonable(manifest), indent=2, sort_keys=True, allow_nan=False) + "\n"
    write_text(out_dir / "manifest.json", text)
    return manifest

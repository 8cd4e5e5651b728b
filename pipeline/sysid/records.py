"""Benchmark records to MCAP and back, with rigtwin's conventions (docs/formats.md, docs/benchmarks.md).

Contract
--------
:func:`write_record` writes one :class:`~pipeline.sysid.source.Record` as an MCAP file: one
fixed-layout stream ``/benchmark/io`` (``rigtwin_msgs/msg/BenchmarkIO``: the input and the output,
float64, in the loader's units, stated in the schema), ``log_time_ns = round(k * Ts * 1e9)``, and a
``benchmark`` metadata record: benchmark, record, role, ``ts``, ``n_init``, samples, the input's and
output's names and units, the reporting unit and scale, the loader and its version, the SHA-256 of
every source file, the citation and the licence. The write is reproducible (no host clock in the
file) and atomic; an existing file is refused unless ``force``.

:func:`read_record` reads such a file back into a :class:`Record` (bit-identical samples) and
refuses, naming the file and field, one that is not a benchmark record or whose samples are not
on the ``Ts`` grid the metadata states.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from pipeline.atomic import check_output
from pipeline.logs.conventions import fixed_stream
from pipeline.logs.reader import read_log
from pipeline.logs.writer import LogWriter
from pipeline.sysid.catalog import BENCHMARKS, LOADER_VERSION
from pipeline.sysid.source import BenchmarkData, BenchmarkDataError, Record

__all__ = ["TOPIC", "write_record", "read_record", "write_benchmark"]

TOPIC = "/benchmark/io"
_SCHEMA = "rigtwin_msgs/msg/BenchmarkIO"


def _layout(bench_name: str):
    b = BENCHMARKS[bench_name]
    return fixed_stream(_SCHEMA, [(b.input_name, "float64", b.input_unit), (b.output_name, "float64", b.output_unit)])


def write_record(record: Record, sha256: dict[str, str], path: str | os.PathLike, *, force: bool = False) -> Path:
    """``record`` as an MCAP file at ``path`` (see the module docstring); returns the path."""
    b = BENCHMARKS[record.benchmark]
    out = check_output(path, force=force)
    layout = _layout(b.name)
    meta = {
        "benchmark": b.name, "title": b.title, "record": record.name, "role": record.role,
        "loader_record": record.loader_name, "ts": repr(record.ts), "n_init": str(record.n_init),
        "samples": str(len(record.y)), "input": b.input_name, "input_unit": b.input_unit,
        "output": b.output_name, "output_unit": b.output_unit, "unit": b.unit, "scale": repr(b.scale),
        "loader": f"nonlinear_benchmarks.{b.loader} {LOADER_VERSION}", "source_sha256": json.dumps(sha256, sort_keys=True),
        "citation": b.citation, "licence": b.licence, "url": b.url,
    }
    times = np.round(np.arange(len(record.y)) * record.ts * 1e9).astype(np.uint64)
    if len(times) > 1 and not np.all(np.diff(times.astype(np.int64)) > 0):
        raise BenchmarkDataError(f"{out}: ts: expected a sampling time that gives increasing nanosecond stamps, "
                                 f"got {record.ts}")
    with LogWriter(out, reproducible=True) as w:
        cid = w.add_fixed_stream(TOPIC, layout)
        w.add_metadata("benchmark", meta)
        w.write_fixed(cid, layout, times, {b.input_name: record.u[:, 0], b.output_name: record.y[:, 0]})
    return out


def write_benchmark(data: BenchmarkData, folder: str | os.PathLike, *, force: bool = False) -> list[Path]:
    """Every record of ``data`` as ``folder/<record>.mcap``."""
    folder = Path(folder)
    return [write_record(r, data.sha256, folder / f"{r.name}.mcap", force=force)
            for r in (*data.train, *data.tests.values())]


def read_record(path: str | os.PathLike) -> Record:
    """The :class:`Record` stored in ``path`` by :func:`write_record`."""
    log = read_log(path)
    meta = dict(next((m for name, m in log.metadata if name == "benchmark"), {}))
    where = str(log.path)
    if not meta:
        raise BenchmarkDataError(f"{where}: metadata 'benchmark': expected a benchmark record, got none "
                                 f"(metadata: {[n for n, _ in log.metadata]})")
    name = meta.get("benchmark", "")
    if name not in BENCHMARKS:
        raise BenchmarkDataError(f"{where}: metadata benchmark: expected one of {sorted(BENCHMARKS)}, got {name!r}")
    b = BENCHMARKS[name]
    frame = log.frame(TOPIC)
    try:
        ts, n_init, samples = float(meta["ts"]), int(meta["n_init"]), int(meta["samples"])
    except (KeyError, ValueError) as exc:
        raise BenchmarkDataError(f"{where}: metadata benchmark: expected ts, n_init and samples, got {exc}") from None
    if frame.height != samples:
        raise BenchmarkDataError(f"{where}: {TOPIC}: expected {samples} messages (metadata samples), got {frame.height}")
    t = frame["log_time_ns"].to_numpy().astype(np.int64)
    want = np.round(np.arange(samples) * ts * 1e9).astype(np.int64)
    if not np.array_equal(t, want):
        k = int(np.argmax(t != want))
        raise BenchmarkDataError(f"{where}: {TOPIC}: message {k}: expected log time {want[k]} ns (k * ts), got {t[k]}")
    u = frame[b.input_name].to_numpy().astype(float).reshape(-1, 1)
    y = frame[b.output_name].to_numpy().astype(float).reshape(-1, 1)
    return Record(name, meta.get("record", ""), meta.get("role", ""), u, y, ts, n_init, meta.get("loader_record", ""))

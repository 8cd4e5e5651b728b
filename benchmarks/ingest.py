"""Benchmark: MCAP ingest of a fixed-layout channel (the fast path of docs/formats.md).

Writes N fixed-layout messages (7 float64 fields, zstd, 1 MiB chunks) with rigtwin's writer,
then times, in the same run and on the same file:

1. the mcap library's loop: ``for _ in make_reader(f).iter_messages(): ...`` (the baseline);
2. rigtwin's fast path: ``read_log(path)`` to a polars DataFrame (CRC checks included), with
   its default decompression threads and again with one thread;
3. plain decompression of every chunk (zstd, nothing else): the floor any reader pays.

Prints a table and, as the last line, one JSON object. Targets: fast path >= 40x the mcap loop
and <= 3x the plain decompression time. ``--quick`` uses 200,000 messages (< 1 minute).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import zstandard
from mcap.reader import make_reader

from pipeline.logs.container import default_threads, open_log
from pipeline.logs.conventions import fixed_stream
from pipeline.logs.reader import read_log
from pipeline.logs.writer import LogWriter

LAYOUT = fixed_stream(
    "rigtwin_msgs/msg/BenchSample", [(f"x{i}", "float64", "rad") for i in range(7)]
)


def write_file(path: Path, n: int, seed: int = 0) -> float:
    rng = np.random.default_rng(seed)
    cols = {name: rng.standard_normal(n) for name in LAYOUT.names}
    times = np.arange(n, dtype=np.uint64) * 1_000_000 + 1_700_000_000_000_000_000
    t0 = time.perf_counter()
    with LogWriter(path, provenance=False) as w:
        cid = w.add_fixed_stream("/bench/sample", LAYOUT)
        w.write_fixed(cid, LAYOUT, times, cols)
    return time.perf_counter() - t0


def time_mcap_loop(path: Path) -> tuple[float, int]:
    t0 = time.perf_counter()
    n = 0
    with open(path, "rb") as f:
        for _schema, _channel, message in make_reader(f).iter_messages():
            n += len(message.data) > 0
    return time.perf_counter() - t0, n


def time_fast(path: Path, threads: int | None = None) -> tuple[float, int]:
    t0 = time.perf_counter()
    frame = read_log(path, threads=threads).frame("/bench/sample")
    return time.perf_counter() - t0, frame.height


def time_fast_1thread(path: Path) -> tuple[float, int]:
    return time_fast(path, threads=1)


def time_decompress(path: Path) -> tuple[float, int]:
    with open_log(path) as log:
        chunks = [(bytes(c.data), c.uncompressed_size) for c in log.chunks]
    t0 = time.perf_counter()
    dctx = zstandard.ZstdDecompressor()
    total = 0
    for data, size in chunks:
        total += len(dctx.decompress(data, max_output_size=size))
    return time.perf_counter() - t0, total


def best(fn, path: Path, repeats: int) -> tuple[float, int]:
    runs = [fn(path) for _ in range(repeats)]
    return min(r[0] for r in runs), runs[0][1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="200,000 messages instead of 1,000,000")
    ap.add_argument("--messages", type=int, default=None)
    args = ap.parse_args()
    n = args.messages or (200_000 if args.quick else 1_000_000)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        t_write = write_file(path, n)
        size = path.stat().st_size
        t_loop, n_loop = time_mcap_loop(path)
        t_fast, n_fast = best(time_fast, path, 5)
        t_fast1, _ = best(time_fast_1thread, path, 5)
        t_dec, raw_bytes = best(time_decompress, path, 5)
    assert n_loop == n_fast == n, (n_loop, n_fast, n)
    rows = [
        ("write (rigtwin LogWriter)", t_write),
        ("mcap iter_messages loop (baseline)", t_loop),
        (f"rigtwin fast path -> polars ({default_threads()} threads)", t_fast),
        ("rigtwin fast path -> polars (1 thread)", t_fast1),
        ("plain zstd decompression of the chunks", t_dec),
    ]
    print(f"{n:,} messages, 7 float64 fields, zstd; file {size / 1e6:.1f} MB, {raw_bytes / 1e6:.1f} MB uncompressed")
    print(f"{'step':46s} {'seconds':>9s} {'M msg/s':>9s}")
    for name, t in rows:
        print(f"{name:46s} {t:9.3f} {n / t / 1e6:9.2f}")
    ratio_loop = t_loop / t_fast
    ratio_dec = t_fast / t_dec
    print(f"fast path is {ratio_loop:.1f}x the mcap loop (target >= 40x) and "
          f"{ratio_dec:.2f}x the plain decompression time (target <= 3x)")
    print(json.dumps({
        "bench": "ingest",
        "messages": n,
        "write_s": round(t_write, 4),
        "mcap_loop_s": round(t_loop, 4),
        "fast_s": round(t_fast, 4),
        "decompress_s": round(t_dec, 4),
        "mcap_loop_msgs_per_s": round(n / t_loop),
        "fast_1thread_s": round(t_fast1, 4),
        "threads": default_threads(),
        "fast_msgs_per_s": round(n / t_fast),
        "ratio_vs_mcap_loop": round(ratio_loop, 2),
        "ratio_vs_decompress": round(ratio_dec, 3),
        "ratio_1thread_vs_mcap_loop": round(t_loop / t_fast1, 2),
        "ratio_1thread_vs_decompress": round(t_fast1 / t_dec, 3),
    }))


if __name__ == "__main__":
    main()

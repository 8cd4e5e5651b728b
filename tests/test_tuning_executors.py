"""The search executors: in-process, a real Dask cluster and a LocalCluster give the same table;
a search killed with SIGKILL resumes without redoing finished chunks; chunk failures, foreign
stores and stray temp files are handled.

The toy search (pipeline/tuning/_selftest.py) is 16 seeded least-squares "trainings" in 4 chunks;
its reference is the in-process run itself, and every other path must equal it exactly.
"""

from __future__ import annotations

import io
import json
import logging
import signal
import subprocess
import sys
import textwrap
import time

import polars as pl
import pytest

from pipeline.errors import ConfigError, RigtwinError
from pipeline.tuning import (Chunk, ChunkFailedError, ChunkStore, FingerprintMismatchError, SearchProgress, StoreError,
                             make_chunks, run_chunks, search_fingerprint)
from pipeline.tuning._selftest import toy_chunk, toy_problem

FP = search_fingerprint({"toy": 1, "n": 16, "chunk": 4, "seed": 0})


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    chunks, payload = toy_problem()
    return run_chunks(toy_chunk, chunks, payload, ChunkStore(tmp_path_factory.mktemp("ref"), FP))


def test_inprocess_table(reference, tmp_path):
    """16 items in 4 chunks: one row per item in chunk order, one file per chunk, reproducible."""
    assert reference.columns == ["config_id", "score", "value"]
    assert reference["config_id"].to_list() == list(range(16))
    assert reference["score"].is_finite().all()
    chunks, payload = toy_problem()
    store = ChunkStore(tmp_path, FP)
    seen = []
    again = run_chunks(toy_chunk, chunks, payload, store, progress=seen.append)
    assert again.equals(reference)
    assert store.done() == {0, 1, 2, 3} and [f.height for f in seen] == [4, 4, 4, 4]
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"chunk_0000{i}.parquet" for i in range(4)] + ["store.json"]
    # a finished search runs nothing again
    assert run_chunks(toy_chunk, chunks, payload, store, progress=seen.append).equals(reference) and len(seen) == 4


def test_dask_cluster_same_table(reference, dask_cluster, tmp_path):
    import dask

    chunks, payload = toy_problem()
    seen = []
    table = run_chunks(toy_chunk, chunks, payload, ChunkStore(tmp_path / "a", FP), executor="dask",
                       scheduler=dask_cluster, workers=2, progress=seen.append)
    assert table.equals(reference)
    assert len(seen) == 4
    # no scheduler argument: the address comes from the Dask config (what DASK_SCHEDULER_ADDRESS sets)
    with dask.config.set({"scheduler-address": dask_cluster}):
        table = run_chunks(toy_chunk, chunks, payload, ChunkStore(tmp_path / "b", FP), executor="dask")
    assert table.equals(reference)


def test_dask_worker_failure_names_chunk(dask_cluster, tmp_path):
    chunks, payload = toy_problem(fail_chunks=(2,))
    store = ChunkStore(tmp_path, FP)
    with pytest.raises(ChunkFailedError, match=r"chunk 2: failed on Dask worker: ValueError: toy failure in chunk 2"):
        run_chunks(toy_chunk, chunks, payload, store, executor="dask", scheduler=dask_cluster)
    assert 2 not in store.done() and store.done() <= {0, 1, 3}


def test_local_cluster_same_table(reference, tmp_path):
    pytest.importorskip("distributed")
    import dask

    chunks, payload = toy_problem()
    with dask.config.set({"scheduler-address": None}):
        table = run_chunks(toy_chunk, chunks, payload, ChunkStore(tmp_path, FP), executor="dask", workers=2)
    assert table.equals(reference)


KILLED_CHILD = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    from pipeline.tuning import ChunkStore, run_chunks
    from pipeline.tuning._selftest import toy_chunk, toy_problem
    chunks, payload = toy_problem(32, 4, sleep_s=0.3)
    run_chunks(toy_chunk, chunks, payload, ChunkStore(Path(sys.argv[1]), sys.argv[2]))
    """
)


def test_kill_and_resume(tmp_path):
    """SIGKILL after >= 2 chunk files; the resume keeps those files and ends with the same table."""
    folder = tmp_path / "chunks"
    proc = subprocess.Popen([sys.executable, "-c", KILLED_CHILD, str(folder), FP])
    try:
        deadline = time.monotonic() + 60
        while len(list(folder.glob("chunk_*.parquet"))) < 2:
            assert proc.poll() is None, "the search exited before it was killed"
            assert time.monotonic() < deadline, "no 2 chunk files after 60 s"
            time.sleep(0.02)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    before = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in folder.glob("chunk_*.parquet")}
    assert 2 <= len(before) < 8, "the kill must leave the search unfinished"

    chunks, payload = toy_problem(32, 4, sleep_s=0.3)
    store = ChunkStore(folder, FP)
    seen = []
    with SearchProgress.resuming(store, chunks, live=False) as progress:
        assert progress.done_items == 4 * len(before)
        table = run_chunks(toy_chunk, chunks, payload, store, progress=lambda f: (seen.append(f), progress(f)))
    assert len(seen) == 8 - len(before), "finished chunks must not run again"
    assert progress.done_items == 32
    for name, stat in before.items():
        p = folder / name
        assert (p.stat().st_ino, p.stat().st_mtime_ns) == stat, f"{name} was rewritten"
    assert not list(folder.glob("*.tmp"))
    uninterrupted = run_chunks(toy_chunk, chunks, dict(payload, sleep_s=0.0), ChunkStore(tmp_path / "full", FP))
    assert table.equals(uninterrupted)


def test_inprocess_failure_keeps_finished_chunks(tmp_path):
    chunks, payload = toy_problem(fail_chunks=(2,))
    store = ChunkStore(tmp_path, FP)
    with pytest.raises(ChunkFailedError, match=r"^chunk 2: ValueError: toy failure in chunk 2$") as info:
        run_chunks(toy_chunk, chunks, payload, store)
    assert info.value.index == 2 and isinstance(info.value, RigtwinError)
    assert isinstance(info.value.__cause__, ValueError)
    assert store.done() == {0, 1}


def _bad_rows(chunk, payload):
    return pl.DataFrame({"score": [1.0]})


def test_chunk_contract_checked(tmp_path):
    chunks, payload = toy_problem()
    with pytest.raises(ChunkFailedError, match=r"chunk 0: the chunk function returned 1 rows, expected one per item"):
        run_chunks(_bad_rows, chunks, payload, ChunkStore(tmp_path, FP))
    assert ChunkStore(tmp_path, FP).done() == set()


def test_fingerprint_mismatch(tmp_path, reference):
    chunks, payload = toy_problem()
    run_chunks(toy_chunk, chunks[:2], payload, ChunkStore(tmp_path, FP))
    other = search_fingerprint({"toy": 2})
    with pytest.raises(FingerprintMismatchError, match=r"belongs to another search .*reset=True"):
        ChunkStore(tmp_path, other)
    assert ChunkStore(tmp_path, FP).done() == {0, 1}  # the failed open changed nothing
    store = ChunkStore(tmp_path, other, reset=True)
    assert store.done() == set()
    assert json.loads((tmp_path / "store.json").read_text())["fingerprint"] == other
    assert run_chunks(toy_chunk, chunks, payload, store).equals(reference)


def test_foreign_folders_refused(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "chunk_00000.parquet").write_bytes(b"")
    with pytest.raises(StoreError, match=r"chunk files but no store.json"):
        ChunkStore(tmp_path / "a", FP)
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "store.json").write_text("{not json")
    with pytest.raises(StoreError, match=r"unreadable chunk store metadata"):
        ChunkStore(tmp_path / "b", FP)
    chunks, payload = toy_problem()
    store = ChunkStore(tmp_path / "c", FP)
    run_chunks(toy_chunk, chunks, payload, store)
    with pytest.raises(StoreError, match=r"holds chunks \[2, 3\] that are not part of this search"):
        run_chunks(toy_chunk, chunks[:2], payload, store)


def test_stray_tmp_ignored(tmp_path, reference):
    chunks, payload = toy_problem()
    store = ChunkStore(tmp_path, FP)
    store.save(0, toy_chunk(chunks[0], payload))
    stray = tmp_path / ".chunk_00001.abc123.tmp"
    stray.write_bytes(b"PAR1 half a parquet file")  # what a kill during save leaves
    assert store.done() == {0}
    assert store.load_all().equals(reference.head(4))
    assert run_chunks(toy_chunk, chunks, payload, store).equals(reference)
    ChunkStore(tmp_path, FP)  # the next open removes it
    assert not stray.exists()


def test_store_round_trip_and_order(tmp_path):
    store = ChunkStore(tmp_path, FP)
    assert store.load_all().is_empty()
    for i in (10, 2, 7):
        store.save(i, pl.DataFrame({"k": [i, i + 100]}))
    assert store.path(7).name == "chunk_00007.parquet"
    assert store.load_all()["k"].to_list() == [2, 102, 7, 107, 10, 110]
    store.save(11, pl.DataFrame({"other": [1.0]}))
    with pytest.raises(StoreError, match=r"chunk 11 has columns"):
        store.load_all()


def test_bad_arguments(tmp_path):
    chunks, payload = toy_problem()
    store = ChunkStore(tmp_path, FP)
    with pytest.raises(ConfigError, match=r"executor: expected one of \['inprocess', 'dask'\], got 'ray'"):
        run_chunks(toy_chunk, chunks, payload, store, executor="ray")
    with pytest.raises(ConfigError, match=r"scheduler and workers apply to executor='dask' only"):
        run_chunks(toy_chunk, chunks, payload, store, scheduler="tcp://127.0.0.1:8786")
    with pytest.raises(ConfigError, match=r"duplicate chunk indices \[0\]"):
        run_chunks(toy_chunk, [chunks[0], chunks[0]], payload, store)
    with pytest.raises(ConfigError, match=r"items must be JSON-able"):
        Chunk(0, ({"f": object()},), 1)
    with pytest.raises(ConfigError, match=r"chunk_size: expected an int >= 1, got 0"):
        make_chunks([{}], 0, 1)


def test_chunk_seeds_independent_of_chunk_size():
    items = [{"i": i} for i in range(10)]
    a, b = make_chunks(items, 4, 7), make_chunks(items, 3, 7)
    assert [len(c.items) for c in a] == [4, 4, 2] and a[2].items == ({"i": 8}, {"i": 9})
    assert [c.seed for c in a] == [c.seed for c in b[:3]]
    assert len({c.seed for c in b}) == 4 and make_chunks(items, 4, 8)[0].seed != a[0].seed


def test_progress_log_lines(caplog):
    progress = SearchProgress(16, done_items=8, best=0.5, live=False)
    with caplog.at_level(logging.INFO, logger="pipeline.tuning.progress"):
        progress.update(pl.DataFrame({"score": [0.7, float("nan"), 0.25, None]}))
        progress.update(pl.DataFrame({"value": [1.0, 2.0]}))  # no score column: best unchanged
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2
    assert lines[0].startswith("search: 12/16 networks (75%), best score 0.25, ETA ")
    assert lines[1].startswith("search: 14/16 networks (88%), best score 0.25, ETA ")
    assert progress.eta_s() is not None and progress.eta_s() >= 0


def test_progress_with_a_table_wide_scorer(caplog):
    """The scorer sees every chunk so far; its minimum is the best, and may rise (by hand: the
    min-max normalisation of [2, 4] gives 0 for 2; of [2, 4, 1] gives 1/3 for 2, 0 for 1)."""
    def scorer(df):  # min-max normalised 'error', only rows that count ('keep')
        e = df["error"]
        return ((e - e.min()) / (e.max() - e.min()) + 1.0).filter(df["keep"])

    progress = SearchProgress(6, live=False, scorer=scorer)
    with caplog.at_level(logging.INFO, logger="pipeline.tuning.progress"):
        progress.update(pl.DataFrame({"error": [2.0, 4.0], "keep": [True, True]}))
        assert progress.best == 1.0
        progress.update(pl.DataFrame({"error": [1.0], "keep": [False]}))  # widens the range, does not count
        assert progress.best == pytest.approx(1 + 1 / 3)
        progress.update(pl.DataFrame({"error": [1.5], "keep": [True]}))
        assert progress.best == pytest.approx(1 + 1 / 6)
    assert [r.getMessage().split(", ETA")[0] for r in caplog.records][0] == "search: 2/6 networks (33%), best score 1"


def test_progress_bar_on_a_terminal():
    from rich.console import Console

    out = io.StringIO()
    with SearchProgress(8, console=Console(file=out, force_terminal=True, width=120)) as progress:
        progress(pl.DataFrame({"score": [3.0, 2.0, 4.0, 5.0]}))
    text = out.getvalue()
    assert "4/8" in text and "networks" in text and "best score 2" in text


def test_misaligned_payload_arrays_are_copied():
    """Dask hands workers arrays at odd byte offsets; chunks must see aligned copies."""
    import dataclasses

    import numpy as np

    from pipeline.tuning.executors import _aligned

    odd = np.frombuffer(b"\0" * 4 + np.arange(6.0).tobytes(), dtype=np.float64, offset=4)
    assert not odd.flags.aligned
    good = np.arange(3.0)

    @dataclasses.dataclass(frozen=True)
    class Data:
        x: np.ndarray
        name: str = "d"

    payload = {"a": odd, "b": [good, (odd, 1)], "c": Data(odd), "d": Data(good)}
    fixed = _aligned(payload)
    for arr in (fixed["a"], fixed["b"][1][0], fixed["c"].x):
        assert arr.flags.aligned and np.array_equal(arr, odd)
    assert fixed["b"][0] is good and fixed["d"] is payload["d"] and fixed["b"][1][1] == 1
    assert payload["a"] is odd  # the caller's payload is not modified
    clean = {"x": good, "n": 3}
    assert _aligned(clean) is clean


def test_unreachable_scheduler(tmp_path):
    pytest.importorskip("distributed")
    import dask

    from pipeline.tuning import ExecutorError

    chunks, payload = toy_problem()
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}), \
            pytest.raises(ExecutorError, match=r"cannot connect to the Dask scheduler at tcp://127.0.0.1:9"):
        run_chunks(toy_chunk, chunks, payload, ChunkStore(tmp_path, FP), executor="dask", scheduler="tcp://127.0.0.1:9")


def test_too_few_workers(dask_cluster, tmp_path, monkeypatch):
    from pipeline.tuning import ExecutorError, executors

    monkeypatch.setattr(executors, "_WORKER_WAIT_S", 1.0)
    chunks, payload = toy_problem()
    with pytest.raises(ExecutorError, match=r"has 2 workers after 1 s, expected 3; start some with `dask worker"):
        run_chunks(toy_chunk, chunks, payload, ChunkStore(tmp_path, FP), executor="dask", scheduler=dask_cluster,
                   workers=3)

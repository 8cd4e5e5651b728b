"""Run the chunks of a search in this process or on a Dask cluster; every finished chunk persists.

The unit of work is a :class:`Chunk`: a few configurations trained together in one process (one
network per task wastes the machine: a search framework's overhead per trial, ~1.2-1.4 s per
trivial Ray Tune trial on 2 CPUs or seconds per DVC experiment, dwarfs a small network's epochs). A *chunk function* is a
top-level, importable callable ``fn(chunk, payload) -> polars.DataFrame`` that is pure: it
returns one row per item of the chunk, and the same rows for the same chunk (its randomness comes
from ``chunk.seed`` only). ``payload`` is read-only data shared by all chunks (the training
arrays, a few MB); it is shipped to each Dask worker once.

:func:`run_chunks` is the contract:

* **Skip, run, save.** Chunks already in the :class:`~pipeline.tuning.store.ChunkStore` are not
  run again. The others run; each is saved atomically as soon as it finishes (in completion
  order), then passed to ``progress``. The result is ``store.load_all()`` — ordered by chunk index
  — so it is the same table in-process, on Dask, and after any number of kills and resumes.
* **Executors.** ``"inprocess"`` (the default) runs the chunks one after another in this process.
  ``"dask"`` submits one task per chunk to a Dask scheduler: ``scheduler`` (``tcp://host:8786``)
  if given, else the Dask config key ``scheduler-address`` (which ``DASK_SCHEDULER_ADDRESS``
  sets), else a ``LocalCluster`` of ``workers`` (default 1) single-threaded worker processes,
  started and closed by the call. With a scheduler of its own the call waits up to 60 s for
  ``workers`` (default 1) workers to join.
* **Threads.** With ``threads`` (default 1) the chunk runs with ``torch.set_num_threads(threads)``
  (restored after; skipped if torch is not installed), and LocalCluster workers get
  ``OMP_NUM_THREADS=1``: the same thread count everywhere keeps results bit-identical across
  executors. ``threads=None`` leaves torch alone.
* **Alignment.** Dask deserialises arrays straight from network buffers, at any byte offset, and
  BLAS/SIMD kernels round differently on misaligned data (seen: last-bit differences on one of two
  workers). So before each chunk, NumPy arrays and CPU tensors of the payload (inside dicts,
  lists, tuples and dataclasses) that are not aligned to their item size are replaced by aligned
  copies — in-process too, so both executors compute on the same layout.
* **Errors.** A chunk function that raises (in this process or on a worker), or returns something
  other than a DataFrame with one row per item, stops the search with :class:`ChunkFailedError`
  naming the chunk index and the original exception (chained as ``__cause__``). On Dask, the
  chunks that had finished by then are saved first and the remaining tasks are cancelled. An
  unreachable scheduler or no workers raise :class:`ExecutorError`.

Security: Dask moves tasks, the payload and results between the search's processes with pickle —
anyone who can reach the scheduler can run code on the workers, and a scheduler can run code in
this process. Connect only to a scheduler you trust, on a network you trust. The artefacts on disk
are Parquet and JSON only, never pickles.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import sys
import uuid
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np
import polars as pl

from pipeline.errors import ConfigError, RigtwinError
from pipeline.tuning.store import ChunkStore, StoreError

__all__ = ["Chunk", "ChunkFn", "chunk_seed", "make_chunks", "run_chunks", "ExecutorError", "ChunkFailedError",
           "EXECUTORS"]

_log = logging.getLogger(__name__)

EXECUTORS = ("inprocess", "dask")
_WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
_WORKER_WAIT_S = 60.0


class ExecutorError(RigtwinError, RuntimeError):
    """The executor cannot run the search: unreachable scheduler, no workers."""


class ChunkFailedError(ExecutorError):
    """A chunk function raised or broke its contract; ``index`` is the chunk's index."""

    def __init__(self, index: int, message: str) -> None:
        self.index = index
        super().__init__(f"chunk {index}: {message}")


@dataclasses.dataclass(frozen=True)
class Chunk:
    """A unit of work: the configurations ``items`` (JSON-able dicts) and the chunk's own seed.

    ``index`` (>= 0) names the chunk in the store (``chunk_00012.parquet``) and in errors; a list of
    items is stored as a tuple.
    """

    index: int
    items: tuple[dict[str, Any], ...]
    seed: int

    def __post_init__(self) -> None:
        for name in ("index", "seed"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ConfigError(f"Chunk: {name}: expected an int >= 0, got {value!r}")
        if not isinstance(self.items, (tuple, list)) or not all(isinstance(i, Mapping) for i in self.items):
            raise ConfigError(f"Chunk {self.index}: items: expected a sequence of dicts, "
                              f"got {type(self.items).__name__}")
        items = tuple(dict(i) for i in self.items)
        try:
            json.dumps(items, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"Chunk {self.index}: items must be JSON-able: {exc}") from exc
        object.__setattr__(self, "items", items)


class ChunkFn(Protocol):
    """``fn(chunk, payload)``: one row per item of ``chunk``, deterministic given ``chunk.seed``."""

    def __call__(self, chunk: Chunk, payload: Any) -> pl.DataFrame: ...


def chunk_seed(seed: int, index: int) -> int:
    """The seed of chunk ``index`` of a search seeded with ``seed`` (NumPy ``SeedSequence``, 32 bits).

    Independent of the chunk size and of the executor, so a chunk can be rerun alone exactly.
    """
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def make_chunks(items: Sequence[Mapping[str, Any]], chunk_size: int, seed: int) -> list[Chunk]:
    """Split ``items`` in order into chunks of ``chunk_size`` (the last may be shorter), seeded by
    :func:`chunk_seed`. Sort the items first (by width, say) to group similar networks."""
    if not isinstance(chunk_size, int) or isinstance(chunk_size, bool) or chunk_size < 1:
        raise ConfigError(f"make_chunks: chunk_size: expected an int >= 1, got {chunk_size!r}")
    return [Chunk(k, tuple(items[start:start + chunk_size]), chunk_seed(seed, k))
            for k, start in enumerate(range(0, len(items), chunk_size))]


def run_chunks(fn: ChunkFn, chunks: Sequence[Chunk], payload: Any, store: ChunkStore, *,
               executor: str = "inprocess", scheduler: str | None = None, workers: int | None = None,
               threads: int | None = 1, progress: Callable[[pl.DataFrame], None] | None = None) -> pl.DataFrame:
    """Run the chunks not yet in ``store`` and return every chunk's rows; see the module docstring.

    ``progress`` (e.g. a :class:`~pipeline.tuning.progress.SearchProgress`) is called with each
    newly finished chunk's table, after it is saved. Raises :class:`ConfigError` on bad arguments,
    :class:`~pipeline.tuning.store.StoreError` if the store holds chunks that are not in
    ``chunks``, :class:`ChunkFailedError` and :class:`ExecutorError` as described above.
    """
    if not callable(fn):
        raise ConfigError(f"run_chunks: fn: expected a callable, got {type(fn).__name__}")
    if executor not in EXECUTORS:
        raise ConfigError(f"run_chunks: executor: expected one of {list(EXECUTORS)}, got {executor!r}")
    if executor == "inprocess" and (scheduler is not None or workers is not None):
        raise ConfigError("run_chunks: scheduler and workers apply to executor='dask' only")
    for name, value in (("workers", workers), ("threads", threads)):
        if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 1):
            raise ConfigError(f"run_chunks: {name}: expected an int >= 1 or None, got {value!r}")
    if not all(isinstance(c, Chunk) for c in chunks):
        raise ConfigError("run_chunks: chunks: expected a sequence of Chunk")
    indices = [c.index for c in chunks]
    if len(set(indices)) != len(indices):
        dupes = sorted({i for i in indices if indices.count(i) > 1})
        raise ConfigError(f"run_chunks: chunks: duplicate chunk indices {dupes}")
    done = store.done()
    foreign = sorted(done - set(indices))
    if foreign:
        raise StoreError(f"{store.directory}: holds chunks {foreign[:10]} that are not part of this search "
                         f"(indices 0..{max(indices, default=-1)})")
    todo = [c for c in chunks if c.index not in done]
    _log.info("search: %d of %d chunks already in %s; running %d (%s)", len(chunks) - len(todo), len(chunks),
              store.directory, len(todo), executor)

    def finish(chunk: Chunk, frame: Any) -> None:
        _check_frame(chunk, frame)
        store.save(chunk.index, frame)
        if progress is not None:
            progress(frame)

    if todo:
        if executor == "inprocess":
            _run_inprocess(fn, todo, payload, threads, finish)
        else:
            _run_dask(fn, todo, payload, store.fingerprint, scheduler, workers, threads, finish)
    return store.load_all()


def _check_frame(chunk: Chunk, frame: Any) -> None:
    if not isinstance(frame, pl.DataFrame):
        raise ChunkFailedError(chunk.index, f"the chunk function returned {type(frame).__name__}, "
                                            f"expected a polars DataFrame")
    if frame.height != len(chunk.items):
        raise ChunkFailedError(chunk.index, f"the chunk function returned {frame.height} rows, "
                                            f"expected one per item ({len(chunk.items)})")


def _aligned(obj: Any) -> Any:
    """``obj`` with every misaligned NumPy array / CPU tensor in it (through dicts, lists, tuples and
    dataclasses) replaced by an aligned copy; ``obj`` itself when nothing needed a copy.

    Dask deserialises arrays in place from network frames, at any byte offset; BLAS and SIMD loops
    take other code paths (and round differently) on data that is not aligned to its item size.
    """
    if isinstance(obj, np.ndarray):
        return obj if obj.flags.aligned else obj.copy(order="K")
    torch = sys.modules.get("torch")
    if torch is not None and isinstance(obj, torch.Tensor):
        return obj.clone() if obj.device.type == "cpu" and obj.data_ptr() % obj.element_size() else obj
    if type(obj) in (dict, list, tuple):
        pairs = list(obj.items()) if type(obj) is dict else list(enumerate(obj))
        new = [(k, _aligned(v)) for k, v in pairs]
        if all(a is b for (_, a), (_, b) in zip(new, pairs, strict=True)):
            return obj
        return dict(new) if type(obj) is dict else type(obj)(v for _, v in new)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        changed = {}
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if f.init and (fixed := _aligned(value)) is not value:
                changed[f.name] = fixed
        return dataclasses.replace(obj, **changed) if changed else obj
    return obj


def _run_chunk(fn: ChunkFn, chunk: Chunk, payload: Any, threads: int | None) -> pl.DataFrame:
    """Run one chunk with ``threads`` torch threads (restored after) on an aligned payload; the
    task a Dask worker runs."""
    payload = _aligned(payload)
    torch = None
    if threads is not None:
        try:
            import torch
        except ImportError:  # a chunk function that does not need torch, on a worker without it
            torch = None
    if torch is None:
        return fn(chunk, payload)
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return fn(chunk, payload)
    finally:
        torch.set_num_threads(old)


def _run_inprocess(fn: ChunkFn, todo: list[Chunk], payload: Any, threads: int | None,
                   finish: Callable[[Chunk, Any], None]) -> None:
    for chunk in todo:
        try:
            frame = _run_chunk(fn, chunk, payload, threads)
        except Exception as exc:
            raise ChunkFailedError(chunk.index, f"{type(exc).__name__}: {exc}") from exc
        finish(chunk, frame)


def _run_dask(fn: ChunkFn, todo: list[Chunk], payload: Any, fingerprint: str, scheduler: str | None,
              workers: int | None, threads: int | None, finish: Callable[[Chunk, Any], None]) -> None:
    try:
        from distributed import as_completed
    except ImportError as exc:
        raise ConfigError("executor 'dask' needs the packages dask and distributed (see requirements.lock)") from exc
    with contextlib.ExitStack() as stack:
        client = _connect(stack, scheduler, workers)
        [shared] = client.scatter([payload], broadcast=True, hash=False)
        run = uuid.uuid4().hex[:8]  # task keys unique per run, readable on the dashboard
        futures = {client.submit(_run_chunk, fn, chunk, shared, threads,
                                 key=f"rigtwin-chunk-{chunk.index:05d}-{fingerprint[:12]}-{run}"): chunk
                   for chunk in todo}
        saved: set[int] = set()
        for future in as_completed(futures, loop=client.loop):
            chunk = futures[future]
            try:
                frame = future.result()
            except Exception as exc:
                for other, other_chunk in futures.items():  # keep what finished meanwhile
                    if other.status == "finished" and other_chunk.index not in saved:
                        with contextlib.suppress(ChunkFailedError):
                            finish(other_chunk, other.result())
                            saved.add(other_chunk.index)
                client.cancel([f for f in futures if not f.done()])
                raise ChunkFailedError(chunk.index, f"failed on Dask worker: {type(exc).__name__}: {exc}") from exc
            finish(chunk, frame)
            saved.add(chunk.index)


def _connect(stack: contextlib.ExitStack, scheduler: str | None, workers: int | None) -> Any:
    """A Dask client (closed by ``stack``): to ``scheduler``, to the configured address, or to a
    LocalCluster started here."""
    import dask
    from distributed import Client, LocalCluster

    address = scheduler if scheduler is not None else dask.config.get("scheduler-address", None)
    if not address:
        cluster = LocalCluster(n_workers=workers or 1, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                               env=dict(_WORKER_ENV))  # no dashboard; its HTTP routes on a free loopback port
        stack.callback(cluster.close)
        client = Client(cluster, set_as_default=False)
        stack.callback(client.close)
        return client
    try:
        client = Client(address, set_as_default=False)
    except (OSError, ValueError) as exc:  # TimeoutError is an OSError
        raise ExecutorError(f"cannot connect to the Dask scheduler at {address}: {exc}") from exc
    stack.callback(client.close)
    try:
        client.wait_for_workers(workers or 1, timeout=_WORKER_WAIT_S)
    except (OSError, TimeoutError) as exc:
        have = len(client.scheduler_info().get("workers", {}))
        raise ExecutorError(f"the Dask scheduler at {address} has {have} workers after {_WORKER_WAIT_S:.0f} s, "
                            f"expected {workers or 1}; start some with `dask worker {address} --nthreads 1`") from exc
    _log.info("search: Dask scheduler %s, %d workers", address, len(client.scheduler_info().get("workers", {})))
    return client

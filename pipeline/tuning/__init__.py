"""Hyperparameter search: chunked execution in-process or on Dask, a resumable chunk store, progress.

Guide: docs/tuning.md ("Executors and resuming").

Public API::

    Chunk, ChunkFn, chunk_seed, make_chunks, run_chunks,
    ExecutorError, ChunkFailedError, EXECUTORS       run chunks in-process or on Dask    (executors)
    ChunkStore, search_fingerprint,
    StoreError, FingerprintMismatchError             one Parquet file per finished chunk (store)
    SearchProgress                                   networks done / total, ETA, best    (progress)
"""

from pipeline.tuning.executors import (EXECUTORS, Chunk, ChunkFailedError, ChunkFn, ExecutorError, chunk_seed,
                                       make_chunks, run_chunks)
from pipeline.tuning.progress import SearchProgress
from pipeline.tuning.store import ChunkStore, FingerprintMismatchError, StoreError, search_fingerprint

__all__ = [
    "Chunk", "ChunkFn", "chunk_seed", "make_chunks", "run_chunks", "ExecutorError", "ChunkFailedError", "EXECUTORS",
    "ChunkStore", "search_fingerprint", "StoreError", "FingerprintMismatchError",
    "SearchProgress",
]

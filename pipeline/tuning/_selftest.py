"""A deterministic toy search for the executor tests (importable by Dask worker processes).

:func:`toy_chunk` "trains" each configuration — gradient descent on a seeded linear least-squares
problem, ``steps`` x a (200, 5) matrix product — and returns ``config_id``, ``score`` (the final
mean squared error) and ``value`` (the sum of the weights). The payload is
:func:`toy_problem`'s dict: the data plus two test hooks, ``sleep_s`` (seconds per chunk) and
``fail_chunks`` (chunk indices that raise ``ValueError``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import polars as pl

from pipeline.tuning.executors import Chunk, make_chunks

__all__ = ["toy_chunk", "toy_problem"]

_SCHEMA = {"config_id": pl.Int64, "score": pl.Float64, "value": pl.Float64}


def toy_chunk(chunk: Chunk, payload: dict[str, Any]) -> pl.DataFrame:
    """One row per item of ``chunk``; the same rows for the same chunk in any process."""
    if payload.get("sleep_s"):
        time.sleep(payload["sleep_s"])
    if chunk.index in payload.get("fail_chunks", ()):
        raise ValueError(f"toy failure in chunk {chunk.index}")
    x, y = payload["x"], payload["y"]                     # (n, d), (n,)
    rows = []
    for position, item in enumerate(chunk.items):
        rng = np.random.default_rng([chunk.seed, position])
        w = rng.normal(scale=0.1, size=x.shape[1])        # (d,)
        for _ in range(item["steps"]):
            w -= item["lr"] * (x.T @ (x @ w - y)) / len(y)
        rows.append({"config_id": item["config_id"], "score": float(np.mean((x @ w - y) ** 2)),
                     "value": float(w.sum())})
    return pl.DataFrame(rows, schema=_SCHEMA)


def toy_problem(n_items: int = 16, chunk_size: int = 4, seed: int = 0, *, sleep_s: float = 0.0,
                fail_chunks: tuple[int, ...] = ()) -> tuple[list[Chunk], dict[str, Any]]:
    """The chunks and payload of a toy search of ``n_items`` configurations (lr, steps)."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(200, 5))
    y = x @ np.arange(1.0, 6.0) + 0.1 * rng.normal(size=200)
    items = [{"config_id": i, "lr": float(rng.uniform(0.01, 0.3)), "steps": int(rng.integers(20, 60))}
             for i in range(n_items)]
    payload = {"x": x, "y": y, "sleep_s": sleep_s, "fail_chunks": tuple(fail_chunks)}
    return make_chunks(items, chunk_size, seed), payload

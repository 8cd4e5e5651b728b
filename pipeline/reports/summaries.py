"""Numbers the report computes from its inputs (no HTML, no plotting).

Durations of the experiments, the run to show, the Pareto front of the architecture search, and
the seed paper's Table 2 with the gray/black-box ratios it is compared on.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import polars as pl

__all__ = [
    "SEED_SOURCE",
    "SEED_TABLE2",
    "decimate",
    "durations",
    "gray_black_ratio",
    "longest_run",
    "pareto_front",
]

#: Seed paper 000, Table 2: 10-step-ahead prediction MSE (rad^2) on the real CE 150 plant.
SEED_TABLE2: dict[str, dict[str, float]] = {
    "gray_box": {"psi": 0.097460, "phi": 0.121542},
    "black_box": {"psi": 0.011128, "phi": 0.083265},
}
SEED_SOURCE = "seed paper 000, Table 2 (real CE 150 plant)"


def durations(states: pl.DataFrame) -> pl.DataFrame:
    """Per (source, experiment): logs, runs, samples, seconds and the psi / phi ranges (rad).

    A run is the rows of one (log, segment, run); its duration is its rows times its sampling
    time (the median step of ``t``).
    """
    runs = (
        states.sort("log", "segment", "run", "t")
        .group_by("source", "experiment", "log", "segment", "run", maintain_order=True)
        .agg(n=pl.len(), ts=pl.col("t").diff().median())
        .with_columns(seconds=pl.col("n") * pl.col("ts").fill_null(0.0))
    )
    ranges = states.group_by("source", "experiment").agg(
        psi_min=pl.col("psi").min(), psi_max=pl.col("psi").max(),
        phi_min=pl.col("phi").min(), phi_max=pl.col("phi").max())
    out = runs.group_by("source", "experiment").agg(
        logs=pl.col("log").n_unique(), runs=pl.len(), samples=pl.col("n").sum(), seconds=pl.col("seconds").sum())
    return out.join(ranges, on=["source", "experiment"]).sort("source", "experiment")


def longest_run(frame: pl.DataFrame, keys: list[str], prefer: Mapping[str, object] | None = None) -> dict:
    """The key values of the run with the most rows (among the ``prefer``-ed rows if any match).

    Ties go to the first run in sorted key order, so the choice is deterministic.
    """
    if prefer:
        sub = frame.filter(*(pl.col(k) == v for k, v in prefer.items()))
        if sub.height:
            frame = sub
    counts = frame.group_by(keys).agg(n=pl.len()).sort(["n", *keys], descending=[True] + [False] * len(keys))
    return {k: counts[k][0] for k in keys}


def pareto_front(weights: np.ndarray, error: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated networks (no other has fewer-or-equal weights and a lower
    error), ordered by weights: the curve of the least error for a given size."""
    weights, error = np.asarray(weights, float), np.asarray(error, float)
    order = np.lexsort((error, weights))  # by weights, then error
    front, best = [], np.inf
    for i in order:
        if np.isfinite(error[i]) and error[i] < best:
            front.append(i)
            best = error[i]
    return np.asarray(front, dtype=int)


def gray_black_ratio(mse: Mapping[str, Mapping[str, float]], axis: str) -> float | None:
    """MSE(gray-box) / MSE(black-box) on ``axis``; None where either is absent or black-box is 0."""
    try:
        gray, black = mse["gray_box"][axis], mse["black_box"][axis]
    except KeyError:
        return None
    return gray / black if black else None


def decimate(n: int, at_most: int) -> slice:
    """A stride that keeps at most ``at_most`` of ``n`` samples (for plotting)."""
    return slice(None, None, max(1, -(-n // at_most)))

"""The validation of a trained model as one call: :func:`evaluate` (the ``validate`` stage wraps it).

Contract: on one split (a :class:`~pipeline.datasets.dataset.Dataset` with the reconstructed
states), from every start ``k0`` (every ``stride`` samples) the model, the nominal gray-box model
and, given its parameters, the virtual rig's truth predict ``n_step`` steps from the
reconstructed state on the measured inputs (:mod:`pipeline.validation.nstep`). Returns an
:class:`Evaluation`: the metrics (docs/reference.md, ``reports/metrics/validate.json``: ``mse``
per model and angle at ``n_step`` [rad^2], ``mse_by_horizon``, the gray/black ratios beside
seed 000's Table 2), the traces of the longest piece (Figure 15) and the error-vs-horizon table.
Writes nothing.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np
import polars as pl

from pipeline.validation.nstep import (NStepWindows, history_needed, mse_by_horizon, predict_gray_box, predict_model,
                                       predict_truth)
from pipeline.validation.params import SEED_TABLE_2, ValidateParams

__all__ = ["Evaluation", "evaluate"]

_ANGLES = ("psi", "phi")


@dataclasses.dataclass(frozen=True, eq=False)
class Evaluation:
    """``metrics`` (JSON-able), ``traces`` (t, run, measured and predicted angles of the longest
    piece) and ``horizon`` (MSE per model and angle vs horizon 1 .. n_step)."""

    metrics: dict[str, Any]
    traces: pl.DataFrame
    horizon: pl.DataFrame


def evaluate(model: Any, ds: Any, p: ValidateParams, truth_params: Any | None = None, where: str = "validate"
             ) -> Evaluation:
    """Predict ``p.n_step`` steps from every start of ``ds`` with ``model``, the gray box and (when
    ``truth_params`` is given) the truth; ``where`` prefixes errors about the data."""
    t0 = time.perf_counter()
    w = NStepWindows.from_dataset(ds, p.n_step, p.stride, history_needed(model), where=where)
    preds = {"black_box": predict_model(model, w), "gray_box": predict_gray_box(w, ts=ds.ts)}
    if truth_params is not None:
        preds["truth"] = predict_truth(w, truth_params, ts=ds.ts)
    by_h = {k: mse_by_horizon(v, w) for k, v in preds.items()}  # (n, 2)
    mse = {k: {"psi": float(v[-1, 0]), "phi": float(v[-1, 1])} for k, v in by_h.items()}
    ratio = {a: mse["gray_box"][a] / mse["black_box"][a] for a in _ANGLES}
    seed_ratio = {a: SEED_TABLE_2["gray_box"][a] / SEED_TABLE_2["black_box"][a] for a in _ANGLES}
    metrics = {
        "n_step": p.n_step, "units": "rad^2", "mse": mse,
        "mse_by_horizon": {k: {"psi": v[:, 0].tolist(), "phi": v[:, 1].tolist()} for k, v in by_h.items()},
        "samples": len(w), "family": model.family, "source": p.source, "split": p.split, "stride": p.stride,
        "ratio_gray_to_black": ratio, "seed_ratio_gray_to_black": seed_ratio,
        "beats_seed_ratios": {a: ratio[a] >= seed_ratio[a] for a in _ANGLES},
        "seed_table_2": SEED_TABLE_2, "seconds": round(time.perf_counter() - t0, 2),
    }
    # Figure 15: the longest piece, every start, the n-step-ahead prediction of each sample
    runs, counts = np.unique(w.run, return_counts=True)
    longest = w.run == runs[np.argmax(counts)]
    cols = {"t": w.t[longest, -1], "run": np.full(int(longest.sum()), str(int(runs[np.argmax(counts)]))),
            "psi": w.y[longest, -1, 0], "phi": w.y[longest, -1, 1]}
    for k, v in preds.items():
        cols[f"psi_{k}"] = v[longest, -1, 0]
        cols[f"phi_{k}"] = v[longest, -1, 1]
    horizon: dict[str, list[Any]] = {"horizon": list(range(1, p.n_step + 1))}
    for k, v in by_h.items():
        horizon[f"{k}_psi"] = v[:, 0].tolist()
        horizon[f"{k}_phi"] = v[:, 1].tolist()
    return Evaluation(metrics=metrics, traces=pl.DataFrame(cols), horizon=pl.DataFrame(horizon))

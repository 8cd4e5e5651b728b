"""The validation of a trained model as one call: :func:`evaluate` (the ``validate`` stage wraps it).

Contract: on one split (a :class:`~pipeline.datasets.dataset.Dataset` with the reconstructed
states), from every start ``k0`` (every ``stride`` samples) the model (``black_box``), the gray
box (``gray_box``: the identified parameters when given, :mod:`pipeline.identification`; then the
datasheet model is a second row, ``gray_box_datasheet``) and, given its parameters, the virtual
rig's truth predict ``n_step`` steps on the measured inputs (:mod:`pipeline.validation.nstep`)
from one start state: with ``validate.start: filter`` (the default) the **causal** forward-EKF
estimate of the gray box (:mod:`pipeline.validation.causal`; no start in a piece's first
``burn_in_s``), with the same windows from the RTS-smoothed reconstruction as a second, labelled
result (``mse_smoother_start``); with ``smoother`` the reconstructed ``x_*`` only. Beside the
n-step error, :func:`free_run` gives the field's free-run simulation error over each piece
(``free_run``: from the same start state at the end of the burn-in to the piece's end). An axis that is mechanically
locked over a window (the single-axis experiments) does not count for that axis's MSE
(``locked_axes: excluded``): a held axis has no error to speak of. Returns an
:class:`Evaluation`: the metrics (docs/reference.md, ``reports/metrics/validation.json``: ``mse``
per model and angle at ``n_step`` [rad^2], ``mse_by_horizon``, ``by_experiment``, the gray/black
ratios beside seed 000's Table 2), the traces of the longest interactions piece (Figure 15; the
longest piece when the data has no experiment names) and the error-vs-horizon table. Writes
nothing.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np
import polars as pl

from pipeline.validation.nstep import (NStepWindows, ValidationError, history_needed, mse_by_horizon,
                                       predict_gray_box, predict_model, predict_truth)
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


def _number(v: float) -> float | None:
    return None if not np.isfinite(v) else float(v)


def _predictions(model: Any, w: NStepWindows, ts: float, gray_box: Any | None, truth_params: Any | None,
                 gray_box_delay: int = 0, model_delay: int = 0) -> dict[str, np.ndarray]:
    from pipeline.plants.ce150 import CE150Nominal

    preds = {"black_box": predict_model(model, w, input_delay=model_delay)}
    if gray_box is not None:
        preds["gray_box"] = predict_gray_box(w, CE150Nominal(gray_box), ts=ts, input_delay=gray_box_delay)
        preds["gray_box_datasheet"] = predict_gray_box(w, ts=ts)
    else:
        preds["gray_box"] = predict_gray_box(w, ts=ts)
    if truth_params is not None:
        preds["truth"] = predict_truth(w, truth_params, ts=ts)
    return preds


def _by_horizon(preds: dict[str, np.ndarray], w: NStepWindows) -> dict[str, np.ndarray]:
    """Per model the (n, 2) MSE by horizon, a locked axis's windows excluded."""
    return {k: mse_by_horizon(v, w, exclude_locked=True) for k, v in preds.items()}


def _at_n(by_h: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Per model and angle the MSE at the last horizon (Table 2)."""
    return {k: {"psi": float(v[-1, 0]), "phi": float(v[-1, 1])} for k, v in by_h.items()}


def free_run(model: Any, ds: Any, burn: int, gray_box: Any | None, truth_params: Any | None,
             gray_box_delay: int = 0, model_delay: int = 0) -> dict[str, Any]:
    """The free-run simulation error of every model over each contiguous piece of ``ds``: from the
    state at the piece's sample ``burn`` (``x_*``), each model runs on the measured inputs to the
    piece's end; the MSE [rad^2] over all those samples of all pieces, a locked axis's pieces
    excluded for that axis. A prediction that is not finite is a diverged piece (counted, left
    out of that model's MSE)."""
    sums: dict[str, np.ndarray] = {}
    counts: dict[str, np.ndarray] = {}
    diverged: dict[str, int] = {}
    pieces = 0
    hist = max(burn, history_needed(model), gray_box_delay, model_delay)
    for piece in ds.pieces():
        n = len(piece) - hist - 1
        if n < 1:
            continue
        w = NStepWindows.from_dataset(piece, n, len(piece), hist, where="free run")
        pieces += 1
        for k, v in _predictions(model, w, ds.ts, gray_box, truth_params, gray_box_delay, model_delay).items():
            sums.setdefault(k, np.zeros(2))
            counts.setdefault(k, np.zeros(2))
            diverged.setdefault(k, 0)
            err = (v - w.y) ** 2  # (1, n, 2)
            if not np.isfinite(err).all():
                diverged[k] += 1
                continue
            free = ~w.locked[0] if w.locked is not None else np.ones(2, dtype=bool)
            sums[k] += np.where(free, err[0].sum(axis=0), 0.0)
            counts[k] += np.where(free, n, 0)
    mse = {k: {a: (float(sums[k][j] / counts[k][j]) if counts[k][j] else None) for j, a in enumerate(_ANGLES)}
           for k in sums}
    return {"free_run": mse, "free_run_pieces": pieces, "free_run_diverged": diverged}


def evaluate(model: Any, ds: Any, p: ValidateParams, truth_params: Any | None = None, where: str = "validate",
             gray_box: Any | None = None, filter_params: Any | None = None, gray_box_delay: int = 0) -> Evaluation:
    """Predict ``p.n_step`` steps from every start of ``ds`` with ``model``, the gray box
    (``gray_box``: identified CE150Params, else the datasheet's) and (when ``truth_params`` is
    given) the truth — the identified gray box with its input delay ``gray_box_delay`` [samples]
    (:func:`~pipeline.identification.load_graybox_delay`); the model with its own ``input_delay``
    (``train.input_delay``) on rig data (none on generated data, whose inputs act at once);
    ``where`` prefixes errors about the data. ``p.start == "filter"`` needs
    ``filter_params`` (the reconstruct section's :class:`~pipeline.estimation.ekf.ReconstructParams`)."""
    from pipeline.plants.ce150 import CE150Nominal
    from pipeline.validation.causal import causal_states, settled

    t0 = time.perf_counter()
    model_delay = int(getattr(model, "input_delay", 0)) if p.source == "rig" else 0
    h = max(history_needed(model), gray_box_delay, model_delay)
    smoothed = NStepWindows.from_dataset(ds, p.n_step, p.stride, h, where=where)
    if p.start == "filter":
        if filter_params is None:
            raise ValidationError(f"{where}: validate.start 'filter' needs the filter's settings (the reconstruct section)")
        plant = CE150Nominal(gray_box) if gray_box is not None else CE150Nominal()
        filtered = causal_states(ds, plant, filter_params)
        w = NStepWindows.from_dataset(filtered, p.n_step, p.stride, h, where=where)
        keep = settled(filtered, w, p.burn_in_s)
        if not keep.any():
            raise ValidationError(f"{where}: no start after the first validate.burn_in_s = {p.burn_in_s:g} s of a piece")
        w, smoothed = w.take(keep), smoothed.take(keep)  # the same windows: only x0 differs
        start_data, burn = filtered, int(round(p.burn_in_s / ds.ts))
    else:
        w, start_data, burn = smoothed, ds, 0
    preds = _predictions(model, w, ds.ts, gray_box, truth_params, gray_box_delay, model_delay)
    by_h = _by_horizon(preds, w)  # (n, 2)
    mse = _at_n(by_h)
    ratio = {a: mse["gray_box"][a] / mse["black_box"][a] for a in _ANGLES}
    seed_ratio = {a: SEED_TABLE_2["gray_box"][a] / SEED_TABLE_2["black_box"][a] for a in _ANGLES}
    by_experiment: dict[str, Any] = {}
    windows: dict[str, int] = {}
    if w.experiment is not None:
        for name in sorted(set(w.experiment.tolist())):
            rows = w.experiment == name
            by_experiment[name], windows[name] = {}, int(rows.sum())
            for k, v in preds.items():
                e = mse_by_horizon(v, w, rows, exclude_locked=True)[-1]
                by_experiment[name][k] = {"psi": _number(e[0]), "phi": _number(e[1])}
    metrics = {
        "n_step": p.n_step, "units": "rad^2", "mse": mse,
        "mse_by_horizon": {k: {"psi": v[:, 0].tolist(), "phi": v[:, 1].tolist()} for k, v in by_h.items()},
        "by_experiment": by_experiment, "windows_by_experiment": windows,
        "samples": len(w), "family": model.family, "source": p.source, "split": p.split, "stride": p.stride,
        "start": p.start, "burn_in_s": p.burn_in_s if p.start == "filter" else 0.0, "locked_axes": "excluded",
        "gray_box_source": "identified" if gray_box is not None else "datasheet",
        "gray_box_input_delay": gray_box_delay if gray_box is not None else 0, "model_input_delay": model_delay,
        "ratio_gray_to_black": ratio, "seed_ratio_gray_to_black": seed_ratio,
        "beats_seed_ratios": {a: ratio[a] >= seed_ratio[a] for a in _ANGLES},
        "seed_table_2": SEED_TABLE_2, "seconds": round(time.perf_counter() - t0, 2),
    }
    metrics |= free_run(model, start_data, burn, gray_box, truth_params, gray_box_delay, model_delay)
    if p.start == "filter":  # the second, labelled column: the same windows from the RTS-smoothed state
        metrics["mse_smoother_start"] = _at_n(_by_horizon(
            _predictions(model, smoothed, ds.ts, gray_box, truth_params, gray_box_delay, model_delay), smoothed))
    if gray_box is not None:
        metrics["gray_box_datasheet"] = mse["gray_box_datasheet"]  # CONTRACTS: also at the top level
        metrics["ratio_gray_datasheet_to_black"] = {a: mse["gray_box_datasheet"][a] / mse["black_box"][a]
                                                    for a in _ANGLES}
    # Figure 15: the longest interactions piece (both axes move), every start, the n-step-ahead
    # prediction of each sample
    pool = np.ones(len(w), dtype=bool)
    if w.experiment is not None and (w.experiment == "interactions").any():
        pool = w.experiment == "interactions"
    runs, counts = np.unique(w.run[pool], return_counts=True)
    piece = runs[np.argmax(counts)]
    longest = w.run == piece
    cols = {"t": w.t[longest, -1], "run": np.full(int(longest.sum()), str(int(piece))),
            "psi": w.y[longest, -1, 0], "phi": w.y[longest, -1, 1]}
    for k, v in preds.items():
        cols[f"psi_{k}"] = v[longest, -1, 0]
        cols[f"phi_{k}"] = v[longest, -1, 1]
    horizon: dict[str, list[Any]] = {"horizon": list(range(1, p.n_step + 1))}
    for k, v in by_h.items():
        horizon[f"{k}_psi"] = v[:, 0].tolist()
        horizon[f"{k}_phi"] = v[:, 1].tolist()
    return Evaluation(metrics=metrics, traces=pl.DataFrame(cols), horizon=pl.DataFrame(horizon))

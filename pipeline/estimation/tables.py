"""EKF + RTS reconstruction of whole ingested tables: :func:`reconstruct_tables`.

Contract: for every table with the CE 150 columns (``psi``, ``phi``, ``u_m``, ``u_t``, ``run``),
each contiguous run (same log, segment and run id, consecutive ``k``, finite measurements) is
reconstructed with the nominal gray-box model — all runs of all tables in one vectorised pass
(:func:`pipeline.estimation.ekf.reconstruct_batch`); a locked axis is held at its reference. The
table gains ``x_<state>``, ``std_<state>`` (units of :data:`~pipeline.plants.ce150.STATE_UNITS`)
and ``cov`` (row-major 6x6), NaN outside the runs; tables of other plants come back unchanged.
The metrics (docs/reference.md, ``reports/metrics/reconstruct.json``): RMSE per state of filter
and smoother against ``true_<state>`` on generated tables, the NIS mean and its expectation on
generated and on rig tables, and the throughput of filter + smoother. All CE 150 tables must
share one Ts (:class:`~pipeline.estimation.ekf.EstimationError` otherwise).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import polars as pl

from pipeline.datasets.dataset import Dataset
from pipeline.estimation.ekf import EstimationError, ReconstructParams, consistency, reconstruct_batch, rmse
from pipeline.estimation.runs import contiguous_runs
from pipeline.plants.ce150 import STATE_NAMES, STATE_UNITS

__all__ = ["NEEDED", "TablesReconstruction", "lock_angles", "reconstruct_tables"]

#: The columns a table needs to be reconstructed.
NEEDED = ("psi", "phi", "u_m", "u_t", "run")


@dataclasses.dataclass(frozen=True, eq=False)
class TablesReconstruction:
    """The tables in their input order (reconstructed or unchanged), the metrics, the runs done."""

    datasets: list[Dataset]
    metrics: dict[str, Any]
    runs: int


def _runs(frame: pl.DataFrame) -> list[np.ndarray]:
    """Row indices of each contiguous run (same log, segment and run id, consecutive k)."""
    keys = [frame[c].to_numpy() for c in ("log", "segment", "run") if c in frame.columns]
    valid = np.all(np.isfinite(frame[["psi", "phi", "u_m", "u_t"]].to_numpy()), axis=1)
    return contiguous_runs(frame["k"].to_numpy(), keys=keys, valid=valid)


def lock_angles(frame: pl.DataFrame, rows: np.ndarray) -> np.ndarray:
    """(n, 2) lock angles of a run, NaN where the axis is free: a locked axis is held at its
    reference (the lock angle of the azimuth experiment, 0 for the elevation experiment)."""
    out = np.full((len(rows), 2), np.nan)
    for j, axis in enumerate(("psi", "phi")):
        if f"{axis}_locked" in frame.columns:
            locked = frame[f"{axis}_locked"].to_numpy()[rows]
            out[locked, j] = frame[f"{axis}_ref"].to_numpy()[rows][locked]
    return out


def _with_states(d: Dataset, runs: list[tuple[np.ndarray, Any]], params: ReconstructParams) -> Dataset:
    """``d`` with the smoothed states, their standard deviations and covariances of ``runs``."""
    n = d.frame.height
    xs, stds, covs = np.full((n, 6), np.nan), np.full((n, 6), np.nan), np.full((n, 36), np.nan)
    for rows, rec in runs:
        xs[rows] = rec.x_smooth  # copies out of the shared batch arrays
        covs[rows] = rec.P_smooth.reshape(len(rows), 36)
        stds[rows] = np.sqrt(np.clip(np.diagonal(rec.P_smooth, axis1=1, axis2=2), 0, None))
    extra = {f"x_{s}": xs[:, j] for j, s in enumerate(STATE_NAMES)}
    extra |= {f"std_{s}": stds[:, j] for j, s in enumerate(STATE_NAMES)}
    frame = d.frame.with_columns([pl.Series(k, v) for k, v in extra.items()]
                                 + [pl.Series("cov", covs, dtype=pl.Array(pl.Float64, 36))])
    units = {**d.units, **{f"x_{s}": u for s, u in STATE_UNITS.items()},
             **{f"std_{s}": u for s, u in STATE_UNITS.items()}}
    return Dataset(frame, d.ts, units, d.inputs, d.outputs, d.provenance.with_step("reconstruct", params))


def _metrics(datasets: list[Dataset], per_table: dict[int, list[tuple[np.ndarray, Any]]]) -> dict[str, Any]:
    """RMSE against the truth and NIS on generated tables, NIS on rig tables."""
    truth_cols = [f"true_{s}" for s in STATE_NAMES]
    gen_t, gen_s, gen_f, gen_recs, rig_recs = [], [], [], [], []
    for i, runs in per_table.items():
        frame, recs = datasets[i].frame, [rec for _, rec in runs]
        if all(c in frame.columns for c in truth_cols) and frame["source"][0] == "generated":
            xf = np.full((frame.height, 6), np.nan)
            for rows, rec in runs:
                xf[rows] = rec.x_filt
            gen_t.append(frame[truth_cols].to_numpy())
            gen_s.append(frame[[f"x_{s}" for s in STATE_NAMES]].to_numpy())
            gen_f.append(xf)
            gen_recs += recs
        elif frame["source"][0] == "rig":
            rig_recs += recs
    metrics: dict[str, Any] = {}
    if gen_t:
        truth, smooth, filt = np.vstack(gen_t), np.vstack(gen_s), np.vstack(gen_f)
        ok = np.all(np.isfinite(truth), axis=1) & np.all(np.isfinite(smooth), axis=1)
        metrics["rmse"] = {"filter": rmse(filt[ok], truth[ok]), "smoother": rmse(smooth[ok], truth[ok])}
        c = consistency(gen_recs)
        metrics["nis_mean"], metrics["nis_expected"], metrics["nis_ratio"] = c["nis_mean"], c["nis_expected"], c["ratio"]
    if rig_recs:
        c = consistency(rig_recs)
        metrics["nis_rig_mean"], metrics["nis_rig_ratio"] = c["nis_mean"], c["ratio"]
    return metrics


def reconstruct_tables(tables: Sequence[Dataset], params: ReconstructParams) -> TablesReconstruction:
    """Reconstruct every CE 150 table of ``tables`` (module docstring)."""
    jobs: list[tuple[int, np.ndarray]] = []  # (table index, row indices of one run)
    ys, us, locks, r_stds = [], [], [], []
    ts_values = set()
    for i, d in enumerate(tables):
        if not all(c in d.frame.columns for c in NEEDED):
            continue
        ts_values.add(round(d.ts, 12))
        psi_phi, inputs = d.frame[["psi", "phi"]].to_numpy(), d.frame[["u_m", "u_t"]].to_numpy()
        for rows in _runs(d.frame):
            jobs.append((i, rows))
            ys.append(psi_phi[rows])
            us.append(inputs[rows])
            locks.append(lock_angles(d.frame, rows))
            r_stds.append(params.r_std_rig if d.frame["source"][0] == "rig" else None)
    if len(ts_values) > 1:
        raise EstimationError(f"reconstruct: the CE 150 tables have different Ts {sorted(ts_values)}; expected one")
    t0 = time.perf_counter()
    recs = reconstruct_batch(ys, us, ts_values.pop(), params, locks=locks, r_stds=r_stds) if jobs else []
    seconds = time.perf_counter() - t0
    per_table: dict[int, list[tuple[np.ndarray, Any]]] = {}
    for (i, rows), rec in zip(jobs, recs, strict=True):
        per_table.setdefault(i, []).append((rows, rec))
    out = [_with_states(d, per_table[i], params) if i in per_table else d for i, d in enumerate(tables)]
    n_samples = sum(len(y) for y in ys)
    metrics = {"samples": n_samples, "seconds": round(seconds, 4),
               "samples_per_s": round(n_samples / seconds) if seconds > 0 else None} | _metrics(out, per_table)
    return TablesReconstruction(datasets=out, metrics=metrics, runs=len(jobs))

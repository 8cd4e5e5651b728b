"""Stage ``reconstruct``: full CE 150 state trajectories by EKF + RTS smoothing (seed 000, A4).

``python -m pipeline.stages.reconstruct PARAMS INTERIM_DIR OUT_DIR METRICS_JSON``

For every ingested table with the CE 150 columns (``psi``, ``phi``, ``u_m``, ``u_t``), each
contiguous run is reconstructed with the nominal gray-box model
(:func:`pipeline.estimation.ekf.reconstruct_batch`: all runs of all logs in one vectorised
pass). The table gains the smoothed state ``x_<state>``, its standard deviations ``std_<state>``
and the full smoothed covariance ``cov`` (row-major 6x6), and is written to
``OUT_DIR/<same name>.parquet``. Tables of other plants (``ingest.map`` logs) are copied as they
are. ``METRICS_JSON`` (docs/reference.md): RMSE per state of filter and smoother on generated data
(where ``/sim/state`` gives the truth), the NIS mean and its expectation on generated data,
the same NIS figures on rig data (``nis_rig_mean``: model mismatch shows here), and the
throughput ``samples_per_s`` of filter + smoother.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import polars as pl

from pipeline.atomic import atomic_dir, write_json
from pipeline.config import load_section
from pipeline.datasets.dataset import Dataset
from pipeline.errors import RigtwinError
from pipeline.estimation.ekf import (
    STATE_NAMES,
    ReconstructParams,
    consistency,
    reconstruct_batch,
    rmse,
)
from pipeline.estimation.runs import contiguous_runs
from pipeline.stages.common import run_stage

NEEDED = ("psi", "phi", "u_m", "u_t", "run")
STATE_UNITS = {"omega_m": "MU", "psi": "rad", "dpsi": "rad/s", "omega_t": "MU", "dphi": "rad/s", "phi": "rad"}


def _runs(frame: pl.DataFrame) -> list[np.ndarray]:
    """Row indices of each contiguous run (same log, segment and run id, consecutive k)."""
    keys = [frame[c].to_numpy() for c in ("log", "segment", "run") if c in frame.columns]
    valid = np.all(np.isfinite(frame[["psi", "phi", "u_m", "u_t"]].to_numpy()), axis=1)
    return contiguous_runs(frame["k"].to_numpy(), keys=keys, valid=valid)


def _locks(frame: pl.DataFrame, rows: np.ndarray) -> np.ndarray:
    """(n, 2) lock angles of a run, NaN where the axis is free: a locked axis is held at its
    reference (the lock angle of the azimuth experiment, 0 for the elevation experiment)."""
    out = np.full((len(rows), 2), np.nan)
    for j, axis in enumerate(("psi", "phi")):
        if f"{axis}_locked" in frame.columns:
            locked = frame[f"{axis}_locked"].to_numpy()[rows]
            out[locked, j] = frame[f"{axis}_ref"].to_numpy()[rows][locked]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.stages.reconstruct", description=__doc__.splitlines()[0])
    ap.add_argument("params", type=Path)
    ap.add_argument("interim", type=Path)
    ap.add_argument("out_dir", type=Path)
    ap.add_argument("metrics", type=Path)
    args = ap.parse_args(argv)

    def body() -> None:
        params: ReconstructParams = load_section(args.params, "reconstruct")
        files = sorted(args.interim.glob("*.parquet"))
        if not files:
            raise RigtwinError(f"reconstruct: no ingested tables in {args.interim}")
        tables = [(f, Dataset.read_parquet(f)) for f in files]
        jobs = []  # (table index, row indices of one run)
        ys, us, locks, r_stds = [], [], [], []
        ts_values = set()
        for i, (f, d) in enumerate(tables):
            if not all(c in d.frame.columns for c in NEEDED):
                continue
            ts_values.add(round(d.ts, 12))
            for rows in _runs(d.frame):
                jobs.append((i, rows))
                ys.append(d.frame[["psi", "phi"]].to_numpy()[rows])
                us.append(d.frame[["u_m", "u_t"]].to_numpy()[rows])
                locks.append(_locks(d.frame, rows))
                r_stds.append(params.r_std_rig if d.frame["source"][0] == "rig" else None)
        if len(ts_values) > 1:
            raise RigtwinError(f"reconstruct: the CE 150 tables have different Ts {sorted(ts_values)}; expected one")
        t0 = time.perf_counter()
        recs = reconstruct_batch(ys, us, ts_values.pop(), params, locks=locks, r_stds=r_stds) if jobs else []
        seconds = time.perf_counter() - t0
        n_samples = sum(len(y) for y in ys)
        per_table: dict[int, list] = {}
        for (i, rows), rec in zip(jobs, recs, strict=True):
            per_table.setdefault(i, []).append((rows, rec))
        gen_f, gen_s, gen_t, gen_recs, rig_recs = [], [], [], [], []
        with atomic_dir(args.out_dir) as out:
            for i, (f, d) in enumerate(tables):
                frame = d.frame
                if i in per_table:
                    n = frame.height
                    xs, stds, covs = np.full((n, 6), np.nan), np.full((n, 6), np.nan), np.full((n, 36), np.nan)
                    xf = np.full((n, 6), np.nan)
                    for rows, rec in per_table[i]:
                        xs[rows], xf[rows] = rec.x_smooth, rec.x_filt  # copies out of the shared batch arrays
                        covs[rows] = rec.P_smooth.reshape(len(rows), 36)
                        stds[rows] = np.sqrt(np.clip(np.diagonal(rec.P_smooth, axis1=1, axis2=2), 0, None))
                    extra = {f"x_{s}": xs[:, j] for j, s in enumerate(STATE_NAMES)}
                    extra |= {f"std_{s}": stds[:, j] for j, s in enumerate(STATE_NAMES)}
                    frame = frame.with_columns([pl.Series(k, v) for k, v in extra.items()]
                                               + [pl.Series("cov", covs, dtype=pl.Array(pl.Float64, 36))])
                    truth = [f"true_{s}" for s in STATE_NAMES]
                    recs_i = [rec for _, rec in per_table[i]]
                    if all(c in frame.columns for c in truth) and frame["source"][0] == "generated":
                        gen_t.append(frame[truth].to_numpy())
                        gen_s.append(xs)
                        gen_f.append(xf)
                        gen_recs += recs_i
                    elif frame["source"][0] == "rig":
                        rig_recs += recs_i
                    units = {**d.units, **{f"x_{s}": u for s, u in STATE_UNITS.items()},
                             **{f"std_{s}": u for s, u in STATE_UNITS.items()}}
                    d = Dataset(frame, d.ts, units, d.inputs, d.outputs, d.provenance.with_step("reconstruct", params))
                d.to_parquet(out / f.name)
        metrics: dict = {"samples": n_samples, "seconds": round(seconds, 4),
                         "samples_per_s": round(n_samples / seconds) if seconds > 0 else None}
        if gen_t:
            truth, smooth, filt = np.vstack(gen_t), np.vstack(gen_s), np.vstack(gen_f)
            ok = np.all(np.isfinite(truth), axis=1) & np.all(np.isfinite(smooth), axis=1)
            metrics["rmse"] = {"filter": rmse(filt[ok], truth[ok]), "smoother": rmse(smooth[ok], truth[ok])}
            c = consistency(gen_recs)
            metrics["nis_mean"], metrics["nis_expected"] = c["nis_mean"], c["nis_expected"]
            metrics["nis_ratio"] = c["ratio"]
        if rig_recs:
            c = consistency(rig_recs)
            metrics["nis_rig_mean"], metrics["nis_rig_ratio"] = c["nis_mean"], c["ratio"]
        write_json(args.metrics, metrics)
        print(f"reconstruct: {len(jobs)} runs, {n_samples} samples in {seconds:.2f} s "
              f"({metrics['samples_per_s']} samples/s) -> {args.out_dir}")

    return run_stage("reconstruct", body)


if __name__ == "__main__":
    sys.exit(main())

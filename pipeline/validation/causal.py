"""Causal start states for the n-step predictor: the forward EKF over the split being validated.

Contract: :func:`causal_states` runs the extended Kalman filter of :mod:`pipeline.estimation.ekf`
(the forward pass only is used: ``x(k|k)`` sees the measurements up to ``k`` and nothing after) with
the given gray-box model — the identified one in the ``validate`` stage — over every contiguous
piece of a dataset (a piece of the test split: the filter starts at the piece's first sample from
the rest state at the measured angles, with the reconstruct section's noise settings, the rig's
measurement noise for rig data, and the piece's mechanical locks). It returns the dataset with the
``x_*`` columns replaced by the filtered states and a column ``since_start``: samples since the
piece's first sample (the ``validate`` stage starts no prediction in a piece's first
``validate.burn_in_s`` seconds, while the filter settles: :func:`settled` says which windows start
after it; the identification uses the same for ``identify.burn_in_s``). Writes nothing.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import polars as pl

from pipeline.plants.ce150 import STATE_NAMES

__all__ = ["causal_states", "settled", "SINCE_START"]

SINCE_START = "since_start"


def causal_states(ds: Any, plant: Any, params: Any) -> Any:
    """``ds`` with ``x_*`` from the forward EKF of ``plant`` (a CE150Nominal) and ``since_start``."""
    from pipeline.datasets.dataset import Dataset
    from pipeline.estimation.ekf import reconstruct_batch
    from pipeline.estimation.tables import lock_angles

    frame = ds.frame
    n = frame.height
    bounds = ds.piece_bounds()
    y, u = frame[["psi", "phi"]].to_numpy(), frame[["u_m", "u_t"]].to_numpy()
    rig = frame["source"].to_numpy() == "rig" if "source" in frame.columns else np.zeros(n, dtype=bool)
    ys, us, locks, r_stds = [], [], [], []
    for a, b in bounds:
        rows = np.arange(a, b)
        ys.append(y[a:b])
        us.append(u[a:b])
        locks.append(lock_angles(frame, rows))
        r_stds.append(params.r_std_rig if rig[a] else None)
    recs = reconstruct_batch(ys, us, ds.ts, params, plant=plant, locks=locks, r_stds=r_stds) if bounds else []
    x = np.full((n, 6), np.nan)
    since = np.zeros(n, dtype=np.int64)
    for (a, b), rec in zip(bounds, recs, strict=True):
        x[a:b] = rec.x_filt
        since[a:b] = np.arange(b - a)
    cols = [pl.Series(f"x_{s}", x[:, j]) for j, s in enumerate(STATE_NAMES)] + [pl.Series(SINCE_START, since)]
    return Dataset(frame.with_columns(cols), ds.ts, ds.units, ds.inputs, ds.outputs,
                   ds.provenance.with_step("causal_states", params))


def settled(filtered: Any, w: Any, burn_in_s: float) -> np.ndarray:
    """Which windows of ``w`` (n-step windows built on ``filtered``, :func:`causal_states`'s output)
    start ``burn_in_s`` seconds or more after their piece's first sample: the filter has settled."""
    return filtered.frame[SINCE_START].to_numpy()[w.k0_row] >= int(round(burn_in_s / float(filtered.ts)))

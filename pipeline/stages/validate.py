"""Stage ``validate``: the n-step-ahead predictor of the trained model vs the gray-box model
(seed paper 000, section 3.4, Figures 13-15, Table 2).

``python -m pipeline.stages.validate PARAMS SPLITS_DIR MODEL_DIR METRICS_JSON OUT_DIR``

On ``SPLITS_DIR/<validate.source>/<validate.split>.parquet`` (default: the rig's test split),
from every start ``k0`` (every ``validate.stride`` samples) the trained model of ``MODEL_DIR``
(the black box), the nominal gray-box model and — on the virtual rig — its truth (``rig.truth``)
predict ``validate.n_step`` steps from the reconstructed state on the measured inputs
(:mod:`pipeline.validation.nstep`). Writes ``METRICS_JSON`` (docs/reference.md: ``n_step``, ``units``,
``mse`` per model and angle at ``n_step``, ``mse_by_horizon``, ``samples``; also the gray/black
ratios beside the seed's and whether ours reach them), ``OUT_DIR/traces.parquet`` (the longest
piece: measured angles and each model's ``n_step``-ahead prediction of them, Figure 15) and
``OUT_DIR/horizon.csv`` (error vs horizon, a DVC plot).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from pipeline.atomic import atomic_dir, write_json
from pipeline.config import load_section
from pipeline.errors import RigtwinError
from pipeline.stages.common import run_stage
from pipeline.validation.params import SEED_TABLE_2, ValidateParams


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.stages.validate", description=__doc__.splitlines()[0])
    for name in ("params", "splits", "model_dir", "metrics", "out_dir"):
        ap.add_argument(name, type=Path)
    args = ap.parse_args(argv)

    def body() -> None:
        import numpy as np
        import polars as pl

        from pipeline.config import RigParams
        from pipeline.datasets.dataset import Dataset
        from pipeline.models import load_model
        from pipeline.validation import (
            NStepWindows,
            history_needed,
            mse_by_horizon,
            predict_gray_box,
            predict_model,
            predict_truth,
        )

        p: ValidateParams = load_section(args.params, "validate")
        rig: RigParams = load_section(args.params, "rig")
        path = args.splits / p.source / f"{p.split}.parquet"
        if not path.is_file():
            raise RigtwinError(f"validate: {path}: no such split (run the split stage first)")
        if not (args.model_dir / "config.json").is_file():
            raise RigtwinError(f"validate: {args.model_dir}: no trained model (run the train stage first)")
        t0 = time.perf_counter()
        model = load_model(args.model_dir)
        ds = Dataset.read_parquet(path)
        w = NStepWindows.from_dataset(ds, p.n_step, p.stride, history_needed(model), where=f"validate: {path}")
        preds = {"black_box": predict_model(model, w), "gray_box": predict_gray_box(w, ts=ds.ts)}
        if p.truth and p.source == "rig":
            from pipeline.plants.base import load_params
            from pipeline.plants.ce150 import CE150TruthParams

            params = CE150TruthParams() if rig.truth is None else load_params(CE150TruthParams, rig.truth, "truth")
            preds["truth"] = predict_truth(w, params, ts=ds.ts)
        by_h = {k: mse_by_horizon(v, w) for k, v in preds.items()}  # (n, 2)
        mse = {k: {"psi": float(v[-1, 0]), "phi": float(v[-1, 1])} for k, v in by_h.items()}
        ratio = {a: mse["gray_box"][a] / mse["black_box"][a] for a in ("psi", "phi")}
        seed_ratio = {a: SEED_TABLE_2["gray_box"][a] / SEED_TABLE_2["black_box"][a] for a in ("psi", "phi")}
        metrics = {
            "n_step": p.n_step, "units": "rad^2", "mse": mse,
            "mse_by_horizon": {k: {"psi": v[:, 0].tolist(), "phi": v[:, 1].tolist()} for k, v in by_h.items()},
            "samples": len(w), "family": model.family, "source": p.source, "split": p.split, "stride": p.stride,
            "ratio_gray_to_black": ratio, "seed_ratio_gray_to_black": seed_ratio,
            "beats_seed_ratios": {a: ratio[a] >= seed_ratio[a] for a in ("psi", "phi")},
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
        horizon = {"horizon": list(range(1, p.n_step + 1))}
        for k, v in by_h.items():
            horizon[f"{k}_psi"] = v[:, 0].tolist()
            horizon[f"{k}_phi"] = v[:, 1].tolist()
        with atomic_dir(args.out_dir) as tmp:
            pl.DataFrame(cols).write_parquet(tmp / "traces.parquet")
            pl.DataFrame(horizon).write_csv(tmp / "horizon.csv")
        write_json(args.metrics, metrics)
        line = ", ".join(f"{k} psi {v['psi']:.3e} phi {v['phi']:.3e}" for k, v in mse.items())
        print(f"validate: {p.n_step}-step MSE on {path} ({len(w)} starts) [rad^2]: {line}; gray/black "
              f"psi {ratio['psi']:.1f}x (seed {seed_ratio['psi']:.2f}x), phi {ratio['phi']:.1f}x "
              f"(seed {seed_ratio['phi']:.2f}x)")

    return run_stage("validate", body)


if __name__ == "__main__":
    sys.exit(main())

"""The benchmarks case's evaluation: every trained model on every official test set (cases/benchmarks/dvc.yaml).

Contract
--------
:func:`evaluate_models`: each model on each official test set by the benchmark protocol
(:func:`~pipeline.sysid.fit.score`: only ``u`` and ``y[:n_init]`` given, RMSE over ``y[n_init:]``
in the benchmark's unit), mean/std over seeds (:func:`family_summary`: a seed
whose free run diverges on a test record is reported as diverged, never averaged away), beside the published figures and
the peers' equal-budget figures (benchmarks/sysid_peers.py's results file, a committed input);
the ``reports/benchmarks.json`` document of docs/benchmarks.md, and the predictions (npz).
The test records are read here only. :func:`family_summary` is one family's entry; ``_peers``
reads benchmarks/sysid_peers.py's results file and refuses a malformed one naming the entry.
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.atomic import read_json, write_json
from pipeline.sysid.case import _manifest, _record, load_trained
from pipeline.sysid.catalog import BENCHMARKS, NEURAL_BASELINES, PUBLISHED
from pipeline.sysid.fit import score, simulate_record
from pipeline.sysid.params import BenchmarksParams, BenchmarksSizes
from pipeline.sysid.source import BenchmarkDataError

__all__ = ["evaluate_models", "family_summary"]

_log = logging.getLogger(__name__)


def _peers(path: str | os.PathLike | None) -> tuple[dict, dict]:
    """The results of benchmarks/sysid_peers.py (``--json-out``): per test, per peer; and its budget/CPU.
    A model that kept no weights within the budget has ``rmse`` null and its reason in ``failed``."""
    if path is None:
        return {}, {}
    doc = read_json(path, error=BenchmarkDataError, what="peer results")
    if not isinstance(doc, dict) or not isinstance(doc.get("results"), dict):
        raise BenchmarkDataError(f"{path}: results: expected a mapping of test sets (benchmarks/sysid_peers.py "
                                 f"--json-out), got {type(doc.get('results') if isinstance(doc, dict) else doc).__name__}")
    for test, peers in doc["results"].items():
        for peer, v in peers.items():
            ok = isinstance(v, dict) and isinstance(v.get("seconds"), (int, float)) and (
                isinstance(v.get("rmse"), (int, float)) or (v.get("rmse") is None and isinstance(v.get("failed"), str)))
            if not ok:
                raise BenchmarkDataError(f"{path}: results.{test}.{peer}: expected numbers rmse and seconds (rmse null "
                                         f"only with the reason in 'failed')")
    return doc["results"], {"budget_s": doc.get("budget_s"), "cpu": doc.get("cpu")}


def family_summary(per_seed: list[dict]) -> dict:
    """One family's entry of ``ours``: mean and sample std over its seeds' test RMSE; a seed whose free
    run diverged has ``rmse`` None, and then the family's ``mean`` and ``std`` are None too (a mean
    over the other seeds would report a partial result as the whole) with ``diverged`` counting them."""
    diverged = sum(1 for s in per_seed if s["rmse"] is None)
    if diverged:
        return {"mean": None, "std": None, "diverged": diverged, "seeds": per_seed}
    values = np.array([s["rmse"] for s in per_seed], dtype=float)
    return {"mean": float(values.mean()), "std": float(values.std(ddof=1)) if len(values) > 1 else 0.0,
            "diverged": 0, "seeds": per_seed}


def evaluate_models(params: BenchmarksParams, sizes: BenchmarksSizes, data_dir: str | os.PathLike,
                    models_dir: str | os.PathLike, out: str | os.PathLike,
                    predictions: str | os.PathLike | None = None, peers: str | os.PathLike | None = None) -> dict:
    """``reports/benchmarks.json`` (module docstring) from the trained models; returns the document.
    ``peers``: benchmarks/sysid_peers.py's results file, shown beside ours (``peers``, ``peers_run``)."""
    data_dir, models_dir = Path(data_dir), Path(models_dir)
    peer_results, peer_run = _peers(peers)
    manifest = _manifest(data_dir)
    timing_file = models_dir / "timing.json"
    timing = read_json(timing_file, error=BenchmarkDataError, what="training times")["models"] if timing_file.is_file() else {}
    doc: dict[str, Any] = {}
    arrays: dict[str, np.ndarray] = {}
    for bench in sizes.benchmarks:
        b = BENCHMARKS[bench]
        for test in b.tests:
            rec = _record(data_dir, manifest, bench, test)
            ours: dict[str, Any] = {}
            for family in sizes.families:
                per_seed = []
                for seed in params.seeds:
                    folder = models_dir / bench / family / f"seed{seed}"
                    model = load_trained(folder)
                    fitted = read_json(folder / "fit.json", error=BenchmarkDataError, what="fit summary")
                    rmse = score(model, rec.u, rec.y, rec.n_init, b.scale)
                    diverged = not math.isfinite(rmse)
                    if diverged:
                        _log.warning("%s/%s/seed%d: the free run over %s diverges (RMSE %s)", bench, family, seed, test, rmse)
                    per_seed.append({"seed": seed, "rmse": None if diverged else rmse, "diverged": diverged,
                                     "val_rmse": fitted["best_val_rmse"],
                                     "train_seconds": timing.get(f"{bench}/{family}/seed{seed}"),
                                     "parameters": fitted["parameters"]})
                    if predictions is not None:
                        arrays[f"{test}/{family}/seed{seed}"] = simulate_record(model, rec.u, rec.y, rec.n_init)[:, 0]
                ours[family] = family_summary(per_seed)
            published = {k: v for k, v in PUBLISHED[test].items()}
            best_neural = min(float(published[k]) for k in NEURAL_BASELINES)
            finite = [v["mean"] for v in ours.values() if v["mean"] is not None]
            best_ours = min(finite) if finite else None
            doc[test] = {"unit": b.unit, "scale": b.scale, "ts": rec.ts, "n_init": rec.n_init, "samples": len(rec.y),
                         "ours": ours,
                         "published": published, "peers": peer_results.get(test, {}), "peers_run": peer_run,
                         "best_ours": best_ours,
                         "ratio_to_best_neural_baseline": None if best_ours is None else best_ours / best_neural,
                         "ratio_to_sota": None if best_ours is None else best_ours / float(published["sota"])}
            if predictions is not None:
                arrays[f"{test}/measured"] = rec.y[rec.n_init:, 0]
    write_json(out, doc)
    if predictions is not None:
        tmp = Path(predictions)
        tmp.parent.mkdir(parents=True, exist_ok=True)
        with open(str(tmp) + ".part", "wb") as fh:
            np.savez_compressed(fh, **arrays)
        os.replace(str(tmp) + ".part", tmp)
    return doc

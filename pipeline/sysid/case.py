"""The benchmarks case's steps (cases/benchmarks/dvc.yaml): import, split, train (evaluate: :mod:`pipeline.sysid.evaluate`).

Contract
--------
- :func:`import_benchmarks`: every benchmark of the profile from verified files through the
  official loader (:func:`~pipeline.sysid.source.load_benchmark`) to ``OUT/<benchmark>/<record>.mcap``
  (:mod:`~pipeline.sysid.records`) and ``OUT/manifest.json`` (records, samples, Ts, windows, the
  MCAP files' and the sources' SHA-256), written as one folder atomically.
- :func:`make_split`: the official split, and the validation record carved from the **end of the
  training record** (``val_fraction``; its first ``n_past`` samples overlap the training part and
  serve only as the initial-state window); test records as the loader gives them. ``split.json``.
- :func:`train_models`: every (benchmark, family, seed) of the profile, trained by
  :func:`~pipeline.sysid.fit.fit` on the training part, best weights on the validation record
  among those that simulate the whole training record without diverging;
  ``OUT/<benchmark>/<family>/seed<k>/`` = ``config.json``, ``weights.safetensors``, ``fit.json``.
  Runs on ``workers`` processes (one thread each); a model's result does not depend on them.
- evaluation on the official test sets: :mod:`pipeline.sysid.evaluate` (its own module, so that a
  change there reruns the evaluation only, never the training).
The test records are read by :func:`pipeline.sysid.evaluate.evaluate_models` only.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file
from safetensors.torch import save as safetensors_bytes

from pipeline.atomic import atomic_dir, read_json, write_json
from pipeline.models.io import canonical_safetensors
from pipeline.sysid.catalog import BENCHMARKS
from pipeline.sysid.fit import FitSettings, fit
from pipeline.sysid.models import IOModel, build, from_config
from pipeline.sysid.params import BenchmarksParams, BenchmarksSizes
from pipeline.sysid.records import read_record, write_benchmark
from pipeline.sysid.source import BenchmarkDataError, Record, load_benchmark

__all__ = ["import_benchmarks", "make_split", "train_models", "load_trained", "FORMAT"]

_log = logging.getLogger(__name__)
FORMAT = "rigtwin-benchmarks/1"


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def import_benchmarks(params: BenchmarksParams, sizes: BenchmarksSizes, out_dir: str | os.PathLike) -> dict:
    """Import the profile's benchmarks into ``out_dir`` (module docstring); returns the manifest."""
    root = None if params.data is None else Path(params.data)
    datas = [load_benchmark(name, root) for name in sizes.benchmarks]   # every file checked before anything is written
    manifest: dict[str, Any] = {"format": FORMAT, "benchmarks": {}}
    with atomic_dir(out_dir) as tmp:
        for data in datas:
            name = data.benchmark.name
            paths = write_benchmark(data, tmp / name)
            records = {}
            for p, r in zip(paths, (*data.train, *data.tests.values())):
                records[r.name] = {"file": f"{name}/{p.name}", "role": r.role, "samples": len(r.y), "ts": r.ts,
                                   "n_init": r.n_init, "sha256": _sha(p)}
            manifest["benchmarks"][name] = {"records": records, "sources": data.sha256,
                                            "unit": data.benchmark.unit, "citation": data.benchmark.citation}
        write_json(tmp / "manifest.json", manifest)
    return manifest


def _manifest(data_dir: Path) -> dict:
    return read_json(data_dir / "manifest.json", error=BenchmarkDataError, what="benchmark manifest", fmt=FORMAT)


def make_split(params: BenchmarksParams, data_dir: str | os.PathLike, out: str | os.PathLike) -> dict:
    """The split document (module docstring), written to ``out``."""
    data_dir = Path(data_dir)
    manifest = _manifest(data_dir)
    doc: dict[str, Any] = {"format": FORMAT, "benchmarks": {}}
    for name, entry in manifest["benchmarks"].items():
        setup = params.setup[name]
        parts = []
        for rec_name, rec in entry["records"].items():
            if rec["role"] != "train":
                continue
            n = rec["samples"]
            cut = int(round(n * (1.0 - setup.val_fraction)))
            if cut - setup.n_past < setup.n_past + setup.horizon or n - cut < setup.n_past:
                raise BenchmarkDataError(f"{name}: record {rec_name} of {n} samples: val_fraction {setup.val_fraction} "
                                         f"leaves too little for training windows of {setup.n_past + setup.horizon} "
                                         f"or validation")
            parts.append({"record": rec_name, "train": [0, cut], "val": [cut - setup.n_past, n],
                          "val_scored_from": cut})
        tests = {k: {"record": k, "n_init": r["n_init"]} for k, r in entry["records"].items() if r["role"] == "test"}
        doc["benchmarks"][name] = {"train": parts, "tests": tests, "n_past": setup.n_past}
    write_json(out, doc)
    return doc


def _record(data_dir: Path, manifest: dict, bench: str, rec: str) -> Record:
    entry = manifest["benchmarks"][bench]["records"][rec]
    path = data_dir / entry["file"]
    if _sha(path) != entry["sha256"]:
        raise BenchmarkDataError(f"{path}: sha256: expected {entry['sha256']} (manifest.json), got {_sha(path)}")
    return read_record(path)


def _train_one(job: dict) -> dict:
    """One (benchmark, family, seed): train and save (runs in a worker process)."""
    torch.set_num_threads(1)
    out = Path(job["out"])
    model = build(job["family"], job["ts"], job["structure"], job["n_past"])
    settings = FitSettings(**job["settings"])
    result = fit(model, job["train"], job["val"], settings, label=job["label"], stability=job["stability"])
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    with atomic_dir(out) as tmp:
        (tmp / "config.json").write_text(json.dumps({"format": FORMAT, **model.config()}, indent=2) + "\n")
        (tmp / "weights.safetensors").write_bytes(canonical_safetensors(safetensors_bytes(state, metadata={
            "family": model.family, "format": FORMAT})))
        write_json(tmp / "fit.json", {"best_val_rmse": result.best_val_rmse * job["scale"], "unit": job["unit"],
                                      "best_iteration": result.best_iteration, "iterations": result.iterations,
                                      "diverged": result.diverged,
                                      "parameters": model.parameter_count(), "settings": job["settings"],
                                      "history": result.history})
    return {"label": job["label"], "val": result.best_val_rmse * job["scale"], "seconds": result.seconds}


def _structure(family: str, setup: Any) -> dict:
    if family == "pnarx":
        extra: dict[str, Any] = {} if setup.pnarx_terms is None else {"terms": setup.pnarx_terms}
        if setup.pnarx_nonlinear is not None:
            extra["nonlinear"] = list(setup.pnarx_nonlinear)
        return {"na": setup.pnarx_lags[0], "nb": setup.pnarx_lags[1], "degree": setup.pnarx_degree, **extra}
    if family == "narx":
        return {"hidden": list(setup.hidden)}
    extra = {"increments": setup.increments} if family == "nnss" else {}
    return {"nx": setup.nx, "hidden": list(setup.hidden), **extra}


def train_models(params: BenchmarksParams, sizes: BenchmarksSizes, data_dir: str | os.PathLike,
                 split: str | os.PathLike, out_dir: str | os.PathLike, *, workers: int | None = None) -> list[dict]:
    """Train the profile's models into ``out_dir`` (module docstring); returns one summary per model."""
    data_dir = Path(data_dir)
    manifest = _manifest(data_dir)
    plan = read_json(split, error=BenchmarkDataError, what="benchmark split", fmt=FORMAT)
    jobs = []
    with atomic_dir(out_dir) as tmp:
        for bench in sizes.benchmarks:
            if bench not in plan["benchmarks"]:
                raise BenchmarkDataError(f"{split}: benchmarks: expected an entry for {bench!r} (rerun the split stage)")
            b, setup, entry = BENCHMARKS[bench], params.setup[bench], plan["benchmarks"][bench]
            train, val, stability = [], None, None
            for part in entry["train"]:
                r = _record(data_dir, manifest, bench, part["record"])
                a, c = part["train"]
                train.append((r.u[a:c], r.y[a:c]))
                va, vb = part["val"]
                val = (r.u[va:vb], r.y[va:vb]) if val is None else val
                stability = (r.u, r.y) if stability is None else stability   # the whole training record
                ts = r.ts
            for family in sizes.families:
                for seed in params.seeds:
                    lr = setup.lr_for(family)
                    settings = FitSettings(iterations=sizes.iterations, batch_size=setup.batch_size,
                                           horizon=setup.horizon, lr=lr, lr_final=lr / 10,
                                           val_every=params.val_every, seed=seed, threads=1,
                                           refine=setup.refine_for(family))
                    jobs.append({"label": f"{bench}/{family}/seed{seed}", "family": family, "ts": ts,
                                 "structure": _structure(family, setup), "n_past": setup.n_past,
                                 "settings": asdict(settings), "train": train, "val": val,
                                 "stability": stability, "scale": b.scale,
                                 "unit": b.unit, "out": str(tmp / bench / family / f"seed{seed}")})
        workers = max(1, min(workers or (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1),
                             len(jobs)))
        t0 = time.monotonic()
        _log.info("train: %d models on %d worker(s)", len(jobs), workers)
        if workers == 1:
            results = [_train_one(j) for j in jobs]
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                results = []
                for r in pool.map(_train_one, jobs):
                    results.append(r)
                    _log.info("train: %s done (%d/%d): val RMSE %.4g, %.0f s; %.0f s elapsed", r["label"],
                              len(results), len(jobs), r["val"], r["seconds"], time.monotonic() - t0)
        write_json(tmp / "timing.json", {"workers": workers, "wall_seconds": round(time.monotonic() - t0, 1),
                                         "models": {r["label"]: round(r["seconds"], 2) for r in results}})
    return results


def load_trained(folder: str | os.PathLike) -> IOModel:
    """A model folder written by :func:`train_models`."""
    folder = Path(folder)
    cfg = read_json(folder / "config.json", error=BenchmarkDataError, what="benchmark model config", fmt=FORMAT)
    model = from_config(cfg)
    try:
        state = load_file(folder / "weights.safetensors")
    except Exception as exc:  # noqa: BLE001 - safetensors raises its own errors for a bad file
        raise BenchmarkDataError(f"{folder / 'weights.safetensors'}: cannot read: {exc}") from None
    model.load_state_dict(state)
    model.eval()
    return model

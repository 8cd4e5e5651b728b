"""The flight case's steps (cases/flight/dvc.yaml): generate, import, ingest, train, validate.

Contract
--------
- :func:`generate_hover`: every hover experiment the params name (seed 001's protocol: +-5 %
  cyclic steps to train, 5 % doublets to test) simulated on the Lynx hover model
  (:mod:`pipeline.plants.hover`) and written by its flight data recorder, one MCAP per
  experiment, and ``manifest.json`` (records, role, samples, seed, SHA-256 of every file); one folder,
  written atomically. Without ``hover`` in the profile's sources: a manifest saying so.
- :func:`import_px4`: the configured PX4 log, verified by SHA-256 (:func:`~pipeline.flight.catalog.locate_log`),
  imported to ``log.mcap`` (:func:`pipeline.logs.ulog.import_ulog`) with ``manifest.json``.
- :func:`ingest`: the networks' records. ``hover``: per network its input and outputs from each
  recorder file (the manifest's digests checked first); ``px4``: the log's channels on one grid
  (:func:`~pipeline.flight.px4.px4_channels`), cut into consecutive windows, the first windows
  train, the next validate, the last test (time order, never shuffled). ``records.npz`` (keys
  ``SOURCE/NET/ROLE/I/u`` and ``.../y``) and ``data.json`` (what each record is, the PX4 log's
  flight states and how much each channel moves).
- :func:`tune_all` (on request, ``flight.tune.enabled``): a grid of hidden sizes and learning rates
  per family, each trained once (seed 0), scored on the validation records; the best per network.
- :func:`train_all`: every (source, network, family, seed) of the profile trained by
  :func:`~pipeline.flight.fit.fit_network` on its training records (the validation records, where
  there are, pick the weights); ``OUT/SOURCE/NET/FAMILY/seedK/`` (the model folder of
  :func:`pipeline.models.io.save_model`, whose metrics.json holds the fit) and ``OUT/timing.json``.
- :func:`validate_all`: each model on its training and test records, free run and one step;
  ``reports/metrics/flight.json`` (docs/flight.md: per family the mean over seeds and each
  seed's figures; beside the families, ``arx``: the linear baseline of :mod:`pipeline.flight.linear`
  on the Narendra family's regressors, least squares on the training records, no seeds) and the
  predictions (npz) for the report. Test records are read here only.
"""

from __future__ import annotations

import io
import json
import logging
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.atomic import atomic_dir, read_json, write_bytes, write_json
from pipeline.datasets.dataset import file_sha256
from pipeline.flight.catalog import FlightDataError, locate_log
from pipeline.flight.fit import (FitSettings, build_network, fit_network, narx_lags, predict, score_predictions,
                                 scores, start_index, weight_count)
from pipeline.flight.linear import fit_arx
from pipeline.flight.params import FlightParams, FlightSizes
from pipeline.flight.px4 import excitation, flight_windows, px4_channels
from pipeline.logs.ulog import import_ulog
from pipeline.models.io import load_model, save_model
from pipeline.plants.base import load_params as load_plant_params
from pipeline.plants.hover import HoverParams, simulate
from pipeline.plants.hover.recorder import read_fdr, write_fdr

__all__ = ["FORMAT", "BASELINE", "generate_hover", "import_px4", "ingest", "tune_all", "train_all", "validate_all",
           "load_records"]

_log = logging.getLogger(__name__)
FORMAT = "rigtwin-flight/1"
#: ``flight.json``'s key, beside the families, of the linear baseline (:mod:`pipeline.flight.linear`).
BASELINE = "arx"



def _manifest(folder: Path, what: str) -> dict:
    return read_json(folder / "manifest.json", error=FlightDataError, what=what, fmt=FORMAT)


# -- generate / import -----------------------------------------------------------------------

def generate_hover(params: FlightParams, sizes: FlightSizes, out_dir: str | os.PathLike) -> dict:
    """The hover experiments as recorder files in ``out_dir`` (module docstring); returns the manifest."""
    manifest: dict[str, Any] = {"format": FORMAT, "source": "hover", "records": {}}
    with atomic_dir(out_dir) as tmp:
        if "hover" in sizes.sources:
            plant = load_plant_params(HoverParams, dict(params.hover.plant), where="flight.hover.plant")
            h = params.hover
            # one noise realisation per experiment, numbered train, test, then val: listing validation
            # records (flight.tune) leaves the training and test records' noise as it was
            roles = {**{n: "train" for n in h.train}, **{n: "test" for n in h.test}, **{n: "val" for n in h.val}}
            for i, (name, role) in enumerate(roles.items()):
                seed = h.seed * 1000 + i
                rec = simulate(name, plant, seed)
                path = write_fdr(rec, tmp / f"{name}.mcap")
                manifest["records"][name] = {"file": path.name, "role": role, "samples": len(rec.t), "seed": seed,
                                             "sha256": file_sha256(path)}
        else:
            manifest["skipped"] = "hover is not a source of this profile"
        write_json(tmp / "manifest.json", manifest)
    return manifest


def import_px4(params: FlightParams, sizes: FlightSizes, out_dir: str | os.PathLike) -> dict:
    """The PX4 log, verified and imported to ``out_dir/log.mcap`` (module docstring)."""
    manifest: dict[str, Any] = {"format": FORMAT, "source": "px4"}
    with atomic_dir(out_dir) as tmp:
        if "px4" in sizes.sources:
            src, digest = locate_log(params.px4.log, params.px4.sha256)
            res = import_ulog(src, tmp / "log.mcap")
            manifest.update({"log": src.name, "log_sha256": digest, "file": "log.mcap",
                             "sha256": file_sha256(tmp / "log.mcap"), "streams": res.streams})
        else:
            manifest["skipped"] = "px4 is not a source of this profile"
        write_json(tmp / "manifest.json", manifest)
    return manifest


# -- ingest ----------------------------------------------------------------------------------

def _checked(folder: Path, entry: dict) -> Path:
    path = folder / entry["file"]
    if not path.is_file():
        raise FlightDataError(f"{path}: file not found (listed in {folder / 'manifest.json'})")
    got = file_sha256(path)
    if got != entry["sha256"]:
        raise FlightDataError(f"{path}: sha256: expected {entry['sha256']} (manifest.json), got {got}")
    return path


def _hover_records(params: FlightParams, folder: Path) -> tuple[dict, dict]:
    manifest = _manifest(folder, "hover recorder manifest")
    arrays: dict[str, np.ndarray] = {}
    about: dict[str, Any] = {"networks": {}, "ts": None}
    recs = {name: (e["role"], read_fdr(_checked(folder, e))) for name, e in manifest["records"].items()}
    for net, spec in params.networks["hover"].items():
        counts = {"train": 0, "val": 0, "test": 0}
        listing = []
        for name, (role, rec) in recs.items():
            chans = {**rec.controls, **rec.channels}
            missing = [c for c in (spec.input, *spec.outputs) if c not in chans]
            if missing:
                raise FlightDataError(f"{folder / manifest['records'][name]['file']}: channel {missing[0]!r}: "
                                      f"expected it for {net}, got {sorted(chans)}")
            if not np.any(chans[spec.input] != 0):
                continue                       # an experiment on another control: not this network's
            i = counts[role]
            arrays[f"hover/{net}/{role}/{i}/u"] = np.asarray(chans[spec.input], float).reshape(-1, 1)
            arrays[f"hover/{net}/{role}/{i}/y"] = np.stack([np.asarray(chans[o], float) for o in spec.outputs], axis=1)
            counts[role] += 1
            listing.append({"record": name, "role": role, "index": i, "samples": len(rec.t)})
            about["ts"] = rec.ts
        if not counts["train"] or not counts["test"]:
            raise FlightDataError(f"{folder}: {net}: expected experiments that move {spec.input} to train and to "
                                  f"test, got {counts['train']} and {counts['test']}")
        about["networks"][net] = {"input": spec.input, "outputs": list(spec.outputs), "records": listing}
    return arrays, about


def _px4_records(params: FlightParams, folder: Path) -> tuple[dict, dict]:
    manifest = _manifest(folder, "PX4 import manifest")
    path = _checked(folder, manifest)
    p = params.px4
    flight = px4_channels(path, p.rate_hz)
    windows = flight_windows(flight, p.window_s)
    n = len(windows)
    n_train = max(1, int(round(n * p.fractions[0])))
    n_val = int(round(n * p.fractions[1]))
    n_test = n - n_train - n_val
    if n_test < 1:
        raise FlightDataError(f"{path}: {n} windows of {p.window_s} s: expected at least one for each of train and "
                              f"test with fractions {list(p.fractions)}")
    roles = ["train"] * n_train + ["val"] * n_val + ["test"] * n_test
    arrays: dict[str, np.ndarray] = {}
    about: dict[str, Any] = {"log": manifest["log"], "log_sha256": manifest["log_sha256"], "ts": 1.0 / p.rate_hz,
                             "rate_hz": p.rate_hz, "window_s": p.window_s, "grid_samples": len(flight.t),
                             "duration_s": float(len(flight.t) / p.rate_hz), "in_air_s": float(flight.in_air.sum() / p.rate_hz),
                             "topics": flight.topics, "interpolated": flight.interpolated,
                             "excitation": excitation(flight), "span_s": list(flight.span_s),
                             "windows": [{**w, "role": r} for w, r in zip(windows, roles)], "networks": {}}
    for net, spec in params.networks["px4"].items():
        missing = [c for c in (spec.input, *spec.outputs) if c not in flight.channels]
        if missing:
            raise FlightDataError(f"{path}: channel {missing[0]!r}: expected one of {sorted(flight.channels)} for {net}")
        counts = {"train": 0, "val": 0, "test": 0}
        for w, role in zip(windows, roles):
            sl = slice(w["start"], w["stop"])
            i = counts[role]
            arrays[f"px4/{net}/{role}/{i}/u"] = flight.channels[spec.input][sl].reshape(-1, 1)
            arrays[f"px4/{net}/{role}/{i}/y"] = np.stack([flight.channels[o][sl] for o in spec.outputs], axis=1)
            counts[role] += 1
        about["networks"][net] = {"input": spec.input, "outputs": list(spec.outputs), "counts": counts}
    return arrays, about


def ingest(params: FlightParams, sizes: FlightSizes, hover_dir: str | os.PathLike, px4_dir: str | os.PathLike,
           out_dir: str | os.PathLike) -> dict:
    """``records.npz`` and ``data.json`` in ``out_dir`` (module docstring); returns data.json's document."""
    arrays: dict[str, np.ndarray] = {}
    doc: dict[str, Any] = {"format": FORMAT, "sources": {}}
    if "hover" in sizes.sources:
        a, about = _hover_records(params, Path(hover_dir))
        arrays.update(a)
        doc["sources"]["hover"] = about
    if "px4" in sizes.sources:
        a, about = _px4_records(params, Path(px4_dir))
        arrays.update(a)
        doc["sources"]["px4"] = about
    with atomic_dir(out_dir) as tmp:
        np.savez(tmp / "records.npz", **arrays)
        write_json(tmp / "data.json", doc)
    return doc


def load_records(folder: str | os.PathLike, roles: tuple[str, ...] = ("train", "val", "test")
                 ) -> tuple[dict[str, dict[str, dict[str, list]]], dict]:
    """``({source: {net: {role: [(u, y), ...]}}}, data.json)`` from an :func:`ingest` folder, the records of
    ``roles`` only (training and tuning never load the test records)."""
    folder = Path(folder)
    doc = read_json(folder / "data.json", error=FlightDataError, what="flight data description", fmt=FORMAT)
    out: dict[str, dict[str, dict[str, list]]] = {}
    with np.load(folder / "records.npz", allow_pickle=False) as z:
        parts = sorted((k.split("/") for k in z.files), key=lambda p: (p[0], p[1], p[2], int(p[3]), p[4]))
        for src, net, role, i, what in parts:
            if what != "u" or role not in roles:
                continue
            out.setdefault(src, {}).setdefault(net, {}).setdefault(role, []).append(
                (z[f"{src}/{net}/{role}/{i}/u"], z[f"{src}/{net}/{role}/{i}/y"]))
    return out, doc


# -- train / validate ------------------------------------------------------------------------

def _k0(params: FlightParams) -> int:
    return start_index([(f, s.structure) for f, s in params.families.items()])


def _fit_job(job: dict):
    """Build and train one network of ``job`` (runs in a worker process); ``(model, FitResult, lr)``."""
    torch.set_num_threads(1)
    params: FlightParams = job["params"]
    recs = job["records"]
    structure, lr = job["structure"], job["lr"]
    names = {"inputs": [job["spec"]["input"]], "outputs": list(job["spec"]["outputs"])}
    model = build_network(job["family"], dict(structure), names, job["ts"], recs["train"])
    settings = FitSettings(epochs=job["epochs"], lr=lr, mode=params.mode, val_every=params.val_every,
                           seed=job["seed"], threads=1,
                           lr_final=None if params.lr_decay is None else lr * params.lr_decay,
                           restarts=job["restarts"], weight_decay=job["weight_decay"],
                           horizon=job["horizon"], horizon_stride=job["horizon_stride"],
                           start=job["start"], start_horizon=job["start_horizon"])
    res = fit_network(model, recs["train"], settings, k0=job["k0"], val=recs.get("val") or None, label=job["label"])
    return model, res


def _train_one(job: dict) -> dict:
    model, res = _fit_job(job)
    metrics = {"epochs": res.epochs, "seconds": res.seconds, "final_loss": res.final_loss,
               "best_epoch": res.best_epoch, "best_val_nrmse": res.best_val_nrmse, "diverged": res.diverged,
               "mode": job["params"].mode, "lr": job["lr"], "lr_decay": job["params"].lr_decay,
               "structure": job["structure"], "tuned": job["tuned"],
               "k0": job["k0"], "weights": weight_count(model), "parameters": model.parameter_counts(),
               "weight_decay": job["weight_decay"], "restarts": job["restarts"],
               "horizon": job["horizon"], "horizon_stride": job["horizon_stride"],
               "start": job["start"], "start_horizon": job["start_horizon"],
               "chosen_restart": res.chosen_restart, "restart_runs": res.restarts,
               "history": res.history}
    save_model(model.float(), job["out"], metrics=metrics)
    _log.info("%s: %d epochs in %.1f s, loss %.4g", job["label"], res.epochs, res.seconds, res.final_loss)
    return {"model": job["label"], "seconds": res.seconds}


def _tune_one(job: dict) -> dict:
    model, res = _fit_job(job)
    val = float(np.mean(scores(model, job["records"]["val"], job["k0"])["nrmse"]))
    _log.info("%s: validation NRMSE %.4g (%.1f s)", job["label"], val, res.seconds)
    return {"source": job["source"], "net": job["net"], "family": job["family"], "structure": job["structure"],
            "lr": job["lr"], "val_nrmse": val if np.isfinite(val) else None, "weights": weight_count(model),
            "seconds": res.seconds, "diverged": res.diverged}


def _jobs(params: FlightParams, sizes: FlightSizes, records: dict, doc: dict, data_dir: str | os.PathLike,
          seeds: tuple[int, ...], choices: dict | None = None) -> list[dict]:
    """One job per (source, network, family, seed) with the family's settings (or the tuned ``choices``)."""
    k0 = _k0(params)
    jobs = []
    for src in sizes.sources:
        if src not in records:
            raise FlightDataError(f"{data_dir}: source {src!r}: expected its records (rerun flight_ingest)")
        for net, spec in params.networks[src].items():
            for family, setup in params.families.items():
                chosen = (choices or {}).get(src, {}).get(net, {}).get(family)
                for seed in seeds:
                    jobs.append({"params": params, "records": records[src][net], "family": family, "seed": seed,
                                 "spec": {"input": spec.input, "outputs": list(spec.outputs)}, "source": src,
                                 "net": net, "ts": float(doc["sources"][src]["ts"]), "epochs": sizes.epochs,
                                 "k0": k0, "label": f"{src}/{net}/{family}/seed{seed}", "tuned": chosen is not None,
                                 "structure": dict(chosen["structure"] if chosen else setup.structure),
                                 "lr": float(chosen["lr"] if chosen else setup.lr), "restarts": setup.restarts,
                                 "weight_decay": setup.weight_decay, "horizon": setup.horizon,
                                 "horizon_stride": setup.horizon_stride, "start": setup.start,
                                 "start_horizon": setup.start_horizon})
    return jobs


#: The worker processes' thread counts: one BLAS thread each. A worker is one training, single-threaded
#: (``torch.set_num_threads(1)``); numpy's BLAS threads beside it oversubscribe the cores (with the
#: horizon's windows, products of a few thousand rows, two workers ran 4-5 times slower; docs/flight.md).
_WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


def _worker_init(level: int | None) -> None:
    """A spawned worker's logging: the parent's progress lines (``pipeline`` logger, stderr) where it had them."""
    ours = logging.getLogger("pipeline")
    if level is not None and not ours.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("%(message)s"))
        ours.addHandler(handler)
        ours.setLevel(level)


def _map(fn, jobs: list[dict], workers: int | None) -> tuple[list, int]:
    """``fn`` over ``jobs`` on ``workers`` processes (default: one per core, at most one per job). The
    workers are spawned with :data:`_WORKER_ENV` (a BLAS reads its thread count when it loads, so a forked
    worker would keep the parent's)."""
    n = workers or max(1, min(len(os.sched_getaffinity(0)), len(jobs)))
    if n == 1:
        return [fn(j) for j in jobs], n
    ours = logging.getLogger("pipeline")
    level = ours.getEffectiveLevel() if ours.handlers else None
    saved = {k: os.environ.get(k) for k in _WORKER_ENV}
    os.environ.update(_WORKER_ENV)
    try:
        with ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_worker_init, initargs=(level,)) as pool:
            return list(pool.map(fn, jobs)), n
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def tune_all(params: FlightParams, sizes: FlightSizes, data_dir: str | os.PathLike, out: str | os.PathLike,
             workers: int | None = None) -> dict:
    """The search on request (``flight.tune``): every grid point of each family, trained with seed 0, scored by
    the mean free-run NRMSE on the validation records; the best per (source, network, family). Written to
    ``out``; ``{"enabled": false}`` when not requested."""
    if not params.tune.enabled:
        doc: dict[str, Any] = {"format": FORMAT, "enabled": False}
        write_json(out, doc)
        return doc
    records, ddoc = load_records(data_dir, ("train", "val"))
    for src in sizes.sources:
        for net in params.networks[src]:
            if not records.get(src, {}).get(net, {}).get("val"):
                raise FlightDataError(f"{data_dir}: {src} {net}: expected validation records for flight.tune (hover: "
                                      f"list experiments in flight.hover.val, e.g. lon_doublet_3, lat_doublet_3; px4: "
                                      f"a val fraction > 0), got none")
    jobs = []
    for job in _jobs(params, sizes, records, ddoc, data_dir, (0,)):
        grid = params.tune.grid.get(job["family"], {})
        hidden = grid.get("hidden", [job["structure"]["hidden"]])
        for h in hidden:
            for lr in grid.get("lr", [job["lr"]]):
                jobs.append({**job, "structure": {**job["structure"], "hidden": h}, "lr": float(lr),
                             "label": f"{job['label']} hidden={h} lr={lr}"})
    t0 = time.monotonic()
    table, n = _map(_tune_one, jobs, workers)
    choices: dict[str, Any] = {}
    for row in table:
        key = (row["source"], row["net"], row["family"])
        best = choices.setdefault(key[0], {}).setdefault(key[1], {}).get(key[2])
        if row["val_nrmse"] is not None and (best is None or row["val_nrmse"] < best["val_nrmse"]):
            choices[key[0]][key[1]][key[2]] = {k: row[k] for k in ("structure", "lr", "val_nrmse", "weights")}
    doc = {"format": FORMAT, "enabled": True, "epochs": sizes.epochs, "workers": n,
           "wall_seconds": time.monotonic() - t0, "choices": choices, "table": table}
    write_json(out, _finite(doc))
    return doc


def train_all(params: FlightParams, sizes: FlightSizes, data_dir: str | os.PathLike, out_dir: str | os.PathLike,
              workers: int | None = None, tuned: str | os.PathLike | None = None) -> list[dict]:
    """Every model of the profile (module docstring), on ``workers`` processes (default: the usable CPUs);
    ``tuned``: :func:`tune_all`'s document, whose choices replace the families' settings when it is enabled."""
    records, doc = load_records(data_dir, ("train", "val"))
    choices = None
    if tuned is not None:
        tdoc = read_json(tuned, error=FlightDataError, what="flight tuning", fmt=FORMAT)
        choices = tdoc.get("choices") if tdoc.get("enabled") else None
    jobs = _jobs(params, sizes, records, doc, data_dir, sizes.seeds, choices)
    with atomic_dir(out_dir) as tmp:
        for job in jobs:
            job["out"] = str(tmp / job["source"] / job["net"] / job["family"] / f"seed{job['seed']}")
        t0 = time.monotonic()
        results, n = _map(_train_one, jobs, workers)
        write_json(tmp / "timing.json", {"workers": n, "wall_seconds": time.monotonic() - t0, "models": results})
    return results


def _mean(values: list[Any]) -> Any:
    if isinstance(values[0], list):
        return [float(np.mean(v)) for v in zip(*values)]
    return float(np.mean(values))


def _baseline(params: FlightParams, recs: dict, outputs: list[str], k0: int, preds: dict[str, np.ndarray],
              key: str) -> dict:
    """The linear ARX baseline on the Narendra family's regressors (:mod:`pipeline.flight.linear`): fitted on
    the training records, scored like the networks; its predictions go to ``preds``."""
    n_u, n_y = narx_lags(params.families["narx"].structure)
    t0 = time.monotonic()
    model = fit_arx(recs["train"], n_u, n_y, k0=k0)
    seconds = time.monotonic() - t0
    out = {}
    for role in ("test", "train"):
        role_preds = model.predict(recs[role], k0)
        out[role] = score_predictions(recs[role], role_preds, k0)
        for i, p in enumerate(role_preds):
            preds[f"{key}/{role}/{i}/{BASELINE}"] = p
    one = score_predictions(recs["test"], model.predict(recs["test"], k0, "one_step"), k0)
    return {"weights": model.weights, **_figures(outputs, out["train"]["nrmse"], out["test"], one),
            "seconds": seconds, "structure": {"n_u_past": n_u, "n_y_past": n_y}, "seeds": []}


def _figures(outputs: list[str], train_nrmse: list[float], test: dict[str, list[float]],
             one: dict[str, list[float]]) -> dict:
    """``flight.json``'s error and fit entries (docs/flight.md) from per-output scores: ``test`` and ``one``
    with ``nrmse``, ``fit_percent`` (``test`` also ``rmse``) as :func:`score_predictions` gives them."""
    return {"train_error": float(np.mean(train_nrmse)), "test_error": float(np.mean(test["nrmse"])),
            "fit_percent": dict(zip(outputs, test["fit_percent"])), "nrmse": dict(zip(outputs, test["nrmse"])),
            "rmse": dict(zip(outputs, test["rmse"])),
            "one_step": {"fit_percent": dict(zip(outputs, one["fit_percent"])),
                         "nrmse": dict(zip(outputs, one["nrmse"]))}}


def validate_all(params: FlightParams, sizes: FlightSizes, data_dir: str | os.PathLike, models_dir: str | os.PathLike,
                 metrics_out: str | os.PathLike, predictions_out: str | os.PathLike) -> dict:
    """``flight.json`` and the predictions (module docstring); returns the metrics document."""
    records, _ = load_records(data_dir)
    models_dir = Path(models_dir)
    k0 = _k0(params)
    doc: dict[str, Any] = {}
    preds: dict[str, np.ndarray] = {}
    for src in sizes.sources:
        for net, spec in params.networks[src].items():
            recs = records[src][net]
            outputs = list(spec.outputs)
            for role in ("test", "train"):
                for i, (u, y) in enumerate(recs[role]):
                    preds[f"{src}/{net}/{role}/{i}/measured"] = y[k0 + 1 :]
                    preds[f"{src}/{net}/{role}/{i}/u"] = u[k0 + 1 :]
            for family in params.families:
                per_seed = []
                weights, how = None, {}
                for seed in sizes.seeds:
                    folder = models_dir / src / net / family / f"seed{seed}"
                    model = load_model(folder)
                    fit_doc = json.loads((folder / "metrics.json").read_text())
                    if weights is None:              # the settings are the family's, the same for every seed
                        weights, how = weight_count(model), fit_doc
                    train_preds = predict(model, recs["train"], k0)
                    tr = score_predictions(recs["train"], train_preds, k0)
                    test_preds = predict(model, recs["test"], k0)
                    te = score_predictions(recs["test"], test_preds, k0)
                    one = scores(model, recs["test"], k0, "one_step")
                    per_seed.append({"seed": seed, "train_nrmse": tr["nrmse"], "test_nrmse": te["nrmse"],
                                     "test_fit_percent": te["fit_percent"], "test_rmse": te["rmse"],
                                     "one_step_fit_percent": one["fit_percent"], "one_step_nrmse": one["nrmse"],
                                     "seconds": fit_doc["seconds"], "diverged": fit_doc["diverged"],
                                     "chosen_restart": int(fit_doc.get("chosen_restart", 0)),
                                     "best_epoch": int(fit_doc.get("best_epoch", 0))})
                    for role, role_preds in (("test", test_preds), ("train", train_preds)):
                        for i, p in enumerate(role_preds):
                            preds[f"{src}/{net}/{role}/{i}/{family}/seed{seed}"] = p
                m = {k: _mean([s[k] for s in per_seed]) for k in per_seed[0]
                     if k not in ("seed", "diverged", "chosen_restart", "best_epoch")}
                doc.setdefault(src, {}).setdefault(net, {})[family] = {
                    "weights": weights,
                    **_figures(outputs, m["train_nrmse"],
                               {"nrmse": m["test_nrmse"], "fit_percent": m["test_fit_percent"], "rmse": m["test_rmse"]},
                               {"nrmse": m["one_step_nrmse"], "fit_percent": m["one_step_fit_percent"]}),
                    "seconds": m["seconds"],
                    "tuned": bool(how.get("tuned")), "structure": how.get("structure"), "lr": how.get("lr"),
                    "restarts": int(how.get("restarts", 1)), "weight_decay": float(how.get("weight_decay", 0.0)),
                    "horizon": how.get("horizon"), "horizon_stride": int(how.get("horizon_stride", 1)),
                    "start": how.get("start", "random"), "start_horizon": how.get("start_horizon"),
                    "seeds": per_seed,
                }
            if "narx" in params.families:
                doc[src][net][BASELINE] = _baseline(params, recs, outputs, k0, preds, f"{src}/{net}")
    doc = _finite(doc)
    Path(metrics_out).parent.mkdir(parents=True, exist_ok=True)
    Path(predictions_out).parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, **preds)
    write_bytes(predictions_out, buf.getvalue())
    write_json(metrics_out, doc)
    return doc


def _finite(obj: Any) -> Any:
    """``obj`` with every non-finite number as None (a diverged free run; JSON has no inf)."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj

"""``make study``: record -> validate again for several virtual-rig truths x training seeds.

``python -m pipeline.stages.study PARAMS STUDY_YAML WORK_DIR OUT_JSON [--tuned TUNED_JSON] [--generated LOGS]``

Not a DVC stage (``make repro`` stays one truth, one seed): a driver that runs the pipeline's
own stages (their ``run`` functions, the same code as ``dvc repro``) for every cell of the study
(:func:`pipeline.validation.study.load_study`; the committed ``studies/ce150.yaml``):

1. per truth, in ``WORK_DIR/<truth>/``: the truth's YAML (the default truth perturbed as the
   study file says), a copy of PARAMS with ``rig.truth`` pointing at it, then ``record`` (the
   virtual rig with that truth, through the real pty and logger), ``ingest`` (with the generated
   logs of the main pipeline, ``--generated``, default ``datasets/generated/logs``),
   ``reconstruct``, ``split`` and ``identify``;
2. per truth and seed, in ``WORK_DIR/<truth>/seed<S>/``: ``train`` with ``train.seed: S`` and
   ``validate`` against that truth's identified gray box.

The cells run through the tuning's executor (:func:`pipeline.tuning.executors.run_chunks`:
``inprocess`` or a Dask cluster, ``executor``/``workers`` of the study file), one chunk per cell;
each finished cell persists in ``WORK_DIR/chunks/``, so a killed study resumes where it stopped
(a changed PARAMS, study file or pipeline code starts afresh). ``OUT_JSON`` (``study.json``,
CONTRACTS) is written only when every cell has finished (:func:`pipeline.validation.study.summarise`)
— a partial study is never reported. Progress: a line per finished cell with the ETA.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import yaml

from pipeline.atomic import write_json, write_text
from pipeline.codedeps import ROOT
from pipeline.config import load_profile, load_section
from pipeline.errors import ConfigError
from pipeline.machine import cpu_model
from pipeline.stages.common import stage_main

__all__ = ["Paths", "main", "run"]



@dataclass(frozen=True)
class Paths:
    study: Path = field(metadata={"help": "the study file (studies/ce150.yaml)"})
    work_dir: Path = field(metadata={"help": "where the cells' data, models and metrics go (git-ignored)"})
    out: Path = field(metadata={"help": "study.json, written when every cell has finished"})
    tuned: Path | None = field(default=None, metadata={"help": "models/tuned.json (train.init: tuned)"})
    generated: Path | None = field(default=None, metadata={"help": "the generated logs (default "
                                                                   "datasets/generated/logs)"})


def _cell_params(base: dict[str, Any], truth_yaml: Path, seed: int) -> str:
    data = json.loads(json.dumps(base))  # a deep copy
    data.setdefault("rig", {})["truth"] = str(truth_yaml.resolve())
    data.setdefault("train", {})["seed"] = seed
    return "# written by make study (pipeline/stages/study.py) from the project's params file\n" + \
        yaml.safe_dump(data, sort_keys=False)


@contextlib.contextmanager
def _inside(folder: Path) -> Iterator[None]:
    """Run with ``folder`` as the working directory (a cell runs alone in its process)."""
    here = Path.cwd()
    os.chdir(folder)
    try:
        yield
    finally:
        os.chdir(here)


def _link_tree(src: Path, dst: Path) -> None:
    """``dst`` holds ``src``'s files as hard links (copies across file systems): the logs keep the
    main pipeline's names, and ingest's keys (relative to the folders' common parent) stay the same."""
    for f in sorted(src.rglob("*")):
        if f.is_file():
            target = dst / f.relative_to(src)
            target.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.link(f, target)
            except OSError:
                shutil.copy2(f, target)


def _data_chunk(chunk: Any, payload: dict[str, Any]) -> Any:
    """Phase 1, one truth: its truth YAML and params, then record -> identify in ``WORK/<truth>``."""
    import polars as pl

    from pipeline.plants.base import dump_params
    from pipeline.stages import identify, ingest, reconstruct, record, split
    from pipeline.validation.study import StudyTruth, perturbed_truth

    (item,) = chunk.items
    t0 = time.perf_counter()
    truth = StudyTruth(item["truth"], "", item["scale"], item["set"])
    d = Path(payload["work"]) / truth.name
    shutil.rmtree(d, ignore_errors=True)  # a rerun of this cell starts clean
    _link_tree(Path(payload["generated"]), d / "datasets" / "generated" / "logs")
    write_text(d / "truth.yaml", dump_params(perturbed_truth(truth, f"study: truths.{truth.name}")))
    write_text(d / "params.yaml", _cell_params(payload["params"], d / "truth.yaml", payload["seeds"][0]))
    p, ds = Path("params.yaml"), Path("datasets")
    with _inside(d):  # the paths of dvc.yaml, relative: the same table names as the main pipeline's
        record.run(p, record.Paths(ds / "raw" / "virtual"))
        ingest.run(p, ingest.Paths(ds / "interim", Path("metrics/ingest.json"), [ds / "generated" / "logs",
                                                                                 ds / "raw"]))
        reconstruct.run(p, reconstruct.Paths(ds / "interim", ds / "states", Path("metrics/reconstruct.json")))
        split.run(p, split.Paths(ds / "states", ds))
        identify.run(p, identify.Paths(ds, Path("models/graybox"), Path("metrics/identify.json")))
    shutil.rmtree(d / "datasets" / "interim")  # the splits are what the cells read
    return pl.DataFrame({"truth": [truth.name], "seconds": [time.perf_counter() - t0]})


def _cell_chunk(chunk: Any, payload: dict[str, Any]) -> Any:
    """Phase 2, one (truth, seed): train, then validate, in ``WORK/<truth>/seed<S>``."""
    import polars as pl

    from pipeline.stages import train, validate

    (item,) = chunk.items
    t0 = time.perf_counter()
    d = Path(payload["work"]) / item["truth"]
    c = d / f"seed{item['seed']}"
    shutil.rmtree(c, ignore_errors=True)
    c.mkdir(parents=True)
    write_text(c / "params.yaml", _cell_params(payload["params"], d / "truth.yaml", item["seed"]))
    family = payload["params"].get("train", {}).get("family", "nnss")
    tuned = Path(payload["tuned"]) if payload["tuned"] else None
    p, ds, m = c / "params.yaml", Path("datasets"), Path(c.name) / "models" / family
    with _inside(d):
        train.run(p, train.Paths(ds, m, Path(c.name) / "train.json", Path(c.name) / "train", tuned=tuned))
        validate.run(p, validate.Paths(ds, m, Path(c.name) / "validation.json", Path(c.name) / "validation",
                                       graybox=Path("models/graybox")))
    metrics = json.loads((c / "validation.json").read_text(encoding="utf-8"))
    return pl.DataFrame({"truth": [item["truth"]], "seed": [item["seed"]], "seconds": [time.perf_counter() - t0],
                         "validation": [json.dumps(metrics)]})


def _git_rev() -> str | None:
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty", "--abbrev=7"], cwd=ROOT, capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


class _Progress:
    def __init__(self, phase: str, total: int, done: int) -> None:
        self.phase, self.total, self.done, self.t0, self.ran = phase, total, done, time.perf_counter(), 0

    def __call__(self, frame: Any) -> None:
        self.done, self.ran = self.done + 1, self.ran + 1
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / self.ran * (self.total - self.done)
        row = frame.row(0, named=True)
        what = f"truth {row['truth']}" + (f", seed {row['seed']}" if "seed" in row else "")
        extra = ""
        if "validation" in row:
            r = json.loads(row["validation"])["ratio_gray_to_black"]
            extra = f": gray/black psi {r['psi']:.2f}x phi {r['phi']:.2f}x"
        print(f"study: {self.phase} {self.done}/{self.total} ({what}) in {row['seconds']:.0f} s{extra}; "
              f"ETA {eta / 60:.1f} min", flush=True)


def run(params: Path, paths: Paths) -> None:
    from pipeline.tuning.executors import make_chunks, run_chunks
    from pipeline.tuning.store import ChunkStore
    from pipeline.validation.params import ValidateParams
    from pipeline.validation.study import fingerprint, load_study, summarise

    t0 = time.perf_counter()
    study = load_study(paths.study)
    profile = load_profile(params)
    validate_p = load_section(params, ValidateParams)
    if validate_p.source != "rig":
        raise ConfigError(f"{params}: validate.source: a study compares on the rig, expected 'rig', "
                          f"got {validate_p.source!r}")
    generated = paths.generated or Path("datasets/generated/logs")
    if not generated.is_dir():
        raise ConfigError(f"{generated}: no generated logs (run `dvc repro generate` first; make study does)")
    params_text = params.read_text(encoding="utf-8")
    base = yaml.safe_load(params_text)
    if (base.get("train") or {}).get("init") == "tuned" and (paths.tuned is None or not paths.tuned.is_file()):
        raise ConfigError(f"{params}: train.init: tuned needs --tuned models/tuned.json (run `dvc repro tune`)")
    paths.work_dir.mkdir(parents=True, exist_ok=True)
    fp = fingerprint(params_text, Path(paths.study).read_text(encoding="utf-8"),
                     paths.tuned.read_text(encoding="utf-8") if paths.tuned else "")
    payload = {"work": str(paths.work_dir.resolve()), "params": base, "seeds": list(study.seeds),
               "generated": str(generated.resolve()), "tuned": str(paths.tuned.resolve()) if paths.tuned else None}
    ex = {"executor": study.executor, "workers": study.workers if study.executor == "dask" else None, "threads": 1}
    print(f"study: {len(study.truths)} truths x {len(study.seeds)} seeds, profile {profile}, "
          f"{study.executor}{f' ({study.workers} workers)' if study.executor == 'dask' else ''}, in {paths.work_dir}",
          flush=True)

    data_items = [{"truth": t.name, "scale": t.scale, "set": t.set} for t in study.truths]
    store = ChunkStore(paths.work_dir / "chunks" / "data", fp, reset=True)
    for i, item in enumerate(data_items):  # a finished truth whose folder is gone runs again
        if i in store.done() and not (paths.work_dir / item["truth"] / "models" / "graybox").is_dir():
            store.path(i).unlink()
    chunks = make_chunks(data_items, 1, 0)
    run_chunks(_data_chunk, chunks, payload, store, progress=_Progress("data", len(chunks), len(store.done())), **ex)

    cell_items = [{"truth": t, "seed": s} for t, s in study.cells]
    store = ChunkStore(paths.work_dir / "chunks" / "cells", fp, reset=True)
    chunks = make_chunks(cell_items, 1, 0)
    rows = run_chunks(_cell_chunk, chunks, payload, store,
                      progress=_Progress("run", len(chunks), len(store.done())), **ex)
    runs = {(r["truth"], r["seed"]): json.loads(r["validation"]) for r in rows.iter_rows(named=True)}
    first = next(iter(runs.values()))
    extra = {"profile": profile, "start": first.get("start"), "split": first.get("split"), "n_step": first["n_step"],
             "units": first.get("units"), "study_file": str(paths.study), "fingerprint": fp, "git_rev": _git_rev(),
             "cpu": cpu_model(), "executor": study.executor, "workers": ex["workers"],
             "seconds": round(time.perf_counter() - t0, 1), "cell_seconds": round(float(rows["seconds"].sum()), 1)}
    out = summarise(study, runs, first["seed_ratio_gray_to_black"], extra)
    write_json(paths.out, out)
    for name, t in out["truths"].items():
        print(f"study: {name}: gray/black psi {t['ratio_psi']['mean']:.2f}x [{t['ratio_psi']['min']:.2f}, "
              f"{t['ratio_psi']['max']:.2f}], phi {t['ratio_phi']['mean']:.2f}x [{t['ratio_phi']['min']:.2f}, "
              f"{t['ratio_phi']['max']:.2f}] (mean [min, max] over {out['seeds']} seeds)", flush=True)
    print(f"study: {paths.out} in {out['seconds'] / 60:.1f} min", flush=True)


def main(argv: list[str] | None = None) -> int:
    return stage_main("study", __doc__, run, Paths, argv, log_progress=True)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())

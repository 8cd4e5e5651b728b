"""The validation study's definition and summary: several virtual-rig truths x training seeds.

Contract:

* :func:`load_study` reads a study YAML (``studies/ce150.yaml``; docs/validation.md, "Spread over
  truths and seeds") strictly: ``seeds`` (distinct ints >= 0: ``train.seed`` of each run),
  ``truths`` (name -> ``{description, scale, set}``: the default truth with fields of
  :class:`~pipeline.plants.ce150.CE150TruthParams` multiplied by ``scale`` or replaced by
  ``set``), ``executor`` (``inprocess`` | ``dask``) and ``workers``. Any bad value raises one
  :class:`~pipeline.errors.ConfigError` naming the file and the field, before anything runs.
* :func:`perturbed_truth` builds one truth's parameters (the dataclass checks the result);
  :func:`fingerprint` is what a study's results depend on.
* :func:`summarise` turns the runs' ``validation.json`` contents into ``study.json``
  (CONTRACTS: ``{"seeds": n, "truths": {NAME: {"ratio_psi": {"mean", "min", "max"}, "ratio_phi":
  ..., "by_experiment": ...}}}``): ratios are gray box / black box 10-step MSE (above 1: the black
  box predicts better), ``min`` is the worst seed for the black box. It also says, per truth and
  overall, whether the worst seed reaches the seed paper's ratios.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from pipeline.codedeps import code_files, hash_files
from pipeline.errors import ConfigError
from pipeline.plants.base import load_params
from pipeline.plants.ce150 import CE150TruthParams

__all__ = ["StudyTruth", "Study", "load_study", "perturbed_truth", "summarise", "fingerprint", "STUDY_PARAMS", "EXECUTORS", "MODELS"]

EXECUTORS = ("inprocess", "dask")
#: The models of validation.json a study compares (gray = the identified gray box).
MODELS = ("black_box", "gray_box", "gray_box_datasheet", "truth")
_NAME = re.compile(r"[a-z][a-z0-9_]{0,39}")
_TOP = ("seeds", "truths", "executor", "workers")
_TRUTH_KEYS = ("description", "scale", "set")


@dataclass(frozen=True)
class StudyTruth:
    """One truth of a study: the default truth with ``scale`` (field -> factor) and ``set`` (field -> value)."""

    name: str
    description: str = ""
    scale: dict[str, float] = field(default_factory=dict)
    set: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Study:
    truths: tuple[StudyTruth, ...]
    seeds: tuple[int, ...]
    executor: str = "dask"
    workers: int = 2
    source: str = "study"

    @property
    def cells(self) -> list[tuple[str, int]]:
        """Every (truth, seed) run, truths in file order, then seeds."""
        return [(t.name, s) for t in self.truths for s in self.seeds]


def _int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _truth(where: str, name: Any, spec: Any) -> StudyTruth:
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ConfigError(f"{where}: expected a truth name of lower-case letters, digits and _ "
                          f"(starting with a letter, at most 40), got {name!r}")
    where = f"{where}.{name}"
    if spec is None:
        spec = {}
    if not isinstance(spec, dict):
        raise ConfigError(f"{where}: expected a mapping with {list(_TRUTH_KEYS)}, got {type(spec).__name__}")
    for key in spec:
        if key not in _TRUTH_KEYS:
            raise ConfigError(f"{where}.{key}: unknown key; expected one of {list(_TRUTH_KEYS)}")
    desc = spec.get("description", "")
    if not isinstance(desc, str):
        raise ConfigError(f"{where}.description: expected text, got {type(desc).__name__}")
    fields = {f.name: f for f in dataclasses.fields(CE150TruthParams) if f.init}
    out: dict[str, dict[str, Any]] = {}
    for key in ("scale", "set"):
        values = spec.get(key) or {}
        if not isinstance(values, dict):
            raise ConfigError(f"{where}.{key}: expected a mapping of truth fields, got {type(values).__name__}")
        for fname, v in values.items():
            if fname not in fields:
                raise ConfigError(f"{where}.{key}.{fname}: unknown truth field; expected one of {sorted(fields)}")
            if key == "scale" and (not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v)
                                   or v <= 0):
                raise ConfigError(f"{where}.scale.{fname}: expected a finite factor > 0, got {v!r}")
        out[key] = dict(values)
    both = sorted(set(out["scale"]) & set(out["set"]))
    if both:
        raise ConfigError(f"{where}: {both[0]}: expected a field in scale or in set, not both")
    truth = StudyTruth(name, desc, {k: float(v) for k, v in out["scale"].items()}, out["set"])
    perturbed_truth(truth, where)  # the dataclass checks the perturbed values now, not mid-study
    return truth


def load_study(path: str | Path) -> Study:
    """Read and check a study YAML (see the module docstring)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such study file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping with {list(_TOP)}, got {type(data).__name__}")
    for key in data:
        if key not in _TOP:
            raise ConfigError(f"{path}: {key}: unknown key; expected one of {list(_TOP)}")
    seeds = data.get("seeds")
    if (not isinstance(seeds, list) or not seeds or not all(_int(s) and 0 <= s < 2**31 for s in seeds)
            or len(set(seeds)) != len(seeds)):
        raise ConfigError(f"{path}: seeds: expected a non-empty list of distinct integers in [0, 2^31), got {seeds!r}")
    truths = data.get("truths")
    if not isinstance(truths, dict) or not truths:
        raise ConfigError(f"{path}: truths: expected a non-empty mapping name -> perturbation, got {truths!r}")
    executor = data.get("executor", "dask")
    if executor not in EXECUTORS:
        raise ConfigError(f"{path}: executor: expected one of {list(EXECUTORS)}, got {executor!r}")
    workers = data.get("workers", 2)
    if not _int(workers) or not 1 <= workers <= 256:
        raise ConfigError(f"{path}: workers: expected an integer in [1, 256], got {workers!r}")
    parsed = tuple(_truth(f"{path}: truths", name, spec) for name, spec in truths.items())
    return Study(parsed, tuple(seeds), executor, workers, str(path))


def perturbed_truth(truth: StudyTruth, where: str = "truth") -> CE150TruthParams:
    """The default truth with ``truth``'s perturbation applied; a value the truth rejects is a ConfigError."""
    base = CE150TruthParams()
    changes: dict[str, Any] = dict(truth.set)
    for name, factor in truth.scale.items():
        value = getattr(base, name)
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ConfigError(f"{where}.scale.{name}: expected a numeric truth field to scale, got {value!r}")
        changes[name] = type(value)(value * factor) if isinstance(value, float) else round(value * factor)
    try:
        return load_params(CE150TruthParams, changes, "truth")
    except (ConfigError, TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {str(exc).removeprefix('truth: ').removeprefix('truth.')}") from None


#: The params.yaml entries a study's results depend on: those its stages (record ... validate) read.
STUDY_PARAMS = ("profile", "logs", "rig", "generate", "record", "ingest", "reconstruct", "split", "tune", "train",
                "identify", "validate")


def fingerprint(params_text: str, study_text: str, tuned_text: str = "") -> str:
    """What a study's results depend on: the params entries of :data:`STUDY_PARAMS` (a later
    stage's section, ``design`` say, does not count), the study file, the tuned choice and the
    code the study runs (every file :func:`pipeline.codedeps.code_files` finds for
    ``pipeline.stages.study``). The report compares it with ``study.json``'s to flag a stale study."""
    try:
        params = yaml.safe_load(params_text) or {}
    except yaml.YAMLError:
        params = {"unreadable": params_text}
    kept = {k: params.get(k) for k in STUDY_PARAMS} if isinstance(params, dict) else params
    h = hashlib.sha256()
    for text in (json.dumps(kept, sort_keys=True, default=str), study_text,
                 hash_files(code_files("pipeline.stages.study")), tuned_text):
        h.update(text.encode())
        h.update(b"\0")
    return h.hexdigest()


def _spread(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    return {"mean": sum(values) / len(values), "min": min(values), "max": max(values)}


def _ratio(gray: float | None, black: float | None) -> float | None:
    if gray is None or black is None or not black > 0:
        return None
    return gray / black


def summarise(study: Study, runs: dict[tuple[str, int], dict[str, Any]], seed_ratios: dict[str, float],
              extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """``study.json`` from every run's validation metrics, ``runs[(truth, seed)]``."""
    missing = [c for c in study.cells if c not in runs]
    if missing:
        raise ConfigError(f"study: runs missing for {missing[:3]}: a partial study is never summarised")
    out: dict[str, Any] = {"seeds": len(study.seeds), "seed_values": list(study.seeds), "ratio": "gray_box / black_box",
                           "seed_ratios": dict(seed_ratios), "truths": {}}
    worst_ok = True
    for t in study.truths:
        rows = [runs[(t.name, s)] for s in study.seeds]
        entry: dict[str, Any] = {"description": t.description, "scale": t.scale, "set": t.set}
        for axis in ("psi", "phi"):
            entry[f"ratio_{axis}"] = _spread([r["ratio_gray_to_black"][axis] for r in rows])
            entry[f"ratio_datasheet_{axis}"] = _spread([r["ratio_gray_datasheet_to_black"][axis] for r in rows])
        entry["mse"] = {m: {axis: _spread([r["mse"][m][axis] for r in rows if m in r["mse"]])
                            for axis in ("psi", "phi")} for m in MODELS if m in rows[0]["mse"]}
        by_exp: dict[str, Any] = {}
        for exp in sorted(rows[0].get("by_experiment", {})):
            by_exp[exp] = {}
            for axis in ("psi", "phi"):
                vals = [_ratio(r["by_experiment"][exp]["gray_box"][axis], r["by_experiment"][exp]["black_box"][axis])
                        for r in rows]
                by_exp[exp][f"ratio_{axis}"] = None if any(v is None for v in vals) else _spread(vals)
        entry["by_experiment"] = by_exp
        entry["per_seed"] = {str(s): {"ratio_psi": runs[(t.name, s)]["ratio_gray_to_black"]["psi"],
                                      "ratio_phi": runs[(t.name, s)]["ratio_gray_to_black"]["phi"]}
                             for s in study.seeds}
        ok = all(entry[f"ratio_{a}"]["min"] >= seed_ratios[a] for a in ("psi", "phi"))
        entry["worst_seed_reaches_seed_ratios"] = ok
        worst_ok = worst_ok and ok
        out["truths"][t.name] = entry
    out["worst_seed_reaches_seed_ratios"] = worst_ok
    return out | (extra or {})

"""The report's inputs: read from a project folder, each one allowed to be absent.

Every input lives at a fixed path relative to the project ROOT (the table below; docs/reference.md
gives the metrics' shapes). A loader returns a typed result, or :class:`Missing` naming the path
when the file is absent — the report then marks what depends on it "not run". A file that exists
but is malformed (bad JSON, a field of the wrong type, a missing column) raises
:class:`ReportInputError` naming the file and the field: a report must never paper over a broken
upstream artefact.

Parsing is kept apart from reading (``parse_*(obj, where)``), so that the comparison page can parse
the same metrics read from a git revision. Units are those of the metrics: SI, angles in rad, MSE
in rad^2.
"""

from __future__ import annotations

import datetime as _dt
import functools
import hashlib
import json
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import yaml

from pipeline.errors import RigtwinError
from pipeline.plants.ce150 import STATE_NAMES

__all__ = [
    "AXES",
    "PATHS",
    "STATES",
    "Curve",
    "InputFile",
    "Missing",
    "Provenance",
    "ReconstructMetrics",
    "ReportInputError",
    "Sources",
    "TrainMetrics",
    "TuningMetrics",
    "ValidationMetrics",
    "flatten",
    "parse_control",
    "parse_deploy",
    "parse_identify",
    "parse_study",
    "parse_design",
    "parse_json",
    "parse_params",
    "parse_reconstruct",
    "parse_train",
    "parse_tuning",
    "parse_validation",
]

#: The six CE 150 states of the reconstruction, in the order of the model.
STATES = STATE_NAMES  # the CE 150 state names, defined once in pipeline.plants.ce150
#: The two measured angles (psi: elevation, phi: azimuth), rad.
AXES = ("psi", "phi")

#: Every input of the report, relative to ROOT.
PATHS = {
    "logs": "reports/metrics/logs.json",
    "ingest": "reports/metrics/ingest.json",
    "reconstruct": "reports/metrics/reconstruct.json",
    "train": "reports/metrics/train.json",
    "tuning": "reports/metrics/tuning.json",
    "validation": "reports/metrics/validation.json",
    "identify": "reports/metrics/identify.json",
    "study": "reports/metrics/study.json",
    "design": "reports/metrics/design.json",
    "control": "reports/metrics/control.json",
    "deploy": "reports/metrics/deploy.json",
    "manifest": "datasets/manifest.json",
    "states": "datasets/states",
    "curves": "reports/train/plots/metrics",
    "tuning_results": "reports/tuning/results.parquet",
    "traces": "reports/validation/traces.parquet",
    "control_traces": "reports/control/traces.parquet",
    "params": "params.yaml",
}

_STATES_COLUMNS = ("log", "source", "experiment", "run", "t", "psi", "phi")
_CE150_SIGNALS = ("psi", "phi", "u_m", "u_t")
_ESTIMATE_COLUMNS = tuple(f"{p}_{s}" for p in ("x", "std") for s in STATES)
_TUNING_COLUMNS = ("layers", "hidden", "weights", "error", "score")
_TRACES_COLUMNS = ("t", "run", "psi", "phi", "psi_black_box", "phi_black_box", "psi_gray_box", "phi_gray_box")
_CURVE_PHASES = ("pretrain", "finetune")
_CURVE_NAMES = ("train_loss", "val_loss")


class ReportInputError(RigtwinError, ValueError):
    """An input of the report exists but is malformed; the message names the file and the field."""


@dataclass(frozen=True)
class Missing:
    """An absent input: ``path`` relative to ROOT (or ``REV:path`` on the comparison page)."""

    path: str

    def __str__(self) -> str:
        return f"{self.path} is missing"


@dataclass(frozen=True)
class InputFile:
    """One file the report read, for the provenance table."""

    path: str
    size: int
    sha256: str


@dataclass(frozen=True)
class Provenance:
    """Where a report came from: when, which revision of ROOT, which params profile."""

    generated: str  # ISO 8601, UTC
    root: str
    git_revision: str | None  # None: ROOT is not in a git repository (or git is absent)
    git_dirty: bool | None
    profile: str | None  # None: no params.yaml, or no ``profile`` key in it


@dataclass(frozen=True)
class ReconstructMetrics:
    """``reconstruct.json``: RMSE per state of the EKF (filter) and RTS smoother on generated data."""

    rmse_filter: dict[str, float]
    rmse_smoother: dict[str, float]
    nis_mean: float | None
    nis_expected: float | None
    samples_per_s: float | None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class TrainMetrics:
    """``train.json``; ``phases`` holds the per-phase details (best_epoch, losses) where present."""

    family: str
    epochs_pretrain: int
    epochs_finetune: int
    stopped_early: bool
    val_loss: float | None
    phases: dict[str, dict[str, Any]]
    trainable: int | None
    seconds: float | None
    structure: str | None = None  # e.g. "hidden [132], sigmoid, init params"


@dataclass(frozen=True)
class TuningMetrics:
    """``tuning.json``: the size of the search and its best network; the kernel that ran it (the
    one-line ``kernel_choice.summary``: name, target ISA, the measured figures of ``auto``, else the
    kernel's name) when the file records it."""

    networks: int
    seconds: float
    best: dict[str, Any]
    kernel: str | None = None


@dataclass(frozen=True)
class ValidationMetrics:
    """``validation.json``: n-step-ahead MSE per model and axis (rad^2), and by horizon 1..n."""

    n_step: int
    units: str
    mse: dict[str, dict[str, float]]  # model -> axis -> MSE
    mse_by_horizon: dict[str, dict[str, list[float]]]  # model -> axis -> [h = 1 .. n]
    samples: int
    family: str | None
    start: str | None = None  # "filter" (causal) or "smoother"
    mse_smoother_start: dict[str, dict[str, float]] | None = None  # with start "filter": the same windows
    free_run: dict[str, dict[str, float | None]] | None = None  # model -> axis -> free-run MSE over each piece


@dataclass(frozen=True)
class Curve:
    """One dvclive curve: ``steps`` (epochs) and ``values``."""

    steps: np.ndarray
    values: np.ndarray


# ----------------------------------------------------------------------------- field checks


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _kind(v: object) -> str:
    return "null" if v is None else type(v).__name__


def _field(obj: Any, dotted: str | tuple[str, ...], where: str, kind: str, *, optional: bool = False) -> Any:
    """The value at ``dotted`` (``"a.b.c"``, or a tuple of keys that may hold dots) of ``obj``,
    checked to be of ``kind``: number, int, str, bool, dict, list.

    ``optional``: an absent key (or null) gives None.
    """
    parts = tuple(dotted.split(".")) if isinstance(dotted, str) else dotted
    dotted = ".".join(parts)
    cur = obj
    for part in parts:
        if not isinstance(cur, dict) or part not in cur:
            if optional:
                return None
            raise ReportInputError(f"{where}: field {dotted}: missing")
        cur = cur[part]
    if cur is None and optional:
        return None
    ok = {
        "number": _is_number(cur),
        "int": isinstance(cur, int) and not isinstance(cur, bool),
        "str": isinstance(cur, str),
        "bool": isinstance(cur, bool),
        "dict": isinstance(cur, dict),
        "list": isinstance(cur, list),
    }[kind]
    if not ok:
        raise ReportInputError(f"{where}: field {dotted}: expected {kind}, got {_kind(cur)} {cur!r:.60}")
    return float(cur) if kind == "number" else cur


def _numbers(obj: Any, dotted: str, where: str) -> dict[str, float]:
    """A mapping of names to numbers at ``dotted``."""
    keys = tuple(dotted.split("."))
    d = _field(obj, keys, where, "dict")
    return {k: _field(obj, (*keys, k), where, "number") for k in d}


def _top(obj: Any, where: str) -> dict:
    if not isinstance(obj, dict):
        raise ReportInputError(f"{where}: expected a JSON object at the top, got {_kind(obj)}")
    return obj


# ----------------------------------------------------------------------------- parsers


def parse_reconstruct(obj: Any, where: str) -> ReconstructMetrics:
    obj = _top(obj, where)
    known = {"rmse", "nis_mean", "nis_expected", "samples_per_s"}
    return ReconstructMetrics(
        rmse_filter=_numbers(obj, "rmse.filter", where),
        rmse_smoother=_numbers(obj, "rmse.smoother", where),
        nis_mean=_field(obj, "nis_mean", where, "number", optional=True),
        nis_expected=_field(obj, "nis_expected", where, "number", optional=True),
        samples_per_s=_field(obj, "samples_per_s", where, "number", optional=True),
        extra={k: v for k, v in obj.items() if k not in known and (_is_number(v) or isinstance(v, str))},
    )


def parse_train(obj: Any, where: str) -> TrainMetrics:
    obj = _top(obj, where)
    phases = {}
    for phase in _CURVE_PHASES:
        d = _field(obj, phase, where, "dict", optional=True)
        if d is not None:
            phases[phase] = {k: v for k, v in d.items() if _is_number(v) or isinstance(v, bool)}
    return TrainMetrics(
        family=_field(obj, "family", where, "str"),
        epochs_pretrain=_field(obj, "epochs_pretrain", where, "int"),
        epochs_finetune=_field(obj, "epochs_finetune", where, "int"),
        stopped_early=_field(obj, "stopped_early", where, "bool"),
        val_loss=_field(obj, "val_loss", where, "number", optional=True),
        phases=phases,
        trainable=_field(obj, "parameters.trainable", where, "int", optional=True),
        seconds=_field(obj, "seconds", where, "number", optional=True),
        structure=_structure(obj),
    )


def _structure(obj: dict) -> str | None:
    """The trained network's structure as one line (``structure`` and ``init`` of train.json)."""
    st = obj.get("structure")
    if not isinstance(st, dict):
        return None
    parts = [f"{k} {v}" for k, v in st.items() if isinstance(v, (int, float, str, list)) and k != "names"]
    init = obj.get("init")
    return ", ".join(parts + ([f"init {init}"] if isinstance(init, str) else [])) or None


def parse_tuning(obj: Any, where: str) -> TuningMetrics:
    obj = _top(obj, where)
    best = _field(obj, "best", where, "dict")
    _field(obj, "best.weights", where, "int")
    _field(obj, "best.score", where, "number")
    choice = obj.get("kernel_choice")
    kernel = choice.get("summary") if isinstance(choice, dict) else None
    if not isinstance(kernel, str):
        kernel = obj.get("kernel") if isinstance(obj.get("kernel"), str) else None
    return TuningMetrics(networks=_field(obj, "networks", where, "int"),
                         seconds=_field(obj, "seconds", where, "number"), best=dict(best), kernel=kernel)


def parse_validation(obj: Any, where: str) -> ValidationMetrics:
    obj = _top(obj, where)
    mse_obj = _field(obj, "mse", where, "dict")
    horizon_obj = _field(obj, "mse_by_horizon", where, "dict")
    for model in ("black_box", "gray_box"):
        _field(obj, f"mse.{model}", where, "dict")
    mse: dict[str, dict[str, float]] = {}
    horizon: dict[str, dict[str, list[float]]] = {}
    for model in mse_obj:
        mse[model] = {axis: _field(obj, f"mse.{model}.{axis}", where, "number") for axis in AXES}
    for model in horizon_obj:
        horizon[model] = {}
        for axis in AXES:
            values = _field(obj, f"mse_by_horizon.{model}.{axis}", where, "list")
            if not values or not all(_is_number(v) for v in values):
                raise ReportInputError(f"{where}: field mse_by_horizon.{model}.{axis}: "
                                       f"expected a non-empty list of numbers, got {values!r:.60}")
            horizon[model][axis] = [float(v) for v in values]
    return ValidationMetrics(
        n_step=_field(obj, "n_step", where, "int"),
        units=_field(obj, "units", where, "str"),
        mse=mse,
        mse_by_horizon=horizon,
        samples=_field(obj, "samples", where, "int"),
        family=_field(obj, "family", where, "str", optional=True),
        start=_field(obj, "start", where, "str", optional=True),
        mse_smoother_start=({m: {a: _field(obj, ("mse_smoother_start", m, a), where, "number") for a in AXES}
                             for m in _field(obj, "mse_smoother_start", where, "dict")}
                            if obj.get("mse_smoother_start") is not None else None),
        free_run=({m: {a: _field(obj, ("free_run", m, a), where, "number", optional=True) for a in AXES}
                   for m in _field(obj, "free_run", where, "dict")} if obj.get("free_run") is not None else None),
    )


def parse_control(obj: Any, where: str) -> dict[str, dict[str, dict[str, float | None]]]:
    """``control.json``: CONTROLLER -> ENV -> metric -> value (null allowed: not measured)."""
    obj = _top(obj, where)
    out: dict[str, dict[str, dict[str, float | None]]] = {}
    for ctrl in obj:
        out[ctrl] = {}
        for env in _field(obj, (ctrl,), where, "dict"):
            metrics = _field(obj, (ctrl, env), where, "dict")
            out[ctrl][env] = {k: _field(obj, (ctrl, env, k), where, "number", optional=True) for k in metrics
                              if k not in ("status", "reason", "timing", "recording", "digest")}
    return out


def parse_design(obj: Any, where: str) -> dict[str, dict[str, dict[str, Any]]]:
    """``design.json``: CONTROLLER -> MODEL -> {status, reason, max_abs_pole, points, max_residual}."""
    obj = _top(obj, where)
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for ctrl in obj:
        out[ctrl] = {}
        for model in _field(obj, (ctrl,), where, "dict"):
            k = (ctrl, model)
            out[ctrl][model] = {"status": _field(obj, (*k, "status"), where, "str"),
                                "reason": _field(obj, (*k, "reason"), where, "str", optional=True),
                                "max_abs_pole": _field(obj, (*k, "max_abs_pole"), where, "number", optional=True),
                                "points": _field(obj, (*k, "points"), where, "int"),
                                "max_residual": _field(obj, (*k, "max_residual"), where, "number", optional=True)}
    return out


def parse_identify(obj: Any, where: str) -> dict[str, Any]:
    """``identify.json``: ``parameters`` (name -> value, std, datasheet) and the val output error
    of the datasheet and the identified gray box (``fit_by_split.val.<model>.all.<axis>``, null
    allowed)."""
    obj = _top(obj, where)
    params = {}
    for name in _field(obj, "parameters", where, "dict"):
        params[name] = {k: _field(obj, ("parameters", name, k), where, "number") for k in ("value", "std", "datasheet")}
    fit = {m: {a: _field(obj, ("fit_by_split", "val", m, "all", a), where, "number", optional=True) for a in AXES}
           for m in ("datasheet", "identified")}
    return {"parameters": params, "fit_val": fit, "horizon": _field(obj, "horizon", where, "int"),
            "at_bound": [str(v) for v in _field(obj, "at_bound", where, "list")]}


def _spread(obj: Any, dotted: tuple[str, ...], where: str, *, optional: bool = False) -> dict[str, float] | None:
    if _field(obj, dotted, where, "dict", optional=optional) is None:
        return None
    return {k: _field(obj, (*dotted, k), where, "number") for k in ("mean", "min", "max")}


def parse_study(obj: Any, where: str) -> dict[str, Any]:
    """``study.json`` (``make study``): per truth the gray/black ratios (mean, min, max over the
    seeds) overall and per experiment (null: the experiment has no windows of that axis), and how
    the study was made."""
    obj = _top(obj, where)
    truths = {}
    for name in _field(obj, "truths", where, "dict"):
        t = ("truths", name)
        entry: dict[str, Any] = {"description": _field(obj, (*t, "description"), where, "str", optional=True) or "",
                                 "reaches": _field(obj, (*t, "worst_seed_reaches_seed_ratios"), where, "bool")}
        for a in AXES:
            entry[f"ratio_{a}"] = _spread(obj, (*t, f"ratio_{a}"), where)
            entry[f"ratio_datasheet_{a}"] = _spread(obj, (*t, f"ratio_datasheet_{a}"), where, optional=True)
        entry["by_experiment"] = {exp: {a: _spread(obj, (*t, "by_experiment", exp, f"ratio_{a}"), where, optional=True)
                                        for a in AXES}
                                  for exp in _field(obj, (*t, "by_experiment"), where, "dict")}
        truths[name] = entry
    meta = {k: _field(obj, k, where, "str", optional=True)
            for k in ("profile", "start", "split", "git_rev", "cpu", "fingerprint", "study_file")}
    return {"seeds": _field(obj, "seeds", where, "int"), "truths": truths,
            "seed_ratios": {a: _field(obj, ("seed_ratios", a), where, "number") for a in AXES},
            "seconds": _field(obj, "seconds", where, "number", optional=True), **meta}


def parse_deploy(obj: Any, where: str) -> dict[str, Any]:
    """``deploy.json``, flattened to ``key.sub`` -> scalar (a list of scalars as one comma-separated string)."""
    obj = _top(obj, where)
    _field(obj, "bundle_sha256", where, "str")
    flat = flatten(obj)
    scalar = lambda v: v is None or _is_number(v) or isinstance(v, (str, bool))  # noqa: E731
    for k, v in flat.items():
        if isinstance(v, list) and all(scalar(x) for x in v):
            flat[k] = ", ".join(str(x) for x in v)
        elif isinstance(v, dict) and not v:  # e.g. ``refused: {}`` when every controller ships
            flat[k] = "none"
        elif not scalar(v):
            raise ReportInputError(f"{where}: field {k}: expected a number or a string, got {_kind(v)}")
    return flat


def parse_params(text: str, where: str) -> dict[str, Any]:
    """A params.yaml, as a mapping (empty for an empty file)."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ReportInputError(f"{where}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if data is None:
        return {}
    return _top(data, where)


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Nested mappings as ``{"a.b.c": leaf}``; lists are leaves."""
    if not isinstance(obj, dict):
        return {prefix: obj}
    out: dict[str, Any] = {}
    for k, v in obj.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and v:
            out.update(flatten(v, key))
        else:
            out[key] = v
    return out


def parse_json(data: bytes, where: str) -> Any:
    try:
        return json.loads(data)
    except UnicodeDecodeError:
        raise ReportInputError(f"{where}: not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise ReportInputError(f"{where}: not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None


# ----------------------------------------------------------------------------- reading


def _kept(method):
    """Keep a loader's result on its :class:`Sources` (each input is read and checked once)."""

    @functools.wraps(method)
    def wrapper(self):
        name = method.__name__
        if name not in self._memo:
            self._memo[name] = method(self)
        return self._memo[name]

    return wrapper


class Sources:
    """The inputs under one project ROOT; records every file it read (``read``) for provenance."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.read: list[InputFile] = []
        self._memo: dict[str, Any] = {}
        self.skipped_states: list[str] = []  # state tables of other plants (see state_files)

    def load_all(self) -> list[Missing]:
        """Read and check every input now (so a malformed one fails before any rendering);
        later calls return the kept results. Returns the absent inputs."""
        loaders = (self.logs, self.ingest, self.manifest, self.states, self.reconstruct, self.tuning,
                   self.tuning_results, self.train, self.curves, self.validation, self.identify, self.study, self.traces, self.design, self.control, self.control_traces,
                   self.deploy)
        return [r for r in (f() for f in loaders) if isinstance(r, Missing)]

    def _path(self, rel: str) -> Path:
        return self.root / rel

    def _note(self, rel: str, data: bytes) -> None:
        self.read.append(InputFile(rel, len(data), hashlib.sha256(data).hexdigest()))

    def _bytes(self, rel: str) -> bytes | None:
        p = self._path(rel)
        if not p.is_file():
            return None
        try:
            data = p.read_bytes()
        except OSError as exc:
            raise ReportInputError(f"{rel}: cannot be read: {exc.strerror}") from None
        self._note(rel, data)
        return data

    def json(self, key: str) -> Any | Missing:
        rel = PATHS[key]
        data = self._bytes(rel)
        return Missing(rel) if data is None else parse_json(data, rel)

    def _parsed(self, key: str, parser) -> Any:
        obj = self.json(key)
        return obj if isinstance(obj, Missing) else parser(obj, PATHS[key])

    @_kept
    def reconstruct(self) -> ReconstructMetrics | Missing:
        return self._parsed("reconstruct", parse_reconstruct)

    @_kept
    def train(self) -> TrainMetrics | Missing:
        return self._parsed("train", parse_train)

    @_kept
    def tuning(self) -> TuningMetrics | Missing:
        return self._parsed("tuning", parse_tuning)

    @_kept
    def validation(self) -> ValidationMetrics | Missing:
        return self._parsed("validation", parse_validation)

    @_kept
    def identify(self) -> dict | Missing:
        return self._parsed("identify", parse_identify)

    @_kept
    def study(self) -> dict | Missing:
        return self._parsed("study", parse_study)

    @_kept
    def design(self) -> dict | Missing:
        return self._parsed("design", parse_design)

    @_kept
    def control(self) -> dict | Missing:
        return self._parsed("control", parse_control)

    @_kept
    def deploy(self) -> dict | Missing:
        return self._parsed("deploy", parse_deploy)

    @_kept
    def ingest(self) -> dict[str, dict[str, Any]] | Missing:
        """``ingest.json``: per log {samples, gaps, interpolated, dropped, (source, experiment)}."""
        rel = PATHS["ingest"]
        obj = self.json("ingest")
        if isinstance(obj, Missing):
            return obj
        obj = _top(obj, rel)
        for log in obj:
            _field(obj, (log,), rel, "dict")
            for k in ("samples", "gaps", "interpolated", "dropped"):
                _field(obj, (log, k), rel, "int")
        return obj

    @_kept
    def logs(self) -> dict[str, dict[str, Any]] | Missing:
        """``logs.json``: the inventory of raw logs, path -> {messages, start_ns, end_ns, problems}."""
        rel = PATHS["logs"]
        obj = self.json("logs")
        if isinstance(obj, Missing):
            return obj
        logs = _field(_top(obj, rel), "logs", rel, "dict")
        for name in logs:
            _field(obj, ("logs", name), rel, "dict")
            _field(obj, ("logs", name, "messages"), rel, "int")
            for k in ("start_ns", "end_ns"):
                _field(obj, ("logs", name, k), rel, "int", optional=True)
            _field(obj, ("logs", name, "problems"), rel, "list", optional=True)
        return logs

    @_kept
    def manifest(self) -> dict[str, dict[str, dict[str, Any]]] | Missing:
        """``datasets/manifest.json``: source -> split -> {rows, seconds, experiments, logs}."""
        rel = PATHS["manifest"]
        obj = self.json("manifest")
        if isinstance(obj, Missing):
            return obj
        splits = _field(_top(obj, rel), "splits", rel, "dict")
        for source in splits:
            for split in _field(obj, ("splits", source), rel, "dict"):
                key = ("splits", source, split)
                _field(obj, key, rel, "dict")
                _field(obj, (*key, "rows"), rel, "int")
                _field(obj, (*key, "seconds"), rel, "number")
                _field(obj, (*key, "experiments"), rel, "list", optional=True)
                _field(obj, (*key, "logs"), rel, "list", optional=True)
        return splits

    def _parquet(self, rel: str, columns: tuple[str, ...], optional: tuple[str, ...] = (),
                 present: tuple[str, ...] = ()) -> pl.DataFrame:
        """``columns`` (required) and ``optional`` columns of a parquet file; ``present`` columns
        must exist but are not read."""
        p = self._path(rel)
        try:
            lazy = pl.scan_parquet(p)
            names = lazy.collect_schema().names()
        except (OSError, pl.exceptions.PolarsError) as exc:
            raise ReportInputError(f"{rel}: not a readable parquet file: {str(exc).splitlines()[0]}") from None
        absent = [c for c in (*columns, *present) if c not in names]
        if absent:
            raise ReportInputError(f"{rel}: column {absent[0]}: missing (expected columns {[*columns, *present]})")
        try:
            frame = lazy.select([*columns, *(c for c in optional if c in names)]).collect()
        except (OSError, pl.exceptions.PolarsError) as exc:
            raise ReportInputError(f"{rel}: not a readable parquet file: {str(exc).splitlines()[0]}") from None
        self.read.append(InputFile(rel, p.stat().st_size, _sha256_file(p)))
        return frame

    @_kept
    def state_files(self) -> list[str] | Missing:
        """The CE 150 reconstructed-state tables, relative to ROOT, sorted.

        A table without the CE 150 signals (``psi``, ``phi``, ``u_m``, ``u_t``) belongs to another
        plant (the reconstruct stage copies those as they are): it is skipped and listed in
        ``skipped_states``. A CE 150 table without its estimates is malformed.
        """
        folder = self._path(PATHS["states"])
        files = sorted(folder.glob("*.parquet")) if folder.is_dir() else []
        out = []
        for f in files:
            rel = str(f.relative_to(self.root))
            try:
                names = pl.scan_parquet(f).collect_schema().names()
            except (OSError, pl.exceptions.PolarsError) as exc:
                raise ReportInputError(f"{rel}: not a readable parquet file: {str(exc).splitlines()[0]}") from None
            if all(c in names for c in _CE150_SIGNALS):
                out.append(rel)
            else:
                self.skipped_states.append(rel)
        if not out:
            return Missing(f"{PATHS['states']}/*.parquet")
        return out

    @_kept
    def states(self) -> pl.DataFrame | Missing:
        """Every row of every state table: log, source, experiment, segment (0 where absent), run,
        t [s], psi, phi [rad]."""
        files = self.state_files()
        if isinstance(files, Missing):
            return files
        frames = []
        for rel in files:
            f = self._parquet(rel, _STATES_COLUMNS, optional=("segment",), present=_ESTIMATE_COLUMNS)
            if "segment" not in f.columns:
                f = f.with_columns(pl.lit(0).alias("segment"))
            frames.append(f.select("log", "source", "experiment", "segment", "run", "t", "psi", "phi")
                          .with_columns(pl.col("segment").cast(pl.Int64), pl.col("run").cast(pl.Int64)))
        return pl.concat(frames, how="vertical_relaxed")

    def state_run(self, log: str) -> pl.DataFrame:
        """All rows of one log's state table with the estimates ``x_*``, ``std_*`` (and truth ``true_*``)."""
        files = self.state_files()
        if isinstance(files, Missing):
            raise ReportInputError(f"{PATHS['states']}: no state tables")
        for rel in files:
            if Path(rel).stem == log:
                break
        else:
            raise ReportInputError(f"{PATHS['states']}: no table for log {log!r}")
        return self._parquet(rel, ("run", "t", "psi", "phi", *_ESTIMATE_COLUMNS),
                             optional=("segment", *(f"true_{s}" for s in STATES)))

    @_kept
    def curves(self) -> dict[str, dict[str, Curve]] | Missing:
        """The dvclive curves phase -> name -> Curve (train_loss, val_loss of pretrain, finetune)."""
        out: dict[str, dict[str, Curve]] = {}
        for phase in _CURVE_PHASES:
            for name in _CURVE_NAMES:
                rel = f"{PATHS['curves']}/{phase}/{name}.tsv"
                data = self._bytes(rel)
                if data is not None:
                    out.setdefault(phase, {})[name] = _parse_tsv(data, rel, name)
        return out if out else Missing(f"{PATHS['curves']}/{{pretrain,finetune}}/*.tsv")

    @_kept
    def tuning_results(self) -> pl.DataFrame | Missing:
        rel = PATHS["tuning_results"]
        if not self._path(rel).is_file():
            return Missing(rel)
        frame = self._parquet(rel, _TUNING_COLUMNS, optional=("config_id", "activation", "epochs", "dataset"))
        if frame.height == 0:
            raise ReportInputError(f"{rel}: no rows")
        if frame["hidden"].dtype.base_type() is not pl.List:
            raise ReportInputError(f"{rel}: column hidden: expected list[int], got {frame['hidden'].dtype}")
        return frame

    @_kept
    def traces(self) -> pl.DataFrame | Missing:
        rel = PATHS["traces"]
        if not self._path(rel).is_file():
            return Missing(rel)
        frame = self._parquet(rel, _TRACES_COLUMNS, optional=("psi_truth", "phi_truth"))
        if frame.height == 0:
            raise ReportInputError(f"{rel}: no rows")
        return frame.with_columns(pl.col("run").cast(pl.String))

    @_kept
    def control_traces(self) -> pl.DataFrame | Missing:
        rel = PATHS["control_traces"]
        if not self._path(rel).is_file():
            return Missing(rel)
        return self._parquet(rel, ("controller", "env", "t", "psi_ref", "psi", "phi_ref", "phi", "u_m", "u_t"))

    def provenance(self) -> Provenance:
        """Generation time, git revision of ROOT (None outside git) and the params profile."""
        now = _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()
        rev = _git(self.root, "rev-parse", "HEAD")
        dirty = None
        if rev is not None:
            status = _git(self.root, "status", "--porcelain", "--untracked-files=no")
            dirty = bool(status) if status is not None else None
        profile = None
        data = self._bytes(PATHS["params"])
        if data is not None:
            params = parse_params(data.decode("utf-8", "replace"), PATHS["params"])
            profile = _field(params, "profile", PATHS["params"], "str", optional=True)
        return Provenance(now, str(self.root.resolve()), rev, dirty, profile)


def _git(root: Path, *args: str) -> str | None:
    """Output of ``git -C root ARGS`` (stripped), or None where git or the repository is absent."""
    try:
        res = subprocess.run(["git", "-C", str(root), *args], check=False, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return res.stdout.strip() if res.returncode == 0 else None


def _sha256_file(p: Path) -> str:
    h = hashlib.sha256()
    with p.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _parse_tsv(data: bytes, where: str, name: str) -> Curve:
    """A dvclive TSV (header ``step<TAB>name``, one row per step)."""
    lines = [ln for ln in data.decode("utf-8", "replace").splitlines() if ln.strip()]
    if not lines:
        raise ReportInputError(f"{where}: empty; expected a header 'step\\t{name}'")
    header = lines[0].split("\t")
    if "step" not in header or name not in header:
        raise ReportInputError(f"{where}: header {header}: expected columns 'step' and {name!r}")
    i_step, i_val = header.index("step"), header.index(name)
    steps, values = [], []
    for n, ln in enumerate(lines[1:], start=2):
        cells = ln.split("\t")
        try:
            steps.append(float(cells[i_step]))
            values.append(float(cells[i_val]))
        except (IndexError, ValueError):
            raise ReportInputError(f"{where}: line {n}: field {name}: expected numbers, got {ln!r:.60}") from None
    return Curve(np.asarray(steps), np.asarray(values))


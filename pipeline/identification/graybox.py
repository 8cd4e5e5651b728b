"""Gray-box identification of the nominal CE 150 model from rig data, and its artefact on disk.

Contract: :func:`identify` estimates the physical parameters ``IdentifyParams.parameters`` of
:class:`~pipeline.plants.ce150.CE150Nominal` from the **train** split, as MATLAB's ``nlgreyest``
or the seed's reference [4] would: it minimises the multi-step output error — from each window's
start state (the reconstructed ``x_*`` columns, the rotor speeds included), the model runs
``horizon`` steps on the measured inputs and its angles are compared with the measured ones,
each angle's error over the measured angle's standard deviation on the train windows; an axis
locked over a window (the single-axis experiments) adds nothing for that axis — with
:func:`scipy.optimize.least_squares` (trust-region reflective, bounds, the logarithm of each
parameter as the unknown, so every parameter stays positive; a parameter whose datasheet value
is 0, the cable stiffness ``k_c``, as ``value / scale`` in ``[0, bound_factor]``). It starts from the datasheet
values and from ``starts - 1`` seeded random points around them, and **selects on the val
split** (the lowest val output error); the test split is never read. The parameters' standard
errors come from the Jacobian at the optimum (``s^2 (J^T J)^-1`` in the log parameters, then the
delta method; overlapping windows make the residuals correlated, so they are a lower bound of
the true uncertainty). Returns an :class:`Identification`; writes nothing.

:func:`save_graybox` / :func:`load_graybox` write and read ``models/graybox/graybox.json``
(format ``rigtwin-graybox/1``: every parameter of :class:`CE150Params`, the fitted ones with
their standard error, datasheet value and bounds); :func:`load_graybox` returns the
:class:`CE150Params` (a malformed file is an :class:`IdentificationError` naming the file and
key).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.atomic import write_json
from pipeline.errors import ConfigError, RigtwinError
from pipeline.identification.params import LINEAR_SCALE, IdentifyParams, IdentifySizes
from pipeline.plants.ce150 import CE150Nominal, CE150Params
from pipeline.validation.nstep import NStepWindows, predict_gray_box

__all__ = ["Identification", "IdentificationError", "identify", "output_error", "save_graybox", "load_graybox",
           "FORMAT", "GRAYBOX_FILE"]

FORMAT = "rigtwin-graybox/1"
GRAYBOX_FILE = "graybox.json"
_log = logging.getLogger(__name__)


class IdentificationError(RigtwinError, ValueError):
    """Data that cannot be identified on, a failed fit, or a malformed gray-box file."""


@dataclasses.dataclass(frozen=True, eq=False)
class Identification:
    """The identified parameters (``params``: every one of CE150Params), the fitted ones'
    standard errors (``se``; ``std`` in the metrics), and the metrics (docs/reference.md, ``reports/metrics/identify.json``)."""

    params: CE150Params
    se: dict[str, float]
    metrics: dict[str, Any]


def _windows(ds: Any, p: IdentifyParams, n: int, rng: np.random.Generator, where: str) -> NStepWindows:
    w = NStepWindows.from_dataset(ds, p.horizon, p.stride, 1, where=where)
    if len(w) > n:
        w = w.take(np.sort(rng.choice(len(w), n, replace=False)))
    return w


def _mask(w: NStepWindows) -> np.ndarray:
    """(W, 1, 2): 1 where an axis is free over the window, 0 where it is locked."""
    free = np.ones((len(w), 2)) if w.locked is None else (~w.locked).astype(float)
    return free[:, None, :]


def output_error(w: NStepWindows, params: CE150Params, ts: float) -> dict[str, Any]:
    """Multi-step output error of ``params`` on ``w``: per angle the MSE over all horizons [rad^2],
    over the windows where that axis is free; overall and per experiment."""
    pred = predict_gray_box(w, CE150Nominal(params), ts=ts)
    mask = _mask(w)
    err = (pred - w.y) ** 2 * mask

    def mse(rows: np.ndarray) -> dict[str, float | None]:
        out: dict[str, float | None] = {}
        for j, angle in enumerate(("psi", "phi")):
            n = float(mask[rows, 0, j].sum()) * w.n
            out[angle] = float(err[rows, :, j].sum() / n) if n else None
        return out

    result: dict[str, Any] = {"all": mse(np.ones(len(w), dtype=bool))}
    if w.experiment is not None:
        for name in sorted(set(w.experiment.tolist())):
            result[name] = mse(w.experiment == name)
    return result


def identify(train: Any, val: Any, p: IdentifyParams, sizes: IdentifySizes, *,
             datasheet: CE150Params | None = None, progress: Callable[[str], None] | None = None) -> Identification:
    """Fit ``p.parameters`` on ``train``, select the start on ``val`` (module docstring)."""
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    base = datasheet or CE150Params()
    names = list(p.parameters)
    rng = np.random.default_rng(p.seed)
    wt = _windows(train, p, sizes.windows, rng, "identify: train")
    wv = _windows(val, p, sizes.windows, rng, "identify: val")
    ts = float(train.ts)
    mask_t, mask_v = _mask(wt), _mask(wv)
    free = mask_t[:, 0, :].astype(bool)
    scale = np.array([float(np.std(wt.y[free[:, j], :, j])) if free[:, j].any() else 1.0 for j in range(2)])
    scale = np.where(scale > 0, scale, 1.0)
    # the unknowns: log(value) for a positive datasheet value, value / scale for LINEAR_SCALE's
    linear = np.array([n in LINEAR_SCALE and getattr(base, n) == 0 for n in names])
    for n, lin in zip(names, linear):
        if not lin and getattr(base, n) <= 0:
            raise IdentificationError(f"identify.parameters: {n}: its datasheet value is {getattr(base, n)!r}; "
                                      "expected > 0 (fitted as a logarithm)")
    lin_scale = np.array([LINEAR_SCALE.get(n, 1.0) for n in names])
    theta0 = np.array([0.0 if lin else math.log(getattr(base, n)) for n, lin in zip(names, linear)])
    half = math.log(p.bound_factor)
    lower = np.where(linear, 0.0, theta0 - half)
    upper = np.where(linear, p.bound_factor, theta0 + half)

    def values_of(theta: np.ndarray) -> np.ndarray:
        return np.where(linear, theta * lin_scale, np.exp(theta))

    def params_of(theta: np.ndarray) -> CE150Params:
        return dataclasses.replace(base, **{n: float(v) for n, v in zip(names, values_of(theta))})

    def residuals(theta: np.ndarray, w: NStepWindows, mask: np.ndarray) -> np.ndarray:
        try:
            pred = predict_gray_box(w, CE150Nominal(params_of(theta)), ts=ts, substeps=p.substeps)
        except ConfigError:  # not reachable inside the bounds; a large residual keeps the solver away
            return np.full(w.y.size, 1e3)
        r = (pred - w.y) / scale * mask
        return np.where(np.isfinite(r), r, 1e3).ravel()

    def objective(theta: np.ndarray, w: NStepWindows, mask: np.ndarray) -> float:
        r = residuals(theta, w, mask)
        return float(r @ r / max(1.0, float(mask.sum()) * w.n))

    def random_start() -> np.ndarray:
        step = rng.uniform(-p.spread, p.spread, len(names))
        return np.where(linear, np.abs(step), theta0 + step)  # a linear one: spread x scale above 0

    starts = [theta0] + [random_start() for _ in range(p.starts - 1)]
    runs = []
    for i, start in enumerate(starts):
        s0 = time.perf_counter()
        res = least_squares(residuals, start, bounds=(lower, upper), args=(wt, mask_t), method="trf",
                            x_scale="jac", max_nfev=sizes.max_nfev)
        run = {"start": i, "train_objective": objective(res.x, wt, mask_t), "val_objective": objective(res.x, wv, mask_v),
               "nfev": int(res.nfev), "status": int(res.status), "message": str(res.message),
               "seconds": round(time.perf_counter() - s0, 2), "theta": res.x, "jac": res.jac, "fun": res.fun}
        runs.append(run)
        line = (f"identify: start {i + 1}/{len(starts)}: train {run['train_objective']:.4g}, val "
                f"{run['val_objective']:.4g} (normalised output error) in {run['nfev']} evaluations, "
                f"{run['seconds']:.1f} s")
        _log.info("%s", line)
        if progress is not None:
            progress(line)
    best = min(runs, key=lambda r: r["val_objective"])
    if not math.isfinite(best["val_objective"]):
        raise IdentificationError("identify: no start reached a finite output error on the val split")
    fitted = params_of(best["theta"])
    # standard errors: s^2 (J^T J)^-1 over the residuals that count (free axes)
    jac, fun = np.asarray(best["jac"]), np.asarray(best["fun"])
    m = int(mask_t.sum()) * wt.n
    dof = max(1, m - len(names))
    s2 = float(fun @ fun) / dof
    cov = s2 * np.linalg.pinv(jac.T @ jac)
    se_log = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    values = values_of(best["theta"])
    se = {n: float(e * (lin_scale[i] if linear[i] else values[i])) for i, (n, e) in enumerate(zip(names, se_log))}
    at_bound = [n for n, t, lo, hi in zip(names, best["theta"], lower, upper) if min(t - lo, hi - t) < 1e-3]
    fit = {which: {"datasheet": output_error(w, base, ts), "identified": output_error(w, fitted, ts)}
           for which, w in (("train", wt), ("val", wv))}
    metrics = {
        "format": FORMAT, "units": "rad^2 (output error: MSE over horizons 1..horizon, free axes only)",
        "horizon": p.horizon, "stride": p.stride, "windows": {"train": len(wt), "val": len(wv)},
        "parameters": {n: {"value": float(v), "std": se[n], "datasheet": float(getattr(base, n)),
                           "lower": float(values_of(lower)[i]), "upper": float(values_of(upper)[i])}
                       for i, (n, v) in enumerate(zip(names, values))},
        "at_bound": at_bound,
        "chosen_start": best["start"], "selected_on": "val",
        "starts": [{k: v for k, v in r.items() if k not in ("theta", "jac", "fun")} for r in runs],
        # CONTRACTS: fit = the identified model's output error on the train split per experiment;
        # fit_by_split: both splits, both models, in full
        "fit": {e: {"mse_psi": v["psi"], "mse_phi": v["phi"]} for e, v in fit["train"]["identified"].items()},
        "fit_by_split": fit, "seconds": round(time.perf_counter() - t0, 2),
    }
    return Identification(params=fitted, se=se, metrics=metrics)


def save_graybox(result: Identification, directory: str | os.PathLike) -> Path:
    """Write ``DIRECTORY/graybox.json`` (atomically): every parameter, the fitted ones' errors."""
    target = Path(directory)
    target.mkdir(parents=True, exist_ok=True)
    doc = {"format": FORMAT, "model": "ce150_nominal",
           "parameters": dataclasses.asdict(result.params),
           "fitted": {n: result.metrics["parameters"][n] for n in result.se},
           "selected_on": "val", "horizon": result.metrics["horizon"]}
    write_json(target / GRAYBOX_FILE, doc)
    return target / GRAYBOX_FILE


def load_graybox(directory: str | os.PathLike) -> CE150Params:
    """The identified :class:`CE150Params` of ``DIRECTORY/graybox.json`` (checked)."""
    path = Path(directory) / GRAYBOX_FILE
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise IdentificationError(f"{path}: no such file (run the identify stage)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise IdentificationError(f"{path}: cannot read the gray box: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise IdentificationError(f"{path}: format: expected {FORMAT!r}, got {got!r}")
    values = doc.get("parameters")
    known = {f.name for f in dataclasses.fields(CE150Params)}
    if not isinstance(values, dict) or set(values) - known:
        extra = sorted(set(values) - known) if isinstance(values, dict) else values
        raise IdentificationError(f"{path}: parameters: expected a mapping of CE150Params fields, got {extra!r}")
    try:
        return CE150Params(**{k: float(v) for k, v in values.items()})
    except (TypeError, ValueError) as exc:  # ConfigError is a ValueError
        raise IdentificationError(f"{path}: parameters: {exc}") from None

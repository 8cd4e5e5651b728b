"""Gray-box identification of the nominal CE 150 model from rig data, and its artefact on disk.

Contract: :func:`identify` estimates the physical parameters ``IdentifyParams.parameters`` of
:class:`~pipeline.plants.ce150.CE150Nominal` from the **train** split, as MATLAB's ``nlgreyest``
or the seed's reference [4] would: it minimises the multi-step output error — from each window's
start state, the model runs
``horizon`` steps on the measured inputs and its angles are compared with the measured ones,
each angle's error over the measured angle's standard deviation on the train windows; an axis
locked over a window (the single-axis experiments) adds nothing for that axis — with
:func:`scipy.optimize.least_squares` (trust-region reflective, bounds, the logarithm of each
parameter as the unknown, so every parameter stays positive; a parameter whose datasheet value
is 0, the cable stiffness ``k_c``, as ``value / scale`` in ``[0, bound_factor]``). It starts from the datasheet
values and from ``starts - 1`` seeded random points around them, and **selects on the val
split** (the lowest val output error); the test split is never read.

The start states (the unmeasured rotor speeds and rates included) come, with ``start:
filter``, from the forward EKF (:func:`pipeline.validation.causal.causal_states`: past samples
only, as the validation's predictor starts) run with the model being fitted: round 1 filters
with the datasheet model and fits from every start; each of the ``filter_rounds - 1`` further
rounds refilters with the fit so far and goes on fitting from it (the same windows, none in a
piece's first ``burn_in_s``). With ``start: smoother`` they are the ``x_*`` columns (the
reconstruct stage's RTS smoother with the datasheet model, which has seen the window's own
samples). The parameters' standard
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
import logging
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.atomic import read_json, write_json
from pipeline.errors import ConfigError, RigtwinError
from pipeline.identification.joint import fit_projected, fit_states, parameter_covariance
from pipeline.identification.params import LINEAR_SCALE, IdentifyParams, IdentifySizes
from pipeline.plants.ce150 import CE150Nominal, CE150Params
from pipeline.validation.nstep import STATES, NStepWindows, predict_gray_box

__all__ = ["Identification", "IdentificationError", "identify", "output_error", "save_graybox", "load_graybox",
           "load_graybox_delay",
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


def _windows(ds: Any, p: IdentifyParams, where: str, filter_params: Any,
             params: CE150Params) -> tuple[NStepWindows, np.ndarray | None]:
    """Every multi-step window of ``ds``; unless ``p.start == "smoother"`` each starts from the
    forward EKF of ``params``'s model (past samples only) and none in a piece's first
    ``p.burn_in_s``. With ``start: estimate`` also the (W, 6) mask of the start-state
    components that are estimated: all but a locked axis's angle and rate."""
    history = max(1, p.input_delay)  # the inputs logged before the window's start that act in it
    if p.start == "smoother":
        return NStepWindows.from_dataset(ds, p.horizon, p.stride, history, where=where), None
    from pipeline.validation.causal import causal_states, settled

    filtered = causal_states(ds, CE150Nominal(params), filter_params)
    w = NStepWindows.from_dataset(filtered, p.horizon, p.stride, history, where=where)
    keep = settled(filtered, w, p.burn_in_s)
    if not keep.any():
        raise IdentificationError(f"{where}: no window starts after the first identify.burn_in_s = {p.burn_in_s:g} s "
                                  "of a piece: expected pieces longer than that")
    w = w.take(keep)
    if p.start != "estimate":
        return w, None
    free = np.ones(w.x0.shape, dtype=bool)
    if w.locked is not None:
        for j, axis in enumerate(("psi", "phi")):
            for name in (axis, f"d{axis}"):
                free[w.locked[:, j], STATES.index(name)] = False
    return w, free


#: start = estimate: the box a window's start state is fitted in, per state of STATES (omega_m,
#: psi, dpsi, omega_t, dphi, phi): rotor speeds within the input range [MU] (a first-order
#: motor never leaves it), elevation within its mechanical range, rates far above anything
#: the rig reaches (about 2 rad/s in the recordings) — a bound only against runaway windows.
STATE_BOX = (np.array([-1.0, -1.6, -5.0, -1.0, -5.0, -4.0]), np.array([1.0, 1.6, 5.0, 1.0, 5.0, 4.0]))


def _tiled(w: NStepWindows, k: int, x0: np.ndarray) -> NStepWindows:
    """``w`` repeated ``k`` times (window-major blocks), with the start states ``x0`` (k * W, 6)."""
    if k == 1:
        return dataclasses.replace(w, x0=x0)
    rows = np.tile(np.arange(len(w)), k)
    return dataclasses.replace(w.take(rows), x0=x0)


def _subset(w: NStepWindows, n: int, rng: np.random.Generator) -> np.ndarray | None:
    """A seeded choice of ``n`` of ``w``'s windows (sorted), None for all of them."""
    return np.sort(rng.choice(len(w), n, replace=False)) if len(w) > n else None


def _mask(w: NStepWindows) -> np.ndarray:
    """(W, 1, 2): 1 where an axis is free over the window, 0 where it is locked."""
    free = np.ones((len(w), 2)) if w.locked is None else (~w.locked).astype(float)
    return free[:, None, :]


def output_error(w: NStepWindows, params: CE150Params, ts: float, input_delay: int = 0) -> dict[str, Any]:
    """Multi-step output error of ``params`` on ``w`` (the inputs ``input_delay`` samples late): per
    angle the MSE over all horizons [rad^2], over the windows where that axis is free; overall and
    per experiment."""
    pred = predict_gray_box(w, CE150Nominal(params), ts=ts, input_delay=input_delay)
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


def identify(train: Any, val: Any, p: IdentifyParams, sizes: IdentifySizes, *, filter_params: Any | None = None,
             datasheet: CE150Params | None = None, progress: Callable[[str], None] | None = None) -> Identification:
    """Fit ``p.parameters`` on ``train``, select the start on ``val`` (module docstring).
    ``p.start == "filter"`` needs ``filter_params`` (the reconstruct section's
    :class:`~pipeline.estimation.ekf.ReconstructParams`)."""
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    base = datasheet or CE150Params()
    if p.start != "smoother" and filter_params is None:
        raise IdentificationError(f"identify: identify.start {p.start!r} needs the filter's settings (the reconstruct "
                                  "section)")
    names = list(p.parameters)
    rng = np.random.default_rng(p.seed)
    splits = {"train": train, "val": val}

    def windows_at(params: CE150Params) -> dict[str, NStepWindows]:
        out = {}
        for which, ds in splits.items():
            w, free = _windows(ds, p, f"identify: {which}", filter_params, params)
            if which not in picks:
                picks[which] = _subset(w, sizes.windows, rng)
            rows = picks[which]
            out[which] = w if rows is None else w.take(rows)
            estimated[which] = free if free is None or rows is None else free[rows]
        return out

    picks: dict[str, np.ndarray | None] = {}  # the same windows in every round: only the start states change
    estimated: dict[str, np.ndarray | None] = {}  # start = estimate: the start-state components fitted
    found = windows_at(base)
    wt, wv = found["train"], found["val"]
    ts = float(train.ts)
    free = _mask(wt)[:, 0, :].astype(bool)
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

    def residuals(theta: np.ndarray, w: NStepWindows, x0: np.ndarray | None = None) -> np.ndarray:
        """(W, horizon * 2) normalised output errors from the start states ``x0`` (default
        ``w.x0``); for states (K, W, 6), K sets of start states at once: (K, W, horizon * 2)."""
        many = x0 is not None and x0.ndim == 3
        K = x0.shape[0] if many else 1
        wx = w if x0 is None else _tiled(w, K, x0.reshape(-1, x0.shape[-1]))
        try:
            pred = predict_gray_box(wx, CE150Nominal(params_of(theta)), ts=ts, substeps=p.substeps,
                                    input_delay=p.input_delay)
        except ConfigError:  # not reachable inside the bounds; a large residual keeps the solver away
            out = np.full((K, len(w), w.n * 2), 1e3)
            return out if many else out[0]
        r = (pred.reshape(K, len(w), w.n, 2) - w.y[None]) / scale * _mask(w)[None]
        r = np.where(np.isfinite(r), r, 1e3).reshape(K, len(w), -1)
        return r if many else r[0]

    def objective(theta: np.ndarray, w: NStepWindows, x0: np.ndarray | None = None) -> float:
        r = residuals(theta, w, x0).ravel()
        return float(r @ r / max(1.0, float(_mask(w).sum()) * w.n))

    def states_for(theta: np.ndarray, w: NStepWindows, which: str) -> np.ndarray | None:
        """start = estimate: every window's start state fitted for the parameters ``theta``."""
        if p.start != "estimate":
            return None
        return fit_states(lambda x: residuals(theta, w, x), np.clip(w.x0, *STATE_BOX), free=estimated[which],
                          box=STATE_BOX).x0

    def random_start() -> np.ndarray:
        step = rng.uniform(-p.spread, p.spread, len(names))
        return np.where(linear, np.abs(step), theta0 + step)  # a linear one: spread x scale above 0

    def fit(start: np.ndarray, wt: NStepWindows, wv: NStepWindows) -> dict[str, Any]:
        s0 = time.perf_counter()
        if p.start == "estimate":
            theta, states, res = fit_projected(lambda th, x: residuals(th, wt, x), start, np.clip(wt.x0, *STATE_BOX),
                                               lower, upper, sizes.max_nfev, free=estimated["train"], box=STATE_BOX)
            x0t, x0v = states.x0, states_for(theta, wv, "val")
        else:
            res = least_squares(lambda th: residuals(th, wt).ravel(), start, bounds=(lower, upper), method="trf",
                                x_scale="jac", max_nfev=sizes.max_nfev)
            theta, x0t, x0v = res.x, None, None
        return {"train_objective": objective(theta, wt, x0t), "val_objective": objective(theta, wv, x0v),
                "nfev": int(res.nfev), "status": int(res.status), "message": str(res.message),
                "seconds": round(time.perf_counter() - s0, 2), "theta": theta, "x0": (x0t, x0v),
                "jac": res.jac, "fun": res.fun}

    def say(line: str) -> None:
        _log.info("%s", line)
        if progress is not None:
            progress(line)

    starts = [theta0] + [random_start() for _ in range(p.starts - 1)]
    runs = []
    for i, start in enumerate(starts):
        run = {"start": i, **fit(start, wt, wv)}
        runs.append(run)
        say(f"identify: start {i + 1}/{len(starts)}: train {run['train_objective']:.4g}, val "
            f"{run['val_objective']:.4g} (normalised output error) in {run['nfev']} evaluations, {run['seconds']:.1f} s")
    best = min(runs, key=lambda r: r["val_objective"])
    if not math.isfinite(best["val_objective"]):
        raise IdentificationError("identify: no start reached a finite output error on the val split")
    rounds = [{"round": 1, "filter_model": "datasheet" if p.start == "filter" else None,
               **{k: best[k] for k in ("train_objective", "val_objective", "nfev", "seconds")}}]
    n_rounds = p.filter_rounds if p.start == "filter" else 1
    for r in range(2, n_rounds + 1):
        # the start states from the filter of the model fitted so far; the fit goes on from there
        found = windows_at(params_of(best["theta"]))
        best = {"start": best["start"], **fit(best["theta"], found["train"], found["val"])}
        wt, wv = found["train"], found["val"]
        rounds.append({"round": r, "filter_model": f"round {r - 1}'s fit",
                       **{k: best[k] for k in ("train_objective", "val_objective", "nfev", "seconds")}})
        say(f"identify: round {r}/{n_rounds} (start states refiltered with round {r - 1}'s fit): train "
            f"{best['train_objective']:.4g}, val {best['val_objective']:.4g} in {best['nfev']} evaluations, "
            f"{best['seconds']:.1f} s")
    if not math.isfinite(best["val_objective"]):
        raise IdentificationError("identify: the refit reached no finite output error on the val split")
    fitted = params_of(best["theta"])
    # standard errors: s^2 (J^T J)^-1 over the residuals that count (free axes); with estimated
    # start states, the parameters' block with the states profiled out
    fun = np.asarray(best["fun"])
    m = int(_mask(wt).sum()) * wt.n
    if p.start == "estimate":
        cov = parameter_covariance(np.asarray(best["jac"]), fun, int(estimated["train"].sum()), m)
    else:
        jac = np.asarray(best["jac"])
        cov = float(fun @ fun) / max(1, m - len(names)) * np.linalg.pinv(jac.T @ jac)
    se_log = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    values = values_of(best["theta"])
    se = {n: float(e * (lin_scale[i] if linear[i] else values[i])) for i, (n, e) in enumerate(zip(names, se_log))}
    at_bound = [n for n, t, lo, hi in zip(names, best["theta"], lower, upper) if min(t - lo, hi - t) < 1e-3]
    if p.start == "filter":  # both models from the identified model's filter, as the validate stage starts them
        found = windows_at(fitted)
        wt, wv = found["train"], found["val"]
    errors: dict[str, Any] = {}
    for which, w, x0 in (("train", wt, best["x0"][0]), ("val", wv, best["x0"][1])):
        x0_base = states_for(theta0, w, which)  # start = estimate: each model from the states it fits best
        errors[which] = {"datasheet": output_error(w if x0_base is None else dataclasses.replace(w, x0=x0_base), base, ts,
                                                   p.input_delay),
                         "identified": output_error(w if x0 is None else dataclasses.replace(w, x0=x0), fitted, ts,
                                                    p.input_delay)}
    metrics = {
        "format": FORMAT, "units": "rad^2 (output error: MSE over horizons 1..horizon, free axes only)",
        "horizon": p.horizon, "stride": p.stride, "windows": {"train": len(wt), "val": len(wv)},
        "input_delay": p.input_delay,
        "start": p.start, "burn_in_s": 0.0 if p.start == "smoother" else p.burn_in_s, "rounds": rounds,
        "parameters": {n: {"value": float(v), "std": se[n], "datasheet": float(getattr(base, n)),
                           "lower": float(values_of(lower)[i]), "upper": float(values_of(upper)[i])}
                       for i, (n, v) in enumerate(zip(names, values))},
        "at_bound": at_bound,
        "chosen_start": best["start"], "selected_on": "val",
        "starts": [{k: v for k, v in r.items() if k not in ("theta", "jac", "fun", "x0")} for r in runs],
        # CONTRACTS: fit = the identified model's output error on the train split per experiment;
        # fit_by_split: both splits, both models, in full
        "fit": {e: {"mse_psi": v["psi"], "mse_phi": v["phi"]} for e, v in errors["train"]["identified"].items()},
        "fit_by_split": errors, "seconds": round(time.perf_counter() - t0, 2),
    }
    return Identification(params=fitted, se=se, metrics=metrics)


def save_graybox(result: Identification, directory: str | os.PathLike) -> Path:
    """Write ``DIRECTORY/graybox.json`` (atomically): every parameter, the fitted ones' errors."""
    target = Path(directory)
    target.mkdir(parents=True, exist_ok=True)
    doc = {"format": FORMAT, "model": "ce150_nominal",
           "parameters": dataclasses.asdict(result.params),
           "fitted": {n: result.metrics["parameters"][n] for n in result.se},
           "selected_on": "val", "horizon": result.metrics["horizon"],
           "input_delay": int(result.metrics.get("input_delay", 0))}
    write_json(target / GRAYBOX_FILE, doc)
    return target / GRAYBOX_FILE


def _graybox_doc(directory: str | os.PathLike) -> tuple[Path, dict[str, Any]]:
    path = Path(directory) / GRAYBOX_FILE
    if not path.exists():
        raise IdentificationError(f"{path}: no such file (run the identify stage)")
    return path, read_json(path, error=IdentificationError, what="cannot read the gray box", fmt=FORMAT)


def load_graybox_delay(directory: str | os.PathLike) -> int:
    """The input delay [samples] ``DIRECTORY/graybox.json`` was identified with (0 when it names none):
    a logged input reaches the model's motors this many samples later."""
    path, doc = _graybox_doc(directory)
    delay = doc.get("input_delay", 0)
    if not (isinstance(delay, int) and not isinstance(delay, bool) and 0 <= delay <= 10):
        raise IdentificationError(f"{path}: input_delay: expected an int in [0, 10] (samples), got {delay!r}")
    return delay


def load_graybox(directory: str | os.PathLike) -> CE150Params:
    """The identified :class:`CE150Params` of ``DIRECTORY/graybox.json`` (checked)."""
    path, doc = _graybox_doc(directory)
    values = doc.get("parameters")
    known = {f.name for f in dataclasses.fields(CE150Params)}
    if not isinstance(values, dict) or set(values) - known:
        extra = sorted(set(values) - known) if isinstance(values, dict) else values
        raise IdentificationError(f"{path}: parameters: expected a mapping of CE150Params fields, got {extra!r}")
    try:
        return CE150Params(**{k: float(v) for k, v in values.items()})
    except (TypeError, ValueError) as exc:  # ConfigError is a ValueError
        raise IdentificationError(f"{path}: parameters: {exc}") from None

"""The flight case's report page: ``reports/flight.html`` from ``reports/metrics/flight.json``.

Contract: :func:`build_flight_report` renders one self-contained HTML page (the CE 150 report's
markup, :mod:`pipeline.reports.markup`): per data source (``hover``: the simulated Lynx,
``px4``: the real PX4 log) the Table-2 analogue — per network (N1, N2) and family (Narendra
``narx``, Memory Neuron ``mnn``) the weight count, training time, training and test error, the
free-run and one-step fit of each output — with seed 001's own Table 2 beside it (its error
measure is undefined, so its figures are not comparable numbers, only orders of magnitude), then
for each network the measured test responses against each family's free-run prediction (the
seed whose mean test error is the median: a typical run), in the style of the seed's Figures
1-4 (with the linear ARX baseline's free run, ``arx``, where the document has it), the same for the
first training record (hover: a step; where ``predictions`` has it), and
for the PX4 log what the data holds (duration, time in the air, how much each channel moves). A
document missing a key is a :class:`~pipeline.flight.catalog.FlightDataError` naming it; the page
is written atomically.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from pipeline.atomic import read_json, write_text
from pipeline.flight.catalog import FlightDataError
from pipeline.flight.px4 import CHANNELS as PX4_CHANNELS
from pipeline.plants.hover import CHANNELS as HOVER_CHANNELS
from pipeline.reports.figures import _png
from pipeline.reports.markup import Section, figure, paragraph, render_page, table

__all__ = ["TITLE", "SEED_TABLE2", "build_flight_report"]

TITLE = "rigtwin flight case: Narendra and Memory Neuron networks (seed 001)"

#: Seed 001 (Suresh et al.), Table 2: training time [s], weights, training and testing error
#: (error measure not defined in the paper).
SEED_TABLE2 = {
    "N1": {"narx": {"seconds": 10, "weights": 260, "train_error": 0.7365, "test_error": 0.8012},
           "mnn": {"seconds": 5, "weights": 117, "train_error": 0.7285, "test_error": 0.7912}},
    "N2": {"narx": {"seconds": 11, "weights": 260, "train_error": 0.6934, "test_error": 0.8375},
           "mnn": {"seconds": 6, "weights": 117, "train_error": 0.6999, "test_error": 0.8175}},
}
_SOURCES = {"hover": "Simulated Westland Lynx in hover (flight data recorder)", "px4": "Real PX4 flight log"}
_FAMILY = {"narx": "Narendra", "mnn": "MNN", "arx": "linear ARX"}
#: The order of the table's rows and the figures' lines: the seed's families, then the baseline.
_ORDER = ("narx", "mnn", "arx")
#: The response figures per network: (role of the record, its name in the title, the caption).
_FIGURES = (
    ("test", "test", "Free-run prediction from the record's first samples only (the Narendra model's delay lines; "
                     "the MNN's memories at rest), as the seed's Figures 1-4."),
    ("train", "training", "A record the networks were trained on (hover: a cyclic step), free run as above: the gap "
                          "between this fit and the test record's is what the networks did not generalise."),
)
_KEYS = ("weights", "train_error", "test_error", "fit_percent", "nrmse", "one_step", "seconds", "seeds")


def _check(doc: Any, where: str) -> dict:
    if not isinstance(doc, dict) or not doc:
        raise FlightDataError(f"{where}: expected a mapping of data sources, got {type(doc).__name__}")
    for src, nets in doc.items():
        if src not in _SOURCES:
            raise FlightDataError(f"{where}: {src}: expected a source from {sorted(_SOURCES)}")
        for net, fams in nets.items():
            for fam, v in fams.items():
                for key in _KEYS:
                    if key not in v:
                        raise FlightDataError(f"{where}: {src}.{net}.{fam}.{key}: missing")
    return doc


def _num(v: Any, fmt: str = ".3g") -> str:
    return "diverged" if v is None else format(float(v), fmt)


def _median_seed(v: dict) -> int | None:
    """The seed of the median test error (None for the baseline, which has no seeds)."""
    if not v["seeds"]:
        return None
    seeds = sorted(v["seeds"], key=lambda s: np.inf if any(x is None for x in s["test_nrmse"])
                   else float(np.mean(s["test_nrmse"])))
    return seeds[(len(seeds) - 1) // 2]["seed"]


def _families(fams: dict) -> list[tuple[str, dict]]:
    return sorted(fams.items(), key=lambda kv: (_ORDER.index(kv[0]) if kv[0] in _ORDER else len(_ORDER), kv[0]))


def _n_seeds(nets: dict) -> int:
    return max((len(v["seeds"]) for fams in nets.values() for v in fams.values()), default=0)


def _label(name: str) -> str:
    """``name [unit]`` from the sources' declared units (the recorder's channels, the PX4 grid's)."""
    units = {**{c.name: c.unit for c in HOVER_CHANNELS}, **PX4_CHANNELS}
    unit = units.get(name) or ("% of travel" if name.endswith("_pct") else "rad" if name.endswith("_rad") else "")
    return f"{name} [{'normalised' if unit == '1' else unit}]" if unit else name


def _figure(title: str, ts: float, u: np.ndarray, measured: np.ndarray, preds: dict[str, np.ndarray],
            names: list[str], input_name: str, dashed: frozenset[str] = frozenset()) -> bytes:
    n_out = measured.shape[1]
    fig = Figure(figsize=(10, 2.2 * (n_out + 1)), layout="constrained")
    axes = fig.subplots(n_out + 1, 1, sharex=True)
    t = np.arange(len(measured)) * ts
    axes[0].plot(t, u[:, 0], color="k", lw=1.0)
    axes[0].set(ylabel=_label(input_name), title=title)
    for j in range(n_out):
        ax = axes[j + 1]
        ax.plot(t, measured[:, j], color="k", lw=1.3, label="measured")
        for label, y in preds.items():
            style = {"ls": "--", "color": "0.45"} if label in dashed else {}     # the baseline
            ax.plot(t, y[:, j], lw=1.0, label=label, **style)
        ax.set(ylabel=_label(names[j]))
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set(xlabel="t [s] from the first predicted sample")
    return _png(fig)


def _data_paragraph(about: dict) -> str:
    ex = about.get("excitation", {})
    moves = ", ".join(f"{k} {v['std']:.3g} (step-to-step {v['diff_std']:.3g})" for k, v in ex.items())
    return (f"Log {about.get('log')} (sha256 {str(about.get('log_sha256', ''))[:12]}…): {about.get('duration_s', 0):.2f} s "
            f"of overlapping commands, rates and attitude on a {about.get('rate_hz')} Hz grid, "
            f"{about.get('in_air_s', 0):.2f} s of it in the air by the land detector; windows of "
            f"{about.get('window_s')} s, train/val/test in time order. Standard deviation of each channel: {moves}. "
            f"Channels used: {about.get('topics')}.")


def build_flight_report(metrics: str | os.PathLike, predictions: str | os.PathLike | None,
                        data: str | os.PathLike | None, out: str | os.PathLike, *,
                        provenance: list[tuple[str, str]] | None = None) -> Path:
    """Render the page (module docstring) to ``out``."""
    doc = _check(read_json(metrics, error=FlightDataError, what="flight metrics"), str(metrics))
    arrays: dict[str, np.ndarray] = {}
    if predictions is not None and Path(predictions).is_file():
        with np.load(predictions, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    about_all = {}
    if data is not None and Path(data).is_file():
        about_all = read_json(data, error=FlightDataError, what="flight data description").get("sources", {})
    sections = []
    for src, nets in doc.items():
        about = about_all.get(src, {})
        rows: list[tuple] = []
        for net, fams in sorted(nets.items()):
            for fam, v in _families(fams):
                fits = "; ".join(f"{o} {_num(x, '.1f')} %" for o, x in v["fit_percent"].items())
                one = "; ".join(f"{o} {_num(x, '.1f')} %" for o, x in v["one_step"]["fit_percent"].items())
                how = (["increment form"] if (v.get("structure") or {}).get("increment") else []) + (
                    [f"best of {v['restarts']} restarts"] if v.get("restarts", 1) > 1 else []) + (
                    [f"{v['horizon']}-step windows"] if v.get("horizon") else []) + (
                    [f"linear start, {v.get('start_horizon') or 1}-step fit"] if v.get("start") == "linear" else []) + (
                    ["the validation check kept the start on every seed"]
                    if v["seeds"] and all(x.get("best_epoch") == 0 and not x.get("diverged") for x in v["seeds"])
                    else []) + (
                    ["baseline: the Narendra regressors, least squares"] if not v["seeds"] else [])
                form = f" ({', '.join(how)})" if how else ""
                rows.append((net, _FAMILY.get(fam, fam) + form, v["weights"], f"{v['seconds']:.1f}",
                             _num(v["train_error"]), _num(v["test_error"]), fits, one))
                s = SEED_TABLE2.get(net, {}).get(fam)
                if s:
                    rows.append((net, f"{_FAMILY.get(fam, fam)} (seed 001, Table 2)", s["weights"], f"≅{s['seconds']}",
                                 s["train_error"], s["test_error"], "not reported", "not reported"))
        parts = [table(["network", "family", "weights", "training time [s]", "train error", "test error",
                        "test fit, free run", "test fit, one step"], rows,
                       caption=f"{_SOURCES[src]}: our figures are the mean over "
                               f"{_n_seeds(nets)} training seeds. Errors: "
                               f"normalised RMSE of the free run (RMSE / std of the measured output, mean of the two "
                               f"outputs); fit = 100 (1 - ||y - ŷ|| / ||y - mean(y)||). The seed's error measure is "
                               f"not defined in the paper. Increment form: the network gives the step of its "
                               f"outputs, y(k+1) = y(k) + N(...), with the seed's weights (docs/models.md). Best of n "
                               f"restarts: trained from n initial weights, the lowest training (or validation) "
                               f"error kept; the training time counts all n. H-step windows: the free-run "
                               f"error trained on is taken over windows of H predictions of the training records, "
                               f"each from its measured past (a window every few samples); every figure here is the "
                               f"whole record's free run. Linear start: the Narendra network starts as the linear "
                               f"model of its regressors fitted on the error n steps ahead, carried by two of "
                               f"its hidden units (pipeline/flight/linear.py). With validation records the weights "
                               f"kept are those of the lowest validation error, the start's included. Linear ARX: "
                               f"the Narendra network's "
                               f"regressors (past inputs and outputs) without its hidden layer, one linear map fitted "
                               f"by least squares on the training records, no seeds (pipeline/flight/linear.py).")]
        if src == "px4" and about:
            parts.append(paragraph(_data_paragraph(about)))
        ts = float(about.get("ts") or 1.0)
        for net, fams in sorted(nets.items()):
            spec = about.get("networks", {}).get(net, {})
            seeds = {fam: _median_seed(v) for fam, v in _families(fams)}
            for role, what, caption in _FIGURES:
                key = f"{src}/{net}/{role}/0/measured"
                if key not in arrays:
                    continue
                preds, dashed = {}, set()
                for fam, seed in seeds.items():        # the baseline has no seed: its key ends at the family
                    pk = f"{src}/{net}/{role}/0/{fam}" + ("" if seed is None else f"/seed{seed}")
                    if pk in arrays:
                        label = _FAMILY.get(fam, fam) + ("" if seed is None else f" seed {seed}") + " (free run)"
                        preds[label] = arrays[pk]
                        if seed is None:
                            dashed.add(label)
                names = spec.get("outputs") or [f"y{j}" for j in range(arrays[key].shape[1])]
                png = _figure(f"{src} {net}: first {what} record", ts, arrays[f"{src}/{net}/{role}/0/u"], arrays[key],
                              preds, names, spec.get("input", "u"), frozenset(dashed))
                parts.append(figure(png, f"{src} {net}: measured and predicted {what} response", caption))
        sections.append(Section(id=src, title=_SOURCES[src], parts=parts,
                                intro="Seed 001's networks N1 (longitudinal: cyclic -> pitch rate, pitch attitude) and "
                                      "N2 (lateral: cyclic -> roll rate, roll attitude)."))
    page = render_page(TITLE, provenance or [], sections)
    target = Path(out)
    write_text(target, page)
    return target

"""The benchmarks case's report page: ``reports/benchmarks.html`` from ``reports/benchmarks.json``.

Contract: :func:`build_benchmarks_report` renders one self-contained HTML page (the CE 150 report's
markup, :mod:`pipeline.reports.markup`) with a section per benchmark test set: our families' mean
and spread over the seeds beside the published baselines and the state of the art (the best
published neural baseline marked), the peers' figures when ``benchmarks/sysid_peers.py`` has
added them, and a figure of the measured output against each family's prediction (the seed whose
test RMSE is the median of the family's seeds: a typical run, not the best one) over a window of
the record and its error over the whole record. The document is checked first: a test key,
unit or number missing is a :class:`~pipeline.sysid.source.BenchmarkDataError` naming it; the page
is written atomically.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from pipeline.atomic import read_json, write_text
from pipeline.reports.figures import _png
from pipeline.reports.markup import Section, figure, paragraph, render_page, table
from pipeline.sysid.catalog import NEURAL_BASELINES, TESTS
from pipeline.sysid.source import BenchmarkDataError

__all__ = ["TITLE", "build_benchmarks_report"]

TITLE = "rigtwin system-identification benchmarks"
_BASELINES = ("lti_ss", "lti_arx", "pnarx", "gp_narx", *NEURAL_BASELINES)
_LABELS = {"lti_ss": "LTI state space", "lti_arx": "LTI ARX", "pnarx": "polynomial NARX", "gp_narx": "GP NARX",
           "mlp_narx": "MLP NARX", "mlp_fir": "MLP FIR", "rnn": "RNN", "gru": "GRU", "lstm": "LSTM", "olstm": "OLSTM"}
_WINDOW = 600   # samples of the zoomed panel


def _check(doc: Any, where: str) -> dict:
    if not isinstance(doc, dict) or not doc:
        raise BenchmarkDataError(f"{where}: expected a mapping of benchmark test sets, got {type(doc).__name__}")
    for test, entry in doc.items():
        if test not in TESTS:
            raise BenchmarkDataError(f"{where}: {test}: expected a test key from {sorted(TESTS)}")
        for key in ("unit", "ours", "published", "n_init"):
            if key not in entry:
                raise BenchmarkDataError(f"{where}: {test}.{key}: missing")
        for fam, v in entry["ours"].items():
            finite = all(isinstance(v.get(k), (int, float)) for k in ("mean", "std"))
            diverged = v.get("mean") is None and v.get("std") is None and isinstance(v.get("diverged"), int) and v["diverged"] > 0
            if not (finite or diverged):
                raise BenchmarkDataError(f"{where}: {test}.ours.{fam}: expected numbers mean and std, or both null with "
                                         f"a count 'diverged' > 0")
    return doc


def _median_seed(fam: dict) -> int | None:
    """The seed whose test RMSE is the median of the family's (a diverged seed counts as the worst);
    None when that seed diverged (there is no free run to draw)."""
    seeds = sorted(fam["seeds"], key=lambda s: math.inf if s.get("rmse") is None else s["rmse"])
    median = seeds[(len(seeds) - 1) // 2]
    return None if median.get("rmse") is None else median["seed"]


def _ours_cell(v: dict) -> str:
    if v["mean"] is not None:
        return f"{v['mean']:.4g} ± {v['std']:.2g}"
    finite = [f"{s['rmse']:.4g}" for s in v["seeds"] if s.get("rmse") is not None]
    return f"diverged on {v['diverged']} of {len(v['seeds'])} seeds" + (f" (the others: {', '.join(finite)})" if finite else "")


def _figure(test: str, unit: str, scale: float, measured: np.ndarray, preds: dict[str, np.ndarray],
            ts: float | None) -> bytes:
    fig = Figure(figsize=(11, 4.6), layout="constrained")
    top, bottom = fig.subplots(2, 1)
    n = len(measured)
    start = max(0, n // 2 - _WINDOW // 2)
    sl = slice(start, min(n, start + _WINDOW))
    k = np.arange(n)
    x = k * ts if ts else k
    xl = "t [s] (from the end of the initialisation window)" if ts else "sample"
    top.plot(x[sl], measured[sl] * scale, color="k", lw=1.3, label="measured")
    for i, (name, y) in enumerate(preds.items()):
        top.plot(x[sl], y[sl] * scale, lw=0.9, label=f"{name} (free run)")
        bottom.plot(x, (y - measured) * scale, lw=0.5, label=name)
    top.set(ylabel=f"y [{unit}]", title=f"{test}: measured and simulated, a window of {_WINDOW} samples")
    bottom.set(ylabel=f"error [{unit}]", xlabel=xl, title="simulation error over the whole test record")
    top.legend(fontsize=7, ncol=4, loc="upper right")
    bottom.legend(fontsize=7, ncol=4, loc="upper right")
    return _png(fig)


def build_benchmarks_report(results: str | os.PathLike, predictions: str | os.PathLike | None,
                            out: str | os.PathLike, *, provenance: list[tuple[str, str]] | None = None) -> Path:
    """Render the page (module docstring) to ``out``."""
    doc = _check(read_json(results, error=BenchmarkDataError, what="benchmark results"), str(results))
    arrays = None
    if predictions is not None and Path(predictions).is_file():
        with np.load(predictions) as z:
            arrays = {k: z[k] for k in z.files}
    sections = []
    for test, entry in doc.items():
        unit = entry["unit"]
        pub = entry["published"]
        best_neural = min(NEURAL_BASELINES, key=lambda k: float(pub[k]))
        rows: list[tuple] = []
        for fam, v in sorted(entry["ours"].items(), key=lambda kv: math.inf if kv[1]["mean"] is None else kv[1]["mean"]):
            rows.append((f"rigtwin {fam}", _ours_cell(v), f"{len(v['seeds'])} seeds", "this run"))
        run = entry.get("peers_run") or {}
        budget = f"{run['budget_s']:.0f} s budget" if isinstance(run.get("budget_s"), (int, float)) else "equal budget"
        for peer, v in sorted(entry.get("peers", {}).items()):
            label = f"rigtwin {peer.split('_', 1)[1]} at the peers' budget" if peer.startswith("rigtwin") else f"peer: {peer}"
            shown = f"{v['rmse']:.4g}" if v.get("rmse") is not None else f"none: {v.get('failed')}"
            rows.append((label, shown, f"{v['seconds']:.0f} s of training", f"benchmarks/sysid_peers.py, {budget}"))
        for key in _BASELINES:
            mark = " (best neural baseline)" if key == best_neural else ""
            rows.append((_LABELS[key] + mark, f"{float(pub[key]):.4g}", "", "Champneys et al. 2024"))
        rows.append(("state of the art", f"{float(pub['sota']):.4g}", "", str(pub.get("sota_source", ""))))
        parts = [table(["model", f"simulation RMSE [{unit}]", "", "source"], rows,
                       caption=f"{test}: official test set, RMSE over y[n_init:] (n_init = {entry['n_init']})")]
        means = [v["mean"] for v in entry["ours"].values() if v["mean"] is not None]
        if means:
            best = min(means)
            verdict = ("below" if best < float(pub[best_neural]) else "above")
            parts.append(paragraph(
                f"Our best family's mean is {best:.4g} {unit}: {verdict} the best published neural baseline "
                f"({_LABELS[best_neural]}, {float(pub[best_neural]):.4g} {unit}) and {best / float(pub['sota']):.2f} times "
                f"the state of the art ({float(pub['sota']):.4g} {unit})."))
        else:
            parts.append(paragraph("Every family diverged on this test record for at least one seed: no mean to compare."))
        if arrays is not None and f"{test}/measured" in arrays:
            preds = {}
            for fam, v in entry["ours"].items():
                seed = _median_seed(v)
                key = f"{test}/{fam}/seed{seed}"
                if seed is not None and key in arrays:
                    preds[f"{fam} seed {seed}"] = arrays[key]
            scale = float(entry.get("scale", 1.0))
            png = _figure(test, unit, scale, arrays[f"{test}/measured"], preds, entry.get("ts"))
            parts.append(figure(png, f"{test}: measured against simulated output",
                                "The median seed of each family (a typical run), simulated from the test "
                                "record's initialisation window only."))
        sections.append(Section(id=test, title=test.replace("_", " "), parts=parts,
                                intro="Simulation RMSE on the benchmark's official test set; our figures are "
                                      "the mean ± standard deviation over the training seeds."))
    header = provenance or []
    page = render_page(TITLE, header, sections)
    target = Path(out)
    write_text(target, page)
    return target

"""The report's figures: matplotlib (Agg, no pyplot state) -> PNG bytes -> ``data:`` URI.

Every function takes plain arrays or tables (computed elsewhere) and returns the PNG bytes of one
small figure (``DPI`` = 90, no timestamps in the file, so the same inputs give the same bytes).
Angles are plotted in rad, MSE in rad^2, time in s — the units of the metrics.
"""

from __future__ import annotations

import base64
import io
from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from pipeline.reports.summaries import pareto_front

__all__ = [
    "DPI",
    "coverage_histogram",
    "data_uri",
    "error_vs_horizon",
    "prediction_traces",
    "state_bands",
    "training_curves",
    "tuning_plots",
]

DPI = 90
_MODEL_COLOURS = {"black_box": "tab:blue", "gray_box": "tab:orange", "gray_box_datasheet": "tab:red", "truth": "tab:green"}
_MODEL_LABELS = {"black_box": "black-box", "gray_box": "gray-box", "gray_box_datasheet": "gray-box, datasheet",
                 "truth": "truth model"}


def _colour(model: str, i: int) -> str:
    return _MODEL_COLOURS.get(model, f"C{(i + 3) % 10}")


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


def data_uri(png: bytes) -> str:
    """A ``data:image/png;base64,...`` URI of PNG bytes."""
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def coverage_histogram(phi: np.ndarray, psi: np.ndarray, groups: Mapping[str, np.ndarray] | None = None,
                       bins: int = 60) -> bytes:
    """2-D histogram of the operating region: azimuth phi (x) vs elevation psi (y), rad, log counts.

    ``groups``: name -> boolean row mask for extra panels (e.g. one per source); the first panel
    has all rows.
    """
    phi, psi = np.asarray(phi, float), np.asarray(psi, float)
    ok = np.isfinite(phi) & np.isfinite(psi)
    panels = [("all rows", ok)] + [(name, ok & np.asarray(m, bool)) for name, m in (groups or {}).items()]
    fig = Figure(figsize=(3.9 * len(panels), 3.4), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    xr = _span(phi[ok]) if ok.any() else (-1.0, 1.0)
    yr = _span(psi[ok]) if ok.any() else (-1.0, 1.0)
    for ax, (name, m) in zip(axes, panels, strict=True):
        counts, xe, ye = np.histogram2d(phi[m], psi[m], bins=bins, range=(xr, yr))
        counts = np.where(counts > 0, counts, np.nan)
        vmax = np.nanmax(counts) if np.isfinite(counts).any() else 1.0
        mesh = ax.pcolormesh(xe, ye, counts.T, norm=LogNorm(vmin=1, vmax=max(vmax, 1.0)), cmap="viridis")
        ax.set(title=f"{name} ({int(m.sum())} samples)", xlabel="phi (azimuth) [rad]", ylabel="psi (elevation) [rad]")
        fig.colorbar(mesh, ax=ax, label="samples")
    return _png(fig)


def _span(v: np.ndarray) -> tuple[float, float]:
    lo, hi = float(np.min(v)), float(np.max(v))
    pad = 0.02 * (hi - lo) if hi > lo else 0.1
    return lo - pad, hi + pad


def state_bands(t: np.ndarray, x: Mapping[str, np.ndarray], std: Mapping[str, np.ndarray],
                units: Mapping[str, str], truth: Mapping[str, np.ndarray] | None = None,
                measured: Mapping[str, np.ndarray] | None = None, title: str = "") -> bytes:
    """One panel per state: the estimate with its +-2 std band, the truth and the measurement
    where given."""
    names = list(x)
    rows = (len(names) + 1) // 2
    fig = Figure(figsize=(10, 2.1 * rows + 0.5), layout="constrained")
    axes = fig.subplots(rows, 2, squeeze=False, sharex=True).ravel()
    for ax, name in zip(axes, names, strict=False):
        est, s = np.asarray(x[name], float), np.asarray(std[name], float)
        ax.fill_between(t, est - 2 * s, est + 2 * s, color="tab:blue", alpha=0.25, lw=0, label="+-2 std")
        if measured and name in measured:
            ax.plot(t, measured[name], ".", ms=1.5, color="0.45", label="measured")
        ax.plot(t, est, color="tab:blue", lw=1.0, label="smoothed")
        if truth and name in truth:
            ax.plot(t, truth[name], "--", color="tab:red", lw=0.9, label="truth")
        ax.set_ylabel(f"{name} [{units.get(name, '')}]")
    for ax in axes[len(names):]:
        ax.set_visible(False)
    for ax in axes[-2:]:
        ax.set_xlabel("t [s]")
    axes[0].legend(loc="upper right", fontsize=7, ncol=4)
    if title:
        fig.suptitle(title, fontsize=10)
    return _png(fig)


def tuning_plots(weights: np.ndarray, score: np.ndarray, error: np.ndarray, layers: np.ndarray,
                 width: np.ndarray, best: int | None = None) -> bytes:
    """Three panels of the architecture search: score vs weights (by layers, the best marked),
    error vs weights with the Pareto front, error vs width of the widest hidden layer."""
    weights, score, error = (np.asarray(a, float) for a in (weights, score, error))
    layers, width = np.asarray(layers), np.asarray(width, float)
    fig = Figure(figsize=(12, 3.6), layout="constrained")
    ax_s, ax_e, ax_w = fig.subplots(1, 3)
    for i, n in enumerate(sorted(set(layers.tolist()))):
        m = layers == n
        kw = {"s": 10, "alpha": 0.7, "color": f"C{i % 10}", "label": f"{n} hidden layer{'s' if n != 1 else ''}"}
        ax_s.scatter(weights[m], score[m], **kw)
        ax_e.scatter(weights[m], error[m], **kw)
        ax_w.scatter(width[m], error[m], **kw)
    front = pareto_front(weights, error)
    if len(front):
        ax_e.step(weights[front], error[front], where="post", color="k", lw=1.2, label="Pareto front")
    if best is not None:
        ax_s.scatter([weights[best]], [score[best]], marker="*", s=160, color="red", zorder=5, label="best")
    ax_s.set(xscale="log", xlabel="weights", ylabel="score", title="score vs size")
    ax_e.set(xscale="log", yscale="log", xlabel="weights", ylabel="normalised error", title="error vs size")
    ax_w.set(yscale="log", xlabel="neurons (widest hidden layer)", ylabel="normalised error", title="error vs width")
    for ax in (ax_s, ax_e):  # weights as plain numbers at 1, 2, 5 x 10^k
        ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0) if np.ptp(np.log10(weights)) < 2.5 else (1.0,)))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
    for ax in (ax_s, ax_e):
        ax.legend(fontsize=7)
    return _png(fig)


def training_curves(curves: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray]]]) -> bytes:
    """One panel per phase (pretrain, finetune): each named loss against the epoch, log scale."""
    phases = list(curves)
    fig = Figure(figsize=(5 * len(phases), 3.2), layout="constrained")
    axes = fig.subplots(1, len(phases), squeeze=False)[0]
    for ax, phase in zip(axes, phases, strict=True):
        for name, (steps, values) in curves[phase].items():
            ax.plot(steps, values, lw=1.2, label=name.replace("_", " "))
        ax.set(yscale="log", xlabel="epoch", ylabel="loss", title=phase)
        ax.legend(fontsize=8)
    return _png(fig)


def prediction_traces(t: np.ndarray, measured: Mapping[str, np.ndarray],
                      predicted: Mapping[str, Mapping[str, np.ndarray]], n_step: int | str, title: str = "") -> bytes:
    """Figure-15 style: per axis, the measured angle and each model's n-step-ahead prediction.

    ``predicted``: model -> axis -> values (rad).
    """
    axes_names = list(measured)
    fig = Figure(figsize=(11, 2.4 * len(axes_names) + 0.4), layout="constrained")
    axes = fig.subplots(len(axes_names), 1, squeeze=False, sharex=True)[:, 0]
    for ax, name in zip(axes, axes_names, strict=True):
        ax.plot(t, measured[name], color="k", lw=1.3, label="measured")
        for i, (model, by_axis) in enumerate(predicted.items()):
            if name in by_axis:
                ax.plot(t, by_axis[name], lw=0.9, color=_colour(model, i),
                        label=f"{_MODEL_LABELS.get(model, model)} ({n_step}-step)")
        ax.set_ylabel(f"{name} [rad]")
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    axes[-1].set_xlabel("t [s]")
    if title:
        fig.suptitle(title, fontsize=10)
    return _png(fig)


def closed_loop(runs: Mapping[str, Mapping[str, np.ndarray]]) -> bytes:
    """Figures 17/19/21 style: per run (label -> columns t, psi_ref, psi, phi_ref, phi, u_m, u_t), the
    references and angles of both axes and the two inputs, one column of panels per run."""
    names = list(runs)
    fig = Figure(figsize=(4.2 * len(names) + 0.6, 8.0), layout="constrained")
    axes = fig.subplots(4, len(names), squeeze=False, sharex=True)
    for j, name in enumerate(names):
        r = runs[name]
        for i, (a, unit) in enumerate((("psi", "rad"), ("phi", "rad"))):
            axes[i, j].plot(r["t"], r[f"{a}_ref"], color="0.5", lw=1.0, ls="--", label="reference")
            axes[i, j].plot(r["t"], r[a], color="k", lw=1.1, label=a)
            axes[i, j].set_ylabel(f"{a} [{unit}]")
        for i, u in ((2, "u_m"), (3, "u_t")):
            axes[i, j].plot(r["t"], r[u], color="C0", lw=0.8)
            axes[i, j].set_ylabel(f"{u} [MU]")
        axes[0, j].set_title(name, fontsize=9)
        axes[0, j].legend(loc="upper right", fontsize=7)
        axes[3, j].set_xlabel("t [s]")
    return _png(fig)


def error_vs_horizon(series: Sequence[tuple[str, str, Mapping[str, Sequence[float]]]],
                     axes_names: Sequence[str] = ("psi", "phi")) -> bytes:
    """MSE against the prediction horizon (1..n steps), one panel per axis, log scale.

    ``series``: (label, model, axis -> [MSE at h = 1..n]); labels with the same model share a
    colour, and a label after ``" @ "`` (a revision) picks the line style.
    """
    fig = Figure(figsize=(10, 3.3 + 0.18 * -(-len(series) // 3)), layout="constrained")
    axes = fig.subplots(1, len(axes_names), squeeze=False)[0]
    styles: dict[str, str] = {}
    models = list(dict.fromkeys(model for _, model, _ in series))
    for label, model, by_axis in series:
        rev = label.split(" @ ", 1)[1] if " @ " in label else ""
        style = styles.setdefault(rev, ("-", "--", ":", "-.")[len(styles) % 4])
        for ax, name in zip(axes, axes_names, strict=True):
            if name in by_axis:
                values = np.asarray(by_axis[name], float)
                ax.plot(np.arange(1, len(values) + 1), values, style, marker="o", ms=3,
                        color=_colour(model, models.index(model)), label=label)
    for ax, name in zip(axes, axes_names, strict=True):
        ax.set(yscale="log", xlabel="horizon [steps]", ylabel=f"MSE {name} [rad^2]", title=name)
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:  # one legend under both panels, so long revision labels do not cover the curves
        fig.legend(handles, labels, loc="outside lower center", ncol=min(3, len(labels)), fontsize=7)
    return _png(fig)

"""The search's two figures: score vs weights (with the Pareto front) and error vs width.

Contract: :func:`search_plots` writes ``pareto.png`` and ``error_vs_width.png`` into a folder from
the scored table of :func:`pipeline.tuning.runner.run_search` (columns ``layers``, ``weights``,
``score``, ``pruned``, ``pareto``, ``activation``, ``width``, ``error``); matplotlib's Agg
backend, no display needed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["search_plots"]


def search_plots(df: Any, out: Path, best: dict[str, Any]) -> None:
    """Draw the two figures of the scored table ``df`` (``best``: the chosen row) into ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    full = df.filter(~df["pruned"])
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=90)
    for layers, marker in ((1, "o"), (2, "s"), (3, "^")):
        sub = df.filter(df["layers"] == layers)
        if sub.height:
            ax.scatter(sub["weights"], sub["score"], s=10, marker=marker, alpha=0.6, label=f"{layers} hidden layer(s)")
    front = full.filter(full["pareto"]).sort("weights")
    ax.plot(front["weights"], front["score"], "k-", lw=1, label="Pareto front (error vs weights)")
    ax.scatter([best["weights"]], [best["score"]], s=80, facecolors="none", edgecolors="r", label="chosen")
    ax.set_xlabel("weights")
    ax.set_ylabel("score (0.9 error + 0.1 complexity)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "pareto.png")
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=90)
    for act in sorted(set(df["activation"].to_list())):
        sub = full.filter(full["activation"] == act)
        ax.scatter(sub["width"], np.maximum(sub["error"].to_numpy(), 1e-12), s=10, alpha=0.6, label=act)
    ax.set_yscale("log")
    ax.set_xlabel("neurons in the first hidden layer")
    ax.set_ylabel("n-step MSE psi + phi [rad^2]")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "error_vs_width.png")
    plt.close(fig)

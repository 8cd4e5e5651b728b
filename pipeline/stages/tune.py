"""Stage ``tune``: the seed's random search over nnss structures (seed paper 000, section 3.2).

``python -m pipeline.stages.tune PARAMS SPLITS_DIR OUT_DIR TUNED_JSON METRICS_JSON CHUNKS_DIR``

Draws ``tune.sizes[profile].networks`` configurations from ``tune.space`` (Table 1), trains them
chunk by chunk as populations on the generated training split (each configuration on its own
training set: with or without interactions), scores them with the n-step-ahead predictor on
the generated validation split and the seed's 0.9 error + 0.1 complexity score
(:mod:`pipeline.tuning.search`; the whole search is :func:`pipeline.tuning.runner.run_search`). Chunks run in-process or on Dask (``tune.executor``) and are kept
in ``CHUNKS_DIR`` as they finish: a killed stage resumes there (a changed search starts afresh).
Writes ``OUT_DIR/results.parquet`` (one row per network), ``OUT_DIR/points.csv`` (the DVC plot
data), ``OUT_DIR/pareto.png`` and ``OUT_DIR/error_vs_width.png``; ``TUNED_JSON`` (the chosen
structure, its training set and its pretrained weights: the ``train`` stage starts from them, the
seed's C2 step) and ``METRICS_JSON`` (docs/reference.md: networks, seconds, best).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.atomic import atomic_dir, write_json
from pipeline.config import load_sized
from pipeline.stages.common import stage_main
from pipeline.tuning.search import TuneParams


@dataclass(frozen=True)
class Paths:
    splits: Path
    out_dir: Path
    tuned_json: Path
    metrics: Path
    chunks_dir: Path
    fresh: bool = field(default=False, metadata={"help": "forget chunks kept from an interrupted run"})


def run(params: Path, paths: Paths) -> None:
    from pipeline.models.io import weights_to_lists
    from pipeline.tuning.plots import search_plots
    from pipeline.tuning.runner import run_search

    p, sizes = load_sized(params, TuneParams)
    split = paths.splits / "generated"
    r = run_search(p, sizes, split / "train.parquet", split / "val.parquet", paths.chunks_dir, fresh=paths.fresh)
    scored, best = r.table, r.best
    with atomic_dir(paths.out_dir) as tmp:
        scored.write_parquet(tmp / "results.parquet")
        scored.select("config_id", "layers", "width", "weights", "error", "score", "pruned", "pareto").write_csv(
            tmp / "points.csv")
        search_plots(scored, tmp, best)
    hyper = {k: best[k] for k in ("config_id", "layers", "hidden", "activation", "epochs", "dataset")}
    best_out = hyper | {k: best[k] for k in ("weights", "score", "error", "mse_psi", "mse_phi")}
    write_json(paths.tuned_json, {
        "family": "nnss", "structure": {"hidden": list(best["hidden"]), "activation": best["activation"]},
        "dataset": best["dataset"], "experiments": list(p.search_space.datasets[best["dataset"]]),
        "epochs": best["epochs"], "epochs_trained": best["epochs_trained"], "score": best["score"],
        "config": r.model.config(), "state_dict": weights_to_lists(r.model)})
    pruned, full_epochs = int(scored["pruned"].sum()), r.network_epochs_without_halving(sizes.epoch_scale)
    write_json(paths.metrics, {
        "networks": scored.height, "seconds": round(r.seconds, 2), "best": best_out, "pruned": pruned,
        "network_epochs": r.network_epochs, "network_epochs_without_halving": full_epochs,
        "epoch_scale": sizes.epoch_scale, "chunks": r.chunks, "chunks_resumed": r.chunks_resumed,
        "executor": p.executor, "device": r.device, "kernel": r.kernel, "kernel_choice": r.kernel_info,
        "ms_per_network_epoch": round(1e3 * r.seconds / max(1, r.network_epochs), 3)})
    print(f"tune: {scored.height} networks ({pruned} pruned, {r.network_epochs} of {full_epochs} network-epochs) "
          f"in {r.seconds:.1f} s; chosen {best['layers']} layer(s) {list(best['hidden'])} {best['activation']}, "
          f"{best['dataset']}: error {best['error']:.3e} rad^2, {best['weights']} weights, "
          f"score {best['score']:.4f} -> {paths.tuned_json}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("tune", __doc__, run, Paths, argv, log_progress=True)


if __name__ == "__main__":
    sys.exit(main())

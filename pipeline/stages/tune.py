"""Stage ``tune``: the seed's random search over nnss structures (seed paper 000, section 3.2).

``python -m pipeline.stages.tune PARAMS SPLITS_DIR OUT_DIR TUNED_JSON METRICS_JSON CHUNKS_DIR``

Draws ``tune.sizes[profile].networks`` configurations from ``tune.space`` (Table 1), trains them
chunk by chunk as populations on the generated training split (each configuration on its own
training set: with or without interactions), scores them with the n-step-ahead predictor on
the generated validation split and the seed's 0.9 error + 0.1 complexity score
(:mod:`pipeline.tuning.search`). Chunks run in-process or on Dask (``tune.executor``) and are kept
in ``CHUNKS_DIR`` as they finish: a killed stage resumes there (a changed search starts afresh).
Writes ``OUT_DIR/results.parquet`` (one row per network), ``OUT_DIR/points.csv`` (the DVC plot
data), ``OUT_DIR/pareto.png`` and ``OUT_DIR/error_vs_width.png``; ``TUNED_JSON`` (the chosen
structure, its training set and its pretrained weights: the ``train`` stage starts from them, the
seed's C2 step) and ``METRICS_JSON`` (docs/reference.md: networks, seconds, best).
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import sys
import time
from pathlib import Path
from typing import Any

from pipeline.atomic import atomic_dir, write_json
from pipeline.codedeps import code_files, hash_files
from pipeline.config import load_profile, load_section, sizes_for
from pipeline.errors import RigtwinError
from pipeline.stages.common import run_stage
from pipeline.tuning.search import pareto_mask

#: The module of the chunk function: the code it can load (pipeline.codedeps, the compiled kernel's
#: source included) is hashed into the search's fingerprint, and covered by the stage's DVC deps.
CHUNK_MODULE = "pipeline.tuning.search"


def _plots(df: Any, out: Path, best: dict[str, Any]) -> None:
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.stages.tune", description=__doc__.splitlines()[0])
    for name in ("params", "splits", "out_dir", "tuned_json", "metrics", "chunks_dir"):
        ap.add_argument(name, type=Path)
    ap.add_argument("--fresh", action="store_true", help="forget chunks kept from an interrupted run")
    args = ap.parse_args(argv)
    ours = logging.getLogger("pipeline")
    if not logging.getLogger().handlers and not ours.handlers:
        # progress lines (and the kernel's build) when no terminal shows the bar; only ours: Dask's
        # INFO chatter stays behind the root logger's default WARNING
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(message)s"))
        ours.addHandler(handler)
        ours.setLevel(logging.INFO)

    def body() -> None:
        import polars as pl
        import torch

        from pipeline.datasets.dataset import Dataset
        from pipeline.models.io import weights_to_lists
        from pipeline.training.engine import resolve_device
        from pipeline.training.kernel_choice import describe
        from pipeline.training.population import resolve_kernel_name
        from pipeline.tuning import (
            ChunkStore,
            FingerprintMismatchError,
            SearchProgress,
            run_chunks,
            search_fingerprint,
        )
        from pipeline.tuning.search import (
            TuneParams,
            build_tuning_data,
            by_cost,
            choose,
            plan_chunks,
            retrain,
            score_table,
            train_chunk,
        )

        p: TuneParams = load_section(args.params, "tune")
        profile = load_profile(args.params)
        sizes = sizes_for(p.sizes, profile, f"{args.params}: tune")
        space = p.search_space
        paths = {s: args.splits / "generated" / f"{s}.parquet" for s in ("train", "val")}
        for path in paths.values():
            if not path.is_file():
                raise RigtwinError(f"tune: {path}: no such split (run the split stage first)")
        t0 = time.perf_counter()
        data = build_tuning_data(Dataset.read_parquet(paths["train"]), Dataset.read_parquet(paths["val"]),
                                 space.datasets, p.n_step, p.stride, window=p.window, max_pairs=sizes.max_pairs,
                                 seed=p.seed)
        device = resolve_device(p.device)
        kernel = resolve_kernel_name(p.kernel, device)  # one choice for every worker (and the fingerprint)
        kernel_info = describe(kernel, p.kernel)  # the target ISA and, for auto, the measured ms per network-epoch
        payload = {"data": data, "scale": sizes.epoch_scale, "lr": p.lr, "batch_size": p.batch_size,
                   "halving": {"enabled": p.halving.enabled, "min_epochs": p.halving.min_epochs, "eta": p.halving.eta},
                   "error_weight": p.error_weight, "complexity_weight": p.complexity_weight, "device": str(device),
                   "kernel": kernel}
        configs = space.sample(sizes.networks, p.seed)
        chunks = plan_chunks(configs, p.chunk_size, p.seed)
        data_hash = hashlib.sha256(b"".join(path.read_bytes() for path in paths.values())).hexdigest()
        code = hash_files(code_files(CHUNK_MODULE))  # the code a chunk runs: a change starts the search afresh
        definition = {"space": p.space, "seed": p.seed, "networks": sizes.networks, "epoch_scale": sizes.epoch_scale,
                      "max_pairs": sizes.max_pairs,
                      "n_step": p.n_step, "stride": p.stride, "window": p.window, "batch_size": p.batch_size, "lr": p.lr,
                      "chunk_size": p.chunk_size, "halving": payload["halving"], "data": data_hash, "code": code,
                      "weights": [p.error_weight, p.complexity_weight], "device": str(device),
                      "kernel": kernel, "kernel_isa": kernel_info["isa"]}
        fingerprint = search_fingerprint(definition)
        try:
            store = ChunkStore(args.chunks_dir, fingerprint, reset=args.fresh)
        except FingerprintMismatchError:
            print(f"tune: {args.chunks_dir} holds another search's chunks; starting afresh", file=sys.stderr)
            store = ChunkStore(args.chunks_dir, fingerprint, reset=True)
        done = len(store.done())
        print(f"tune: {sizes.networks} networks in {len(chunks)} chunks ({done} already done), epoch scale "
              f"{sizes.epoch_scale:g}, executor {p.executor}, device {device}, kernel {kernel_info['summary']}",
              flush=True)
        kw: dict[str, Any] = {}
        if p.executor == "dask":
            kw = {"scheduler": p.scheduler, "workers": p.workers}
        def provisional(df: pl.DataFrame) -> pl.Series:  # the score over the networks finished so far
            return score_table(df, p.error_weight, p.complexity_weight).filter(~pl.col("pruned"))["score"]

        with SearchProgress.resuming(store, chunks, description="tune", scorer=provisional) as progress:
            table = run_chunks(train_chunk, by_cost(chunks, sizes.epoch_scale), payload, store, executor=p.executor,
                               threads=p.threads, progress=progress, **kw)
        scored = score_table(table, p.error_weight, p.complexity_weight)
        full = scored.filter(~pl.col("pruned"))
        mask = pareto_mask(full["weights"].to_list(), full["error"].to_list())
        pareto_ids = {cid for cid, m in zip(full["config_id"].to_list(), mask) if m}
        scored = scored.with_columns(pl.col("config_id").is_in(list(pareto_ids)).alias("pareto")).sort("config_id")
        best = choose(scored)
        old = torch.get_num_threads()
        torch.set_num_threads(p.threads)
        try:
            model = retrain(best, chunks[best["chunk"]].seed, payload)
        finally:
            torch.set_num_threads(old)
        seconds = time.perf_counter() - t0
        with atomic_dir(args.out_dir) as tmp:
            scored.write_parquet(tmp / "results.parquet")
            scored.select("config_id", "layers", "width", "weights", "error", "score", "pruned", "pareto").write_csv(
                tmp / "points.csv")
            _plots(scored, tmp, best)
        net_epochs = int(scored["epochs_trained"].sum())
        full_epochs = int(sum(max(1, round(c["epochs"] * sizes.epoch_scale)) for c in configs))
        hyper = {k: best[k] for k in ("config_id", "layers", "hidden", "activation", "epochs", "dataset")}
        best_out = hyper | {"weights": best["weights"], "score": best["score"], "error": best["error"],
                            "mse_psi": best["mse_psi"], "mse_phi": best["mse_phi"]}
        write_json(args.tuned_json, {
            "family": "nnss", "structure": {"hidden": list(best["hidden"]), "activation": best["activation"]},
            "dataset": best["dataset"], "experiments": list(space.datasets[best["dataset"]]),
            "epochs": best["epochs"], "epochs_trained": best["epochs_trained"], "score": best["score"],
            "config": model.config(), "state_dict": weights_to_lists(model)})
        write_json(args.metrics, {
            "networks": scored.height, "seconds": round(seconds, 2), "best": best_out,
            "pruned": int(scored["pruned"].sum()), "network_epochs": net_epochs,
            "network_epochs_without_halving": full_epochs, "epoch_scale": sizes.epoch_scale,
            "chunks": len(chunks), "chunks_resumed": done,
            "executor": p.executor, "device": str(device), "kernel": kernel, "kernel_choice": kernel_info,
            "ms_per_network_epoch": round(1e3 * seconds / max(1, net_epochs), 3)})
        print(f"tune: {scored.height} networks ({int(scored['pruned'].sum())} pruned, {net_epochs} of {full_epochs} "
              f"network-epochs) in {seconds:.1f} s; chosen {best['layers']} layer(s) {list(best['hidden'])} "
              f"{best['activation']}, {best['dataset']}: error {best['error']:.3e} rad^2, {best['weights']} weights, "
              f"score {best['score']:.4f} -> {args.tuned_json}")

    return run_stage("tune", body)


if __name__ == "__main__":
    sys.exit(main())

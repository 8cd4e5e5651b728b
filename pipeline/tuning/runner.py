"""The whole search as one call: :func:`run_search` (the ``tune`` stage is a thin wrapper of it).

Contract: from the generated train/val splits and the ``tune`` params (sizes resolved for the
profile), :func:`run_search` draws the configurations, plans the chunks, trains them through the
executor into a resumable :class:`~pipeline.tuning.store.ChunkStore` (a store of another search —
another fingerprint — is started afresh, with a line on stderr), scores the table, marks the
Pareto front, chooses the best network and retrains it alone. It returns a
:class:`SearchResult`; it writes nothing but the chunk store (outputs are the caller's).

The fingerprint of the search covers everything that changes its results: the definition of the
search (space, seed, sizes, predictor), the :class:`~pipeline.tuning.search.ChunkSettings`, the
bytes of the two splits, the code a chunk runs (:func:`pipeline.codedeps.code_files` of
:data:`CHUNK_MODULE`, the compiled kernel's C source included) and the kernel's ISA.
"""

from __future__ import annotations

import dataclasses
import hashlib
import sys
import time
from pathlib import Path
from typing import Any

from pipeline.codedeps import code_files, hash_files
from pipeline.errors import RigtwinError
from pipeline.tuning.search import TuneParams, TuneSizes

__all__ = ["CHUNK_MODULE", "SearchResult", "run_search"]

#: The module of the chunk function: the code it can load is hashed into the search's fingerprint
#: (and covered by the tune stage's DVC deps, tests/test_dvc_deps.py).
CHUNK_MODULE = "pipeline.tuning.search"


@dataclasses.dataclass(frozen=True, eq=False)
class SearchResult:
    """One finished search: the scored table (one row per network, ``pareto`` marked), the chosen
    row, its retrained model, and what the metrics report about the run."""

    table: Any                  # polars.DataFrame, sorted by config_id
    best: dict[str, Any]
    model: Any                  # the chosen NNSSModel (cpu)
    configs: list[dict[str, Any]]
    chunks: int
    chunks_resumed: int
    device: str
    kernel: str
    kernel_info: dict[str, Any]
    seconds: float

    @property
    def network_epochs(self) -> int:
        return int(self.table["epochs_trained"].sum())

    def network_epochs_without_halving(self, epoch_scale: float) -> int:
        return int(sum(max(1, round(c["epochs"] * epoch_scale)) for c in self.configs))


def run_search(p: TuneParams, sizes: TuneSizes, train_path: Path, val_path: Path, chunks_dir: Path, *,
               fresh: bool = False) -> SearchResult:
    """Run the search of ``p`` with ``sizes`` on the splits at ``train_path`` / ``val_path``."""
    import polars as pl
    import torch

    from pipeline.datasets.dataset import Dataset
    from pipeline.training.engine import resolve_device
    from pipeline.training.kernel_choice import describe
    from pipeline.training.population import resolve_kernel_name
    from pipeline.tuning import ChunkStore, FingerprintMismatchError, SearchProgress, run_chunks, search_fingerprint
    from pipeline.tuning.search import (ChunkSettings, build_tuning_data, by_cost, choose, pareto_mask, plan_chunks,
                                        retrain, score_table, train_chunk)

    for path in (train_path, val_path):
        if not path.is_file():
            raise RigtwinError(f"tune: {path}: no such split (run the split stage first)")
    t0 = time.perf_counter()
    space = p.search_space
    data = build_tuning_data(Dataset.read_parquet(train_path), Dataset.read_parquet(val_path), space.datasets,
                             p.n_step, p.stride, window=p.window, max_pairs=sizes.max_pairs, seed=p.seed)
    device = resolve_device(p.device)
    kernel = resolve_kernel_name(p.kernel, device)  # one choice for every worker (and the fingerprint)
    kernel_info = describe(kernel, p.kernel)  # the target ISA and, for auto, the measured ms per network-epoch
    settings = ChunkSettings(data=data, scale=sizes.epoch_scale, lr=p.lr, batch_size=p.batch_size, halving=p.halving,
                             error_weight=p.error_weight, complexity_weight=p.complexity_weight, device=str(device),
                             kernel=kernel)
    configs = space.sample(sizes.networks, p.seed)
    chunks = plan_chunks(configs, p.chunk_size, p.seed)
    definition = settings.fingerprint() | {
        "space": p.space, "seed": p.seed, "networks": sizes.networks, "max_pairs": sizes.max_pairs,
        "n_step": p.n_step, "stride": p.stride, "window": p.window, "chunk_size": p.chunk_size,
        "data": hashlib.sha256(train_path.read_bytes() + val_path.read_bytes()).hexdigest(),
        "code": hash_files(code_files(CHUNK_MODULE)),  # the code a chunk runs: a change starts afresh
        "kernel_isa": kernel_info["isa"]}
    fingerprint = search_fingerprint(definition)
    try:
        store = ChunkStore(chunks_dir, fingerprint, reset=fresh)
    except FingerprintMismatchError:
        print(f"tune: {chunks_dir} holds another search's chunks; starting afresh", file=sys.stderr)
        store = ChunkStore(chunks_dir, fingerprint, reset=True)
    resumed = len(store.done())
    print(f"tune: {sizes.networks} networks in {len(chunks)} chunks ({resumed} already done), epoch scale "
          f"{sizes.epoch_scale:g}, executor {p.executor}, device {device}, kernel {kernel_info['summary']}",
          flush=True)
    executor: dict[str, Any] = {"scheduler": p.scheduler, "workers": p.workers} if p.executor == "dask" else {}

    def provisional(df: pl.DataFrame) -> pl.Series:  # the score over the networks finished so far
        return score_table(df, p.error_weight, p.complexity_weight).filter(~pl.col("pruned"))["score"]

    with SearchProgress.resuming(store, chunks, description="tune", scorer=provisional) as progress:
        table = run_chunks(train_chunk, by_cost(chunks, sizes.epoch_scale), settings, store, executor=p.executor,
                           threads=p.threads, progress=progress, **executor)
    scored = score_table(table, p.error_weight, p.complexity_weight)
    full = scored.filter(~pl.col("pruned"))
    mask = pareto_mask(full["weights"].to_list(), full["error"].to_list())
    front = [cid for cid, m in zip(full["config_id"].to_list(), mask) if m]
    scored = scored.with_columns(pl.col("config_id").is_in(front).alias("pareto")).sort("config_id")
    best = choose(scored)
    old = torch.get_num_threads()
    torch.set_num_threads(p.threads)
    try:
        model = retrain(best, chunks[best["chunk"]].seed, settings)
    finally:
        torch.set_num_threads(old)
    return SearchResult(table=scored, best=best, model=model, configs=configs, chunks=len(chunks),
                        chunks_resumed=resumed, device=str(device), kernel=kernel, kernel_info=kernel_info,
                        seconds=time.perf_counter() - t0)

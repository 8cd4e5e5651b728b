"""Benchmark: the hyperparameter search — batched population training vs one network at a time.

Part 1, per network-epoch (the issue's first target). ``--nets`` networks 8-132-5 (the seed's
best structure with the trigonometric input layer) trained for ``--epochs`` epochs on
``--samples`` one-step pairs, batch 256, Adam: as one :class:`~pipeline.training.population.Population`
versus one at a time with the plain PyTorch loop (``nn.Sequential`` + ``torch.optim.Adam``,
:func:`~pipeline.training.population.fit_single`) on the same data order, both with 1 torch thread,
in this run. Equal results: the largest weight difference between the two is printed. Also the
same with mixed widths drawn from Table 1 (one hidden layer, sorted, one population), and the
population with the PyTorch-operations step (``kernel="torch"``) beside the compiled kernel that
``auto`` picks (pipeline/training/population_kernel.c).

Part 2, the whole search (the second target). ``--configs`` configurations drawn from the real
search space (seed 000, Table 1; epochs scaled by ``--epoch-scale``) on closed-loop data of the
nominal CE 150 model (interactions and single-axis runs), run by the tune stage's chunk
function in-process: with successive halving (the search as the stage runs it) and with full
training (every network to its epochs). The one-at-a-time estimate for the same configurations
is ``sum(epochs_i x t_i)`` with ``t_i`` one epoch of network ``i`` timed with the plain loop in
this run. Quality: the network the halving search chooses vs the best that full training finds,
both scored on one normalisation (the union of the two tables).

The run names the machine: the CPU model, the highest x86-64 level it runs (v2 SSE4.2, v3 AVX2,
v4 AVX-512), the kernel's target and the choice of ``kernel="auto"`` with its probe figures; part 1
checks that choice against both paths timed here (the issue's target: ``auto`` within 10 % of the
faster). ``--march x86-64-v3`` builds the kernel for another target (``RIGTWIN_KERNEL_MARCH``):
on an AVX-512 machine it emulates an AVX2-only one (the kernel's code; PyTorch's own kernels still
use what the CPU has, so the torch path is not emulated).

Prints a table and, as the last line, one JSON object ``{"bench": "tuning", ...}``.
``--quick``: < 1 minute.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import polars as pl
import torch

from pipeline.datasets.dataset import Dataset
from pipeline.estimation.synthetic import nominal_run
from pipeline.machine import cpu_model
from pipeline.training import kernel_choice, native
from pipeline.training.population import Population, fit_population, fit_single, resolve_kernel_name
from pipeline.tuning.search import build_tuning_data, by_cost, plan_chunks, score_table, train_chunk
from pipeline.tuning.space import SearchSpace

SPACE = {"layers": {1: [[36, 200]], 2: [[36, 128], [12, 48]], 3: [[36, 100], [22, 96], [10, 32]]},
         "activations": ["sigmoid", "tanh"], "epochs": {"min": 250, "max": 900, "step": 50},
         "datasets": {"interactions": ["interactions"], "separate": ["elevation", "azimuth"]}}


def _frame(experiment: str, n: int, seed: int, **locks) -> pl.DataFrame:
    return nominal_run(n, seed, **locks).frame(f"{experiment}{seed}", experiment)


def make_data(samples: int, seed: int = 0) -> tuple[Dataset, Dataset]:
    """Training and validation data: the three experiments of the generate stage, on the nominal model."""
    def ds(n: int, s: int) -> Dataset:
        f = pl.concat([_frame("interactions", n, s), _frame("elevation", n, s + 1, lock_phi=0.0),
                       _frame("azimuth", n, s + 2, lock_psi=0.2)])
        return Dataset.from_frame(f, 0.05, inputs=("u_m", "u_t"), outputs=("psi", "phi"))
    return ds(samples, seed), ds(max(400, samples // 5), seed + 100)


def per_network_epoch(nets: int, samples: int, epochs: int, single: int, widths: list[int] | None,
                      threads: int = 1, kernel: str = "auto") -> dict:
    g = torch.Generator().manual_seed(0)
    x, y = torch.randn(samples, 8, generator=g), torch.randn(samples, 5, generator=g)
    hidden = [[w] for w in (widths or [132] * nets)]
    warm = Population(8, hidden[:2], 5, kernel=kernel)
    fit_population(warm, x[:512], y[:512], epochs=1)
    pop = Population(8, hidden, 5, seeds=list(range(len(hidden))), kernel=kernel)
    picked = np.linspace(0, len(hidden) - 1, min(single, len(hidden))).round().astype(int).tolist()  # spread
    starts = [pop.extract(i) for i in picked]
    torch.set_num_threads(threads)
    t0 = time.perf_counter()
    fit_population(pop, x, y, epochs=epochs, seed=1)
    batched = (time.perf_counter() - t0) / (epochs * len(hidden))
    torch.set_num_threads(1)  # the plain loop's fastest setting (tiny operations; 2 threads are slower)
    fit_single(pop.extract(0), x[:512], y[:512], epochs=1, lr=1e-3)  # warm-up
    t0 = time.perf_counter()
    for net in starts:
        fit_single(net, x, y, epochs=epochs, lr=1e-3, seed=1)
    one = (time.perf_counter() - t0) / (epochs * len(starts))
    diff = max(float((a - b).detach().abs().max()) for i, net in zip(picked, starts)
               for a, b in zip(net.parameters(), pop.extract(i).parameters()))
    return {"batched_ms": batched * 1e3, "single_ms": one * 1e3, "ratio": one / batched, "max_abs_diff": diff,
            "nets": len(hidden)}


def isa_level() -> str:
    """The highest x86-64 micro-architecture level this CPU runs (asked of the compiler), or the machine."""
    if platform.machine() != "x86_64":
        return platform.machine()
    try:
        for level in ("x86-64-v4", "x86-64-v3", "x86-64-v2"):
            if native.target_runs_here(level):
                return level
    except Exception:  # no compiler: the level is not known  # noqa: BLE001
        return "x86-64 (level unknown: no compiler)"
    return "x86-64"


def single_epoch_seconds(cfg: dict, data, batch_size: int) -> float:
    """One epoch of ``cfg``'s network alone with the plain loop (nn.Sequential + Adam)."""
    ds = data.datasets[cfg["dataset"]]
    pop = Population(ds.x.shape[1], [cfg["hidden"]], ds.y.shape[1], cfg["activation"], seeds=[cfg["seed"]])
    net = pop.extract(0)
    x, y = torch.from_numpy(ds.x), torch.from_numpy(ds.y)
    t0 = time.perf_counter()
    fit_single(net, x, y, epochs=1, lr=1e-3, batch_size=batch_size, seed=cfg["seed"])
    return time.perf_counter() - t0


def search(chunks, payload, threads: int, workers: int = 1) -> tuple[pl.DataFrame, float]:
    """The stage's way: run_chunks in-process (workers 1) or on a local Dask cluster."""
    import tempfile
    from pathlib import Path

    from pipeline.tuning import ChunkStore, run_chunks

    with tempfile.TemporaryDirectory() as tmp:
        store = ChunkStore(Path(tmp), "bench")
        kw = {"executor": "dask", "workers": workers} if workers > 1 else {}
        t0 = time.perf_counter()
        df = run_chunks(train_chunk, by_cost(chunks, payload["scale"]), payload, store, threads=threads, **kw)
        seconds = time.perf_counter() - t0
    torch.set_num_threads(1)
    return df, seconds


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes (< 1 minute)")
    ap.add_argument("--nets", type=int, default=32, help="networks per population (part 1)")
    ap.add_argument("--samples", type=int, default=20_000, help="training pairs (part 1)")
    ap.add_argument("--epochs", type=int, default=2, help="epochs timed (part 1)")
    ap.add_argument("--configs", type=int, default=100, help="configurations of the search (part 2)")
    ap.add_argument("--epoch-scale", type=float, default=0.1, help="fraction of each configuration's epochs")
    ap.add_argument("--chunk-size", type=int, default=32)
    ap.add_argument("--workers", type=int, default=1,
                    help="part 2 also on a local Dask cluster of this many worker processes (1: in-process only)")
    ap.add_argument("--min-epochs", type=int, default=50, help="first successive-halving rung (before the scale)")
    ap.add_argument("--eta", type=int, default=3, help="keep the best 1/eta at each rung")
    ap.add_argument("--march", default=None,
                    help="build the compiled kernel for this -march target (default: $RIGTWIN_KERNEL_MARCH or native); "
                         "e.g. x86-64-v3 emulates an AVX2-only machine on an AVX-512 one")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads of the population and the search (the one-at-a-time loop: always 1, its fastest)")
    args = ap.parse_args(argv)
    if args.quick:
        args.samples, args.configs, args.epoch_scale, args.nets = 5000, 48, 0.03, 16
    if args.march:
        os.environ["RIGTWIN_KERNEL_MARCH"] = args.march  # this process, its Dask workers and auto's probe
    torch.set_num_threads(1)
    t_all = time.perf_counter()

    choice = kernel_choice.auto_choice()
    kernel = resolve_kernel_name("auto")
    has_native = native.native_available()
    isa = native.population_kernel().isa if has_native else "none (no compiler)"
    p_native = per_network_epoch(args.nets, args.samples, args.epochs, 2, None, args.threads, "native") \
        if has_native else None
    p_torch = per_network_epoch(args.nets, args.samples, args.epochs, 1, None, args.threads, "torch")
    p_same = p_native if kernel == "native" else p_torch  # what auto runs
    best_ms = min(r["batched_ms"] for r in (p_native, p_torch) if r is not None)
    auto_over_best = p_same["batched_ms"] / best_ms - 1
    rng = np.random.default_rng(0)
    widths = sorted(int(w) for w in rng.integers(36, 201, args.nets))
    p_mixed = per_network_epoch(args.nets, args.samples, args.epochs, 4, widths, args.threads)

    space = SearchSpace.from_mapping(SPACE)
    train, val = make_data(max(1000, args.samples // 3))
    data = build_tuning_data(train, val, space.datasets, 10, 5)
    configs = space.sample(args.configs, 0)
    chunks = plan_chunks(configs, args.chunk_size, 0)
    base = {"data": data, "scale": args.epoch_scale, "lr": 1e-3, "batch_size": 256, "error_weight": 0.9,
            "complexity_weight": 0.1}
    halving, t_halving = search(chunks, base | {"halving": {"enabled": True, "min_epochs": args.min_epochs,
                                                            "eta": args.eta}}, args.threads)
    full, t_full = search(chunks, base | {"halving": {"enabled": False, "min_epochs": 50, "eta": 3}}, args.threads)
    t_workers = None
    if args.workers > 1:
        again, t_workers = search(chunks, base | {"halving": {"enabled": True, "min_epochs": args.min_epochs,
                                                              "eta": args.eta}}, 1, args.workers)
        assert again.drop("seconds").equals(halving.drop("seconds")), "Dask and in-process tables differ"
    t_single = {c["config_id"]: single_epoch_seconds(c, data, 256) for c in configs}
    epochs = {c["config_id"]: max(1, round(c["epochs"] * args.epoch_scale)) for c in configs}
    estimate = sum(epochs[i] * t_single[i] for i in t_single)
    both = score_table(pl.concat([halving.with_columns(pl.lit("halving").alias("run")),
                                  full.with_columns(pl.lit("full").alias("run"))]))
    h = both.filter((pl.col("run") == "halving") & ~pl.col("pruned")).sort(["score", "config_id"]).row(0, named=True)
    f = both.filter(pl.col("run") == "full").sort(["score", "config_id"]).row(0, named=True)
    gap = (h["score"] - f["score"]) / f["score"] if f["score"] > 0 else (0.0 if h["score"] == f["score"] else float("inf"))
    net_epochs_h, net_epochs_f = int(halving["epochs_trained"].sum()), int(full["epochs_trained"].sum())

    machine = f"{cpu_model()}, {isa_level()}, {os.cpu_count()} cores, torch {torch.__version__}"
    march = native.default_march()
    print(f"tuning benchmark ({machine}; population/search: {args.threads} torch thread(s), one-at-a-time loop: 1)")
    print(f"kernel: -march={march}; auto chose {kernel_choice.describe(kernel, 'auto')['summary']}")
    print(f"part 1: {args.samples} pairs, batch 256, Adam, {args.epochs} epochs; ms per network-epoch")
    print(f"  {'':<36}{'population':>12}{'one at a time':>15}{'ratio':>8}{'max |dw|':>11}")
    rows = [(f"{args.nets} x 8-132-5 (native kernel)", p_native)] if p_native else []
    rows += [(f"{args.nets} x 8-132-5 (torch kernel)", p_torch),
             (f"{args.nets} x 8-[36..200]-5 (sorted, {kernel})", p_mixed)]
    for label, r in rows:
        print(f"  {label:<36}{r['batched_ms']:>12.2f}{r['single_ms']:>15.2f}{r['ratio']:>7.1f}x{r['max_abs_diff']:>11.1e}")
    print(f"  auto ({kernel}) vs the faster path here: {100 * auto_over_best:+.1f} % (target: within +10 %)")
    print(f"part 2: {args.configs} configurations of Table 1, epochs x {args.epoch_scale}, {len(chunks)} chunks")
    print(f"  search with successive halving : {t_halving:8.1f} s  ({net_epochs_h} network-epochs)")
    print(f"  search, full training          : {t_full:8.1f} s  ({net_epochs_f} network-epochs)")
    print(f"  one at a time (estimate)       : {estimate:8.1f} s  (plain loop, every network to its epochs)")
    print(f"  ratio estimate / halving search: {estimate / t_halving:8.1f}x;  / full search: {estimate / t_full:.1f}x")
    if t_workers is not None:
        print(f"  halving search on {args.workers} Dask workers: {t_workers:6.1f} s = {estimate / t_workers:.1f}x the "
              f"estimate (same table as in-process)")
    print(f"  chosen (halving): {h['hidden']} {h['activation']} {h['dataset']} score {h['score']:.4f}; "
          f"best of full training: {f['hidden']} {f['activation']} {f['dataset']} score {f['score']:.4f}; "
          f"gap {100 * gap:+.2f} %")
    print(json.dumps({
        "bench": "tuning",
        "machine": machine,
        "threads": args.threads,
        "per_network_epoch_ms": {"population": p_same["batched_ms"], "one_at_a_time": p_same["single_ms"],
                                 "ratio": p_same["ratio"], "max_abs_weight_diff": p_same["max_abs_diff"]},
        "kernel": kernel,
        "cpu": cpu_model(), "isa_level": isa_level(), "march": march, "kernel_isa": isa,
        "auto": {"choice": kernel, "reason": choice.reason, "probe_native_ms": choice.native_ms,
                 "probe_torch_ms": choice.torch_ms, "over_best": auto_over_best},
        "per_network_epoch_native_kernel_ms": None if p_native is None else {
            "population": p_native["batched_ms"], "one_at_a_time": p_native["single_ms"], "ratio": p_native["ratio"]},
        "per_network_epoch_torch_kernel_ms": {"population": p_torch["batched_ms"],
                                              "one_at_a_time": p_torch["single_ms"], "ratio": p_torch["ratio"]},
        "per_network_epoch_mixed_widths_ms": {"population": p_mixed["batched_ms"],
                                              "one_at_a_time": p_mixed["single_ms"], "ratio": p_mixed["ratio"]},
        "search": {"configs": args.configs, "epoch_scale": args.epoch_scale, "halving_s": t_halving,
                   "full_s": t_full, "one_at_a_time_estimate_s": estimate, "ratio_vs_estimate": estimate / t_halving,
                   "workers": args.workers, "halving_workers_s": t_workers,
                   "ratio_vs_estimate_workers": estimate / t_workers if t_workers else None,
                   "network_epochs": {"halving": net_epochs_h, "full": net_epochs_f},
                   "chosen_score": h["score"], "best_full_score": f["score"], "score_gap": gap,
                   "chosen_config": h["config_id"], "best_full_config": f["config_id"]},
        "quick": args.quick,
        "wall_s": round(time.perf_counter() - t_all, 2),
    }))


if __name__ == "__main__":
    main()

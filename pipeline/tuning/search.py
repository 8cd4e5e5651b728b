"""The seed's random search over ``nnss`` structures: chunks of networks trained as populations.

Recipe (seed 000, section 3.2, docs/references.md; docs/tuning.md):

1. :meth:`SearchSpace.sample` draws ``networks`` configurations (``tune.seed``).
2. :func:`plan_chunks` groups them by what a population must share — depth, activation and
   training set — sorts each group by widths (less padding) and cuts it into chunks of
   ``chunk_size``; every chunk has its own seed (:func:`~pipeline.tuning.executors.chunk_seed`),
   which fixes the data order its networks share. The chunks do not depend on the executor.
3. :func:`train_chunk` trains one chunk as a :class:`~pipeline.training.population.Population`
   on the one-step pairs of the generated training split (the nnss net's normalised features ->
   normalised targets, the normalisation of the :class:`~pipeline.models.NNSSModel` it becomes)
   for each network's own number of epochs (``epochs x epoch_scale``). With successive halving,
   at every rung epoch (``min_epochs x eta^r x epoch_scale``) the networks still due to train
   longer are ranked by the chunk-local score and only the best ``1/eta`` go on (the others
   keep their rung error and ``pruned = True``). A network's error is measured with the
   **n-step-ahead recurrent predictor** on the generated validation split (the validation
   stage's predictor: start at the reconstructed state, run ``n_step`` steps on the measured
   inputs, compare psi and phi with the measured angles): ``error = mse_psi + mse_phi`` [rad^2]
   at step ``n_step``, on the whole generated validation split (all experiments) whatever the
   network's training set, so errors compare.
4. :func:`score_table` scores the whole table: ``score = 0.9 e + 0.1 c`` with the normalised
   prediction error ``e = (log10 err - min) / (max - min)`` (log: errors span decades, and a
   linear min-max would let one diverged network squash every other error to ~0) and the
   normalised complexity ``c = (weights - min) / (max - min)``, min and max over the table.
   The chosen network is the lowest score among those trained to their full epochs.
5. :func:`retrain` trains the chosen configuration alone with the same seed and data order (a
   population gives the same weights as one network alone) and returns its ``NNSSModel``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np
import polars as pl
import torch

from pipeline.config import check_choices
from pipeline.errors import ConfigError
from pipeline.training.errors import TrainingError
from pipeline.plants.ce150 import INPUT_NAMES as INPUTS
from pipeline.plants.ce150 import STATE_NAMES as STATES
from pipeline.tuning.executors import Chunk, chunk_seed
from pipeline.tuning.space import SearchSpace, n_weights

__all__ = ["pareto_mask", "ChunkSettings", "TuneParams", "TuneSizes", "HalvingParams", "TuningData", "DatasetArrays", "build_tuning_data",
           "plan_chunks", "by_cost",
           "train_chunk", "score_table",
           "choose", "retrain", "nstep_errors", "RESULT_COLUMNS"]


#: The most networks one search samples (``tune.sizes.<profile>.networks``).
MAX_NETWORKS = 1_000_000

#: Columns of one chunk's table (and of reports/tuning/results.parquet, before scoring).
RESULT_COLUMNS = ("config_id", "chunk", "layers", "hidden", "width", "activation", "epochs", "dataset", "seed",
                  "weights", "epochs_trained", "pruned", "mse_psi", "mse_phi", "error", "seconds")


@dataclass(frozen=True)
class TuneSizes:
    networks: int
    epoch_scale: float
    max_pairs: int | None = None  # one-step pairs per training set (a seeded subset; None: all)

    def check(self, where: str) -> None:
        """Raise :class:`ConfigError` naming ``<where>.<key>`` for a value out of range."""
        if not 1 <= self.networks <= MAX_NETWORKS:  # the sampled configurations are one table in memory
            raise ConfigError(f"{where}.networks: expected an int in [1, {MAX_NETWORKS}], got {self.networks}")
        if not (math.isfinite(self.epoch_scale) and 0 < self.epoch_scale <= 1):
            raise ConfigError(f"{where}.epoch_scale: expected a fraction of each network's epochs in (0, 1], "
                              f"got {self.epoch_scale}")
        if self.max_pairs is not None and self.max_pairs < 1:
            raise ConfigError(f"{where}.max_pairs: expected an int >= 1 or null, got {self.max_pairs}")


@dataclass(frozen=True)
class HalvingParams:
    enabled: bool = True
    min_epochs: int = 50  # the first rung (before epoch_scale)
    eta: int = 3          # keep the best 1/eta at each rung


@dataclass(frozen=True)
class TuneParams:
    """The ``tune`` section of params.yaml (see docs/tuning.md)."""

    SECTION: ClassVar[str] = "tune"

    space: dict[str, Any]
    seed: int = 0
    n_step: int = 10            # the predictor's horizon (seed 000: 10-step-ahead)
    stride: int = 5             # predictor starts every `stride` samples of the validation split
    window: int = 50            # training pairs come from sequences of this many samples (within runs)
    batch_size: int = 256
    lr: float = 1e-3            # Adam (seed 000)
    chunk_size: int = 32        # networks per population
    error_weight: float = 0.9   # seed 000: 90 % normalised prediction error ...
    complexity_weight: float = 0.1  # ... and 10 % normalised complexity (weights)
    halving: HalvingParams = field(default_factory=HalvingParams)
    executor: Literal["inprocess", "dask"] = "inprocess"
    scheduler: str | None = None  # dask: tcp://host:port (None: DASK_SCHEDULER_ADDRESS or a local cluster)
    workers: int | None = None   # dask local cluster: worker processes (None: 1)
    threads: int = 1             # torch threads per worker
    device: Literal["cpu", "cuda", "auto"] = "cpu"
    kernel: Literal["auto", "native", "torch"] = "auto"  # the population's training step (docs/tuning.md)
    sizes: dict[str, TuneSizes] = field(default_factory=lambda: {
        "quick": TuneSizes(16, 0.01, 5000), "standard": TuneSizes(160, 0.1, 20_000),
        "paper": TuneSizes(10_000, 1.0, 20_000)})

    def __post_init__(self) -> None:
        check_choices(self, "tune")
        SearchSpace.from_mapping(self.space, "tune.space")  # raises naming the key
        for name, low in (("n_step", 1), ("stride", 1), ("window", 2), ("batch_size", 1), ("chunk_size", 1),
                          ("threads", 1)):
            v = getattr(self, name)
            if v < low:
                raise ConfigError(f"tune.{name}: expected an int >= {low}, got {v}")
        if not 0 <= self.seed <= 2**32 - 1:  # every section's seed range (NumPy refuses negative seeds)
            raise ConfigError(f"tune.seed: expected an int in [0, {2**32 - 1}], got {self.seed}")
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"tune.workers: expected an int >= 1 or null, got {self.workers}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ConfigError(f"tune.lr: expected a number > 0, got {self.lr}")
        for name, low in (("eta", 2), ("min_epochs", 1)):
            if getattr(self.halving, name) < low:
                raise ConfigError(f"tune.halving.{name}: expected an int >= {low}, got {getattr(self.halving, name)}")
        for name in ("error_weight", "complexity_weight"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ConfigError(f"tune.{name}: expected a finite number >= 0, got {getattr(self, name)}")
        if self.error_weight + self.complexity_weight <= 0:
            raise ConfigError("tune.complexity_weight: expected a number > 0 when tune.error_weight is 0, got 0")
        for profile, sizes in self.sizes.items():
            sizes.check(f"tune.sizes.{profile}")

    @property
    def search_space(self) -> SearchSpace:
        return SearchSpace.from_mapping(self.space, "tune.space")


# --- data --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class DatasetArrays:
    """One training set, ready for a population: normalised one-step pairs and the
    normalisation of the nnss model they belong to."""

    x: np.ndarray            # (S, n_features) float32, normalised net inputs
    y: np.ndarray            # (S, n_net_out) float32, normalised net targets
    normalisation: dict[str, dict[str, list[float]]]
    mask: np.ndarray | None = None  # (S, n_net_out) 0/1: targets held by a lock do not count


@dataclass(frozen=True, eq=False)
class TuningData:
    """The payload every chunk gets: one :class:`DatasetArrays` per training-set name and the
    n-step validation windows (physical units) of the whole generated validation split, the
    same for every network whatever its training set."""

    ts: float
    n_step: int
    datasets: dict[str, DatasetArrays]
    x0: np.ndarray           # (W, 6) reconstructed state at each predictor start
    u: np.ndarray            # (W, n, 2) measured inputs u(k0 .. k0+n-1)
    y_val: np.ndarray        # (W, 2) measured psi, phi at k0 + n
    locked: np.ndarray | None = None  # (W, 2) psi / phi locked over the window: held by the predictor


@dataclass(frozen=True, eq=False)
class ChunkSettings:
    """What every chunk of one search gets (the executor's payload, pickled to Dask workers): the
    data and the training settings. :meth:`fingerprint` is its part of the search's fingerprint."""

    data: TuningData
    scale: float                # epoch_scale: each network trains round(epochs x scale) epochs
    lr: float
    batch_size: int
    halving: HalvingParams
    error_weight: float
    complexity_weight: float
    device: str                 # a resolved torch device ("cpu", "cuda:0")
    kernel: str                 # a resolved kernel name ("native" or "torch"), one for every worker

    def fingerprint(self) -> dict[str, Any]:
        """Every setting but the data (the search hashes its input files instead)."""
        return {"epoch_scale": self.scale, "lr": self.lr, "batch_size": self.batch_size,
                "halving": dataclasses.asdict(self.halving), "weights": [self.error_weight, self.complexity_weight],
                "device": self.device, "kernel": self.kernel}


def _template(ts: float, hidden: Sequence[int], activation: str, normalisation: Mapping | None = None):
    from pipeline.models import NNSSModel

    return NNSSModel(ts=ts, hidden=list(hidden), activation=activation, normalisation=dict(normalisation or {}))


def build_tuning_data(train: Any, val: Any, datasets: Mapping[str, Sequence[str]], n_step: int, stride: int,
                      who: str = "tune", window: int = 50, max_pairs: int | None = None,
                      seed: int = 0) -> TuningData:
    """Payload from the generated ``train`` and ``val`` splits (:class:`~pipeline.datasets.Dataset`
    with columns ``experiment``, ``x_<state>``, ``u_m``, ``u_t``, ``psi``, ``phi``)."""
    from pipeline.training.data import LOCKED_AXES, TrainData

    out = {}
    ts = float(train.ts)
    cols = [f"x_{s}" for s in STATES]
    for name, exps in datasets.items():
        tr = train.filter(pl.col("experiment").is_in(list(exps)))
        if len(tr) == 0:
            have = sorted(set(train.frame["experiment"].unique().to_list()))
            raise ConfigError(f"{who}: tune.space.datasets.{name}: the generated train split has no rows of "
                              f"experiments {list(exps)}; it has {have}")
        td = TrainData.from_dataset(tr, cols, INPUTS, length=window, locks=LOCKED_AXES)
        x, u, x_next = (t.float() for t in td.pairs())
        pm = td.pair_mask()
        model = _template(ts, [8], "sigmoid")
        model.fit_normalisation(x, u, x_next)
        with torch.no_grad():
            feats = model.norm_inputs(model.features(x, u))
            target = model.norm_outputs(x_next[:, model._net_idx])
        mask = None if pm is None else pm[:, model._net_idx].numpy().astype(np.float32)
        keep = np.arange(feats.shape[0])
        if max_pairs is not None and feats.shape[0] > max_pairs:  # a seeded subset, in time order
            keep = np.sort(np.random.default_rng([seed, 1]).choice(feats.shape[0], max_pairs, replace=False))
        out[name] = DatasetArrays(x=feats.numpy()[keep].astype(np.float32), y=target.numpy()[keep].astype(np.float32),
                                  normalisation=dict(model.config()["normalisation"]),
                                  mask=None if mask is None else mask[keep])
    from pipeline.validation.nstep import NStepWindows

    w = NStepWindows.from_dataset(val, n_step, stride, 1, where=f"{who}: the generated validation split")
    return TuningData(ts, n_step, out, x0=w.x0.astype(np.float32), u=w.u.astype(np.float32),
                      y_val=w.y[:, -1].astype(np.float32), locked=w.locked)


# --- chunks ------------------------------------------------------------------------------------


def _cost(c: Mapping[str, Any]) -> int:
    """A population's cost per network is set by its widest layers: the padded weight count."""
    return n_weights(8, c["hidden"], 5)


def plan_chunks(configs: Sequence[Mapping[str, Any]], chunk_size: int, seed: int,
                max_pad: float = 2.0) -> list[Chunk]:
    """Group by (layers, activation, dataset), sort each group by widths, cut into chunks of at
    most ``chunk_size`` networks whose widest member costs at most ``max_pad`` times the
    narrowest (padding wastes at most that; a population is as fast per network at 4 networks
    as at 64, docs/tuning.md)."""
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for c in configs:
        groups.setdefault((c["layers"], c["activation"], c["dataset"]), []).append(c)
    chunks: list[Chunk] = []
    for key in sorted(groups):
        items = sorted(groups[key], key=lambda c: (tuple(c["hidden"]), c["config_id"]))
        cur: list[Mapping[str, Any]] = []
        for c in items + [None]:  # type: ignore[list-item]
            if cur and (c is None or len(cur) == chunk_size or _padded(cur + [c]) > max_pad * _cost(cur[0])):
                k = len(chunks)
                chunks.append(Chunk(k, tuple(dict(i) for i in cur), chunk_seed(seed, k)))
                cur = []
            if c is not None:
                cur.append(c)
    return chunks


def by_cost(chunks: Sequence[Chunk], scale: float = 1.0) -> list[Chunk]:
    """``chunks`` longest first (padded weights x the longest epochs of each): the order to hand
    them to parallel workers so that no long chunk starts last. The table does not depend on it."""
    def cost(ch: Chunk) -> float:
        return len(ch.items) * _padded(ch.items) * max(_epochs(c, scale) for c in ch.items)
    return sorted(chunks, key=lambda ch: (-cost(ch), ch.index))


def _padded(cs: Sequence[Mapping[str, Any]]) -> int:
    widths = [max(c["hidden"][l] for c in cs) for l in range(len(cs[0]["hidden"]))]
    return n_weights(8, widths, 5)


def _epochs(c: Mapping[str, Any], scale: float) -> int:
    return max(1, int(round(c["epochs"] * scale)))


def _rungs(p: HalvingParams, scale: float, max_epochs: int) -> list[int]:
    if not p.enabled:
        return []
    rungs, r = [], p.min_epochs
    while True:
        e = max(1, int(round(r * scale)))
        if e >= max_epochs:
            return rungs
        if not rungs or e > rungs[-1]:
            rungs.append(e)
        r *= p.eta


@torch.no_grad()
def nstep_errors(pop: Any, template: Any, data: TuningData, n_step: int, rows: int = 4096) -> np.ndarray:
    """Squared n-step errors of every model of ``pop``: (N, 2) mean over the validation windows
    of (psi, phi) at step ``n_step`` [rad^2]; a model whose simulation leaves the finite range
    gets ``inf``."""
    from pipeline.validation.nstep import hold_locked, state_index

    x0 = torch.from_numpy(data.x0)
    u = torch.from_numpy(data.u)
    y = torch.from_numpy(data.y_val)
    n = pop.n_models
    W = x0.shape[0]
    index = state_index(STATES)
    out = torch.zeros(n, 2, dtype=torch.float64)
    for a in range(0, W, rows):
        b = min(a + rows, W)
        x = x0[a:b].expand(n, -1, -1).reshape(n * (b - a), 6)           # (N*w, 6)
        locked = None if data.locked is None else np.tile(data.locked[a:b], (n, 1))
        start = np.tile(data.x0[a:b][:, [1, 5]].astype(np.float64), (n, 1))
        for k in range(n_step):
            uk = u[a:b, k].repeat(n, 1)                                   # (N*w, 2)
            z = template.norm_inputs(template.features(x, uk)).view(n, b - a, -1)  # (N, w, F)
            o = pop.forward(z)                                            # (N, w, n_out)
            x = template.next_state(x, template.norm_outputs.inverse(o.reshape(n * (b - a), -1)))
            x = torch.nan_to_num(x, nan=1e6, posinf=1e6, neginf=-1e6).clamp(-1e6, 1e6)
            x = hold_locked(x, locked, start, index)                      # locked axes stay
        pred = x.view(n, b - a, 6)[:, :, [1, 5]]                          # (N, w, 2): psi, phi
        out += ((pred - y[a:b]) ** 2).sum(dim=1).double()
    err = (out / W).numpy()
    err[~np.isfinite(err) | (err > 1e10)] = np.inf
    return err


def _scores(err: np.ndarray, weights: np.ndarray, we: float, wc: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised error, normalised complexity and score (module docstring, step 4) of a set of
    networks: the whole table, or the networks of a chunk at a rung."""
    en = _norm(np.log10(_safe(err)))
    cn = _norm(np.asarray(weights, dtype=float))
    return en, cn, we * en + wc * cn


def _safe(err: np.ndarray) -> np.ndarray:
    e = np.where(np.isfinite(err), err, 1e12)
    return np.clip(e, 1e-20, 1e12)


def _norm(v: np.ndarray) -> np.ndarray:
    lo, hi = float(np.min(v)), float(np.max(v))
    return np.zeros_like(v, dtype=float) if hi - lo <= 0 else (v - lo) / (hi - lo)


def _arrays(ds: DatasetArrays, device: torch.device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """A training set on ``device``: inputs with the ones column, targets, mask."""
    from pipeline.training.population import with_ones

    mask = None if ds.mask is None else torch.from_numpy(ds.mask).to(device)
    return with_ones(torch.from_numpy(ds.x).to(device)), torch.from_numpy(ds.y).to(device), mask


def train_chunk(chunk: Chunk, payload: ChunkSettings) -> pl.DataFrame:
    """Train one chunk (same depth, activation and training set) as a population; one row per
    configuration (:data:`RESULT_COLUMNS`). Deterministic given the chunk (its seed fixes the
    data order) and the kernel."""
    from pipeline.training.population import Population, batch_orders

    data: TuningData = payload.data
    items = list(chunk.items)
    first = items[0]
    ds = data.datasets[first["dataset"]]
    device = torch.device(payload.device)
    t0 = time.perf_counter()
    template = _template(data.ts, first["hidden"], first["activation"], ds.normalisation)
    n_in, n_out = ds.x.shape[1], ds.y.shape[1]
    pop = Population(n_in, [c["hidden"] for c in items], n_out, first["activation"], seeds=[c["seed"] for c in items],
                     lr=payload.lr, device=device,
                     kernel=payload.kernel)
    target = np.array([_epochs(c, payload.scale) for c in items])
    weights = np.array([n_weights(n_in, c["hidden"], n_out) for c in items])
    rungs = set(_rungs(payload.halving, payload.scale, int(target.max())))
    xa, y, mask = _arrays(ds, device)
    gen = batch_orders(chunk.seed)
    alive = list(range(len(items)))                   # population row -> item index
    result: dict[int, dict[str, Any]] = {}
    epoch = 0
    while alive:
        epoch += 1
        order = torch.randperm(xa.shape[0], generator=gen).to(device)
        pop.fit_epoch(xa, y, order, payload.batch_size, epoch, mask)
        done = [r for r, i in enumerate(alive) if target[i] == epoch]  # population rows at their budget
        keep = [r for r, i in enumerate(alive) if target[i] != epoch]
        rung = epoch in rungs and len(keep) > 1
        if not done and not rung:
            continue
        err = nstep_errors(pop, template, data, data.n_step)     # (N, 2)
        for r in done:
            result[alive[r]] = {"epochs_trained": epoch, "pruned": False, "mse": err[r]}
        if rung:
            tot = err[keep].sum(axis=1)
            sc = _scores(tot, weights[[alive[r] for r in keep]], payload.error_weight,
                         payload.complexity_weight)[2]
            n_keep = max(1, math.ceil(len(keep) / payload.halving.eta))
            ranked = [keep[j] for j in np.argsort(sc, kind="stable")]
            for r in ranked[n_keep:]:
                result[alive[r]] = {"epochs_trained": epoch, "pruned": True, "mse": err[r]}
            keep = sorted(ranked[:n_keep])
        if keep and len(keep) < len(alive):
            pop.select(keep)
        alive = [alive[r] for r in keep]
    seconds = time.perf_counter() - t0
    rows = []
    for i, c in enumerate(items):
        r = result[i]
        mse = [float(v) for v in r["mse"]]
        rows.append({"config_id": int(c["config_id"]), "chunk": chunk.index, "layers": int(c["layers"]),
                     "hidden": [int(h) for h in c["hidden"]], "width": int(c["hidden"][0]),
                     "activation": c["activation"], "epochs": int(c["epochs"]), "dataset": c["dataset"],
                     "seed": int(c["seed"]), "weights": int(weights[i]), "epochs_trained": int(r["epochs_trained"]),
                     "pruned": bool(r["pruned"]), "mse_psi": mse[0], "mse_phi": mse[1], "error": mse[0] + mse[1],
                     "seconds": seconds / len(items)})
    return pl.DataFrame(rows, schema_overrides={"hidden": pl.List(pl.Int64)}).select(RESULT_COLUMNS)


def score_table(df: pl.DataFrame, error_weight: float = 0.9, complexity_weight: float = 0.1) -> pl.DataFrame:
    """Add ``error_norm``, ``complexity_norm`` and ``score`` (module docstring, step 4)."""
    en, cn, score = _scores(df["error"].to_numpy(), df["weights"].to_numpy(), error_weight, complexity_weight)
    return df.with_columns(pl.Series("error_norm", en), pl.Series("complexity_norm", cn), pl.Series("score", score))


def choose(scored: pl.DataFrame) -> dict[str, Any]:
    """The best-scoring network among those trained to their full epochs."""
    full = scored.filter(~pl.col("pruned") & pl.col("error").is_finite())
    if full.height == 0:
        raise TrainingError("tune: no network of the search finished its training with a finite error")
    return full.sort(["score", "config_id"]).row(0, named=True)


def retrain(row: Mapping[str, Any], chunk_seed_value: int, payload: ChunkSettings) -> Any:
    """Train configuration ``row`` alone, with its chunk's data order, to its full epochs;
    returns the :class:`~pipeline.models.NNSSModel` (cpu, float32) with those weights."""
    from pipeline.training.population import Population, batch_orders

    data: TuningData = payload.data
    ds = data.datasets[row["dataset"]]
    device = torch.device(payload.device)
    pop = Population(ds.x.shape[1], [list(row["hidden"])], ds.y.shape[1], row["activation"], seeds=[row["seed"]],
                     lr=payload.lr, device=device,
                     kernel=payload.kernel)
    xa, y, mask = _arrays(ds, device)
    gen = batch_orders(chunk_seed_value)
    for epoch in range(1, _epochs(row, payload.scale) + 1):
        order = torch.randperm(xa.shape[0], generator=gen).to(device)
        pop.fit_epoch(xa, y, order, payload.batch_size, epoch, mask)
    model = _template(data.ts, row["hidden"], row["activation"], ds.normalisation)
    lin = [m for m in model.net if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for l, layer in enumerate(lin):
            w, b = pop.layer(l, 0)
            layer.weight.copy_(w.cpu())
            layer.bias.copy_(b.cpu())
    return model


def pareto_mask(weights: list[int], error: list[float]) -> list[bool]:
    """True where no other network has fewer-or-equal weights and a lower error."""
    order = sorted(range(len(weights)), key=lambda i: (weights[i], error[i]))
    best = float("inf")
    mask = [False] * len(weights)
    for i in order:
        if error[i] < best:
            mask[i] = True
            best = error[i]
    return mask

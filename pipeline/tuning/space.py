"""The search space of the hyperparameter search (seed 000, Table 1) as data, and random sampling.

:class:`SearchSpace` is the ``tune.space`` section of params.yaml::

    layers:                        # hidden layers -> one [min, max] neuron range per layer
      1: [[36, 200]]
      2: [[36, 128], [12, 48]]
      3: [[36, 100], [22, 96], [10, 32]]
    activations: [sigmoid, tanh]
    epochs: {min: 250, max: 900, step: 50}
    datasets:                      # training set name -> the generated experiments it holds
      interactions: [interactions]           # experiment 1
      separate: [elevation, azimuth]         # experiments 2 and 3

:meth:`SearchSpace.sample` draws ``n`` configurations with NumPy's ``default_rng([seed, 0])``: the
number of layers, the activation, the epochs and the training set uniformly; each width uniformly
in its range, and never wider than the layer before it (widths descend from input to output, as
in Table 1). The same seed and space give the same configurations. A configuration is a JSON-able
dict ``{config_id, layers, hidden, activation, epochs, dataset, seed}`` (``seed``: its weights'
initialisation). Malformed spaces raise :class:`~pipeline.errors.ConfigError` naming the key.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.errors import ConfigError

__all__ = ["SearchSpace", "n_weights", "ACTIVATIONS"]

ACTIVATIONS = ("sigmoid", "tanh")


def n_weights(n_in: int, hidden: list[int] | tuple[int, ...], n_out: int) -> int:
    """Trainable parameters (weights and biases) of an MLP ``n_in -> hidden -> n_out``."""
    sizes = [n_in, *hidden, n_out]
    return sum((sizes[i] + 1) * sizes[i + 1] for i in range(len(sizes) - 1))


@dataclass(frozen=True)
class SearchSpace:
    """Table 1 of seed 000 (see the module docstring); build with :meth:`from_mapping`."""

    layers: dict[int, tuple[tuple[int, int], ...]]
    activations: tuple[str, ...]
    epochs: tuple[int, int, int]  # min, max, step
    datasets: dict[str, tuple[str, ...]]

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any], where: str = "tune.space") -> SearchSpace:
        if not isinstance(m, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {m!r}")
        known = {"layers", "activations", "epochs", "datasets"}
        for k in m:
            if k not in known:
                raise ConfigError(f"{where}.{k}: unknown key; expected one of {sorted(known)}")
        for k in known:
            if k not in m:
                raise ConfigError(f"{where}.{k}: missing")
        layers: dict[int, tuple[tuple[int, int], ...]] = {}
        if not isinstance(m["layers"], Mapping) or not m["layers"]:
            raise ConfigError(f"{where}.layers: expected a mapping depth -> ranges, got {m['layers']!r}")
        for depth, ranges in m["layers"].items():
            w = f"{where}.layers.{depth}"
            try:
                d = int(depth)
            except (TypeError, ValueError):
                raise ConfigError(f"{w}: the key must be a number of hidden layers, got {depth!r}") from None
            if d < 1 or not isinstance(ranges, (list, tuple)) or len(ranges) != d:
                raise ConfigError(f"{w}: expected {d} [min, max] ranges (one per hidden layer), got {ranges!r}")
            out = []
            for i, r in enumerate(ranges):
                if (not isinstance(r, (list, tuple)) or len(r) != 2
                        or not all(isinstance(v, int) and not isinstance(v, bool) for v in r)):
                    raise ConfigError(f"{w}[{i}]: expected [min, max] integers, got {r!r}")
                lo, hi = r
                if lo < 1 or lo > hi:
                    raise ConfigError(f"{w}[{i}]: expected 1 <= min <= max, got min={lo}, max={hi}")
                out.append((lo, hi))
            layers[d] = tuple(out)
        acts = m["activations"]
        if not isinstance(acts, (list, tuple)) or not acts:
            raise ConfigError(f"{where}.activations: expected a non-empty list, got {acts!r}")
        for a in acts:
            if a not in ACTIVATIONS:
                raise ConfigError(f"{where}.activations: unknown activation {a!r}; expected one of {list(ACTIVATIONS)}")
        ep = m["epochs"]
        if not isinstance(ep, Mapping) or set(ep) != {"min", "max", "step"}:
            raise ConfigError(f"{where}.epochs: expected {{min, max, step}}, got {ep!r}")
        lo, hi, step = ep["min"], ep["max"], ep["step"]
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (lo, hi, step)):
            raise ConfigError(f"{where}.epochs: expected integers, got {ep!r}")
        if lo < 1 or lo > hi or step < 1 or (hi - lo) % step:
            raise ConfigError(f"{where}.epochs: expected 1 <= min <= max, step >= 1 dividing max - min, "
                              f"got min={lo}, max={hi}, step={step}")
        ds = m["datasets"]
        if not isinstance(ds, Mapping) or not ds:
            raise ConfigError(f"{where}.datasets: expected a mapping name -> experiments, got {ds!r}")
        datasets = {}
        for name, exps in ds.items():
            if not isinstance(exps, (list, tuple)) or not exps or not all(isinstance(e, str) for e in exps):
                raise ConfigError(f"{where}.datasets.{name}: expected a non-empty list of experiment names, "
                                  f"got {exps!r}")
            datasets[str(name)] = tuple(exps)
        return cls(layers, tuple(acts), (lo, hi, step), datasets)

    def max_weights(self, n_in: int, n_out: int) -> int:
        """The most parameters any configuration of the space can have."""
        best = 0
        for ranges in self.layers.values():
            widths, prev = [], None
            for lo, hi in ranges:
                w = hi if prev is None else max(lo, min(hi, prev))
                widths.append(w)
                prev = w
            best = max(best, n_weights(n_in, widths, n_out))
        return best

    def sample(self, n: int, seed: int) -> list[dict[str, Any]]:
        """``n`` configurations, deterministic for ``seed`` (see the module docstring)."""
        if not isinstance(n, int) or n < 1:
            raise ConfigError(f"tune: networks: expected an int >= 1, got {n!r}")
        rng = np.random.default_rng([int(seed), 0])
        depths = sorted(self.layers)
        names = sorted(self.datasets)
        lo, hi, step = self.epochs
        n_epochs = (hi - lo) // step + 1
        out = []
        for i in range(n):
            d = depths[int(rng.integers(len(depths)))]
            hidden, prev = [], None
            for a, b in self.layers[d]:
                b = b if prev is None else min(b, prev)
                a = min(a, b)
                w = int(rng.integers(a, b + 1))
                hidden.append(w)
                prev = w
            out.append({
                "config_id": i,
                "layers": d,
                "hidden": hidden,
                "activation": self.activations[int(rng.integers(len(self.activations)))],
                "epochs": lo + step * int(rng.integers(n_epochs)),
                "dataset": names[int(rng.integers(len(names)))],
                "seed": int(rng.integers(2**31 - 1)),
            })
        return out

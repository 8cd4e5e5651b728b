"""The ``flight`` section of the flight case's params file (cases/flight/params.yaml).

Contract: :func:`load_flight_params` reads that file (:func:`pipeline.caseparams.read_case_file`)
into :class:`FlightParams` and the :class:`FlightSizes` of its profile; every value is checked on
construction, an error naming the key's path, the expected and the actual value
(:class:`~pipeline.errors.ConfigError`).

- ``families``: per family (``narx``, ``mnn``) the learning rate and the network structure — seed
  001 Table 1: Narendra 11-20-2 (2 past inputs, 4 past outputs, 20 sigmoid hidden, lr 0.01),
  MNN 3-10-2 with 2 output memory neurons (tanh hidden, chosen on the validation doublets: the seed
  names no activation; lr 0.03); both in the increment form (``increment``:
  the network gives the step of its outputs, chosen on validation doublets; false: the seed's form).
  ``restarts``: trainings per network and seed from independent initial weights, the best kept
  (Narendra: 3); ``weight_decay``: AdamW's decoupled decay (MNN: 0.1); ``horizon``: the free-run
  loss over windows of that many predictions of the training records, one starting every
  ``horizon_stride`` samples (Narendra 90, MNN 60, every 3; ``null``: the whole records); all
  chosen on the validation doublets (docs/flight.md). ``start``: ``random`` (the seeded weights) or
  ``linear`` (Narendra only: the linear model of its regressors fitted on the error ``start_horizon``
  steps ahead, :mod:`pipeline.flight.linear`; the Narendra default, chosen on a choice set of doublets
  that are neither validation nor test records, docs/flight.md).
- ``lr_decay``: each family's learning rate (the seed's) decays by a cosine to ``lr x lr_decay``
  over the epochs (``null``: constant; 0.1, chosen on the 3 % validation doublets: docs/flight.md).
- ``networks``: N1 (longitudinal: one input -> rate, attitude) and N2 (lateral), named per data
  source: ``hover`` (the simulated Lynx's flight data recorder) and ``px4`` (the PX4 log's grid,
  :mod:`pipeline.flight.px4`).
- ``hover``: the recorder's seed, which experiments train, validate and test (seed 001: +-5 % steps
  train, 5 % doublets test, none validate; rigtwin validates on 3 % doublets: early stopping and the
  restart kept, and flight.tune's choice), and overrides of the plant's parameters
  (:class:`pipeline.plants.hover.HoverParams`, empty: its defaults).
- ``px4``: the log (``null``: ``$RIGTWIN_DATA/ulog/sample_log_small.ulg``), its expected SHA-256
  (``null``: the catalog's, :data:`pipeline.flight.catalog.LOGS`, for a log it knows), the grid
  rate, the window length and the time-ordered train/val/test fractions of the windows.
- ``tune``: the search on request (``enabled``; off by default: the seed's Table 1 settings are
  used) over the ``grid`` of hidden sizes and learning rates per family, chosen on the validation
  records (hover: ``hover.val``, e.g. the 3 % doublets; px4: the validation windows).
- ``sizes``: per profile the data sources, epochs and seeds (seed 001: 1000 epochs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pipeline.caseparams import read_case_file
from pipeline.config import from_mapping, sizes_for
from pipeline.errors import ConfigError

__all__ = ["SECTION", "FamilySetup", "NetworkSpec", "HoverSetup", "PX4Setup", "TuneSetup", "FlightSizes", "FlightParams",
           "load_flight_params", "SOURCES"]

SECTION = "flight"
SOURCES = ("hover", "px4")


def _need(ok: bool, key: str, expected: str, got: object) -> None:
    if not ok:
        raise ConfigError(f"{key}: expected {expected}, got {got!r}")


@dataclass(frozen=True)
class FamilySetup:
    lr: float
    structure: dict[str, Any]
    restarts: int = 1              # trainings from independent initial weights per network and seed; the best is kept
    weight_decay: float = 0.0      # AdamW's decoupled weight decay; 0: Adam, as the seed
    horizon: int | None = None     # the free-run loss over windows of this many predictions; None: whole records
    horizon_stride: int = 1        # samples between two windows' starts
    start: str = "random"          # initial weights: random (seeded), or linear (Narendra: the linear model's)
    start_horizon: int | None = 10  # the linear start's fit: the error this many steps ahead (null: one step)


@dataclass(frozen=True)
class NetworkSpec:
    input: str
    outputs: tuple[str, ...]


@dataclass(frozen=True)
class HoverSetup:
    seed: int = 0
    train: tuple[str, ...] = ("lon_step_p5", "lon_step_m5", "lat_step_p5", "lat_step_m5")
    val: tuple[str, ...] = ("lon_doublet_3", "lat_doublet_3")   # not in the seed's protocol: 3 % doublets
    test: tuple[str, ...] = ("lon_doublet", "lat_doublet")
    plant: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class PX4Setup:
    log: str | None = None
    sha256: str | None = None
    rate_hz: float = 50.0
    window_s: float = 1.0
    fractions: tuple[float, float, float] = (0.6, 0.2, 0.2)


@dataclass(frozen=True)
class TuneSetup:
    """The search on request: every combination of ``grid[family]`` (keys ``hidden``, ``lr``) trained with
    seed 0 and the profile's epochs, scored by the free-run error on the validation records."""

    enabled: bool = False
    grid: dict[str, dict[str, list[Any]]] = field(default_factory=lambda: {
        "narx": {"hidden": [[10], [20], [40]], "lr": [0.003, 0.01, 0.03]},
        "mnn": {"hidden": [5, 10, 20], "lr": [0.01, 0.03, 0.1]}})


@dataclass(frozen=True)
class FlightSizes:
    sources: tuple[str, ...]
    epochs: int
    seeds: tuple[int, ...]


def _families() -> dict[str, FamilySetup]:
    # increment: the networks give the step of their outputs (not the seed's form; docs/flight.md)
    # restarts (Narendra), weight_decay and tanh (MNN), the horizons: chosen on the validation doublets; the
    # Narendra network's linear start on a choice set of other doublets (docs/flight.md)
    return {"narx": FamilySetup(0.01, {"n_u_past": 2, "n_y_past": 4, "hidden": [20], "activation": "sigmoid",
                                       "increment": True}, restarts=3, horizon=90, horizon_stride=3,
                                 start="linear", start_horizon=10),
            "mnn": FamilySetup(0.03, {"hidden": 10, "n_out_memory": 2, "activation": "tanh", "increment": True},
                               weight_decay=0.1, horizon=60, horizon_stride=3)}


def _networks() -> dict[str, dict[str, NetworkSpec]]:
    return {"hover": {"N1": NetworkSpec("d_beta_pct", ("q", "theta")),
                      "N2": NetworkSpec("d_alpha_pct", ("p", "phi"))},
            "px4": {"N1": NetworkSpec("pitch_cmd", ("q", "theta")), "N2": NetworkSpec("roll_cmd", ("p", "phi"))}}


@dataclass(frozen=True)
class FlightParams:
    """The ``flight`` section (module docstring)."""

    mode: Literal["simulation", "series_parallel"] = "simulation"
    threads: int = 1
    val_every: int = 10
    lr_decay: float | None = 0.1      # each family's lr decays by a cosine to lr x lr_decay over the epochs; None: constant
    families: dict[str, FamilySetup] = field(default_factory=_families)
    networks: dict[str, dict[str, NetworkSpec]] = field(default_factory=_networks)
    hover: HoverSetup = field(default_factory=HoverSetup)
    px4: PX4Setup = field(default_factory=PX4Setup)
    tune: TuneSetup = field(default_factory=TuneSetup)
    sizes: dict[str, FlightSizes] = field(default_factory=lambda: {
        "quick": FlightSizes(("hover",), 200, (0,)),
        "standard": FlightSizes(("hover", "px4"), 1000, (0, 1, 2)),
        "paper": FlightSizes(("hover", "px4"), 1000, (0, 1, 2))})

    def __post_init__(self) -> None:
        w = SECTION
        _need(self.threads >= 1, f"{w}.threads", "an int >= 1", self.threads)
        _need(self.val_every >= 1, f"{w}.val_every", "an int >= 1", self.val_every)
        _need(self.lr_decay is None or (math.isfinite(self.lr_decay) and 0 < self.lr_decay <= 1), f"{w}.lr_decay",
              "null or a number in (0, 1]", self.lr_decay)
        bad = sorted(set(self.families) - {"narx", "mnn"})
        _need(not bad and self.families, f"{w}.families", "keys from ['mnn', 'narx']", bad or list(self.families))
        for name, f in self.families.items():
            _need(math.isfinite(f.lr) and f.lr > 0, f"{w}.families.{name}.lr", "a finite number > 0", f.lr)
            _need(not isinstance(f.restarts, bool) and isinstance(f.restarts, int) and f.restarts >= 1,
                  f"{w}.families.{name}.restarts", "an int >= 1", f.restarts)
            _need(not isinstance(f.weight_decay, bool) and isinstance(f.weight_decay, (int, float))
                  and math.isfinite(f.weight_decay) and f.weight_decay >= 0,
                  f"{w}.families.{name}.weight_decay", "a finite number >= 0", f.weight_decay)
            _need(f.horizon is None or (not isinstance(f.horizon, bool) and isinstance(f.horizon, int)
                                        and f.horizon >= 1),
                  f"{w}.families.{name}.horizon", "null or an int >= 1", f.horizon)
            _need(not isinstance(f.horizon_stride, bool) and isinstance(f.horizon_stride, int) and f.horizon_stride >= 1,
                  f"{w}.families.{name}.horizon_stride", "an int >= 1", f.horizon_stride)
            _need(f.start in ("random", "linear"), f"{w}.families.{name}.start", "'random' or 'linear'", f.start)
            _need(f.start == "random" or name == "narx", f"{w}.families.{name}.start",
                  "'random' (the linear start is the Narendra network's)", f.start)
            _need(f.start_horizon is None or (not isinstance(f.start_horizon, bool) and isinstance(f.start_horizon, int)
                                              and f.start_horizon >= 1),
                  f"{w}.families.{name}.start_horizon", "null or an int >= 1", f.start_horizon)
            _need(f.horizon is None or self.mode == "simulation", f"{w}.families.{name}.horizon",
                  f"null with mode {self.mode!r} (a horizon is a free run's)", f.horizon)
        _need(set(self.networks) <= set(SOURCES), f"{w}.networks", f"keys from {list(SOURCES)}", sorted(self.networks))
        for src, nets in self.networks.items():
            _need(set(nets) == {"N1", "N2"}, f"{w}.networks.{src}", "exactly the networks N1 and N2", sorted(nets))
            for net, spec in nets.items():
                _need(len(spec.outputs) >= 1 and len(set(spec.outputs)) == len(spec.outputs),
                      f"{w}.networks.{src}.{net}.outputs", "distinct channel names", list(spec.outputs))
        h = self.hover
        _need(h.seed >= 0, f"{w}.hover.seed", "an int >= 0", h.seed)
        _need(bool(h.train) and bool(h.test) and len({*h.train, *h.val, *h.test}) == len(h.train) + len(h.val) + len(h.test),
              f"{w}.hover.train/val/test", "disjoint lists of experiments (train and test non-empty)",
              [list(h.train), list(h.val), list(h.test)])
        for fam, axes in self.tune.grid.items():
            _need(fam in self.families, f"{w}.tune.grid.{fam}", f"a family from {sorted(self.families)}", fam)
            _need(set(axes) <= {"hidden", "lr"} and all(isinstance(v, list) and v for v in axes.values()),
                  f"{w}.tune.grid.{fam}", "non-empty lists under the keys hidden and lr", axes)
            _need(all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0
                      for x in axes.get("lr", [])), f"{w}.tune.grid.{fam}.lr", "numbers > 0", axes.get("lr"))
        p = self.px4
        _need(math.isfinite(p.rate_hz) and p.rate_hz > 0, f"{w}.px4.rate_hz", "a number > 0", p.rate_hz)
        _need(math.isfinite(p.window_s) and p.window_s > 0, f"{w}.px4.window_s", "a number > 0 s", p.window_s)
        _need(all(f >= 0 for f in p.fractions) and p.fractions[0] > 0 and p.fractions[2] > 0
              and abs(sum(p.fractions) - 1) < 1e-9, f"{w}.px4.fractions",
              "train, val, test fractions >= 0 summing to 1 (train and test > 0)", list(p.fractions))
        _need(p.sha256 is None or (len(p.sha256) == 64 and all(c in "0123456789abcdef" for c in p.sha256)),
              f"{w}.px4.sha256", "null or 64 lower-case hex digits", p.sha256)
        for profile, s in self.sizes.items():
            where = f"{w}.sizes.{profile}"
            _need(bool(s.sources) and set(s.sources) <= set(SOURCES) and len(set(s.sources)) == len(s.sources),
                  f"{where}.sources", f"distinct names from {list(SOURCES)}", list(s.sources))
            _need(s.epochs >= 1, f"{where}.epochs", "an int >= 1", s.epochs)
            _need(bool(s.seeds) and all(0 <= k < 2**32 for k in s.seeds) and len(set(s.seeds)) == len(s.seeds),
                  f"{where}.seeds", "distinct ints in [0, 2**32)", list(s.seeds))
            missing = [src for src in s.sources if src not in self.networks]
            _need(not missing, f"{where}.sources", "sources with a networks entry", missing)


def load_flight_params(path: str | Path) -> tuple[FlightParams, FlightSizes]:
    """The ``flight`` section of the case params file at ``path`` and the sizes of its profile."""
    profile, body = read_case_file(path, SECTION)
    params = from_mapping(FlightParams, body, f"{path}: {SECTION}")
    return params, sizes_for(params.sizes, profile, f"{path}: {SECTION}")

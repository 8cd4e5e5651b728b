"""The ``benchmarks`` section of the benchmarks case's params file (cases/benchmarks/params.yaml).

Contract: :func:`load_case_params` reads that file (top-level keys ``profile`` and ``benchmarks``
only; the CE 150 case's params.yaml and its sections are another file) into
:class:`BenchmarksParams` and the sizes of its profile. :class:`BenchmarksParams` holds the case's
keys (an unknown key is a :class:`~pipeline.errors.ConfigError` naming it); ``setup`` the per-benchmark model and training
settings (:class:`BenchmarkSetup`), ``sizes`` what each profile runs (:class:`BenchmarksSizes`:
which benchmarks and families, how many training iterations). Every value is checked on
construction, the message naming the key's path, the expected and the actual value. The settings
were chosen on the validation records (carved from the training data), never on a test set
(docs/benchmarks.md, How the settings were chosen).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from pipeline.config import PROFILES, from_mapping, sizes_for
from pipeline.errors import ConfigError
from pipeline.sysid.catalog import BENCHMARKS
from pipeline.sysid.models import FAMILIES, pnarx_monomials

__all__ = ["BenchmarkSetup", "BenchmarksSizes", "BenchmarksParams", "load_case_params", "SECTION"]

#: The section of the case's params file.
SECTION = "benchmarks"


def _need(ok: bool, key: str, expected: str, got: object) -> None:
    if not ok:
        raise ConfigError(f"{key}: expected {expected}, got {got!r}")


@dataclass(frozen=True)
class BenchmarkSetup:
    """How one benchmark's models are built and trained."""

    n_past: int = 20                  # past samples of u and y for the initial state (<= the test's window)
    nx: int = 4                       # state dimension (nnss, gru)
    hidden: tuple[int, ...] = (64, 64)
    horizon: int = 50                 # T of the simulation loss
    batch_size: int = 256
    lr: float = 1e-3
    val_fraction: float = 0.1         # the end of the training record held out for validation
    increments: bool = False          # nnss: the network predicts x(j+1) - x(j)
    pnarx_lags: tuple[int, ...] = (2, 2)   # pnarx: past outputs na and past inputs nb (each <= n_past)
    pnarx_degree: int = 3             # pnarx: the monomials' highest degree
    pnarx_lr: float = 1e-3            # pnarx: Adam's lr after the least-squares start (its own scale)
    pnarx_terms: int | None = None    # pnarx: keep this many monomials, chosen by FROLS; None: every one
    pnarx_nonlinear: tuple[int, ...] | None = None   # pnarx: [qy, qu], the lags in monomials of degree >= 2; None: all
    pnarx_refine: int = 0             # pnarx: Levenberg-Marquardt iterations on the simulation error after least squares

    def lr_for(self, family: str) -> float:
        """Adam's learning rate for ``family``'s training: ``pnarx_lr`` for pnarx, else ``lr``."""
        return self.pnarx_lr if family == "pnarx" else self.lr

    def refine_for(self, family: str) -> int:
        """The output-error refinement's iterations for ``family``: ``pnarx_refine`` for pnarx, else 0."""
        return self.pnarx_refine if family == "pnarx" else 0

    def check(self, where: str) -> None:
        for name, low in (("n_past", 1), ("nx", 1), ("horizon", 1), ("batch_size", 1)):
            v = getattr(self, name)
            _need(not isinstance(v, bool) and isinstance(v, int) and v >= low, f"{where}.{name}", f"an int >= {low}", v)
        _need(1 <= len(self.hidden) <= 3 and all(isinstance(n, int) and n >= 1 for n in self.hidden),
              f"{where}.hidden", "1 to 3 layer widths >= 1", list(self.hidden))
        _need(math.isfinite(self.lr) and self.lr > 0, f"{where}.lr", "a finite number > 0", self.lr)
        _need(0 < self.val_fraction < 1, f"{where}.val_fraction", "a number in (0, 1)", self.val_fraction)
        _need(len(self.pnarx_lags) == 2 and all(not isinstance(n, bool) and isinstance(n, int) and 1 <= n <= self.n_past
                                                 for n in self.pnarx_lags),
              f"{where}.pnarx_lags", f"[na, nb], each an int in [1, n_past = {self.n_past}]", list(self.pnarx_lags))
        _need(not isinstance(self.pnarx_degree, bool) and isinstance(self.pnarx_degree, int) and 1 <= self.pnarx_degree <= 4,
              f"{where}.pnarx_degree", "an int in [1, 4]", self.pnarx_degree)
        _need(math.isfinite(self.pnarx_lr) and self.pnarx_lr > 0, f"{where}.pnarx_lr", "a finite number > 0", self.pnarx_lr)
        nl = self.pnarx_nonlinear
        _need(nl is None or (len(nl) == 2 and all(not isinstance(n, bool) and isinstance(n, int) for n in nl)
                             and 0 <= nl[0] <= self.pnarx_lags[0] and 0 <= nl[1] <= self.pnarx_lags[1]),
              f"{where}.pnarx_nonlinear", f"null or [qy, qu], ints in [0, na = {self.pnarx_lags[0]}] and "
              f"[0, nb = {self.pnarx_lags[1]}]", None if nl is None else list(nl))
        _need(not isinstance(self.pnarx_refine, bool) and isinstance(self.pnarx_refine, int) and self.pnarx_refine >= 0,
              f"{where}.pnarx_refine", "an int >= 0", self.pnarx_refine)
        n_monomials = len(pnarx_monomials(*self.pnarx_lags, self.pnarx_degree, nl))
        _need(self.pnarx_terms is None or (not isinstance(self.pnarx_terms, bool) and isinstance(self.pnarx_terms, int)
                                           and 1 <= self.pnarx_terms <= n_monomials),
              f"{where}.pnarx_terms", f"null or an int in [1, {n_monomials}] (the monomials of pnarx_lags, "
              f"pnarx_degree and pnarx_nonlinear)", self.pnarx_terms)


@dataclass(frozen=True)
class BenchmarksSizes:
    """What a profile runs."""

    benchmarks: tuple[str, ...]
    families: tuple[str, ...]
    iterations: int

    def check(self, where: str) -> None:
        for name, known in (("benchmarks", BENCHMARKS), ("families", FAMILIES)):
            v = getattr(self, name)
            _need(len(v) >= 1 and all(x in known for x in v) and len(set(v)) == len(v), f"{where}.{name}",
                  f"distinct names from {sorted(known)}", list(v))
        _need(self.iterations >= 1, f"{where}.iterations", "an int >= 1", self.iterations)


def _setups() -> dict[str, BenchmarkSetup]:
    return {
        "cascaded_tanks": BenchmarkSetup(n_past=10, nx=3, hidden=(32,), horizon=150, batch_size=64, val_fraction=0.2,
                                         increments=True, pnarx_lags=(2, 2), pnarx_degree=2),
        "silverbox": BenchmarkSetup(n_past=20, nx=4, horizon=50, batch_size=256, val_fraction=0.1, pnarx_lags=(20, 20),
                                    pnarx_degree=3, pnarx_nonlinear=(4, 0), pnarx_refine=40),
        "emps": BenchmarkSetup(n_past=20, nx=4, horizon=300, batch_size=64, val_fraction=0.2, increments=True,
                               pnarx_lags=(2, 3), pnarx_degree=3, pnarx_lr=1e-7, pnarx_terms=8),
    }


@dataclass(frozen=True)
class BenchmarksParams:
    """The ``benchmarks`` section."""

    data: str | None = None           # the data folder; null: $RIGTWIN_DATA/sysid
    seeds: tuple[int, ...] = (0, 1, 2)
    threads: int = 1
    val_every: int = 100
    setup: dict[str, BenchmarkSetup] = field(default_factory=_setups)
    sizes: dict[str, BenchmarksSizes] = field(default_factory=lambda: {
        "quick": BenchmarksSizes(("cascaded_tanks",), ("nnss",), 300),
        "standard": BenchmarksSizes(("cascaded_tanks", "silverbox", "emps"), ("nnss", "narx", "gru", "pnarx"), 1000),
        "paper": BenchmarksSizes(("cascaded_tanks", "silverbox", "emps"), ("nnss", "narx", "gru", "pnarx"), 10000)})

    def __post_init__(self) -> None:
        _need(len(self.seeds) >= 1 and all(0 <= s <= 2**32 - 1 for s in self.seeds) and len(set(self.seeds)) == len(
            self.seeds), "benchmarks.seeds", "distinct ints in [0, 2**32 - 1]", list(self.seeds))
        _need(self.threads >= 1, "benchmarks.threads", "an int >= 1", self.threads)
        _need(self.val_every >= 1, "benchmarks.val_every", "an int >= 1", self.val_every)
        unknown = sorted(set(self.setup) - set(BENCHMARKS))
        _need(not unknown, "benchmarks.setup", f"keys from {sorted(BENCHMARKS)}", unknown[:1])
        for name, s in self.setup.items():
            s.check(f"benchmarks.setup.{name}")
        for profile, sizes in self.sizes.items():
            sizes.check(f"benchmarks.sizes.{profile}")
            missing = [b for b in sizes.benchmarks if b not in self.setup]
            _need(not missing, f"benchmarks.sizes.{profile}.benchmarks", "benchmarks with a setup entry", missing)


def load_case_params(path: str | Path) -> tuple[BenchmarksParams, BenchmarksSizes]:
    """The ``benchmarks`` section of the case's params file at ``path`` and the sizes of its ``profile``."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping with keys profile and {SECTION}, got {type(data).__name__}")
    unknown = sorted(set(data) - {"profile", SECTION})
    if unknown:
        raise ConfigError(f"{path}: {unknown[0]}: unknown key; expected profile and {SECTION}")
    profile = data.get("profile", "standard")
    if profile not in PROFILES:
        raise ConfigError(f"{path}: profile: expected one of {list(PROFILES)}, got {profile!r}")
    section = data.get(SECTION) or {}
    if not isinstance(section, dict):
        raise ConfigError(f"{path}: {SECTION}: expected a mapping, got {section!r}")
    params = from_mapping(BenchmarksParams, section, f"{path}: {SECTION}")
    return params, sizes_for(params.sizes, profile, f"{path}: {SECTION}")

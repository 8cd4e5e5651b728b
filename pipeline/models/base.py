"""The one protocol of rigtwin's dynamical models, and the helpers every family shares.

A model is a discrete-time state-space map ``x(k+1) = f(x(k), u(k))`` at a fixed sampling
period ``ts`` [s]. It takes and returns **physical units** (the units of the plant's signals,
e.g. rad, rad/s, MU); any normalisation is inside the model and stored in its config.

Contract (every family in :mod:`pipeline.models` implements it):

- ``step(x (B, nx), u (B, nu)) -> (B, nx)``: the one-step map;
- ``simulate(x0 (B, nx), u_seq (B, H, nu)) -> (B, H, nx)``: the n-step recurrent predictor,
  row ``k`` is ``x(k+1)`` (the model fed its own predictions);
- ``observe(x (..., nx)) -> (..., ny)``: the outputs ``output_names`` picked from the state;
- ``jacobians(x, u) -> (A (B, nx, nx), Bm (B, nx, nu))``: ``df/dx``, ``df/du`` by autograd;
- ``config() -> dict`` (JSON-able) and ``from_config(cfg)``; weights are the ``state_dict``;
- ``parameter_counts() -> dict``: ``trainable``, ``connection_weights`` (matrix entries),
  ``biases`` and family-specific entries.

Errors: :class:`ModelError` (a :class:`~pipeline.errors.RigtwinError` and a ``ValueError``)
for bad configs, names and tensor shapes.
"""

from __future__ import annotations

import inspect
import math
from typing import ClassVar, Sequence

import torch
from torch import Tensor, nn

from pipeline.errors import RigtwinError

__all__ = ["ModelError", "DynamicalModel", "Normaliser", "ACTIVATIONS", "mlp"]

_CONFIG_KEYS = ("family", "ts", "structure", "names", "normalisation", "input_delay")
_NAME_KEYS = ("states", "inputs", "outputs")


class ModelError(RigtwinError, ValueError):
    """A model config, file or argument is invalid (unknown family or key, wrong shape)."""


ACTIVATIONS: dict[str, type[nn.Module]] = {"sigmoid": nn.Sigmoid, "tanh": nn.Tanh}


def mlp(n_in: int, hidden: Sequence[int], n_out: int, activation: str, who: str) -> nn.Sequential:
    """``Linear -> act`` per hidden layer, then a linear output layer."""
    if activation not in ACTIVATIONS:
        raise ModelError(f"{who}: activation: expected one of {sorted(ACTIVATIONS)}, got {activation!r}")
    layers: list[nn.Module] = []
    for n in hidden:
        layers += [nn.Linear(n_in, n), ACTIVATIONS[activation]()]
        n_in = n
    layers.append(nn.Linear(n_in, n_out))
    return nn.Sequential(*layers)


def check_int(who: str, name: str, value: object, low: int, high: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low or (high is not None and value > high):
        rng = f"[{low}, {high}]" if high is not None else f">= {low}"
        raise ModelError(f"{who}: {name}: expected an integer in {rng}, got {value!r}")
    return value


def check_bool(who: str, name: str, value: object) -> bool:
    if not isinstance(value, bool):
        raise ModelError(f"{who}: {name}: expected true or false, got {value!r}")
    return value


def check_hidden(who: str, hidden: object, max_layers: int = 3) -> tuple[int, ...]:
    if isinstance(hidden, int) and not isinstance(hidden, bool):
        hidden = [hidden]
    if not isinstance(hidden, (list, tuple)) or not 1 <= len(hidden) <= max_layers:
        raise ModelError(f"{who}: hidden: expected 1 to {max_layers} layer sizes, got {hidden!r}")
    return tuple(check_int(who, "hidden", n, 1) for n in hidden)


class Normaliser(nn.Module):
    """Affine normalisation ``(v - mean) / std`` of named channels; the values live in the
    model's config (``normalisation``), not in its weights (non-persistent buffers)."""

    def __init__(self, n: int, mean: Sequence[float] | None = None, std: Sequence[float] | None = None,
                 who: str = "Normaliser") -> None:
        super().__init__()
        mean = [0.0] * n if mean is None else list(mean)
        std = [1.0] * n if std is None else list(std)
        if len(mean) != n or len(std) != n:
            raise ModelError(f"{who}: expected mean and std of length {n}, got {len(mean)} and {len(std)}")
        if not all(math.isfinite(s) and s > 0 for s in std) or not all(math.isfinite(m) for m in mean):
            raise ModelError(f"{who}: expected finite means and stds > 0, got mean={mean}, std={std}")
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32), persistent=False)
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32), persistent=False)

    def forward(self, v: Tensor) -> Tensor:  # physical -> normalised
        return (v - self.mean) / self.std

    def inverse(self, z: Tensor) -> Tensor:  # normalised -> physical
        return z * self.std + self.mean

    def to_config(self) -> dict:
        return {"mean": [float(v) for v in self.mean], "std": [float(v) for v in self.std]}


class DynamicalModel(nn.Module):
    """Base class of every model family (see the module docstring for the contract).

    Subclasses set ``family``, ``state_names``, ``input_names``, ``output_names``, ``ts`` and
    ``_norm_keys`` (name -> channel count of each :class:`Normaliser`), implement ``step`` and
    ``structure()`` (the constructor's keyword arguments, JSON-able) and ``observe``.
    """

    family: ClassVar[str] = ""
    #: samples from a logged input to the input this model takes (``u`` of :meth:`step` is the logged
    #: input of ``k - input_delay``): set by the training recipe (``train.input_delay``), saved in
    #: config.json (only when not 0), read by every consumer that feeds the model logged inputs
    input_delay: int = 0
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    ts: float

    # -- set-up helpers ----------------------------------------------------------------------

    def _init_common(self, ts: float, names: dict | None, default_names: dict,
                     derived: Sequence[str] = ()) -> dict:
        """Check ``ts`` and ``names`` (keys ``states``, ``inputs``, ``outputs``). Names in
        ``derived`` are computed by the family: a given value must then match."""
        who = type(self).__name__
        if isinstance(ts, bool) or not isinstance(ts, (int, float)) or not (math.isfinite(ts) and ts > 0):
            raise ModelError(f"{who}: ts: expected a finite number > 0 s, got {ts!r}")
        self.ts = float(ts)
        names = dict(names or {})
        unknown = sorted(set(names) - set(_NAME_KEYS))
        if unknown:
            raise ModelError(f"{who}: names: unknown key {unknown[0]!r}; expected keys {list(_NAME_KEYS)}")
        out = {}
        for key in _NAME_KEYS:
            if key in derived:
                continue
            val = names.get(key, default_names.get(key))
            if not isinstance(val, (list, tuple)) or not val or not all(isinstance(s, str) for s in val):
                raise ModelError(f"{who}: names.{key}: expected a non-empty list of strings, got {val!r}")
            out[key] = tuple(val)
        self._given_names = {k: tuple(v) for k, v in names.items() if k in derived}
        return out

    def _check_derived_names(self) -> None:
        for key, given in self._given_names.items():
            actual = {"states": self.state_names, "inputs": self.input_names, "outputs": self.output_names}[key]
            if tuple(given) != tuple(actual):
                raise ModelError(f"{type(self).__name__}: names.{key}: expected {list(actual)} "
                                 f"(derived from the structure), got {list(given)}")

    def _normalisers(self, normalisation: dict | None, sizes: dict[str, int]) -> None:
        who = type(self).__name__
        normalisation = dict(normalisation or {})
        unknown = sorted(set(normalisation) - set(sizes))
        if unknown:
            raise ModelError(f"{who}: normalisation: unknown key {unknown[0]!r}; expected keys {sorted(sizes)}")
        for key, n in sizes.items():
            entry = normalisation.get(key, {})
            if not isinstance(entry, dict) or set(entry) - {"mean", "std"}:
                raise ModelError(f"{who}: normalisation.{key}: expected {{'mean': [...], 'std': [...]}}, got {entry!r}")
            setattr(self, f"norm_{key}", Normaliser(n, entry.get("mean"), entry.get("std"), f"{who}: normalisation.{key}"))
        self._norm_keys = tuple(sizes)

    def set_normalisation(self, key: str, mean: Sequence[float], std: Sequence[float]) -> None:
        """Replace one normaliser (e.g. from training-set statistics) in place."""
        if key not in self._norm_keys:
            raise ModelError(f"{type(self).__name__}: normalisation: unknown key {key!r}; expected one of {list(self._norm_keys)}")
        old: Normaliser = getattr(self, f"norm_{key}")
        new = Normaliser(old.mean.numel(), mean, std, f"{type(self).__name__}: normalisation.{key}")
        setattr(self, f"norm_{key}", new.to(device=old.mean.device, dtype=old.mean.dtype))

    # -- shapes ------------------------------------------------------------------------------

    @property
    def nx(self) -> int:
        return len(self.state_names)

    @property
    def nu(self) -> int:
        return len(self.input_names)

    def _check_xu(self, x: Tensor, u: Tensor, who: str) -> None:
        if torch.jit.is_tracing():  # shapes are symbolic while exporting
            return
        if x.ndim != 2 or x.shape[1] != self.nx:
            raise ModelError(f"{type(self).__name__}.{who}: x: expected shape (B, {self.nx}), got {tuple(x.shape)}")
        if u.ndim != 2 or u.shape != (x.shape[0], self.nu):
            raise ModelError(f"{type(self).__name__}.{who}: u: expected shape ({x.shape[0]}, {self.nu}), got {tuple(u.shape)}")

    # -- the protocol ------------------------------------------------------------------------

    def step(self, x: Tensor, u: Tensor) -> Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def forward(self, x: Tensor, u: Tensor) -> Tensor:
        return self.step(x, u)

    def observe(self, x: Tensor) -> Tensor:
        """Outputs (..., ny) from states (..., nx): the channels named ``output_names``."""
        idx = [self.state_names.index(n) for n in self.output_names]
        return x[..., idx]

    def simulate(self, x0: Tensor, u_seq: Tensor) -> Tensor:
        """n-step recurrent predictor: ``x(k+1..k+H)`` (B, H, nx) from ``x0`` (B, nx)."""
        if u_seq.ndim != 3 or u_seq.shape[0] != x0.shape[0] or u_seq.shape[2] != self.nu:
            raise ModelError(f"{type(self).__name__}.simulate: u_seq: expected shape "
                             f"({x0.shape[0]}, H, {self.nu}), got {tuple(u_seq.shape)}")
        x, out = x0, []
        for k in range(u_seq.shape[1]):
            x = self.step(x, u_seq[:, k])  # (B, nx)
            out.append(x)
        if not out:
            return x0.new_zeros(x0.shape[0], 0, self.nx)
        return torch.stack(out, dim=1)  # (B, H, nx)

    def jacobians(self, x: Tensor, u: Tensor) -> tuple[Tensor, Tensor]:
        """``A = df/dx`` (B, nx, nx) and ``Bm = df/du`` (B, nx, nu) of :meth:`step`, by reverse-
        mode autograd of the batch sum (batch rows are independent, so the sum's gradient with
        respect to row b is row b's Jacobian)."""
        self._check_xu(x, u, "jacobians")
        x = x.detach()
        u = u.detach()
        A, Bm = torch.func.jacrev(lambda xx, uu: self.step(xx, uu).sum(0), argnums=(0, 1))(x, u)
        # A: (nx, B, nx), Bm: (nx, B, nu)
        return A.permute(1, 0, 2), Bm.permute(1, 0, 2)

    # -- config ------------------------------------------------------------------------------

    def structure(self) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError

    def config(self) -> dict:
        return {
            "family": self.family,
            "ts": self.ts,
            "structure": self.structure(),
            "names": {"states": list(self.state_names), "inputs": list(self.input_names),
                      "outputs": list(self.output_names)},
            "normalisation": {k: getattr(self, f"norm_{k}").to_config() for k in self._norm_keys},
        } | ({"input_delay": self.input_delay} if self.input_delay else {})

    @classmethod
    def from_config(cls, cfg: dict) -> "DynamicalModel":
        who = cls.__name__
        if not isinstance(cfg, dict):
            raise ModelError(f"{who}.from_config: expected a dict, got {type(cfg).__name__}")
        unknown = sorted(set(cfg) - set(_CONFIG_KEYS))
        if unknown:
            raise ModelError(f"{who}.from_config: unknown key {unknown[0]!r}; expected keys {list(_CONFIG_KEYS)}")
        if cfg.get("family") != cls.family:
            raise ModelError(f"{who}.from_config: family: expected {cls.family!r}, got {cfg.get('family')!r}")
        if "ts" not in cfg:
            raise ModelError(f"{who}.from_config: missing key 'ts'")
        structure = cfg.get("structure", {})
        if not isinstance(structure, dict):
            raise ModelError(f"{who}.from_config: structure: expected a dict, got {structure!r}")
        allowed = [p for p in inspect.signature(cls.__init__).parameters
                   if p not in ("self", "ts", "names", "normalisation")]
        bad = sorted(set(structure) - set(allowed))
        if bad:
            raise ModelError(f"{who}.from_config: structure: unknown key {bad[0]!r}; expected keys {allowed}")
        delay = cfg.get("input_delay", 0)
        if isinstance(delay, bool) or not isinstance(delay, int) or delay < 0:
            raise ModelError(f"{who}.from_config: input_delay: expected an int >= 0 (samples), got {delay!r}")
        model = cls(ts=cfg["ts"], names=cfg.get("names"), normalisation=cfg.get("normalisation"), **structure)
        model.input_delay = delay
        return model

    def parameter_counts(self) -> dict:
        """``trainable`` (all trainable scalars), ``connection_weights`` (entries of weight
        matrices), ``biases``; families add their own entries (the rest of ``trainable``)."""
        weights = biases = 0
        for name, p in self.named_parameters():
            if not p.requires_grad:
                continue
            if name.endswith("bias"):
                biases += p.numel()
            elif name.endswith("weight") and p.ndim == 2:
                weights += p.numel()
        trainable = sum(p.numel() for p in self.parameters() if p.requires_grad)
        return {"trainable": trainable, "connection_weights": weights, "biases": biases}

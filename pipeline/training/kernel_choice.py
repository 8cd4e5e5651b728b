"""Which step ``kernel="auto"`` runs: decided by measurement, once per machine and kernel build.

Contract: :func:`auto_choice` returns a :class:`KernelChoice` — ``"native"`` (the compiled
``population_kernel.c``, :mod:`pipeline.training.native`) or ``"torch"`` (the PyTorch-operations
population) — and why. The decision times a short standard step of both (:data:`PROBE`: 16
networks 8-132-5 on 4,096 pairs, batch 256, Adam, one thread, the best of three interleaved runs)
and takes the faster; the compiled kernel's speed depends on the CPU's vector units and the
compiler's code for them, the torch path's on PyTorch's, so no rule of thumb decides it on every
machine. The result is kept beside the built library (``<library>.choice.json``, written
atomically; measured again when PyTorch's version or the probe changes) and in the process, and
logged with both figures when measured. Without a working compiler, or with
``RIGTWIN_POPULATION_KERNEL=torch``, it is ``"torch"`` with no measurement;
``RIGTWIN_POPULATION_KERNEL=native`` takes the kernel without one. float64 and CUDA never ask
(they always run torch; :func:`pipeline.training.population._resolve_kernel`).

:func:`describe` is the record of a choice that ``tuning.json`` and the tune stage's log carry:
the kernel, its target ISA and the measured ms per network-epoch, with its one-line ``summary``
(what the stage's log, the report and ``benchmarks/tuning.py`` show).
"""

from __future__ import annotations

import functools
import json
import logging
import os
import time
from dataclasses import asdict, dataclass
from typing import Any

import torch

from pipeline.atomic import write_json
from pipeline.training import native
from pipeline.training.errors import TrainingError

__all__ = ["KernelChoice", "PROBE", "auto_choice", "measure", "decide", "describe", "summary", "clear_cache"]

log = logging.getLogger(__name__)

#: The probe's sizes: the tuning benchmark's standard step at a fifth of its pairs.
PROBE = {"networks": 16, "n_in": 8, "hidden": 132, "n_out": 5, "pairs": 4096, "batch": 256, "epochs": 2,
         "repeats": 3, "threads": 1}
ENV = "RIGTWIN_POPULATION_KERNEL"


@dataclass(frozen=True)
class KernelChoice:
    """The step ``auto`` runs and why; the probe's figures in ms per network-epoch when measured."""

    name: str                      # "native" | "torch"
    reason: str                    # "measured", "cached measurement", "RIGTWIN_POPULATION_KERNEL=torch", ...
    isa: str | None = None         # PopulationKernel.isa of the build, when one was built
    march: str | None = None
    native_ms: float | None = None
    torch_ms: float | None = None

    def as_json(self) -> dict[str, Any]:
        return asdict(self)


def decide(native_ms: float, torch_ms: float) -> str:
    """The faster of the two (the kernel on a tie)."""
    return "native" if native_ms <= torch_ms else "torch"


def measure(kernel: native.PopulationKernel, probe: dict[str, int] | None = None) -> tuple[float, float]:
    """ms per network-epoch of the compiled ``kernel`` and of the torch path on the probe, one
    thread (restored afterwards), the best of ``repeats`` runs of each, interleaved."""
    from pipeline.training.population import Population, fit_population

    p = dict(PROBE if probe is None else probe)
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(p["pairs"], p["n_in"], generator=gen)
    y = torch.randn(p["pairs"], p["n_out"], generator=gen)
    hidden = [[p["hidden"]]] * p["networks"]
    old = torch.get_num_threads()
    torch.set_num_threads(p["threads"])
    best = {"native": float("inf"), "torch": float("inf")}
    try:
        pops = {name: Population(p["n_in"], hidden, p["n_out"], seeds=list(range(p["networks"])), kernel=k)
                for name, k in (("native", kernel), ("torch", "torch"))}
        for pop in pops.values():  # warm-up: workspaces, buffers, first-touch pages
            fit_population(pop, x[:2 * p["batch"]], y[:2 * p["batch"]], epochs=1, batch_size=p["batch"])
        for r in range(p["repeats"]):
            for name, pop in pops.items():
                t0 = time.perf_counter()
                fit_population(pop, x, y, epochs=p["epochs"], batch_size=p["batch"], seed=r)
                best[name] = min(best[name], (time.perf_counter() - t0) / (p["epochs"] * p["networks"]))
    finally:
        torch.set_num_threads(old)
    return best["native"] * 1e3, best["torch"] * 1e3


def _read(path) -> dict | None:
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    ok = (isinstance(rec, dict) and rec.get("torch") == torch.__version__ and rec.get("probe") == PROBE
          and rec.get("name") in ("native", "torch") and all(isinstance(rec.get(k), float)
                                                             for k in ("native_ms", "torch_ms")))
    return rec if ok else None


def _write(path, rec: dict) -> None:
    try:
        write_json(path, rec)
    except OSError as e:  # a read-only cache still decides, it only cannot remember
        log.warning("population kernel: could not keep the measured choice in %s (%s)", path, e)


@functools.lru_cache(maxsize=None)
def _choice(env: str, march: str, cc: str, cache: str) -> KernelChoice:
    del cc, cache  # part of the key only: another compiler or cache folder decides afresh
    if env == "torch":
        return KernelChoice("torch", f"{ENV}=torch")
    try:
        kernel = native.population_kernel()
    except TrainingError as e:
        return KernelChoice("torch", f"no compiled kernel: {str(e).splitlines()[0]}")
    base = {"isa": kernel.isa, "march": march}
    if env == "native":
        return KernelChoice("native", f"{ENV}=native", **base)
    path = kernel.path.with_suffix(".choice.json")
    rec = _read(path)
    if rec is not None:
        return KernelChoice(rec["name"], "cached measurement", native_ms=rec["native_ms"], torch_ms=rec["torch_ms"],
                            **base)
    native_ms, torch_ms = measure(kernel)
    name = decide(native_ms, torch_ms)
    log.info("population kernel: auto chose %s (measured ms per network-epoch, %d x %d-%d-%d, 1 thread: "
             "native [%s] %.2f, torch %.2f)", name, PROBE["networks"], PROBE["n_in"], PROBE["hidden"],
             PROBE["n_out"], kernel.isa, native_ms, torch_ms)
    _write(path, {"name": name, "native_ms": native_ms, "torch_ms": torch_ms, "isa": kernel.isa, "march": march,
                  "torch": torch.__version__, "probe": PROBE})
    return KernelChoice(name, "measured", native_ms=native_ms, torch_ms=torch_ms, **base)


def auto_choice() -> KernelChoice:
    """What ``kernel="auto"`` runs for float32 on the CPU (module docstring)."""
    env = os.environ.get(ENV, "auto")
    return _choice(env if env in ("torch", "native") else "auto", native.default_march(), os.environ.get("CC", "gcc"),
                   str(native.cache_dir()))


def summary(info: dict[str, Any]) -> str:
    """One line of a :func:`describe` record: ``native (AVX2, 8 floats per vector, gradient block
    4x2; auto, measured: native 6.10 vs torch 16.90 ms per network-epoch)``."""
    parts = [info["isa"]] if info["isa"] else []
    if info["native_ms"] is not None:
        parts.append(f"auto, {info['reason']}: native {info['native_ms']:.2f} vs torch {info['torch_ms']:.2f} ms per "
                     f"network-epoch")
    else:
        parts.append(info["reason"])
    return f"{info['name']} ({'; '.join(parts)})"


def describe(name: str, requested: str) -> dict[str, Any]:
    """The record of a resolved kernel ``name`` (``requested``: the ``tune.kernel`` setting):
    ``{"name", "requested", "reason", "isa", "march", "native_ms", "torch_ms", "summary"}``."""
    choice = auto_choice() if requested == "auto" else None
    if choice is not None and choice.name == name:
        out = {"requested": requested} | choice.as_json()
    else:
        why = f"tune.kernel: {requested}" if requested != "auto" else "float64 or not the CPU: the torch path"
        out = {"name": name, "requested": requested, "reason": why, "isa": None, "march": None, "native_ms": None,
               "torch_ms": None}
        if name == "native":
            k = native.population_kernel()
            out |= {"isa": k.isa, "march": k.march}
    return out | {"summary": summary(out)}


def clear_cache() -> None:
    """Forget the decisions and kernels of this process (tests)."""
    _choice.cache_clear()
    native.clear_cache()

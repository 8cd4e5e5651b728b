"""The compiled population kernel: ``population_kernel.c`` built with the C compiler, called via ctypes.

Contract: :func:`population_kernel` returns the loaded :class:`PopulationKernel`, building the
shared library on first use into the cache folder (``$RIGTWIN_CACHE_DIR``, else
``$XDG_CACHE_HOME/rigtwin``, else ``~/.cache/rigtwin``) under a name that hashes the source, the
flags, the compiler's version and the machine, so a changed source or another machine gets its own
build (written to a temporary file and renamed: concurrent builds by several Dask workers are
safe). ``-march=native``: the build is for the machine it runs on. When no compiler works it
raises :class:`~pipeline.training.errors.TrainingError` with the compiler's message;
:func:`native_available` says whether it can be had without raising. ``$CC`` names the compiler
(default ``gcc``); ``RIGTWIN_POPULATION_KERNEL=torch`` turns the kernel off for ``kernel="auto"``.

:meth:`PopulationKernel.train_step` is one Adam step of every network of a population, with the
layout and results of :meth:`~pipeline.training.population.Population.train_step` (the C file's
header comment); float32 on the CPU only.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import logging
import os
import platform
import subprocess
import tempfile
from pathlib import Path

import torch

from pipeline.training.errors import TrainingError

__all__ = ["PopulationKernel", "population_kernel", "native_available", "cache_dir", "ACT_CODES"]

log = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("population_kernel.c")
FLAGS = ("-O3", "-march=native", "-fno-math-errno", "-fPIC", "-shared", "-std=gnu11")
#: Activation name -> the kernel's code.
ACT_CODES = {"sigmoid": 1, "tanh": 2}


def cache_dir() -> Path:
    """Where built kernels are kept."""
    if os.environ.get("RIGTWIN_CACHE_DIR"):
        return Path(os.environ["RIGTWIN_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rigtwin"


def _compiler_identity(cc: str) -> str:
    """The compiler's version and the macros ``-march=native`` defines (the target's features)."""
    try:
        version = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30, check=True).stdout
        target = subprocess.run([cc, "-march=native", "-dM", "-E", "-x", "c", os.devnull], capture_output=True,
                                text=True, timeout=30, check=True).stdout
    except (OSError, subprocess.SubprocessError) as e:
        raise TrainingError(f"population kernel: the C compiler {cc!r} is not usable ({e}); set $CC or use "
                            f"kernel='torch'") from e
    return version + "\n".join(sorted(target.splitlines()))


def _build(cc: str, target: Path, flags: tuple[str, ...]) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=target.stem + ".", suffix=".so.tmp", dir=target.parent)
    os.close(fd)
    try:
        res = subprocess.run([cc, *flags, "-o", tmp, str(SOURCE), "-lm"], capture_output=True, text=True, check=False,
                             timeout=300)
        if res.returncode != 0:
            raise TrainingError(f"population kernel: {cc} failed building {SOURCE.name} (exit {res.returncode}):\n"
                                f"{res.stderr.strip()[-2000:]}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


@functools.lru_cache(maxsize=1)
def population_kernel() -> PopulationKernel:
    """The kernel, built on first use (module docstring). Raises TrainingError when it cannot be built."""
    cc = os.environ.get("CC", "gcc")
    identity = _compiler_identity(cc)
    errors = []
    for extra in (("-fopenmp",), ()):  # without OpenMP the kernel runs one thread
        flags = FLAGS + extra
        key = hashlib.sha256("\0".join([SOURCE.read_text(), " ".join(flags), identity, platform.machine()]).encode())
        target = cache_dir() / f"population_kernel-{key.hexdigest()[:16]}.so"
        try:
            if not target.exists():
                log.info("building the population kernel: %s %s -> %s", cc, " ".join(flags), target)
                _build(cc, target, flags)
            return PopulationKernel(ctypes.CDLL(str(target)), threads="-fopenmp" in extra, path=target)
        except (TrainingError, OSError) as e:
            errors.append(str(e))
    raise TrainingError(errors[-1] if len(errors) == 1 else "\n".join(errors))


def native_available() -> bool:
    """Whether :func:`population_kernel` can be had (builds it if needed); never raises."""
    try:
        population_kernel()
    except TrainingError:
        return False
    return True


_P = ctypes.c_void_p


class PopulationKernel:
    """ctypes bindings of ``population_kernel.c`` (``pop_train_step``, ``pop_workspace_floats``)."""

    def __init__(self, lib: ctypes.CDLL, *, threads: bool, path: Path) -> None:
        self.lib, self.threads, self.path = lib, threads, path
        lib.pop_workspace_floats.restype = ctypes.c_size_t
        lib.pop_workspace_floats.argtypes = [ctypes.c_int, _P, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int]
        lib.pop_train_step.restype = ctypes.c_int
        f = ctypes.c_float
        lib.pop_train_step.argtypes = [ctypes.c_int, ctypes.c_int, _P, _P, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                                       _P, _P, _P, _P, _P, _P, _P, ctypes.c_long, ctypes.c_int,
                                       f, f, f, f, f, _P, _P, ctypes.c_int]

    def workspace(self, pad: torch.Tensor, n_in1: int, n_out: int, batch: int, threads: int) -> torch.Tensor:
        """A float32 workspace for batches of up to ``batch`` samples on ``threads`` threads."""
        n = self.lib.pop_workspace_floats(int(pad.numel()), pad.data_ptr(), n_in1, n_out, batch, threads)
        if n == 0:
            raise TrainingError(f"population kernel: bad sizes (depth {pad.numel()}, n_in + 1 = {n_in1}, "
                                f"n_out {n_out}, batch {batch})")
        return torch.empty(int(n), dtype=torch.float32)

    def train_step(self, *, pad: torch.Tensor, widths: torch.Tensor, n_in1: int, n_out: int, activation: str,
                   flat: torch.Tensor, m: torch.Tensor, v: torch.Tensor, lr: torch.Tensor, x: int, y: int,
                   mask: int | None, ld: int, batch: int, betas: tuple[float, float], eps: float, step: int,
                   loss: torch.Tensor, work: torch.Tensor, threads: int) -> None:
        """One step; ``x``, ``y``, ``mask`` are addresses of the batch's first column in feature-major
        (rows x ``ld``) float32 arrays (the caller keeps them alive). ``step``: Adam's step number (>= 1)."""
        b1, b2 = betas
        rc = self.lib.pop_train_step(widths.shape[0], int(pad.numel()), pad.data_ptr(), widths.data_ptr(), n_in1,
                                     n_out, ACT_CODES[activation], flat.data_ptr(), m.data_ptr(), v.data_ptr(),
                                     lr.data_ptr(), x, y, mask, ld, batch, b1, b2, eps, 1 - b1 ** step,
                                     1 - b2 ** step, loss.data_ptr(), work.data_ptr(),
                                     threads if self.threads else 1)
        if rc != 0:
            raise TrainingError(f"population kernel: pop_train_step refused its sizes (rc {rc})")

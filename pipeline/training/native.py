"""The compiled population kernel: ``population_kernel.c`` built with the C compiler, called via ctypes.

Contract: :func:`population_kernel` returns the loaded :class:`PopulationKernel` for a target
(``march``: default ``$RIGTWIN_KERNEL_MARCH``, else ``native``, i.e. the machine it runs on; any
``-march=`` value of the compiler, e.g. ``x86-64-v2``, ``x86-64-v3``, ``x86-64-v4``, ``armv8-a``),
building the shared library on first use into the cache folder (``$RIGTWIN_CACHE_DIR``, else
``$XDG_CACHE_HOME/rigtwin``, else ``~/.cache/rigtwin``) under a name that hashes the source, the
flags, the compiler's version and the target's feature macros, so a changed source or another
machine gets its own build (written to a temporary file and renamed: concurrent builds by several
Dask workers are safe). Beside it, ``<name>.build.json`` keeps the command and the compiler's
warnings: a build is made with ``-Wall -Wextra``, its warnings are logged (every time the library
is loaded from the cache too), and ``werror=True`` turns them into a build error (the tests).
A target the CPU cannot run (its instruction-set macros are not a subset of ``-march=native``'s)
is refused with :class:`~pipeline.training.errors.TrainingError` before anything is loaded; so is a
compiler that does not work (with its message). :func:`native_available` says whether the default
target can be had without raising. ``$CC`` names the compiler (default ``gcc``).

:meth:`PopulationKernel.train_step` is one Adam step of every network of a population, with the
layout and results of :meth:`~pipeline.training.population.Population.train_step` (the C file's
header comment); float32 on the CPU only. :attr:`PopulationKernel.isa` says what the build targets
(``"AVX2, 8 floats per vector, gradient block 4x2"``). Whether ``kernel="auto"`` uses it is decided
by measurement (:mod:`pipeline.training.kernel_choice`).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import json
import logging
import os
import platform
import re
import subprocess
from pathlib import Path

import torch

from pipeline.atomic import atomic_path, default_mode, write_json
from pipeline.training.errors import TrainingError

__all__ = ["PopulationKernel", "population_kernel", "native_available", "cache_dir", "default_march",
           "target_runs_here", "clear_cache", "ACT_CODES"]

log = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("population_kernel.c")
#: Flags of every build; ``-march=<target>`` (and ``-fopenmp`` where it links) are added.
FLAGS = ("-O3", "-fno-math-errno", "-fPIC", "-shared", "-std=gnu11", "-Wall", "-Wextra")
#: Activation name -> the kernel's code.
ACT_CODES = {"sigmoid": 1, "tanh": 2}
#: The instruction-set feature macros a target defines (compared with the CPU's own, -march=native).
_ISA_MACRO = re.compile(r"^#define (__(?:SSE\w*|AVX\w*|FMA\w*|F16C|BMI2?|LZCNT|POPCNT|MOVBE|ABM|ADX|PCLMUL|AES"
                        r"|ARM_NEON\w*|ARM_FEATURE_\w+)__)\b")


def cache_dir() -> Path:
    """Where built kernels are kept."""
    if os.environ.get("RIGTWIN_CACHE_DIR"):
        return Path(os.environ["RIGTWIN_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rigtwin"


def default_march() -> str:
    """The target of the default build: ``$RIGTWIN_KERNEL_MARCH``, else ``native``."""
    return os.environ.get("RIGTWIN_KERNEL_MARCH") or "native"


def _cc() -> str:
    return os.environ.get("CC", "gcc")


def _run(cmd: list[str]) -> str:
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=30, check=True).stdout
    except subprocess.CalledProcessError as e:
        raise TrainingError(f"population kernel: {' '.join(cmd)} failed (exit {e.returncode}): "
                            f"{(e.stderr or '').strip()[-500:]}") from e
    except (OSError, subprocess.SubprocessError) as e:
        raise TrainingError(f"population kernel: the C compiler {cmd[0]!r} is not usable ({e}); set $CC or use "
                            f"kernel='torch'") from e


@functools.lru_cache(maxsize=None)
def _target_macros(cc: str, march: str) -> str:
    """The macros ``-march=<march>`` defines (the target's features), sorted."""
    return "\n".join(sorted(_run([cc, f"-march={march}", "-dM", "-E", "-x", "c", os.devnull]).splitlines()))


def _isa_features(macros: str) -> set[str]:
    return {m.group(1) for line in macros.splitlines() if (m := _ISA_MACRO.match(line))}


def _missing_features(cc: str, march: str) -> list[str]:
    """The instruction-set macros ``-march=<march>`` defines and ``-march=native`` does not, sorted."""
    if march == "native":
        return []
    return sorted(_isa_features(_target_macros(cc, march)) - _isa_features(_target_macros(cc, "native")))


def target_runs_here(march: str) -> bool:
    """Whether this CPU runs code built for ``-march=<march>``: the target's instruction-set macros
    are a subset of ``-march=native``'s (raises TrainingError when the compiler is not usable)."""
    return not _missing_features(_cc(), march)


def _build(cc: str, target: Path, flags: tuple[str, ...]) -> str:
    """Compile to ``target`` (atomically, :func:`pipeline.atomic.atomic_path`; the library keeps the
    compiler's executable mode); returns the compiler's warnings ('' when none)."""
    with atomic_path(target, mode=default_mode(directory=True)) as tmp:
        res = subprocess.run([cc, *flags, "-o", str(tmp), str(SOURCE), "-lm"], capture_output=True, text=True,
                             check=False, timeout=300)
        if res.returncode != 0:
            raise TrainingError(f"population kernel: {cc} failed building {SOURCE.name} (exit {res.returncode}):\n"
                                f"{res.stderr.strip()[-2000:]}")
        warnings = res.stderr.strip()
        write_json(target.with_suffix(".build.json"),
                   {"command": [cc, *flags, "-o", target.name, SOURCE.name, "-lm"], "warnings": warnings})
    return warnings


@functools.lru_cache(maxsize=None)
def _load(cc: str, march: str, werror: bool) -> PopulationKernel:
    """The kernel built by ``cc`` for ``march`` (one object per arguments in a process)."""
    identity = _run([cc, "--version"]) + _target_macros(cc, march)
    if missing := _missing_features(cc, march):
        raise TrainingError(f"population kernel: this CPU cannot run code built for -march={march} (it lacks "
                            f"{', '.join(m.strip('_') for m in missing[:6])}); use another RIGTWIN_KERNEL_MARCH "
                            f"or the default, native")
    errors = []
    for extra in (("-fopenmp",), ()):  # without OpenMP the kernel runs one thread
        flags = FLAGS + (f"-march={march}",) + (("-Werror",) if werror else ()) + extra
        key = hashlib.sha256("\0".join([SOURCE.read_text(), " ".join(flags), identity, platform.machine()]).encode())
        target = cache_dir() / f"population_kernel-{key.hexdigest()[:16]}.so"
        try:
            if target.exists():
                side = target.with_suffix(".build.json")
                warnings = json.loads(side.read_text()).get("warnings", "") if side.exists() else ""
            else:
                log.info("building the population kernel: %s %s -> %s", cc, " ".join(flags), target)
                warnings = _build(cc, target, flags)
            if warnings:
                log.warning("population kernel: %s warned building %s for -march=%s:\n%s", cc, SOURCE.name, march,
                            warnings[-2000:])
            return PopulationKernel(ctypes.CDLL(str(target)), threads="-fopenmp" in extra, path=target, march=march,
                                    warnings=warnings)
        except (TrainingError, OSError, json.JSONDecodeError) as e:
            errors.append(str(e))
    raise TrainingError(errors[-1] if len(errors) == 1 else "\n".join(errors))


def population_kernel(march: str | None = None, *, werror: bool = False) -> PopulationKernel:
    """The kernel for ``march`` (default :func:`default_march`), built on first use (module
    docstring); one object per compiler, target and ``werror`` in a process. Raises TrainingError
    when it cannot be built or this CPU cannot run the target."""
    return _load(_cc(), march or default_march(), werror)


def clear_cache() -> None:
    """Forget the kernels (and compiler look-ups) loaded in this process (tests; a changed $CC)."""
    _load.cache_clear()
    _target_macros.cache_clear()


def native_available() -> bool:
    """Whether :func:`population_kernel` (the default target) can be had (builds it if needed); never raises."""
    try:
        population_kernel()
    except TrainingError:
        return False
    return True


_P = ctypes.c_void_p


class PopulationKernel:
    """ctypes bindings of ``population_kernel.c`` (``pop_train_step``, ``pop_workspace_floats``,
    ``pop_kernel_info``); ``march`` the target it was built for, ``warnings`` the compiler's."""

    def __init__(self, lib: ctypes.CDLL, *, threads: bool, path: Path, march: str = "native",
                 warnings: str = "") -> None:
        self.lib, self.threads, self.path, self.march, self.warnings = lib, threads, path, march, warnings
        lib.pop_kernel_info.restype = ctypes.c_char_p
        lib.pop_kernel_info.argtypes = []
        lib.pop_kernel_vector_floats.restype = ctypes.c_int
        lib.pop_kernel_vector_floats.argtypes = []
        #: what the build targets, e.g. "AVX2, 8 floats per vector, gradient block 4x2"
        self.isa: str = lib.pop_kernel_info().decode()
        #: floats per vector (16 AVX-512, 8 AVX/AVX2, 4 SSE/NEON); samples are blocked by twice that
        self.vector_floats: int = int(lib.pop_kernel_vector_floats())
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

    def __repr__(self) -> str:
        return f"PopulationKernel(march={self.march!r}, isa={self.isa!r}, threads={self.threads}, path={str(self.path)!r})"

"""Benchmark files in, verified, through the official loader: :func:`load_benchmark` and :func:`fetch`.

Contract
--------
The data folder (``root``) is ``$RIGTWIN_DATA/sysid`` unless one is given. A file of
:data:`~pipeline.sysid.catalog.BENCHMARKS` is found there in either layout: the official loader's
cache layout (``Silverbox/SilverboxFiles/SNLS80mV.mat``, what ``nonlinear_benchmarks`` leaves after
a download into that folder) or a flat mirror (``Silverbox/SNLS80mV.mat``, the team's mirror).

:func:`load_benchmark` reads every file the benchmark needs, checks its SHA-256 against the
catalogue **before any use**, writes exactly those verified bytes into a private folder in the
loader's layout (with the archive the loader looks for, rebuilt from them, so it never downloads),
and calls the official loader ``nonlinear_benchmarks.<loader>`` (:data:`~pipeline.sysid.catalog.
LOADER_VERSION`) on it: its train/test split, sampling time and state-initialisation window are
the benchmark's. It returns a :class:`BenchmarkData` of :class:`Record` (numpy copies, ``u`` and
``y`` as (N, 1) float64, the loader's units). A missing file is a :class:`BenchmarkDataError`
(one line: which file, where it was looked for, where it comes from and how to put it there); a
file whose hash differs is one too (expected and actual hash); the loader's own messages go to
the log, never to stdout.

:func:`fetch` fills a data folder: from a local folder (``source``, either layout; every file
verified, copied atomically in the flat layout, an existing different file kept unless
``force``), or, without one, by the official loader's download into a scratch folder (it turns
TLS certificate checks off while downloading; the files are verified here before they are
copied). Machines without internet use ``source``.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import io
import logging
import os
import tempfile
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.atomic import write_bytes
from pipeline.errors import RigtwinError
from pipeline.sysid.catalog import BENCHMARKS, LOADER_VERSION, Benchmark, DataFile

__all__ = ["BenchmarkDataError", "Record", "BenchmarkData", "default_root", "find_file", "read_verified",
           "load_benchmark", "fetch", "FetchResult"]

_log = logging.getLogger(__name__)
_DOCS = "docs/benchmarks.md"


class BenchmarkDataError(RigtwinError, FileNotFoundError):
    """A benchmark file is missing, unreadable or not the expected one (its SHA-256 differs)."""


@dataclass(frozen=True, eq=False)
class Record:
    """One record of a benchmark as the official loader splits it (the loader's units)."""

    benchmark: str
    name: str                    # "train" or a BENCHMARK_TEST key
    role: str                    # "train" | "test"
    u: np.ndarray                # (N, 1) float64
    y: np.ndarray                # (N, 1) float64
    ts: float                    # s
    n_init: int                  # the state-initialisation window (0 for training records)
    loader_name: str = ""        # the loader's own name of the record


@dataclass(frozen=True)
class BenchmarkData:
    """A benchmark's official split: ``train`` records and ``tests`` (BENCHMARK_TEST key -> record)."""

    benchmark: Benchmark
    train: tuple[Record, ...]
    tests: dict[str, Record]
    sha256: dict[str, str] = field(default_factory=dict)   # loader path -> verified SHA-256


def default_root() -> Path:
    """``$RIGTWIN_DATA/sysid``; a :class:`BenchmarkDataError` when ``RIGTWIN_DATA`` is unset."""
    value = os.environ.get("RIGTWIN_DATA")
    if not value:
        raise BenchmarkDataError("RIGTWIN_DATA is not set: expected the reference-data folder whose sysid/ holds "
                                 f"the benchmark files ({_DOCS}; `rigtwin benchmarks fetch` fills it)")
    return Path(value) / "sysid"


def find_file(root: Path, f: DataFile) -> Path | None:
    """``f`` under ``root`` in the loader's layout, else in the flat one; ``None`` when in neither."""
    for rel in (f.loader_path, f.mirror_path):
        p = root / rel
        if p.is_file():
            return p
    return None


def _missing(bench: Benchmark, f: DataFile, root: Path) -> BenchmarkDataError:
    return BenchmarkDataError(
        f"{bench.name}: {Path(f.loader_path).name} not found under {root} (looked for {f.loader_path} and "
        f"{f.mirror_path}): put the benchmark's files there (official archive {bench.archive}: {bench.url}; "
        f"`rigtwin benchmarks fetch --from FOLDER` copies and checks a local copy; {_DOCS})")


def read_verified(path: Path, f: DataFile) -> bytes:
    """The bytes of ``path``, checked against ``f.sha256``; a :class:`BenchmarkDataError` otherwise."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise BenchmarkDataError(f"{path}: cannot read: {exc.strerror or exc}") from None
    digest = hashlib.sha256(data).hexdigest()
    if digest != f.sha256:
        raise BenchmarkDataError(f"{path}: sha256: expected {f.sha256} (the benchmark's {Path(f.loader_path).name}, "
                                 f"{f.size} bytes), got {digest} ({len(data)} bytes)")
    return data


def _verified(bench: Benchmark, root: Path) -> list[tuple[DataFile, bytes]]:
    """Every file of ``bench`` under ``root`` (either layout), read and checked; the first missing or
    different one is the error."""
    out = []
    for f in bench.files:
        path = find_file(root, f)
        if path is None:
            raise _missing(bench, f, root)
        out.append((f, read_verified(path, f)))
    return out


def _stage(bench: Benchmark, root: Path, work: Path) -> dict[str, str]:
    """Verified copies of ``bench``'s files in the loader's layout under ``work``, and its archive."""
    digests: dict[str, str] = {}
    blobs: list[tuple[str, bytes]] = []
    for f, data in _verified(bench, root):
        target = work / f.loader_path
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
        blobs.append((f.loader_path, data))
        digests[f.loader_path] = f.sha256
    archive = work / bench.cache_dir / bench.archive     # present: the loader reads, never downloads
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_STORED) as z:
        for rel, data in blobs:
            z.writestr(os.path.relpath(rel, bench.cache_dir), data)
    return digests


def _loader(bench: Benchmark):
    try:
        module = importlib.import_module("nonlinear_benchmarks")
    except ImportError:
        raise BenchmarkDataError(f"the official loader is not installed: expected nonlinear-benchmarks=="
                                 f"{LOADER_VERSION} (make venv installs it)") from None
    version = getattr(module, "__version__", None)
    if version is None:
        try:
            from importlib.metadata import version as _v
            version = _v("nonlinear-benchmarks")
        except Exception:  # noqa: BLE001 - metadata missing: the loader's own check below decides
            version = LOADER_VERSION
    if version != LOADER_VERSION:
        raise BenchmarkDataError(f"nonlinear-benchmarks: expected version {LOADER_VERSION} (its splits are the ones "
                                 f"rigtwin reports on), got {version}")
    return getattr(module, bench.loader)


def _record(bench: Benchmark, data: object, name: str, role: str) -> Record:
    u = np.array(getattr(data, "u"), dtype=float, copy=True).reshape(-1, 1)
    y = np.array(getattr(data, "y"), dtype=float, copy=True).reshape(-1, 1)
    ts = float(getattr(data, "sampling_time"))
    n_init = getattr(data, "state_initialization_window_length", None)
    return Record(bench.name, name, role, u, y, ts, int(n_init or 0), str(getattr(data, "name", "") or ""))


def load_benchmark(name: str, root: str | os.PathLike | None = None) -> BenchmarkData:
    """The official split of benchmark ``name`` from verified files under ``root`` (module docstring)."""
    if name not in BENCHMARKS:
        raise BenchmarkDataError(f"benchmark: expected one of {sorted(BENCHMARKS)}, got {name!r}")
    bench = BENCHMARKS[name]
    base = default_root() if root is None else Path(root)
    loader = _loader(bench)
    with tempfile.TemporaryDirectory(prefix="rigtwin-sysid-") as tmp:
        work = Path(tmp)
        digests = _stage(bench, base, work)
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            train, tests = loader(dir_placement=str(work), atleast_2d=True, always_return_tuples_of_datasets=True)
        for line in out.getvalue().splitlines():
            _log.info("nonlinear_benchmarks: %s", line)
        if not isinstance(tests, (tuple, list)):
            tests = (tests,)
        if len(tests) != len(bench.tests):
            raise BenchmarkDataError(f"{bench.name}: the loader returned {len(tests)} test sets, expected "
                                     f"{len(bench.tests)} ({', '.join(bench.tests)})")
        train_records = tuple(_record(bench, d, "train" if len(train) == 1 else f"train_{i}", "train")
                              for i, d in enumerate(train))
        test_records = {key: _record(bench, d, key, "test") for key, d in zip(bench.tests, tests)}
    return BenchmarkData(bench, train_records, test_records, digests)


@dataclass(frozen=True)
class FetchResult:
    """What :func:`fetch` did: files copied, files already present and identical."""

    copied: tuple[Path, ...]
    present: tuple[Path, ...]


def _download(bench: Benchmark, work: Path) -> Path:
    """The official loader's download of ``bench`` into ``work`` (needs the internet)."""
    loader = _loader(bench)
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            loader(dir_placement=str(work), data_file_locations=True)
    except Exception as exc:  # noqa: BLE001 - the loader raises bare Exception/ValueError on a failed download
        raise BenchmarkDataError(f"{bench.name}: download from {bench.url} failed ({exc}); on a machine without "
                                 f"internet use `rigtwin benchmarks fetch --from FOLDER` ({_DOCS})") from None
    finally:
        for line in out.getvalue().splitlines():
            _log.info("nonlinear_benchmarks: %s", line)
    return work


def fetch(names: Sequence[str] | None, dest: str | os.PathLike, source: str | os.PathLike | None = None, *,
          force: bool = False) -> FetchResult:
    """Fill ``dest`` (flat layout) with the verified files of ``names`` (all when ``None``); see the module."""
    names = list(BENCHMARKS) if not names else list(names)
    bad = [n for n in names if n not in BENCHMARKS]
    if bad:
        raise BenchmarkDataError(f"benchmark: expected one of {sorted(BENCHMARKS)}, got {bad[0]!r}")
    dest = Path(dest)
    copied: list[Path] = []
    present: list[Path] = []
    for name in names:
        bench = BENCHMARKS[name]
        with tempfile.TemporaryDirectory(prefix="rigtwin-fetch-") as tmp:
            origin = Path(source) if source is not None else _download(bench, Path(tmp))
            for f, data in _verified(bench, origin):
                target = dest / f.mirror_path
                if target.is_file():
                    if hashlib.sha256(target.read_bytes()).hexdigest() == f.sha256:
                        present.append(target)
                        continue
                    if not force:
                        raise BenchmarkDataError(f"{target}: exists and differs from the benchmark's file "
                                                 f"(sha256 expected {f.sha256}); --force replaces it")
                target.parent.mkdir(parents=True, exist_ok=True)
                write_bytes(target, data)
                copied.append(target)
                _log.info("%s: %s (%d bytes, sha256 ok)", bench.name, target, len(data))
    return FetchResult(tuple(copied), tuple(present))

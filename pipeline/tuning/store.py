"""The chunk store: one Parquet file per finished chunk, so that a killed search can resume.

A :class:`ChunkStore` is a folder (``reports/tuning/chunks/`` by default in the tune stage; the
folder is always a parameter) that holds

* ``store.json`` — ``{"format": 1, "fingerprint": "<sha256>"}``: the fingerprint of the search
  definition (space, seed, sizes, data hash; see :func:`search_fingerprint`). Opening a folder
  whose fingerprint differs raises :class:`FingerprintMismatchError`, or with ``reset=True``
  deletes the old chunk files and starts afresh — results of another search are never mixed in.
* ``chunk_00012.parquet`` — the result table of chunk 12, written to a temporary file in the same
  folder, ``fsync``-ed, then renamed over the final name (``os.replace``): a file with a final name
  is always complete. A process killed mid-write leaves only a ``.chunk_*.tmp`` file, which
  :meth:`ChunkStore.done` and :meth:`ChunkStore.load_all` ignore and the next open removes.

Everything on disk is Parquet or JSON, never a pickle. One search writes to a store at a time.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import polars as pl

from pipeline.atomic import atomic_file, write_json
from pipeline.errors import ConfigError, RigtwinError

__all__ = ["ChunkStore", "StoreError", "FingerprintMismatchError", "search_fingerprint"]

_FORMAT = 1
_META = "store.json"
_CHUNK = re.compile(r"chunk_(\d+)\.parquet")
_TMP_PREFIX = ".chunk_"


class StoreError(RigtwinError, OSError):
    """A chunk store folder cannot be used: unreadable ``store.json``, foreign files, a bad chunk."""


class FingerprintMismatchError(StoreError, ValueError):
    """The store folder belongs to a different search definition (another fingerprint)."""

    def __init__(self, directory: Path, expected: str, actual: str) -> None:
        self.directory = directory
        self.expected = expected
        self.actual = actual
        super().__init__(f"{directory}: the chunk store belongs to another search (fingerprint {actual[:16]}…, "
                         f"this search is {expected[:16]}…); delete the folder or open it with reset=True")


def search_fingerprint(definition: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of ``definition`` as canonical JSON (sorted keys, no spaces).

    ``definition`` should hold everything that changes the results: the search space, the seed,
    the sizes, a hash of the training data. Raises :class:`ConfigError` if it is not JSON-able.
    """
    try:
        text = json.dumps(definition, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"search_fingerprint: the definition is not JSON-able: {exc}") from exc
    return hashlib.sha256(text.encode()).hexdigest()


class ChunkStore:
    """The finished chunks of one search in ``directory``; see the module docstring.

    ``fingerprint`` identifies the search (:func:`search_fingerprint`). The folder is created if
    it does not exist. Raises :class:`FingerprintMismatchError` when it holds another search's
    chunks (unless ``reset``), :class:`StoreError` when it holds chunk files but no ``store.json``
    or an unreadable one.
    """

    def __init__(self, directory: Path, fingerprint: str, *, reset: bool = False) -> None:
        if not isinstance(fingerprint, str) or not fingerprint:
            raise ConfigError(f"ChunkStore: fingerprint: expected a non-empty string, got {fingerprint!r}")
        self.directory = Path(directory)
        self.fingerprint = fingerprint
        self.directory.mkdir(parents=True, exist_ok=True)
        for stray in self.directory.glob(f"{_TMP_PREFIX}*.tmp"):  # left by a killed writer
            stray.unlink(missing_ok=True)
        meta = self.directory / _META
        if not meta.exists():
            if self.done() and not reset:
                raise StoreError(f"{self.directory}: holds chunk files but no {_META}; "
                                 f"delete the folder or open it with reset=True")
            self._create()
            return
        try:
            stored = json.loads(meta.read_text())
            actual = stored["fingerprint"]
            if not isinstance(actual, str):
                raise TypeError(f"fingerprint {actual!r} is not a string")
            if stored.get("format") != _FORMAT:
                raise ValueError(f"format {stored.get('format')!r}, expected {_FORMAT}")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            if not reset:
                raise StoreError(f"{meta}: unreadable chunk store metadata ({exc}); "
                                 f"delete the folder or open it with reset=True") from exc
            actual = None
        if actual != fingerprint:
            if not reset:
                raise FingerprintMismatchError(self.directory, fingerprint, actual)
            self._create()

    def _create(self) -> None:
        self.clear()
        write_json(self.directory / _META, {"format": _FORMAT, "fingerprint": self.fingerprint})

    def clear(self) -> None:
        """Delete every chunk file (the metadata stays)."""
        for index in self.done():
            self.path(index).unlink(missing_ok=True)

    def path(self, index: int) -> Path:
        """The file of chunk ``index``: ``<directory>/chunk_00012.parquet``."""
        return self.directory / f"chunk_{index:05d}.parquet"

    def done(self) -> set[int]:
        """The indices of the chunks whose file exists (complete by construction)."""
        found = (_CHUNK.fullmatch(p.name) for p in self.directory.iterdir())
        return {int(m.group(1)) for m in found if m}

    def save(self, index: int, frame: pl.DataFrame) -> Path:
        """Write chunk ``index`` atomically (temp file, fsync, rename; an existing one is replaced)."""
        if not isinstance(index, int) or index < 0:
            raise ConfigError(f"ChunkStore.save: index: expected an int >= 0, got {index!r}")
        if not isinstance(frame, pl.DataFrame):
            raise ConfigError(f"ChunkStore.save: chunk {index}: expected a polars DataFrame, "
                              f"got {type(frame).__name__}")
        final = self.path(index)
        with atomic_file(final, "wb") as f:  # temp ".chunk_NNNNN.parquet.*.tmp", fsync, rename, fsync the folder
            frame.write_parquet(f)
        return final

    def load(self, index: int) -> pl.DataFrame:
        """The table of chunk ``index``; :class:`StoreError` if it is missing or unreadable."""
        path = self.path(index)
        try:
            return pl.read_parquet(path)
        except (OSError, pl.exceptions.PolarsError) as exc:
            raise StoreError(f"{path}: cannot read chunk {index}: {exc}") from exc

    def load_all(self) -> pl.DataFrame:
        """Every finished chunk, concatenated by chunk index, rows in their saved order.

        An empty store gives an empty DataFrame. :class:`StoreError` if the chunks' columns differ.
        """
        indices = sorted(self.done())
        frames = [self.load(i) for i in indices]
        if not frames:
            return pl.DataFrame()
        first = frames[0].schema
        for i, f in zip(indices, frames, strict=True):
            if f.schema != first:
                raise StoreError(f"{self.path(i)}: chunk {i} has columns {dict(f.schema)}, "
                                 f"chunk {indices[0]} has {dict(first)}")
        return pl.concat(frames, how="vertical")

"""The live progress of a search: networks done / total, ETA, best score so far.

:class:`SearchProgress` is the ``progress`` callback of :func:`~pipeline.tuning.executors.run_chunks`:
each call gets one finished chunk's table. On a terminal (stderr is a tty, or ``live=True``) it
draws a rich progress bar; otherwise it logs one line per chunk (``logging``, INFO, logger
``pipeline.tuning.progress``)::

    search: 48/160 networks (30%), best score 0.0123, ETA 0:01:20

The best score is the minimum of the finite values of the column ``score`` (the name is a
parameter) over all chunks seen, resumed ones included; a table without that column leaves it
unchanged. A search whose score is normalised over the whole table (the tune stage's) passes
``scorer``: a function from the table of every chunk seen so far to the scores that count; the
best is then the minimum of those, recomputed at each chunk (a provisional score: it may rise
when a new chunk widens the normalisation range). The ETA is the remaining networks over the rate since this process started — chunks
done before a resume count towards the total but not towards the rate.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any, Self

import polars as pl

from pipeline.errors import ConfigError
from pipeline.tuning.executors import Chunk
from pipeline.tuning.store import ChunkStore

__all__ = ["SearchProgress"]

_log = logging.getLogger(__name__)


class SearchProgress:
    """Progress of a search over ``total_items`` networks; see the module docstring.

    ``done_items`` and ``best`` are the state at a resume (:meth:`resuming` reads them from a
    store). ``live``: None draws the bar when ``console`` (default: rich's stderr console) is a
    terminal. Use as a context manager, or call :meth:`close`, to end the bar.
    """

    def __init__(self, total_items: int, *, done_items: int = 0, best: float | None = None, score: str = "score",
                 description: str = "search", live: bool | None = None, console: Any = None,
                 scorer: Callable[[pl.DataFrame], pl.Series] | None = None) -> None:
        if not isinstance(total_items, int) or total_items < 0:
            raise ConfigError(f"SearchProgress: total_items: expected an int >= 0, got {total_items!r}")
        if not isinstance(done_items, int) or not 0 <= done_items <= total_items:
            raise ConfigError(f"SearchProgress: done_items: expected an int in [0, {total_items}], got {done_items!r}")
        self.total_items = total_items
        self.done_items = done_items
        self.best = best
        self.score = score
        self.description = description
        self._resumed = done_items
        self._start = time.monotonic()
        self._console = console
        self._live = live
        self._bar: Any = None
        self._task: Any = None
        self._scorer = scorer
        self._frames: list[pl.DataFrame] = []

    @classmethod
    def resuming(cls, store: ChunkStore, chunks: Sequence[Chunk], **kwargs: Any) -> SearchProgress:
        """A progress for ``chunks`` that starts from the chunks already in ``store``."""
        done = store.done()
        total = sum(len(c.items) for c in chunks)
        done_items = sum(len(c.items) for c in chunks if c.index in done)
        progress = cls(total, done_items=done_items, **kwargs)
        for index in sorted(done):
            progress._track_best(store.load(index))
        return progress

    def __enter__(self) -> Self:
        self._ensure_bar()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __call__(self, frame: pl.DataFrame) -> None:
        self.update(frame)

    def update(self, frame: pl.DataFrame) -> None:
        """Count one finished chunk's rows (one per network) and refresh the display."""
        self.done_items = min(self.total_items, self.done_items + frame.height)
        self._track_best(frame)
        if self._ensure_bar():
            self._bar.update(self._task, completed=self.done_items, info=self._info())
        else:
            _log.info("%s", self.line())

    def eta_s(self) -> float | None:
        """Seconds left at the rate since this process started; None before the first chunk."""
        new = self.done_items - self._resumed
        elapsed = time.monotonic() - self._start
        if new <= 0 or elapsed <= 0:
            return None
        return (self.total_items - self.done_items) * elapsed / new

    def line(self) -> str:
        """The one-line status: ``search: 48/160 networks (30%), best score 0.0123, ETA 0:01:20``."""
        pct = 100.0 * self.done_items / self.total_items if self.total_items else 100.0
        return f"{self.description}: {self.done_items}/{self.total_items} networks ({pct:.0f}%), {self._info(', ')}"

    def close(self) -> None:
        """End the bar (it stays on screen); later updates log lines instead."""
        if self._bar is not None:
            self._bar.stop()
        self._bar = None
        self._live = False

    def _info(self, sep: str = "  ") -> str:
        best = "-" if self.best is None else f"{self.best:.6g}"
        eta = self.eta_s()
        return f"best {self.score} {best}{sep}ETA {'?' if eta is None else _hms(eta)}"

    def _track_best(self, frame: pl.DataFrame) -> None:
        if self._scorer is not None:
            self._frames.append(frame)
            values = self._scorer(pl.concat(self._frames, how="vertical_relaxed"))
            previous, self.best = self.best, None
        elif self.score not in frame.columns:
            return
        else:
            values, previous = frame[self.score], self.best
        if not values.dtype.is_numeric():
            return
        values = values.cast(pl.Float64)
        finite = values.filter(values.is_finite())
        if finite.len():
            low = float(finite.min())
            self.best = low if previous is None or self._scorer is not None else min(previous, low)

    def _ensure_bar(self) -> bool:
        if self._bar is not None:
            return True
        if self._console is None and self._live is not False:
            from rich.console import Console

            self._console = Console(stderr=True)
        if self._live is None:
            self._live = bool(self._console.is_terminal) and sys.stderr is not None
        if not self._live:
            return False
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self._bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                             TextColumn("networks"), TimeElapsedColumn(), TextColumn("{task.fields[info]}"),
                             console=self._console)
        self._task = self._bar.add_task(self.description, total=self.total_items, completed=self.done_items,
                                        info=self._info())
        self._bar.start()
        return True


def _hms(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    s = round(seconds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"

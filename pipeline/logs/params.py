"""The ``logs`` section of params.yaml: :class:`LogsParams`, how rigtwin writes MCAP logs.

Contract: the fields are the section's keys (read by :func:`pipeline.config.load_section`); values
are checked on construction (:class:`~pipeline.errors.ConfigError` naming the key, the expected
and the actual value). Used by the log writer's callers: the logger, ``generate``, ``record``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar, Literal

from pipeline.config import check_choices
from pipeline.errors import ConfigError

__all__ = ["LogsParams"]

#: The largest chunk: the writer holds (and compresses) a whole chunk in memory.
MAX_CHUNK_SIZE = 2**30


@dataclasses.dataclass(frozen=True)
class LogsParams:
    """How rigtwin writes MCAP logs (``params.yaml`` section ``logs``)."""

    SECTION: ClassVar[str] = "logs"

    compression: Literal["zstd", "lz4", "none"] = "zstd"
    chunk_size: int = 1024 * 1024
    flush_interval_s: float = 1.0
    fsync_interval_s: float | None = None

    def __post_init__(self) -> None:
        check_choices(self, "logs")
        if self.chunk_size < 1024:
            raise ConfigError(f"logs.chunk_size: expected >= 1024 bytes, got {self.chunk_size}")
        if self.chunk_size > MAX_CHUNK_SIZE:
            raise ConfigError(f"logs.chunk_size: expected <= {MAX_CHUNK_SIZE} bytes (1 GiB), got {self.chunk_size}")
        if not (math.isfinite(self.flush_interval_s) and self.flush_interval_s > 0):
            raise ConfigError(f"logs.flush_interval_s: expected a finite number > 0, got {self.flush_interval_s}")
        if self.fsync_interval_s is not None and not (math.isfinite(self.fsync_interval_s) and self.fsync_interval_s > 0):
            raise ConfigError(f"logs.fsync_interval_s: expected a finite number > 0 or null, got {self.fsync_interval_s}")

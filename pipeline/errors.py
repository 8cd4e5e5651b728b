"""The one exception hierarchy of rigtwin.

Every error that rigtwin raises on purpose derives from :class:`RigtwinError`, and most also
derive from the built-in exception that describes them best (``ValueError``,
``FileNotFoundError``, ``KeyError``), so callers can catch either. Messages say *what* is wrong,
*where* (file, field, byte offset) and, where it applies, the expected and the actual value —
the CLI prints them as one line.

The errors of the packages derive from it too and live beside their code: ``SignalError``
(signals), ``PlantError`` (plants), ``ProtocolError``, ``LinkError``, ``LoggerError`` (rig),
``ControllerError`` (experiments), ``DatasetError`` (datasets), ``EstimationError`` (estimation),
``ModelError`` (models), ``TrainingError`` (training), ``ValidationError`` (validation),
``ExecutorError``, ``StoreError`` (tuning), ``ReportInputError`` (reports). :class:`OutputError`
is an output path refused before any work (it exists, it is a folder, it is the input, it cannot
be created); :class:`OptionError` a command-line option's value out of range. :class:`ConfigError`
is for configuration only: a params file or section, a truth or design file, a key or value in
them; data, a failed computation or a bad file of results raise the package's own error.
"""

from __future__ import annotations

__all__ = [
    "RigtwinError",
    "ConfigError",
    "LogError",
    "LogNotFoundError",
    "NotMcapError",
    "LogReadError",
    "CorruptChunkError",
    "UnknownTopicError",
    "LogWriteError",
    "SchemaError",
    "OutputError",
    "OutputExistsError",
    "OptionError",
]


class RigtwinError(Exception):
    """Base of every error rigtwin raises on purpose."""


class ConfigError(RigtwinError, ValueError):
    """A parameter file or section is invalid: unknown key, wrong type, value out of range."""


class OptionError(RigtwinError, ValueError):
    """A command-line option's value is out of range (the message names the option)."""


class OutputError(RigtwinError, OSError):
    """An output path is refused before anything is read or written: it is a folder where a file
    is expected (or the reverse), it is one of the command's inputs, or it cannot be created."""


class OutputExistsError(OutputError, FileExistsError):
    """An output exists and the caller did not ask to replace it (``--force``)."""


class SchemaError(RigtwinError, ValueError):
    """A stream declaration (field names, dtypes, units) is invalid."""


class LogError(RigtwinError):
    """Base of errors about an MCAP log file; ``path`` names the file."""

    def __init__(self, path: object, message: str) -> None:
        self.path = str(path)
        self.detail = message
        super().__init__(f"{self.path}: {message}")


class LogNotFoundError(LogError, FileNotFoundError):
    """The log file does not exist."""


class NotMcapError(LogError, ValueError):
    """The file is not an MCAP file (bad or missing magic bytes)."""


class LogReadError(LogError, OSError):
    """The file exists but cannot be read (permissions, a directory, an I/O error)."""


class CorruptChunkError(LogError, ValueError):
    """A chunk failed its CRC check or could not be decompressed.

    ``offset`` is the byte offset of the chunk record in the file.
    """

    def __init__(self, path: object, offset: int, message: str) -> None:
        self.offset = offset
        super().__init__(path, f"chunk at byte offset {offset}: {message}")


class UnknownTopicError(LogError, KeyError):
    """A topic that the caller named is not in the log."""

    def __str__(self) -> str:  # KeyError would quote the message
        return f"{self.path}: {self.detail}"


class LogWriteError(LogError, OSError):
    """A log could not be written or finalised."""

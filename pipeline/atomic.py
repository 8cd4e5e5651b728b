"""Atomic files and folders: a reader sees the old content or the new one, never a part of either.

Contract (every writer of a finished artefact in the package goes through here):

* :func:`atomic_path` yields a temporary path in the target's folder; when the block ends
  without an exception the file is fsynced, given the mode a plain ``open()`` would give it
  (``0o666`` less the umask), renamed over the target (``os.replace``), and the folder is
  fsynced, so after a crash the name holds either the old or the new file. On any exception
  (``KeyboardInterrupt`` included) the temporary file is removed and the target is untouched.
* :func:`atomic_file` is the same around an open file object; :func:`write_text`,
  :func:`write_bytes` and :func:`write_json` write a whole file at once.
* :func:`read_json` is the reading side: a document of the package's JSON artefacts, one line
  naming the file when it is unreadable, not JSON or (``fmt``) not of that format.
* :func:`atomic_dir` yields a temporary sibling folder to fill; on success its files and
  itself are fsynced, it gets ``0o777`` less the umask, and it replaces the target folder (the
  old one is moved aside and removed after the swap); on failure it is removed and the old
  folder stays.
* ``overwrite=False`` refuses an existing target with
  :class:`~pipeline.errors.OutputExistsError` (a ``FileExistsError``) before anything is written
  (the CLI prints it as its one-line error; ``--force`` passes ``overwrite=True``).
* :func:`check_output` is the check every command runs on its output path *before any work*:
  an existing output is refused unless ``force``; an output that is one of the inputs is refused
  even with ``force``; a folder where a file is expected (or a file where a folder is), a parent
  that is a file, or a missing path whose nearest existing ancestor is not a writable folder is
  refused. It raises :class:`~pipeline.errors.OutputError` and writes nothing.

Temporary names start with ``.`` and contain ``.tmp`` so globbing tools and DVC's ``.dvcignore``
can skip them. Only the standard library and :mod:`pipeline.errors` are imported: this module
sits below every package.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any, Literal

from pipeline.errors import OutputError, OutputExistsError

__all__ = ["atomic_path", "atomic_file", "atomic_dir", "write_text", "write_bytes", "write_json", "fsync_dir",
           "default_mode", "check_output"]

_UMASK_LOCK = threading.Lock()


def default_mode(directory: bool = False) -> int:
    """The mode ``open()`` (``0o666``) or ``mkdir()`` (``0o777``) would give under the current umask."""
    with _UMASK_LOCK:  # os.umask can only be read by setting it
        mask = os.umask(0o022)
        os.umask(mask)
    return (0o777 if directory else 0o666) & ~mask


def fsync_dir(directory: Path) -> None:
    """fsync a folder, so a rename inside it survives a crash (a no-op where folders cannot be opened)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _refuse_existing(path: Path, overwrite: bool) -> None:
    if not overwrite and (path.exists() or path.is_symlink()):
        raise OutputExistsError(f"{path}: exists (pass --force to replace it)")


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet): compare where they would be
        return a.resolve() == b.resolve()


def _creatable(path: Path) -> None:
    """Refuse a missing ``path`` whose nearest existing ancestor is not a writable folder."""
    ancestor = path.parent
    while not (ancestor.exists() or ancestor.is_symlink()) and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputError(f"{path}: cannot be created: {ancestor} is a file, expected a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputError(f"{path}: cannot be created: no permission to write in {ancestor}")


def check_output(path: str | os.PathLike, *, force: bool = False, kind: Literal["file", "dir"] = "file",
                 inputs: tuple[str | os.PathLike, ...] | list[str | os.PathLike] = ()) -> Path:
    """Refuse the output ``path`` before any work (module docstring); returns it as a Path.

    ``kind="file"``: ``path`` is replaced as a whole (an existing file needs ``force``).
    ``kind="dir"``: files are written into the folder ``path`` (a folder that is not empty needs
    ``force``; an empty one is fine). ``inputs``: paths the command reads; ``path`` may be none
    of them, whatever ``force`` says.
    """
    target = Path(path)
    for src in inputs:
        if _same_file(target, Path(src)):
            raise OutputError(f"{target}: is the input {src}; write the output to another path "
                              "(the input is never replaced, even with --force)")
    if target.is_dir():
        if kind == "file":
            raise OutputError(f"{target}: is a folder, expected a file path")
        if not force and any(target.iterdir()):
            raise OutputExistsError(f"{target}: is a folder that is not empty (pass --force to write into it)")
        if not os.access(target, os.W_OK | os.X_OK):
            raise OutputError(f"{target}: no permission to write in this folder")
        return target
    if kind == "dir" and (target.exists() or target.is_symlink()):
        raise OutputError(f"{target}: is a file, expected a folder")
    _refuse_existing(target, force)
    _creatable(target)
    return target


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, overwrite: bool = True, mode: int | None = None) -> Iterator[Path]:
    """A temporary path beside ``path`` to write; renamed over ``path`` on success (module docstring).
    ``mode``: the final file's mode (default :func:`default_mode`)."""
    target = Path(path)
    _refuse_existing(target, overwrite)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, default_mode() if mode is None else mode)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(target.parent)


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "w", *, encoding: str | None = "utf-8",
                overwrite: bool = True) -> Iterator[IO[Any]]:
    """An open file (``mode`` ``"w"`` or ``"wb"``) whose content replaces ``path`` atomically on success."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_file: mode: expected 'w' or 'wb', got {mode!r}")
    with atomic_path(path, overwrite=overwrite) as tmp:
        with open(tmp, mode, encoding=None if "b" in mode else encoding) as fh:
            yield fh
            fh.flush()


def write_text(path: str | os.PathLike, text: str, *, overwrite: bool = True) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_file(path, "w", overwrite=overwrite) as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path: str | os.PathLike, data: bytes, *, overwrite: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_file(path, "wb", overwrite=overwrite) as fh:
        fh.write(data)
    return Path(path)


def write_json(path: str | os.PathLike, obj: Any, *, overwrite: bool = True, sort_keys: bool = True) -> Path:
    """Write ``obj`` as indented JSON (a trailing newline; NaN refused) to ``path`` atomically."""
    text = json.dumps(obj, indent=2, sort_keys=sort_keys, allow_nan=False) + "\n"
    return write_text(path, text, overwrite=overwrite)


def read_json(path: str | os.PathLike, *, error: type[Exception], what: str, fmt: str | None = None) -> Any:
    """The JSON document at ``path``; an unreadable or non-JSON file is ``error("PATH: WHAT: reason")``, and
    with ``fmt`` a document that is no mapping whose ``format`` is ``fmt`` is ``error("PATH: format: ...")``."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise error(f"{path}: {what}: {exc}") from None
    if fmt is not None and (not isinstance(doc, dict) or doc.get("format") != fmt):
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise error(f"{path}: format: expected {fmt!r}, got {got!r}")
    return doc


def _fsync_tree(root: Path) -> None:
    for folder, _dirs, files in os.walk(root):
        for name in files:
            p = Path(folder) / name
            if p.is_symlink():
                continue
            with open(p, "rb") as fh:
                os.fsync(fh.fileno())
        fsync_dir(Path(folder))


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike, *, overwrite: bool = True) -> Iterator[Path]:
    """A temporary sibling folder to fill; it replaces the folder ``path`` on success (module docstring)."""
    target = Path(path)
    _refuse_existing(target, overwrite)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    try:
        yield tmp
        _fsync_tree(tmp)
        os.chmod(tmp, default_mode(directory=True))
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    try:
        if target.exists() or target.is_symlink():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", suffix=".tmp", dir=target.parent))
            os.replace(target, old / "content")
        os.replace(tmp, target)
    except BaseException:
        if old is not None and (old / "content").exists() and not target.exists():
            os.replace(old / "content", target)  # put the previous folder back
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        raise
    fsync_dir(target.parent)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)

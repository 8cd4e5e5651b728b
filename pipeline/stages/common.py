"""The shape every stage has: a ``Paths`` dataclass, a module-level ``run`` and :func:`stage_main`.

A stage module declares the files it reads and writes as a frozen dataclass (a ``Path`` field is
a positional argument, a ``list[Path]`` field takes one or more, a ``Path | None`` field with
default None is an option ``--name``, a ``bool`` field an option ``--name`` that sets it) and a
``run(params, paths)`` (or ``run(paths)`` for a stage without params) that reads its params
section, calls one library function and writes the outputs. ``main`` is one call of
:func:`stage_main`, which builds the command line from the dataclass and turns a
:class:`~pipeline.errors.RigtwinError` into one line on stderr and exit status 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipeline.errors import RigtwinError

__all__ = ["stage_main"]


def _arguments(ap: argparse.ArgumentParser, paths: type) -> None:
    hints = typing.get_type_hints(paths)
    for f in dataclasses.fields(paths):
        tp, help_ = hints[f.name], f.metadata.get("help")
        if tp is Path:
            ap.add_argument(f.name, type=Path, help=help_)
        elif tp == list[Path]:
            ap.add_argument(f.name, type=Path, nargs="+", help=help_)
        elif tp == Path | None:
            ap.add_argument(f"--{f.name.replace('_', '-')}", dest=f.name, type=Path, default=None, help=help_)
        elif tp is bool:
            ap.add_argument(f"--{f.name.replace('_', '-')}", dest=f.name, action="store_true", help=help_)
        else:
            raise TypeError(f"{paths.__name__}.{f.name}: unsupported stage argument type {tp!r}")  # a bug


def _log_progress() -> None:
    """Progress lines of ``pipeline`` loggers to stderr when nothing else shows them (Dask's INFO
    chatter stays behind the root logger's default WARNING)."""
    ours = logging.getLogger("pipeline")
    if not logging.getLogger().handlers and not ours.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(message)s"))
        ours.addHandler(handler)
        ours.setLevel(logging.INFO)


def stage_main(name: str, doc: str, run: Callable[..., Any], paths: type, argv: list[str] | None = None, *,
               params: bool = True, log_progress: bool = False) -> int:
    """Parse ``argv`` into ``[PARAMS] paths`` and call ``run``; returns the exit status."""
    ap = argparse.ArgumentParser(prog=f"python -m pipeline.stages.{name}", description=doc.strip().splitlines()[0])
    if params:
        ap.add_argument("params", type=Path, help="the params file (params.yaml)")
    _arguments(ap, paths)
    args = ap.parse_args(argv)
    where = paths(**{f.name: getattr(args, f.name) for f in dataclasses.fields(paths)})
    if log_progress:
        _log_progress()
    try:
        run(args.params, where) if params else run(where)
    except RigtwinError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 1
    return 0

"""The params file of a case study beside the CE 150 one (``cases/<case>/params.yaml``).

Contract: :func:`read_case_file` reads such a file — a YAML mapping with the top-level keys
``profile`` (one of :data:`pipeline.config.PROFILES`, default ``standard``) and the case's one
section — and returns ``(profile, section mapping)``. A missing file, invalid YAML, another
top-level key, an unknown profile or a section that is not a mapping is a
:class:`~pipeline.errors.ConfigError` naming the file and the key. The section's dataclass is
the caller's (``pipeline.flight.params``); the benchmarks case reads its file the same way in
``pipeline.sysid.params``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from pipeline.config import PROFILES
from pipeline.errors import ConfigError

__all__ = ["read_case_file"]


def read_case_file(path: str | Path, section: str) -> tuple[str, dict[str, Any]]:
    """``(profile, section)`` of the case params file at ``path`` (module docstring)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping with keys profile and {section}, got {type(data).__name__}")
    unknown = sorted(set(data) - {"profile", section})
    if unknown:
        raise ConfigError(f"{path}: {unknown[0]}: unknown key; expected profile and {section}")
    profile = data.get("profile", "standard")
    if profile not in PROFILES:
        raise ConfigError(f"{path}: profile: expected one of {list(PROFILES)}, got {profile!r}")
    body = data.get(section) or {}
    if not isinstance(body, dict):
        raise ConfigError(f"{path}: {section}: expected a mapping, got {body!r}")
    return profile, body

"""The machine a figure was measured on: its CPU's name, for every benchmark and the study.

Contract: :func:`cpu_model` returns the CPU's model name from ``/proc/cpuinfo`` (x86 ``model
name``; ARM ``Model`` or ``Hardware``), else what :mod:`platform` says. Never raises.
"""

from __future__ import annotations

import platform
from pathlib import Path

__all__ = ["cpu_model"]


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux, else what platform says)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.split(":")[0].strip() in ("model name", "Model", "Hardware"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()

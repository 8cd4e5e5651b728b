"""The virtual rig as a process: start ``rigtwin sim-rig`` in a subprocess, read its port, stop it.

Contract: :func:`start_sim_rig` returns the running process and the port path it printed on its
first stdout line (a :class:`~pipeline.errors.RigtwinError` with the sim-rig's stderr when it
printed none); :func:`stop_sim_rig` ends it with SIGTERM (the sim-rig then removes its port),
SIGKILL after 10 s; :func:`sim_rig` is the two as a context manager yielding the port. Used by the ``record`` stage, the end-to-end tests and ``benchmarks/logger.py``.
"""

from __future__ import annotations

import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from pipeline.errors import RigtwinError

__all__ = ["start_sim_rig", "stop_sim_rig", "sim_rig"]

#: the code the sim-rig subprocess runs (pipeline.codedeps counts it: a DVC dep of the stages that use it)
__runs__ = ("pipeline.rig.virtual",)


def start_sim_rig(seed: int, truth: str | None, speed: float = 0.0, extra: list[str] | None = None,
                  link_dir: Path | None = None) -> tuple[subprocess.Popen, str]:
    """Start ``rigtwin sim-rig`` in a subprocess; returns (process, port path).

    Without ``link_dir`` the sim-rig puts its port in a temporary folder of its own and removes
    it when it ends.
    """
    cmd = [sys.executable, "-m", "pipeline.cli", "sim-rig", "--speed", str(speed), "--seed", str(seed),
           *(["--link", str(link_dir / "rig")] if link_dir is not None else []), *(extra or [])]
    if truth:
        cmd += ["--truth", truth]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline().strip()
    if not line:
        err = proc.stderr.read() if proc.poll() is not None else ""
        proc.kill()
        raise RigtwinError(f"sim-rig did not start: {err.strip() or 'no port printed'}")
    return proc, line


def stop_sim_rig(proc: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL after 10 s; waits for the process."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@contextmanager
def sim_rig(seed: int, truth: str | None, speed: float = 0.0, extra: list[str] | None = None,
            link_dir: Path | None = None) -> Iterator[str]:
    """A running ``rigtwin sim-rig`` for the ``with`` block: yields its port, stops it on the way out."""
    proc, port = start_sim_rig(seed, truth, speed=speed, extra=extra, link_dir=link_dir)
    try:
        yield port
    finally:
        stop_sim_rig(proc)

"""Host in the loop: a controller on the rig PC closes the loop over the serial protocol, recorded to MCAP.

Contract: :func:`run_host_loop` opens the port, does the handshake (the device must have the
HOST_INPUT capability, docs/protocol.md 7.8), starts one experiment in mode 3 and, for every
Sample ``k`` of it, calls ``step(y, ref) -> u`` (``y``: the measured psi, phi [rad] from the
encoder counts; ``ref``: the reference of sample ``k``) and sends ``Input(k, u)``, which the
device applies from sample ``k + 1``. The references go to the device ahead (so Samples report
the reference in effect). Everything goes to ``OUT`` as the logger writes it
(:mod:`pipeline.rig.logger`: ``/rig/sample``, ``/rig/reference``, ``/rig/event``, the device and
host metadata) plus ``/rig/input`` (every Input sent and the controller's compute time), so
the run ingests and opens in Foxglove like any recording. Returns a :class:`HostLoopResult`:
the arrays of the run (measured angles, applied inputs, references) and the counts the protocol
gives (samples the device marked HOST_LATE, frames lost, CRC errors).

With ``step=None`` the run is in mode 4 (docs/protocol.md 7.9): the controller image uploaded to the
device (``rigtwin deploy``) computes the inputs onboard; the device must have the PARAM_BUNDLE
capability and an active image, whose ParamStatus (controller, digest, size, CRC, whether it was
forced past the thresholds) goes to the recording's ``deployed`` metadata and to
``HostLoopResult.deployed``; no Input is sent (``late`` is 0, ``compute_ms`` NaN).

A run that does not finish — the device's watchdog ended it, it stopped for another reason, a
sample gap, the link lost, Ctrl-C — raises :class:`~pipeline.rig.logger.LoggerError` (the device
is stopped first) and leaves only ``OUT.part``: a partial run is never reported as complete.
There is no reconnect: the watchdog has switched the rig off long before a port reappears.
"""

from __future__ import annotations

import dataclasses
import math
import platform
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pipeline import __version__
from pipeline.logs.params import LogsParams
from pipeline.rig import protocol as p
from pipeline.rig import streams as s
from pipeline.rig.link import SerialLink
from pipeline.rig.logger import (REFERENCE_WINDOW, SAMPLE_TIMEOUT_S, LoggerError, LoggerStats, _check_out,
                                 _experiment_id, _Session, _Stop)

__all__ = ["HostLoopResult", "run_host_loop"]

Step = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclasses.dataclass(frozen=True, eq=False)
class HostLoopResult:
    """One host-in-the-loop run: ``y`` (n, 2) measured angles, ``u`` (n, 2) inputs the device
    applied, ``ref`` (n, 2) references, ``late`` samples with HOST_LATE (deadline misses),
    ``compute_ms`` the controller's median time per step, ``stats`` the logger's counts."""

    path: Path
    y: np.ndarray
    u: np.ndarray
    ref: np.ndarray
    late: int
    compute_ms: float
    stats: LoggerStats
    deployed: dict[str, str] | None = None


class _HostSession(_Session):
    """The logger's link, handshake, requests and writer, without a design."""

    def __init__(self, port: str, baud: int, out: Path, ts: float, name: str, logs: LogsParams,
                 metadata: dict[str, str], force: bool) -> None:
        self.ts, self.name, self.metadata = ts, name, metadata
        self.mode_name = "host"  # "deployed": mode 4
        self._init_link(port, baud, out, logs, None, force)

    def open_writer(self) -> None:
        w = self._open_streams()
        self.ch_input = w.add_fixed_stream(s.TOPIC_INPUT, s.INPUT)
        w.add_metadata("experiment", {"name": self.name, "mode": self.mode_name, "ts": repr(self.ts), "segments": "1",
                                      "source": "rig", **self.metadata})
        w.add_metadata("host", {"host": platform.node(), "rigtwin_version": __version__, "baud": str(self.baud),
                                "session_id": str(self.session_id)})

    def run(self, step: Step | None, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, list[float]]:
        n = len(ref)
        mode, bit = ((p.ExperimentMode.HOST, p.Capability.HOST_INPUT) if step is not None else
                     (p.ExperimentMode.DEPLOYED, p.Capability.PARAM_BUNDLE))
        if not self.info.capabilities & bit:
            raise LoggerError(f"{self.port}: the device cannot run mode {int(mode)} (DeviceInfo.capabilities "
                              f"{self.info.capabilities:#x}: expected the {bit.name} bit {int(bit)})")
        eid = _experiment_id(0)
        self.experiment_id = eid
        self.request(p.StartExperiment(experiment_id=eid, mode=int(mode),
                                       ts_us=int(round(self.ts * 1e6)), n_samples=n, u_fixed=0.0, lock_angle=0.0),
                     "the host-input experiment")
        sent = min(n, REFERENCE_WINDOW)
        self._send_refs(ref, 0, sent)
        self.event("start", f"host-input experiment {self.name}: {n} samples", k=0, count=n)
        y, u = np.full((n, 2), np.nan), np.full((n, 2), np.nan)
        late, compute = 0, []
        last_k, last_sample_at, last_hb = -1, time.monotonic(), 0.0
        while True:
            if self.stop_requested.is_set():
                raise _Stop
            done = False
            for msg, _seq in self.receive(0.02):
                if isinstance(msg, p.Sample) and msg.experiment_id != eid:
                    self.stats.foreign_samples += 1
                    continue
                if isinstance(msg, p.Sample):
                    if msg.k != last_k + 1:
                        self.event("gap", f"samples {last_k + 1}..{msg.k - 1} missing", k=last_k + 1,
                                   count=msg.k - last_k - 1)
                        raise LoggerError(f"{self.port}: samples {last_k + 1}..{msg.k - 1} of the host-input run "
                                          "were lost: a closed loop with a gap is no evaluation")
                    last_k, last_sample_at = msg.k, time.monotonic()
                    self._write_sample(msg, 0)
                    if msg.flags & p.SampleFlags.HOST_LATE:
                        late += 1
                    y[msg.k] = self.counts_to_rad(msg.enc_psi, msg.enc_phi)
                    u[msg.k] = (msg.u_m, msg.u_t)
                    if step is None:
                        continue
                    t0 = time.perf_counter()
                    cmd = np.asarray(step(y[msg.k].copy(), ref[msg.k]), float)
                    compute.append(time.perf_counter() - t0)
                    if msg.k < n - 1:
                        self.send(p.Input(k=msg.k, u_m=float(cmd[0]), u_t=float(cmd[1])))
                        self.writer.write(self.ch_input, time.time_ns(),
                                          s.INPUT.encode_values(msg.k, 0, float(cmd[0]), float(cmd[1]), compute[-1]),
                                          sequence=msg.k)
                elif isinstance(msg, p.StopExperiment) and msg.experiment_id == eid:
                    reason = p.stop_reason_name(msg.reason)
                    self.event("stop", f"device stopped the host-input run: {reason}", k=last_k)
                    if msg.reason != p.StopReason.COMPLETED or last_k != n - 1:
                        raise LoggerError(f"{self.port}: the device stopped the host-input run after sample "
                                          f"{last_k} of {n} ({reason})")
                    done = True
                elif isinstance(msg, p.Nack):
                    self.event("nack", msg.detail, k=last_k)
                elif isinstance(msg, p.Fault):
                    self.event("fault", f"device fault {msg.code}: {msg.detail}", k=last_k)
            self.stats.frames_lost = self.decoder.stats.lost
            if done:
                break
            want = min(n, last_k + 1 + REFERENCE_WINDOW)
            if want > sent:
                self._send_refs(ref, sent, want)
                sent = want
            now = time.monotonic()
            if now - last_hb >= p.HEARTBEAT_INTERVAL_S:
                last_hb = now
                self.send(p.Heartbeat(time_us=time.monotonic_ns() // 1000))
            if now - last_sample_at > SAMPLE_TIMEOUT_S:
                raise LoggerError(f"{self.port}: no sample from the device for {SAMPLE_TIMEOUT_S:g} s")
        self.experiment_id = 0
        self.stats.segments_done = 1
        return y, u, late, compute

    def _send_refs(self, ref: np.ndarray, start: int, stop: int) -> None:  # type: ignore[override]
        now = time.time_ns()
        for k in range(start, stop):
            psi_ref, phi_ref = float(ref[k, 0]), float(ref[k, 1])
            self.send(p.Reference(k=k, psi_ref=psi_ref, phi_ref=phi_ref))
            self.writer.write(self.ch_ref, now, s.REFERENCE.encode_values(k, 0, psi_ref, phi_ref), sequence=k)




def run_host_loop(port: str, step: Step | None, ref: np.ndarray, out: str | Path, *, ts: float, name: str = "host-loop",
                  baud: int = 921_600, logs: LogsParams | None = None, metadata: dict[str, str] | None = None,
                  force: bool = False, install_signals: bool = True) -> HostLoopResult:
    """Run ``step`` in closed loop with the rig at ``port`` for ``len(ref)`` samples (module docstring)."""
    out = Path(out)
    ref = np.asarray(ref, float)
    if ref.ndim != 2 or ref.shape[1] != 2 or len(ref) < 2 or not np.isfinite(ref).all():
        raise LoggerError(f"reference: expected (n >= 2, 2) finite angles [rad], got shape {ref.shape}")
    if not (math.isfinite(ts) and ts > 0):
        raise LoggerError(f"ts: expected a sample period > 0 s, got {ts}")
    _check_out(out, force)
    session = _HostSession(port, baud, out, ts, name, logs or LogsParams(), metadata or {}, force)
    session.mode_name = "host" if step is not None else "deployed"
    previous = None
    if install_signals and threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, lambda *_: session.stop_requested.set())
    try:
        session.link = SerialLink(port, baud)
        session.open_writer()
        try:
            session.info = session.handshake()
            if round(session.info.ts_us) != round(ts * 1e6):
                raise LoggerError(f"{port}: the device samples every {session.info.ts_us} us, the controller was "
                                  f"designed for {ts * 1e6:.0f} us")
            session.write_device()
            deployed = session.deployed() if step is None else None
            y, u, late, compute = session.run(step, ref)
            session.writer.close()
        except (_Stop, KeyboardInterrupt):
            session.stop_device()
            session.writer.close(rename=False)
            raise LoggerError(f"{port}: the host-input run was stopped by the user; {out}.part holds what was "
                              "recorded") from None
        except BaseException:
            session.stop_device()
            session.writer.close(rename=False)
            raise
    finally:
        if session.link is not None:
            session.link.release()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return HostLoopResult(path=out, y=y, u=u, ref=ref, late=late,
                          compute_ms=float(np.median(compute) * 1e3) if compute else math.nan, stats=session.stats,
                          deployed=deployed)

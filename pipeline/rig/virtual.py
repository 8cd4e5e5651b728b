"""The virtual rig: a simulated CE 150 + STM32 behind a pseudo-terminal (``rigtwin sim-rig``).

It behaves like the rig's microcontroller as docs/protocol.md describes it: answers the
handshake with its DeviceInfo, runs the truth plant (:class:`~pipeline.plants.ce150.TruthRig`)
and the onboard data-collection controller at Ts, streams a Sample per period while an
experiment runs, obeys Lock/Unlock and Start/Stop, accepts chunked parameter uploads (controller
gains as JSON; controller images, checked by the device's own loader before they replace the
active one), answers ParamQuery with the active parameters, and sends a Heartbeat every 0.5 s.

Deployed controller (mode 4, docs/protocol.md 7.9): an uploaded controller image runs onboard
through the device's loader and kernels compiled in float32 — ``SimOptions.image_loader``, a
factory of loaders with ``load(blob, plant=, ts_us=, where=)``, ``info`` (the loaded image's header,
None when none), ``reset()``, ``step(y, ref)``;
``rigtwin sim-rig`` passes :class:`pipeline.control.image.CImage` (``csrc/rt_image.c``, the C a
Cortex-M4F runs) — its output from sample ``k`` applied from ``k + 1``. Without a loader (or a
C compiler to build it) the device lacks the PARAM_BUNDLE capability.

Pacing: ``speed`` K > 0 runs K times faster than real time; ``speed`` 0 runs as fast as the host
keeps up — a sample k is computed as soon as the host's Reference for k has arrived (the logger
sends references ahead) and the outgoing buffer has room, so nothing is dropped and the run is
deterministic for a seed.

Host input (mode 3, docs/protocol.md 7.8): the onboard controller is off and the inputs come
from the host's Input messages, ``Input(k)`` applied from sample ``k + 1``; a sample without its
Input holds the previous input (flag HOST_LATE) and ``ceil(WATCHDOG_S / ts)`` such samples in a
row switch the inputs off and end the experiment (reason WATCHDOG). At ``speed`` 0 this is
**lockstep**: sample ``k + 1`` waits for ``Input(k)`` (no misses, faster than real time).

Faults on purpose: ``corrupt_rate`` flips each outgoing byte's random bit with that
probability; ``drop_after_s`` closes the port that many seconds after the first experiment
starts (``drop_after_chunks``: after acknowledging that many chunks of a parameter upload: a cable
pulled mid-upload) and opens a new one after ``drop_pause_s`` (the printed path is a symlink that then
points to the new pty, as a USB-serial device reappears under the same name). The experiment
keeps running while the link is down (its samples are lost, like on a real cable pull); after
10 s without hearing the host the device stops it (reason "host lost").

The first line written to stdout is the port path. SIGINT/SIGTERM end it cleanly.
"""

from __future__ import annotations

import errno
import json
import logging
import math
import os
import select
import signal
import sys
import tempfile
import time
import tty
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from pipeline import __version__
from pipeline.rig import protocol as p

__all__ = ["VirtualRig", "SimOptions"]

log = logging.getLogger(__name__)

HEARTBEAT_S = 0.5
MAX_UPLOAD = 256 * 1024  # bytes the virtual device stages (ParamBegin.total_len above: Nack LENGTH)
FAULT_CONTROLLER = 7  # Fault code: the deployed controller failed (docs/protocol.md 7.9)
HOST_LOST_S = 10.0
EXCITATION_QUEUE = 256  # pending Excitation messages a device keeps (docs/protocol.md 7.10)
MAX_RATE_HZ = 2000  # samples/s the simulated device can stream (speed x 1/Ts)
OUT_HIGH_WATER = 32 * 1024  # bytes queued for the host before speed-0 pacing waits


@dataclass
class SimOptions:
    truth_path: Path | None = None
    seed: int = 0
    speed: float = 1.0
    corrupt_rate: float = 0.0
    drop_after_s: float | None = None
    drop_pause_s: float = 2.0
    drop_after_chunks: int | None = None
    link_path: Path | None = None  # where the stable symlink to the pty goes
    ts: float = 0.05
    #: a factory of controller-image loaders (module docstring); None: no PARAM_BUNDLE
    image_loader: Callable[[], Any] | None = None


@dataclass
class _Experiment:
    experiment_id: int
    mode: int
    n_samples: int
    u_fixed: float
    lock_angle: float
    refs: dict[int, tuple[float, float]] = field(default_factory=dict)
    #: modes 0-2: queued Excitation offsets by k, and the one in effect (docs/protocol.md 7.10)
    excitations: dict[int, tuple[float, float]] = field(default_factory=dict)
    excitation: tuple[float, float] = (0.0, 0.0)
    k: int = 0
    started_wall: float = 0.0
    #: mode 3: the on-time Input for the next sample, the input applied last, late samples in a row
    host_input: tuple[float, float] | None = None
    held: tuple[float, float] = (0.0, 0.0)
    late_run: int = 0
    late: int = 0
    #: mode 4: the deployed controller's output for the next sample
    onboard_next: tuple[float, float] = (0.0, 0.0)


class VirtualRig:
    """One virtual rig; :meth:`run` serves until stopped."""

    def __init__(self, options: SimOptions) -> None:
        from pipeline.experiments.controller import ControllerGains, DataCollectionController
        from pipeline.plants.base import load_params
        from pipeline.plants.ce150 import CE150Nominal, CE150TruthParams, TruthRig

        self.opt = options
        params = CE150TruthParams() if options.truth_path is None else load_params(
            CE150TruthParams, options.truth_path, str(options.truth_path))
        self.rig = TruthRig(params, seed=options.seed, ts=options.ts)
        self.rig.reset()
        self.nominal = CE150Nominal()
        self._gains_cls = ControllerGains
        self.controller = DataCollectionController(self.nominal, options.ts)
        self._make_controller = lambda gains: DataCollectionController(self.nominal, options.ts, gains)
        self.rng = np.random.default_rng([options.seed, 7])
        self.encoder = p.Encoder()
        self.decoder = p.FrameDecoder()
        self.out = bytearray()
        self.exp: _Experiment | None = None
        self.last_ref = (0.0, 0.0)
        self.uploads: dict[int, dict] = {}
        self.closed: dict[int, tuple[int, str]] = {}  # upload_id -> its ParamEnd answer (0: Ack)
        self.stored: dict[int, bytes] = {}
        self.images = self._image_loaders(options.image_loader)  # [active, staging]; None: no PARAM_BUNDLE
        self._stop = False
        self._t0 = time.monotonic()
        self._last_heard = time.monotonic()
        self._last_heartbeat = 0.0
        self._dropped = False
        self._chunks_acked = 0
        self._link_down_until: float | None = None
        self.master: int | None = None
        self.slave: int | None = None
        self._own_dir = options.link_path is None  # a temporary folder we remove at the end
        self.link = options.link_path or Path(tempfile.mkdtemp(prefix="rigtwin-sim-")) / "rig"
        self.samples_sent = 0
        #: mode 3: late samples in a row that end the experiment (docs/protocol.md 7.8)
        self.watchdog_samples = max(1, math.ceil(p.WATCHDOG_S / options.ts - 1e-9))
        self._locks: dict[str, float | None] = {"psi": None, "phi": None}
        #: drawn at every start (not from the seed: a restarted rig must look restarted)
        self.boot_id = int.from_bytes(os.urandom(4), "little") or 1
        self.session_id = 0  # NO_SESSION

    @staticmethod
    def _image_loaders(factory: Callable[[], Any] | None) -> list | None:
        from pipeline.errors import RigtwinError

        if factory is None:
            return None
        try:
            return [factory(), factory()]
        except (RigtwinError, OSError) as exc:
            log.warning("no controller images on this virtual rig (no PARAM_BUNDLE): %s", exc)
            return None

    @property
    def image_info(self) -> dict | None:
        """The active controller image's header (None: none is active)."""
        return self.images[0].info if self.images else None

    def _lock(self, axis: str, angle: float | None) -> None:
        self.rig.lock(axis, angle)
        self._locks[axis] = angle

    # --- the port ------------------------------------------------------------------------
    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self.master, self.slave = master, slave
        target = os.ttyname(slave)
        tmp = self.link.with_name(self.link.name + ".new")
        tmp.unlink(missing_ok=True)
        os.symlink(target, tmp)
        os.replace(tmp, self.link)
        self.decoder = p.FrameDecoder()
        self.out.clear()

    def _close_pty(self) -> None:
        for fd in (self.master, self.slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master = self.slave = None
        self.link.unlink(missing_ok=True)

    def info(self) -> p.DeviceInfo:
        return p.DeviceInfo(
            protocol_version=p.PROTOCOL_VERSION,
            firmware=f"rigtwin-virtual/{__version__}",
            device_id=f"virtual-ce150-seed{self.opt.seed}",
            ts_us=int(round(self.opt.ts * 1e6)),
            counts_per_rev_psi=self.rig.counts_per_rev_psi,
            counts_per_rev_phi=self.rig.counts_per_rev_phi,
            psi_zero_count=self.rig.psi_zero_count,
            phi_zero_count=self.rig.phi_zero_count,
            max_rate_hz=MAX_RATE_HZ,
            capabilities=int(p.Capability.LOCK_PSI | p.Capability.LOCK_PHI | p.Capability.PARAM_GAINS
                             | p.Capability.VIRTUAL | p.Capability.HOST_INPUT
                             | (p.Capability.PARAM_BUNDLE if self.images else 0)),
            boot_id=self.boot_id,
            experiment_id=self.exp.experiment_id if self.exp is not None else 0,
        )

    # --- output --------------------------------------------------------------------------
    def send(self, msg: p.Message) -> None:
        frame = self.encoder.encode(msg)
        if self.opt.corrupt_rate > 0:
            buf = np.frombuffer(frame, dtype=np.uint8).copy()
            hits = np.nonzero(self.rng.random(buf.size) < self.opt.corrupt_rate)[0]
            if hits.size:
                buf[hits] ^= (1 << self.rng.integers(0, 8, hits.size)).astype(np.uint8)
                frame = buf.tobytes()
        if self.master is not None:
            self.out += frame

    def _flush_out(self) -> None:
        if self.master is None or not self.out:
            return
        try:
            n = os.write(self.master, self.out)
            del self.out[:n]
        except BlockingIOError:
            pass
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EBADF):
                self.out.clear()
            else:
                raise

    # --- input ---------------------------------------------------------------------------
    def _read_in(self) -> None:
        if self.master is None:
            return
        try:
            data = os.read(self.master, 65536)
        except BlockingIOError:
            return
        except OSError as exc:
            if exc.errno == errno.EIO:  # no process has the slave open right now
                return
            raise
        if data:
            for msg, seq in self.decoder.feed(data):
                self._last_heard = time.monotonic()
                self._handle(msg, seq)

    def _ack(self, seq: int) -> None:
        self.send(p.Ack(ack_seq=seq, code=0))

    def _nack(self, seq: int, code: int, detail: str) -> None:
        self.send(p.Nack(nack_seq=seq, code=code, detail=detail))

    def _handle(self, msg: p.Message, seq: int) -> None:
        if isinstance(msg, p.Hello):
            self.encoder = p.Encoder()  # a new session: our seq starts at 0 (docs/protocol.md 7.1)
            self.uploads.clear()
            if msg.protocol_version != p.PROTOCOL_VERSION:
                self._nack(seq, p.NackCode.VERSION,
                           f"protocol version {msg.protocol_version} not supported, device speaks {p.PROTOCOL_VERSION}")
                self.send(self.info())
                return
            if msg.session_id != self.session_id:
                # another host session: what the old one left running ends here, and its queued
                # samples never reach the new host (docs/protocol.md 7.1)
                self.out.clear()
                if self.exp is not None:
                    self._end(p.StopReason.NEW_SESSION)
                self.session_id = msg.session_id
            self.send(self.info())
        elif isinstance(msg, p.Heartbeat):
            pass
        elif isinstance(msg, p.StartExperiment):
            self._start(msg, seq)
        elif isinstance(msg, p.StopExperiment):
            if self.exp is not None:
                self._end(msg.reason)
            self._ack(seq)
        elif isinstance(msg, p.Reference):
            if self.exp is not None:
                self.exp.refs[msg.k] = (msg.psi_ref, msg.phi_ref)
        elif isinstance(msg, p.Excitation):
            self._excitation(msg, seq)
        elif isinstance(msg, p.Input):
            self._input(msg, seq)
        elif isinstance(msg, p.Lock):
            if msg.axis not in (0, 1):
                self._nack(seq, p.NackCode.BAD_VALUE, f"lock axis {msg.axis}: expected 0 (psi) or 1 (phi)")
                return
            self._lock("psi" if msg.axis == 0 else "phi", msg.angle if msg.locked else None)
            self._ack(seq)
        elif isinstance(msg, p.ParamBegin):
            self._begin_upload(msg, seq)
        elif isinstance(msg, p.ParamChunk):
            self._chunk(msg, seq)
        elif isinstance(msg, p.ParamEnd):
            self._finish_upload(msg, seq)
        elif isinstance(msg, p.ParamQuery):
            self._status(msg, seq)
        else:
            self._nack(seq, p.NackCode.UNSUPPORTED, f"{type(msg).__name__} is not accepted by the device")

    def _end(self, reason: int) -> None:
        """End the running experiment: its StopExperiment, inputs off. (The host releases the
        locks it set; the virtual rig keeps them, so a segment's end leaves the plant as it was.)"""
        assert self.exp is not None
        self.send(p.StopExperiment(experiment_id=self.exp.experiment_id, reason=int(reason)))
        self.exp = None
        self.rig.apply(np.zeros(2))

    def _start(self, msg: p.StartExperiment, seq: int) -> None:
        if self.exp is not None and self.exp.experiment_id == msg.experiment_id:
            self._ack(seq)  # a resent start (its Ack was lost): already running
            return
        if msg.mode not in (0, 1, 2, 3, 4):
            self._nack(seq, p.NackCode.UNSUPPORTED, f"mode {msg.mode}: expected 0, 1, 2, 3 or 4")
            return
        if msg.mode == p.ExperimentMode.DEPLOYED and self.image_info is None:
            self._nack(seq, p.NackCode.BAD_STATE if self.images else p.NackCode.UNSUPPORTED,
                       "mode 4: no controller image is active (upload one: rigtwin deploy)" if self.images else
                       "mode 4: this virtual rig has no C compiler for controller images")
            return
        if msg.ts_us != int(round(self.opt.ts * 1e6)):
            self._nack(seq, p.NackCode.BAD_VALUE, f"ts_us {msg.ts_us}: this device runs at {int(round(self.opt.ts * 1e6))}")
            return
        if msg.mode == 1:
            self._lock("phi", 0.0)
            self._lock("psi", None)
        elif msg.mode == 2:
            self._lock("psi", msg.lock_angle)
            self._lock("phi", None)
        else:
            self._lock("psi", None)
            self._lock("phi", None)
        self.controller.reset()
        if msg.mode == p.ExperimentMode.DEPLOYED:
            self.images[0].reset()
        self.exp = _Experiment(msg.experiment_id, msg.mode, msg.n_samples, msg.u_fixed, msg.lock_angle,
                               started_wall=time.monotonic())
        self._ack(seq)

    def _excitation(self, msg: p.Excitation, seq: int) -> None:
        """Modes 0-2: queue the offsets for sample ``msg.k`` (docs/protocol.md 7.10)."""
        exp = self.exp
        if exp is None or exp.mode not in (0, 1, 2):
            self._nack(seq, p.NackCode.BAD_STATE, "Excitation: no experiment of mode 0, 1 or 2 is running")
            return
        if not (np.isfinite(msg.du_m) and np.isfinite(msg.du_t)):
            self._nack(seq, p.NackCode.BAD_VALUE, f"Excitation: expected finite offsets, got {msg.du_m}, {msg.du_t}")
            return
        if len(exp.excitations) >= EXCITATION_QUEUE and msg.k not in exp.excitations:
            self._nack(seq, p.NackCode.BAD_STATE, f"Excitation: the queue of {EXCITATION_QUEUE} is full")
            return
        exp.excitations[msg.k] = (msg.du_m, msg.du_t)

    def _input(self, msg: p.Input, seq: int) -> None:
        """Mode 3: keep ``Input(k)`` for sample ``k + 1`` when it answers the last Sample."""
        exp = self.exp
        if exp is None or exp.mode != p.ExperimentMode.HOST:
            self._nack(seq, p.NackCode.BAD_STATE, "Input: no host-input (mode 3) experiment is running")
            return
        if not (np.isfinite(msg.u_m) and np.isfinite(msg.u_t)):
            self._nack(seq, p.NackCode.BAD_VALUE, f"Input({msg.k}): inputs must be finite, got {msg.u_m}, {msg.u_t}")
            return
        if msg.k >= exp.k:
            self._nack(seq, p.NackCode.BAD_VALUE, f"Input({msg.k}): sample {msg.k} was not sent yet (last {exp.k - 1})")
            return
        if msg.k == exp.k - 1:
            exp.host_input = (float(msg.u_m), float(msg.u_t))
        # an older k is late: discarded (its sample already held the previous input)

    def _begin_upload(self, msg: p.ParamBegin, seq: int) -> None:
        """ParamBegin (docs/protocol.md 7.6): IDLE only; aborts an unfinished upload."""
        if self.exp is not None:
            self._nack(seq, p.NackCode.BAD_STATE, "ParamBegin: an experiment is running (uploads in IDLE only)")
            return
        if msg.kind not in (0, 1) or (msg.kind == 1 and not self.images):
            self._nack(seq, p.NackCode.UNSUPPORTED, f"ParamBegin: parameter kind {msg.kind} is not accepted by this device")
            return
        if not 0 < msg.total_len <= MAX_UPLOAD:
            self._nack(seq, p.NackCode.LENGTH, f"ParamBegin: total_len {msg.total_len}: expected 1..{MAX_UPLOAD} bytes")
            return
        self.uploads = {msg.upload_id: {"kind": msg.kind, "total": msg.total_len, "crc": msg.crc32,
                                        "data": bytearray(msg.total_len), "received": 0}}
        self.closed.pop(msg.upload_id, None)
        self._ack(seq)

    def _chunk(self, msg: p.ParamChunk, seq: int) -> None:
        up = self.uploads.get(msg.upload_id)
        if up is None:
            self._nack(seq, p.NackCode.BAD_STATE, f"upload {msg.upload_id}: no such upload in progress")
            return
        end = msg.offset + len(msg.data)
        if msg.offset > up["received"] or end > up["total"]:
            self._nack(seq, p.NackCode.LENGTH, f"upload {msg.upload_id}: chunk {msg.offset}..{end} leaves a gap after "
                       f"{up['received']} bytes or passes total_len {up['total']}")
            return
        up["data"][msg.offset:end] = msg.data  # a retransmitted chunk is written again
        up["received"] = max(up["received"], end)
        self._ack(seq)
        self._chunks_acked += 1
        if not self._dropped and self._chunks_acked == self.opt.drop_after_chunks:
            self._flush_out()  # the chunk's Ack goes out before the cable does
            self._pull_cable(time.monotonic(), f"after {self._chunks_acked} upload chunks")

    def _finish_upload(self, msg: p.ParamEnd, seq: int) -> None:
        if msg.upload_id in self.closed:  # a retransmitted ParamEnd: the same answer again
            code, detail = self.closed[msg.upload_id]
            self._ack(seq) if code == 0 else self._nack(seq, code, detail)
            return
        up = self.uploads.pop(msg.upload_id, None)
        if up is None:
            self._nack(seq, p.NackCode.BAD_STATE, f"upload {msg.upload_id} was never begun")
            return
        code, detail = self._accept(up)
        self.closed = {msg.upload_id: (code, detail)}
        self._ack(seq) if code == 0 else self._nack(seq, code, detail)

    def _accept(self, up: dict) -> tuple[int, str]:
        """Check a complete upload and make it active: ``(0, "")`` or the Nack's code and detail."""
        data = bytes(up["data"])
        if up["received"] != up["total"]:
            return p.NackCode.LENGTH, f"expected {up['total']} bytes, got {up['received']}"
        if zlib.crc32(data) != up["crc"]:
            return p.NackCode.CRC, "blob CRC mismatch"
        if up["kind"] == 0:
            try:
                from pipeline.config import from_mapping

                gains = from_mapping(self._gains_cls, json.loads(data), "controller gains")
            except Exception as exc:  # noqa: BLE001 - any bad blob is the host's error
                return p.NackCode.BAD_VALUE, f"controller gains: {exc}"
            self.controller = self._make_controller(gains)
        elif up["kind"] == 1:
            from pipeline.errors import RigtwinError

            staging = self.images[1]
            try:  # the device's own loader, into the idle image: the active one is untouched
                info = staging.load(data, plant="ce150", ts_us=int(round(self.opt.ts * 1e6)), where="image")
            except RigtwinError as exc:
                return p.NackCode.BAD_VALUE, str(exc)
            self.images.reverse()  # the staging loader becomes the active one
            log.info("controller image %s (%s, %d bytes) is active", info["digest"][:12], info["controller"], len(data))
        self.stored[up["kind"]] = data
        return 0, ""

    def _status(self, msg: p.ParamQuery, seq: int) -> None:
        import hashlib

        data = self.stored.get(msg.kind)
        if data is None:
            self.send(p.ParamStatus(query_seq=seq, kind=msg.kind, loaded=0, length=0, crc32=0, flags=0, digest=b"",
                                    label=""))
            return
        if msg.kind == 1:
            info = self.image_info
            digest, flags, label = bytes.fromhex(info["digest"]), info["flags"], info["controller"]
        else:
            digest, flags, label = hashlib.sha256(data).digest(), 0, "controller gains" if msg.kind == 0 else ""
        self.send(p.ParamStatus(query_seq=seq, kind=msg.kind, loaded=1, length=len(data), crc32=zlib.crc32(data),
                                flags=flags, digest=digest, label=label))

    # --- the control period ----------------------------------------------------------------
    def _sample(self) -> None:
        exp = self.exp
        assert exp is not None
        k = exp.k
        if k in exp.refs:
            self.last_ref = exp.refs.pop(k)
            for old in [key for key in exp.refs if key < k]:
                del exp.refs[old]
        psi_ref, phi_ref = self.last_ref
        enc_psi, enc_phi = self.rig.read_encoders()
        psi, phi = self.rig.counts_to_rad(enc_psi, enc_phi)
        flags = p.SampleFlags.RUNNING
        if exp.mode == p.ExperimentMode.HOST:
            if k == 0:
                u_m, u_t = 0.0, 0.0  # the rotors start from rest; Input(0) answers this sample
            elif exp.host_input is not None:
                (u_m, u_t), exp.host_input, exp.late_run = exp.host_input, None, 0
            else:
                u_m, u_t = exp.held
                flags |= p.SampleFlags.HOST_LATE
                exp.late += 1
                exp.late_run += 1
                if exp.late_run >= self.watchdog_samples:
                    log.info("host-input watchdog: %d samples without an Input, inputs off", exp.late_run)
                    self._end(p.StopReason.WATCHDOG)
                    return
            exp.held = (u_m, u_t)
        elif exp.mode == p.ExperimentMode.DEPLOYED:
            u_m, u_t = exp.onboard_next  # computed at k - 1 (0 MU at k = 0), docs/protocol.md 7.9
        else:
            u_m, u_t = self.controller.step(psi, phi, psi_ref, phi_ref, exp.mode, exp.u_fixed)
            if exp.excitations:
                due = [key for key in exp.excitations if key <= k]
                if due:
                    exp.excitation = exp.excitations[max(due)]
                    for key in due:
                        del exp.excitations[key]
            u_m, u_t = u_m + exp.excitation[0], u_t + exp.excitation[1]  # clipped by apply (SAT_M / SAT_T)
        applied = self.rig.apply(np.array([u_m, u_t]))
        if self._locks["psi"] is not None:
            flags |= p.SampleFlags.PSI_LOCKED
        if self._locks["phi"] is not None:
            flags |= p.SampleFlags.PHI_LOCKED
        if abs(applied[0] - u_m) > 1e-9:
            flags |= p.SampleFlags.SAT_M
        if abs(applied[1] - u_t) > 1e-9:
            flags |= p.SampleFlags.SAT_T
        stop_psi, stop_phi = self.rig.at_stop
        if stop_psi:
            flags |= p.SampleFlags.AT_STOP_PSI
        if stop_phi:
            flags |= p.SampleFlags.AT_STOP_PHI
        self.send(p.Sample(k=k, device_time_us=int(round(k * self.opt.ts * 1e6)), enc_psi=enc_psi, enc_phi=enc_phi,
                           u_m=float(applied[0]), u_t=float(applied[1]), psi_ref=psi_ref, phi_ref=phi_ref,
                           flags=int(flags), experiment_id=exp.experiment_id))
        if exp.mode == p.ExperimentMode.DEPLOYED and not self._onboard_step(exp, psi, phi, psi_ref, phi_ref):
            return
        self.samples_sent += 1
        self.rig.advance()
        exp.k += 1
        if exp.n_samples and exp.k >= exp.n_samples:
            self._end(p.StopReason.COMPLETED)

    def _onboard_step(self, exp: _Experiment, psi: float, phi: float, psi_ref: float, phi_ref: float) -> bool:
        """Mode 4: the deployed controller on sample k; a failure is a fault (inputs off, the experiment ends)."""
        from pipeline.errors import RigtwinError

        try:
            u = self.images[0].step((psi, phi), (psi_ref, phi_ref))
        except RigtwinError as exc:
            u, why = None, str(exc)
        if u is None or not np.isfinite(u).all():
            why = why if u is None else f"the deployed controller's output is not finite: {u.tolist()}"
            self.send(p.Fault(code=FAULT_CONTROLLER, detail=why[:200]))
            self._end(p.StopReason.FAULT)
            return False
        exp.onboard_next = (float(u[0]), float(u[1]))
        return True

    def _due(self, now: float) -> bool:
        exp = self.exp
        if exp is None:
            return False
        if self.opt.speed > 0:
            return now >= exp.started_wall + exp.k * self.opt.ts / self.opt.speed
        if self.master is None:  # link down at speed 0: keep running at 20x real time
            return now >= exp.started_wall + exp.k * self.opt.ts / 20
        if len(self.out) > OUT_HIGH_WATER:
            return False
        if exp.mode == p.ExperimentMode.HOST:  # lockstep: sample k + 1 waits for Input(k)
            return exp.k == 0 or exp.host_input is not None
        if exp.k in exp.refs:
            return True
        return now - self._last_heard > 0.05  # no reference coming: hold the last one

    def request_stop(self, *_: object) -> None:
        self._stop = True

    def run(self, stdout: TextIO = sys.stdout) -> int:
        """Serve until SIGINT/SIGTERM; prints the port path as the first stdout line."""
        signal.signal(signal.SIGTERM, self.request_stop)
        signal.signal(signal.SIGINT, self.request_stop)
        self._open_pty()
        print(self.link, file=stdout, flush=True)
        try:
            while not self._stop:
                now = time.monotonic()
                self._drop_or_restore(now)
                if now - self._last_heartbeat >= HEARTBEAT_S:
                    self._last_heartbeat = now
                    self.send(p.Heartbeat(time_us=int((now - self._t0) * 1e6)))
                if self.exp is not None and now - self._last_heard > HOST_LOST_S:
                    self._end(p.StopReason.HOST_LOST)
                    self.session_id = 0  # NO_SESSION
                burst = 0
                while self._due(time.monotonic()) and burst < 64:
                    if self.master is None:
                        # the cable is pulled: the rig keeps running, its samples are lost
                        self.out.clear()
                    self._sample()
                    burst += 1
                    if self.master is not None and self.exp is not None and self.opt.speed == 0:
                        self._read_in()
                self._flush_out()
                self._wait(time.monotonic())
                self._read_in()
        finally:
            self._close_pty()
            if self._own_dir:
                try:
                    self.link.parent.rmdir()
                except OSError:
                    pass
        return 0

    def _wait(self, now: float) -> None:
        if self.master is None:
            time.sleep(0.002)
            return
        timeout = 0.02
        exp = self.exp
        if exp is not None and self.opt.speed > 0:
            timeout = max(0.0, min(timeout, exp.started_wall + exp.k * self.opt.ts / self.opt.speed - now))
        elif exp is not None and self.opt.speed == 0 and self._due(now):
            timeout = 0.0
        wfds = [self.master] if self.out else []
        try:
            select.select([self.master], wfds, [], timeout)
        except (OSError, ValueError):
            time.sleep(timeout)

    def _pull_cable(self, now: float, when: str) -> None:
        """The port goes away (the samples of a running experiment are lost) until ``drop_pause_s`` later."""
        log.info("simulated cable pull %s, for %.1f s", when, self.opt.drop_pause_s)
        self._dropped = True
        self._close_pty()
        self._link_down_until = now + self.opt.drop_pause_s

    def _drop_or_restore(self, now: float) -> None:
        if self.opt.drop_after_s is None and self._link_down_until is None:
            return
        if (not self._dropped and self.exp is not None and self.opt.drop_after_s is not None
                and now - self.exp.started_wall >= self.opt.drop_after_s):
            self._pull_cable(now, f"{self.opt.drop_after_s:g} s into the experiment")
        elif self._link_down_until is not None and now >= self._link_down_until:
            self._link_down_until = None
            self._open_pty()
            self._last_heard = now

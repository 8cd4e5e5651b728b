"""``rigtwin log``: drive an experiment on the rig over its serial link and record it to MCAP.

:func:`record` opens the port, does the handshake (Hello -> DeviceInfo; the protocol versions
must match), writes the device info, the design and the host provenance as metadata and the
design file as an attachment, then runs the design's segments one after the other: locks,
StartExperiment, the references sent ahead of the device (so that host jitter never starves its
controller), every Sample recorded to ``/rig/sample`` (angles converted from encoder counts with
the device info), every Reference sent to ``/rig/reference``, and everything noteworthy to
``/rig/event``: start/stop, lock changes, faults, CRC and frame errors (counted and skipped; the
decoder resynchronises at the next delimiter), sample gaps, disconnects and reconnects.

Sessions (docs/protocol.md 7.1): the logger opens the file first (``OUT.part``), then the
handshake with a random session id — which ends anything another session left running on the
device — and gives every segment a random experiment id; a Sample of any other experiment (an
orphan of a killed logger, stale bytes on a reused port) is dropped and counted
(``foreign_samples``, one ``foreign`` event per segment), never recorded. A disconnect is
retried with backoff; after the reconnect the DeviceInfo says whether the device is the same
boot and still runs our experiment: then the gap is recorded and the recording resumes; a
restarted device (``device_restart`` event) or a lost experiment (``experiment_lost``) ends the
segment with its missing samples recorded as a gap — samples of the old run are never mixed with
a new one.

One logger per port: the port is locked for the whole recording (:mod:`pipeline.rig.link`).

Stopping: Ctrl-C or SIGTERM at any moment — handshake, running, waiting for a vanished rig —
stops the experiment on the device (when there is one), finalises the file within about 0.5 s
and returns normally (exit 0). Errors (:class:`LoggerError`, :class:`~pipeline.rig.link.LinkError`) name the port and
what went wrong: no such port, no answer to the handshake, protocol version mismatch, a device
that refuses the experiment.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import platform
import secrets
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline import __version__
from pipeline.logs.params import LogsParams
from pipeline.atomic import check_output
from pipeline.errors import OutputExistsError, RigtwinError
from pipeline.experiments.designs import Design, Segment, design_yaml, plan
from pipeline.logs.writer import STALE_PART, LogWriter
from pipeline.rig import protocol as p
from pipeline.rig import streams as s
from pipeline.rig.link import LinkError, LinkInterrupted, LinkLost, SerialLink

__all__ = ["LoggerError", "LoggerStats", "record", "REFERENCE_WINDOW"]

log = logging.getLogger(__name__)

#: How many samples of references the host keeps ahead of the device.
REFERENCE_WINDOW = 200
HANDSHAKE_TIMEOUT_S = 3.0
SAMPLE_TIMEOUT_S = 5.0
IDLE_END_S = 1.5  # heartbeats but no samples for this long: the experiment has ended
RECONNECT_DEADLINE_S = 30.0


class LoggerError(RigtwinError, RuntimeError):
    """The rig did not do what the protocol says (handshake, version, refusal, silence)."""


@dataclass
class LoggerStats:
    samples: int = 0
    crc_errors: int = 0
    frame_errors: int = 0
    frames_lost: int = 0
    gaps: int = 0
    gap_samples: int = 0
    reconnects: int = 0
    foreign_samples: int = 0  #: samples of another experiment or session, dropped
    device_restarts: int = 0
    segments_done: int = 0
    stopped_by_user: bool = False
    path: str = ""


class _Stop(Exception):
    pass


class _Session:
    def __init__(self, port: str, baud: int, design: Design, design_text: str, out: Path,
                 duration_s: float | None, logs: LogsParams,
                 status: Callable[[dict], None] | None, hover_u_m: Callable[[float], float] | None,
                 force: bool = False) -> None:
        if duration_s is not None:  # the user's duration replaces the design's, per segment
            design = dataclasses.replace(design, duration_s=float(duration_s))
        self.design, self.design_text = design, design_text
        self.segments = plan(design, hover_u_m)
        self.n_samples = design.samples_per_segment
        self._init_link(port, baud, out, logs, status, force)

    def _init_link(self, port: str, baud: int, out: Path, logs: LogsParams,
                   status: Callable[[dict], None] | None, force: bool) -> None:
        """The state of one recording's session: link, codec, counters, writer (also the host loop's)."""
        self.port, self.baud = port, baud
        self.out = out
        self.force = force  # replace an existing OUT.part (record's force)
        self.logs = logs
        self.status = status
        self.stats = LoggerStats(path=str(out))
        self.encoder = p.Encoder()
        self.decoder = p.FrameDecoder(sync=True)  # the port may be joined mid-frame
        self.info: p.DeviceInfo | None = None
        self.stop_requested = threading.Event()
        self.link: SerialLink | None = None
        self.writer: LogWriter | None = None
        self.last = {"psi": 0.0, "phi": 0.0, "psi_ref": 0.0, "phi_ref": 0.0}
        self._pending: list[tuple[p.Message, int]] = []
        self._seen_errors = 0
        self.segment = 0
        self.session_id = secrets.randbits(32) or 1
        self.experiment_id = 0  # the running segment's (0: none)
        self._foreign_in_segment = 0

    # --- link ------------------------------------------------------------------------------
    def send(self, msg: p.Message) -> int:
        seq = self.encoder.next_seq
        self.link.write(self.encoder.encode(msg))
        return seq

    def receive(self, timeout_s: float) -> list[tuple[p.Message, int]]:
        """Messages kept back by a handshake or request first, else what arrives in ``timeout_s``."""
        if self._pending:
            out, self._pending = self._pending, []
            return out
        return self._read_link(timeout_s)

    def _read_link(self, timeout_s: float) -> list[tuple[p.Message, int]]:
        """Messages that arrive on the link within ``timeout_s`` (at least one read)."""
        deadline = time.monotonic() + timeout_s
        while True:
            data = self.link.read()
            msgs = self.decoder.feed(data) if data else []
            self._note_decoder_errors()
            if msgs or time.monotonic() >= deadline:
                return msgs

    def _note_decoder_errors(self) -> None:
        errors = self.decoder.errors
        while self._seen_errors < len(errors):
            text = errors[self._seen_errors]
            self._seen_errors += 1
            kind = "crc_error" if "crc" in text.lower() else "frame_error"
            if kind == "crc_error":
                self.stats.crc_errors += 1
            else:
                self.stats.frame_errors += 1
            self.event(kind, text)
        if len(errors) > 10_000:  # keep memory bounded on a very noisy line
            del errors[:]
            self._seen_errors = 0

    def handshake(self) -> p.DeviceInfo:
        for _attempt in range(3):
            self.send(p.Hello(protocol_version=p.PROTOCOL_VERSION, session_id=self.session_id,
                              host=f"rigtwin/{__version__} {platform.node()}"[:64]))
            deadline = time.monotonic() + HANDSHAKE_TIMEOUT_S / 3
            while time.monotonic() < deadline:
                if self.stop_requested.is_set():
                    raise _Stop
                batch = self._read_link(0.05)
                for i, (msg, seq) in enumerate(batch):
                    if isinstance(msg, p.Nack) and msg.code == p.NackCode.VERSION:
                        raise LoggerError(f"{self.port}: protocol version mismatch: {msg.detail}")
                    if isinstance(msg, p.DeviceInfo):
                        if msg.protocol_version != p.PROTOCOL_VERSION:
                            raise LoggerError(
                                f"{self.port}: protocol version mismatch: the device speaks version "
                                f"{msg.protocol_version}, rigtwin {__version__} speaks {p.PROTOCOL_VERSION}")
                        self._pending.extend(batch[i + 1:])
                        return msg
                    if isinstance(msg, p.Sample):
                        self._pending.append((msg, seq))
        raise LoggerError(f"{self.port}: no answer to the handshake within {HANDSHAKE_TIMEOUT_S:g} s "
                          "(is the rig powered and its firmware running?)")

    def request(self, msg: p.Message, what: str, tries: int = 3) -> None:
        """Send ``msg`` and wait for its Ack, resending up to ``tries`` times (a noisy line can
        eat the Ack; every request is idempotent on the device). A Nack raises naming ``what``."""
        self.ask(msg, what, lambda reply, seq: isinstance(reply, p.Ack) and reply.ack_seq == seq, "acknowledgement",
                 tries)

    def ask(self, msg: p.Message, what: str, answers: Callable[[p.Message, int], bool], answer_name: str,
            tries: int = 3) -> p.Message:
        """Send ``msg`` and return the first reply ``answers(reply, seq)`` accepts, resending up to
        ``tries`` times; a Nack of it raises naming ``what``; the other frames that arrive are kept."""
        for _attempt in range(tries):
            seq = self.send(msg)
            deadline = time.monotonic() + HANDSHAKE_TIMEOUT_S / tries
            while time.monotonic() < deadline:
                if self.stop_requested.is_set():
                    raise _Stop
                batch = self._read_link(0.05)
                for i, (reply, rseq) in enumerate(batch):
                    if answers(reply, seq):
                        self._pending.extend(batch[i + 1:])  # what came with the answer is kept
                        return reply
                    if isinstance(reply, p.Nack) and reply.nack_seq == seq:
                        self.event("nack", f"{what}: {reply.detail}")
                        raise LoggerError(
                            f"{self.port}: the device refused {what}: {p.NackCode(reply.code).name}: {reply.detail}")
                    self._pending.append((reply, rseq))
        raise LoggerError(f"{self.port}: no {answer_name} for {what} within {HANDSHAKE_TIMEOUT_S:g} s")

    def param_status(self, kind: int) -> p.ParamStatus:
        """The device's active parameters of ``kind``: ParamQuery, answered by ParamStatus."""
        return self.ask(p.ParamQuery(kind=kind), f"ParamQuery({kind})",
                        lambda reply, seq: isinstance(reply, p.ParamStatus) and reply.query_seq == seq, "ParamStatus")

    # --- recording -------------------------------------------------------------------------
    def event(self, kind: str, detail: str, k: int = -1, segment: int = -1, count: int = 0) -> None:
        if self.writer is not None:
            self.writer.write(self.ch_event, time.time_ns(),
                              s.EVENT.encode({"kind": kind, "detail": detail, "k": k, "segment": segment, "count": count}))

    def open_writer(self) -> None:
        """Open ``OUT.part`` with the experiment's metadata (before the handshake: a stop during it
        still leaves a finished file)."""
        w = self._open_streams()
        self.ch_exc = w.add_fixed_stream(s.TOPIC_EXCITATION, s.EXCITATION) if self.design.excitation.active else None
        w.add_metadata("experiment", {
            "name": self.design.name, "mode": self.design.mode, "seed": str(self.design.seed),
            "ts": repr(self.design.ts), "segments": str(len(self.segments)),
            "samples_per_segment": str(self.n_samples), "source": "rig",
            "design_yaml": design_yaml(self.design),
        })
        w.add_metadata("host", {"host": platform.node(), "rigtwin_version": __version__, "baud": str(self.baud),
                                "session_id": str(self.session_id)})
        w.add_attachment(f"{self.design.name}.yaml", self.design_text.encode(), "application/yaml")

    def _open_streams(self) -> LogWriter:
        """``OUT.part`` with the sample, reference and event streams (every recording has them)."""
        self.writer = LogWriter(self.out, compression=self.logs.compression, chunk_size=self.logs.chunk_size,
                                flush_interval_s=self.logs.flush_interval_s, fsync_interval_s=self.logs.fsync_interval_s,
                                exclusive=not self.force)
        self.ch_sample = self.writer.add_fixed_stream(s.TOPIC_SAMPLE, s.SAMPLE)
        self.ch_ref = self.writer.add_fixed_stream(s.TOPIC_REFERENCE, s.REFERENCE)
        self.ch_event = self.writer.add_json_stream(s.TOPIC_EVENT, s.EVENT)
        return self.writer

    def write_device(self) -> None:
        self.writer.add_metadata("device", {k: str(v) for k, v in dataclasses.asdict(self.info).items()}
                                 | {"port": self.port})

    def deployed(self) -> dict[str, str]:
        """The device's active controller image (ParamStatus), written to the recording's ``deployed``
        metadata; none active (or no PARAM_BUNDLE) is a :class:`LoggerError`."""
        if not self.info.capabilities & p.Capability.PARAM_BUNDLE:
            raise LoggerError(f"{self.port}: the device runs no uploaded controllers (no PARAM_BUNDLE capability)")
        st = self.param_status(int(p.ParamKind.BUNDLE))
        if not st.loaded:
            raise LoggerError(f"{self.port}: no controller image is active on the device: upload one with "
                              "rigtwin deploy dist/bundle --port PORT")
        meta = {"controller": st.label, "digest": st.digest.hex(), "bytes": str(st.length),
                "crc32": f"{st.crc32:#010x}", "forced": str(bool(st.flags & 1)).lower()}
        self.writer.add_metadata("deployed", meta)
        return meta

    def counts_to_rad(self, enc_psi: int, enc_phi: int) -> tuple[float, float]:
        info = self.info
        return (2 * math.pi * (enc_psi - info.psi_zero_count) / info.counts_per_rev_psi,
                2 * math.pi * (enc_phi - info.phi_zero_count) / info.counts_per_rev_phi)

    def run_segment(self, seg: Segment, experiment_id: int) -> None:
        st = self.stats
        self.segment = seg.index
        n = min(self.n_samples, len(seg.psi_ref))
        if seg.lock_psi is not None:
            self.request(p.Lock(axis=0, locked=1, angle=seg.lock_psi), "locking the elevation")
            self.event("lock", f"elevation locked at {math.degrees(seg.lock_psi):.1f} deg", segment=seg.index)
        if seg.lock_phi is not None:
            self.request(p.Lock(axis=1, locked=1, angle=seg.lock_phi), "locking the azimuth")
            self.event("lock", f"azimuth locked at {math.degrees(seg.lock_phi):.1f} deg", segment=seg.index)
        self.experiment_id, self._foreign_in_segment = experiment_id, 0
        self.request(p.StartExperiment(experiment_id=experiment_id, mode=seg.mode,
                                       ts_us=int(round(self.design.ts * 1e6)), n_samples=n,
                                       u_fixed=float(seg.u_fixed or 0.0),
                                       lock_angle=float(seg.lock_psi or 0.0)), "the experiment")
        sent = min(n, REFERENCE_WINDOW)
        self._exc_last: np.ndarray | None = None  # the excitation last sent (sent again on a change)
        self._send_refs(seg, 0, sent)
        self.event("start", f"segment {seg.index} of {self.design.name}: {n} samples", k=0, segment=seg.index, count=n)
        last_k, last_sample_at, last_hb = -1, time.monotonic(), 0.0
        heartbeat_since_sample = False
        while True:
            if self.stop_requested.is_set():
                raise _Stop
            try:
                msgs = self.receive(0.02)
            except LinkLost as exc:
                if not self._reconnect(str(exc), seg, last_k, n):
                    break
                last_sample_at = time.monotonic()
                continue
            done = False
            for msg, _seq in msgs:
                if isinstance(msg, p.Sample) and msg.experiment_id != experiment_id:
                    self._foreign(msg, seg)
                    continue
                if isinstance(msg, p.StopExperiment) and msg.experiment_id != experiment_id:
                    continue  # the end of another session's experiment
                if isinstance(msg, p.Sample):
                    last_sample_at = time.monotonic()
                    heartbeat_since_sample = False
                    if msg.k != last_k + 1 and last_k >= 0 and msg.k > last_k:
                        missing = msg.k - last_k - 1
                        st.gaps += 1
                        st.gap_samples += missing
                        self.event("gap", f"samples {last_k + 1}..{msg.k - 1} missing", k=last_k + 1,
                                   segment=seg.index, count=missing)
                    last_k = max(last_k, msg.k)
                    self._write_sample(msg, seg.index)
                elif isinstance(msg, p.StopExperiment):
                    reason = p.stop_reason_name(msg.reason)
                    self.event("stop", f"device stopped segment {seg.index}: {reason}", k=last_k, segment=seg.index)
                    if msg.reason != 1:
                        raise LoggerError(f"{self.port}: the device stopped the experiment ({reason})")
                    done = True
                elif isinstance(msg, p.Heartbeat):
                    heartbeat_since_sample = True
                elif isinstance(msg, p.Fault):
                    self.event("fault", f"device fault {msg.code}: {msg.detail}", k=last_k, segment=seg.index)
                elif isinstance(msg, p.Nack):
                    self.event("nack", msg.detail, k=last_k, segment=seg.index)
            st.frames_lost = self.decoder.stats.lost
            if done or last_k >= n - 1:
                break
            sent = max(sent, last_k + 1)  # after a gap: references for the past are useless
            want = min(n, last_k + 1 + REFERENCE_WINDOW)
            now = time.monotonic()
            try:
                if want > sent:
                    self._send_refs(seg, sent, want)
                    sent = want
                if now - last_hb >= 0.5:
                    last_hb = now
                    self.send(p.Heartbeat(time_us=time.monotonic_ns() // 1000))
                    self._report(seg, last_k, n)
            except LinkLost as exc:
                if not self._reconnect(str(exc), seg, last_k, n):
                    break
                last_sample_at = time.monotonic()
                continue
            if last_k >= 0 and heartbeat_since_sample and now - last_sample_at > IDLE_END_S:
                # the device is alive but sends no samples: its end-of-experiment frame (and the
                # last samples) were lost on the line; record the missing tail as a gap
                missing = n - 1 - last_k
                st.gaps += 1
                st.gap_samples += missing
                self.event("gap", f"samples {last_k + 1}..{n - 1} missing: the device went idle", k=last_k + 1,
                           segment=seg.index, count=missing)
                break
            if now - last_sample_at > SAMPLE_TIMEOUT_S:
                raise LoggerError(f"{self.port}: no sample from the device for {SAMPLE_TIMEOUT_S:g} s")
        self.experiment_id = 0
        if self._foreign_in_segment:
            self.event("foreign", f"{self._foreign_in_segment} samples of another experiment or session dropped",
                       segment=seg.index, count=self._foreign_in_segment)
        if seg.lock_psi is not None:
            self.request(p.Lock(axis=0, locked=0, angle=0.0), "unlocking the elevation")
            self.event("unlock", "elevation unlocked", segment=seg.index)
        if seg.lock_phi is not None:
            self.request(p.Lock(axis=1, locked=0, angle=0.0), "unlocking the azimuth")
            self.event("unlock", "azimuth unlocked", segment=seg.index)
        st.segments_done += 1

    def _send_refs(self, seg: Segment, start: int, stop: int) -> None:
        """References (and, on a change, the input excitation) for samples ``start`` to ``stop - 1``;
        an Excitation goes before the Reference of the same k (a lockstep device takes sample k
        when its Reference arrives)."""
        now = time.time_ns()
        exc = seg.excitation
        for k in range(start, stop):
            if exc is not None and (self._exc_last is None or (exc[k] != self._exc_last).any()):
                self._exc_last = exc[k]
                du_m, du_t = float(exc[k, 0]), float(exc[k, 1])
                self.send(p.Excitation(k=k, du_m=du_m, du_t=du_t))
                self.writer.write(self.ch_exc, now, s.EXCITATION.encode_values(k, seg.index, du_m, du_t), sequence=k)
            psi_ref, phi_ref = float(seg.psi_ref[k]), float(seg.phi_ref[k])
            self.send(p.Reference(k=k, psi_ref=psi_ref, phi_ref=phi_ref))
            self.writer.write(self.ch_ref, now, s.REFERENCE.encode_values(k, seg.index, psi_ref, phi_ref), sequence=k)

    def _write_sample(self, msg: p.Sample, segment: int) -> None:
        psi, phi = self.counts_to_rad(msg.enc_psi, msg.enc_phi)
        t = msg.device_time_us * 1e-6
        self.writer.write(
            self.ch_sample, time.time_ns(),
            s.SAMPLE.encode_values(msg.k, segment, msg.flags, t, psi, phi, msg.enc_psi, msg.enc_phi,
                                   msg.u_m, msg.u_t, msg.psi_ref, msg.phi_ref),
            sequence=msg.k,
        )
        self.stats.samples += 1
        self.last = {"psi": psi, "phi": phi, "psi_ref": msg.psi_ref, "phi_ref": msg.phi_ref}

    def _foreign(self, msg: p.Sample, seg: Segment) -> None:
        self.stats.foreign_samples += 1
        self._foreign_in_segment += 1
        if self._foreign_in_segment == 1:
            log.info("%s: dropping samples of experiment %d (ours: %d)", self.port, msg.experiment_id,
                     self.experiment_id)

    def _reconnect(self, why: str, seg: Segment, last_k: int, n: int) -> bool:
        """Reopen the port and redo the handshake; True when the device still runs our experiment
        (the recording resumes), False when it restarted or lost it (the rest of the segment is
        recorded as a gap). A stop request while waiting raises :class:`_Stop`."""
        self.event("disconnect", why, segment=seg.index)

        def waiting(attempt: int) -> None:
            if self.status is not None:
                self.status({"waiting": attempt, "port": self.port})

        try:
            attempts = self.link.reopen(deadline_s=RECONNECT_DEADLINE_S, stop=self.stop_requested, attempt=waiting)
        except LinkInterrupted:
            raise _Stop from None
        self.decoder = p.FrameDecoder(sync=True)  # the port may be joined mid-frame
        self._seen_errors = 0
        self._pending.clear()
        self.stats.reconnects += 1
        first = self.info
        info = self.handshake()
        self.event("reconnect", f"port reopened after {attempts} attempts", segment=seg.index)
        lost = None
        if info.boot_id != first.boot_id or info.device_id != first.device_id:
            self.stats.device_restarts += 1
            lost = ("device_restart", f"the device restarted (boot {first.boot_id:#x} -> {info.boot_id:#x}): "
                                      f"segment {seg.index} ends")
        elif info.experiment_id != self.experiment_id:
            lost = ("experiment_lost", f"the device no longer runs experiment {self.experiment_id} "
                                       f"(it reports {info.experiment_id}): segment {seg.index} ends")
        self.info = info
        if lost is None:
            self._exc_last = None  # frames may have been lost on the line: the next batch resends the excitation
            return True
        self.event(lost[0], lost[1], k=last_k + 1, segment=seg.index)
        missing = n - 1 - last_k
        if missing > 0:
            self.stats.gaps += 1
            self.stats.gap_samples += missing
            self.event("gap", f"samples {last_k + 1}..{n - 1} missing: {lost[0].replace('_', ' ')}", k=last_k + 1,
                       segment=seg.index, count=missing)
        return False

    def _report(self, seg: Segment, last_k: int, n: int) -> None:
        if self.status is None:
            return
        self.status({
            "segment": seg.index, "segments": len(self.segments), "k": last_k + 1, "n": n,
            "ts": self.design.ts, "samples": self.stats.samples, "crc_errors": self.stats.crc_errors,
            "frames_lost": self.decoder.stats.lost, "gaps": self.stats.gap_samples, **self.last,
        })

    def stop_device(self) -> None:
        if self.link is None or not self.link.is_open or self.info is None:
            return
        try:
            self.send(p.StopExperiment(experiment_id=self.experiment_id, reason=0))
            deadline = time.monotonic() + 0.5
            while time.monotonic() < deadline:
                for msg, _ in self._read_link(0.05):
                    if (isinstance(msg, p.Sample) and msg.flags & p.SampleFlags.RUNNING
                            and msg.experiment_id == self.experiment_id and self.experiment_id):
                        self._write_sample(msg, self.segment)
                    if isinstance(msg, (p.Ack, p.StopExperiment)):
                        return
        except (LinkError, OSError):
            pass


def record(port: str, design: Design, design_text: str, out: str | Path, *, baud: int = 921_600,
           duration_s: float | None = None, logs: LogsParams | None = None,
           status: Callable[[dict], None] | None = None, install_signals: bool = True,
           force: bool = False) -> LoggerStats:
    """Run ``design`` on the rig at ``port`` and record it to ``out`` (see the module docstring).

    ``out`` (and ``out.part``) must not exist (unless ``force``), nor be a folder, and must be
    creatable (missing folders are made): checked before the port is touched. ``duration_s`` (finite, > 0) replaces the design's per segment.
    """
    from pipeline.plants.ce150 import CE150Nominal

    out = Path(out)
    _check_out(out, force)
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise LoggerError(f"duration: expected a finite number of seconds > 0, got {duration_s}")
    if baud <= 0:
        raise LoggerError(f"baud: expected a baud rate > 0, got {baud}")
    session = _Session(port, baud, design, design_text, out, duration_s, logs or LogsParams(), status,
                       CE150Nominal().u_m_star, force)
    previous = None
    if install_signals and threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, lambda *_: session.stop_requested.set())
    try:
        session.link = SerialLink(port, baud)  # raises before anything is written: no port, port in use
        session.open_writer()
        try:
            session.info = session.handshake()
            session.write_device()
            if any(seg.mode == p.ExperimentMode.DEPLOYED for seg in session.segments):
                session.deployed()  # which image runs: the recording's "deployed" metadata
            for seg in session.segments:
                session.run_segment(seg, _experiment_id(session.experiment_id))
            session.writer.close()
        except (_Stop, KeyboardInterrupt):
            session.stats.stopped_by_user = True
            session.event("stop", "stopped by the user (Ctrl-C or SIGTERM)")
            session.stop_device()
            session.writer.close()
        except BaseException:
            session.stop_device()
            session.writer.close(rename=False)
            if session.info is None:  # nothing but a header: no answer, wrong version, port trouble
                Path(str(out) + ".part").unlink(missing_ok=True)
            raise
    finally:
        if session.link is not None:
            session.link.release()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    session.stats.frames_lost = session.decoder.stats.lost
    return session.stats


def _experiment_id(previous: int) -> int:
    """A random non-zero 31-bit experiment id, not the previous segment's."""
    while True:
        value = secrets.randbits(31)
        if value and value != previous:
            return value


def _check_out(out: Path, force: bool) -> None:
    """Refuse, before any work, an output that exists (without ``force``), is a folder or cannot be
    created (:func:`pipeline.atomic.check_output`), and a ``OUT.part`` left by another logger
    (running, or stopped: its recording is salvaged with ``rigtwin logs recover``)."""
    check_output(out, force=force)
    part = out.with_name(out.name + ".part")
    if not force and (part.exists() or part.is_symlink()):
        raise OutputExistsError(f"{part}: {STALE_PART}")
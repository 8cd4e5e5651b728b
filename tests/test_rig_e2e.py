"""End to end over a real pseudo-terminal: ``rigtwin log`` <-> ``rigtwin sim-rig``.

Both ends run as separate processes, exactly as a user runs them; the bytes cross a real pty.
"""

from __future__ import annotations

import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline.logs.reader import read_log
from pipeline.logs.recovery import recover
from pipeline.rig.process import start_sim_rig, stop_sim_rig

pytestmark = pytest.mark.slow


def _log_cmd(port: str, experiment: str, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "pipeline.cli", "log", "--port", port, "--experiment", experiment,
            "-o", str(out), "--quiet", *extra]


@pytest.fixture
def sim(tmp_path):
    started = []

    def start(*extra: str, speed: float = 0.0, seed: int = 0):
        proc, port = start_sim_rig(seed, None, speed=speed, extra=list(extra), link_dir=tmp_path)
        started.append(proc)
        return port

    yield start
    for proc in started:
        stop_sim_rig(proc)


class _Lines:
    """The stderr lines of a running logger, read by a thread: :meth:`wait` for one that matches
    (an event to wait for, instead of a fixed sleep)."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc, self.q, self.seen = proc, queue.Queue(), []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.q.put(line)
        self.q.put(None)

    def wait(self, pattern: str, timeout_s: float = 120.0) -> re.Match:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                line = self.q.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"no line matching {pattern!r} within {timeout_s:g} s; saw {self.seen}") from None
            if line is None:
                raise AssertionError(f"the logger ended (rc {self.proc.wait()}) before {pattern!r}; saw {self.seen}")
            self.seen.append(line)
            m = re.search(pattern, line)
            if m:
                return m

    def rest(self, timeout_s: float = 60.0) -> str:
        """Wait for the process to end; all of its stderr."""
        self.proc.wait(timeout=timeout_s)
        while True:
            line = self.q.get(timeout=timeout_s)
            if line is None:
                return "".join(self.seen)
            self.seen.append(line)


def _logging(port: str, experiment: str, out: Path, *extra: str) -> tuple[subprocess.Popen, _Lines]:
    """A logger with its status lines on stderr (no --quiet)."""
    cmd = [a for a in _log_cmd(port, experiment, out, *extra) if a != "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    return proc, _Lines(proc)


RECORDING = r"\s(\d+) samples\s"  # the status line once samples are recorded


def _recording(lines: _Lines, at_least: int = 1) -> int:
    while True:
        n = int(lines.wait(RECORDING).group(1))
        if n >= at_least:
            return n


def _events(data, kind=None):
    ev = data.frame("/rig/event")
    rows = ev.to_dicts()
    return [r for r in rows if kind is None or r["kind"] == kind]


@pytest.mark.parametrize("experiment, duration, segments", [("interactions", 20, 1), ("elevation", 10, 1), ("azimuth", 5, 4)])
def test_each_experiment_records_completely(sim, tmp_path, experiment, duration, segments):
    port = sim()
    out = tmp_path / f"{experiment}.mcap"
    r = subprocess.run(_log_cmd(port, experiment, out, "--duration", str(duration)), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert out.exists() and not out.with_name(out.name + ".part").exists()
    data = read_log(out)
    sample = data.frame("/rig/sample")
    n = int(round(duration / 0.05))
    assert sample.height == n * segments
    for seg in range(segments):
        ks = sample.filter(sample["segment"] == seg)["k"].to_list()
        assert ks == list(range(n)), f"segment {seg}: samples missing or out of order"
    assert data.frame("/rig/reference").height == n * segments
    meta = dict(data.metadata)
    assert meta["experiment"]["name"] == experiment and meta["device"]["firmware"].startswith("rigtwin-virtual/")
    assert int(meta["device"]["protocol_version"]) == 5 and "host" in meta["host"]
    assert data.attachment_names == [f"{experiment}.yaml"]
    assert len(_events(data, "start")) == segments and len(_events(data, "stop")) == segments
    assert _events(data, "gap") == [] and _events(data, "crc_error") == []
    # angles come from encoder counts: a whole number of encoder steps
    cpr = int(meta["device"]["counts_per_rev_psi"])
    assert np.array_equal(sample["enc_psi"].to_numpy() - int(meta["device"]["psi_zero_count"]),
                          np.round(sample["psi"].to_numpy() * cpr / (2 * np.pi)).astype(np.int64))
    if experiment == "elevation":
        # the azimuth is locked at 0: only encoder noise (a few counts) moves the reading
        assert np.max(np.abs(sample["enc_phi"].to_numpy() - int(meta["device"]["phi_zero_count"]))) <= 3
        assert np.allclose(sample["u_t"].to_numpy(), 0.03, atol=1e-6)  # the constant tail input u_T0
    if experiment == "interactions":
        # the controller lifts the helicopter off the lower stop towards the reference
        assert sample["psi"][-1] > np.radians(-40)
    assert "recorded" in r.stderr and "0 frames lost" in r.stderr


def test_sigint_finalizes(sim, tmp_path):
    port = sim(speed=5.0)
    out = tmp_path / "int.mcap"
    proc, lines = _logging(port, "interactions", out)
    _recording(lines, 50)
    proc.send_signal(signal.SIGINT)
    err = lines.rest()
    assert proc.returncode == 0, err
    assert out.exists() and not out.with_name(out.name + ".part").exists()
    data = read_log(out)
    assert data.indexed and data.frame("/rig/sample").height >= 50
    assert any("stopped by the user" in e["detail"] for e in _events(data, "stop"))
    assert "stopped by the user" in err


def test_sigterm_finalizes(sim, tmp_path):
    port = sim(speed=5.0)
    out = tmp_path / "term.mcap"
    proc, lines = _logging(port, "elevation", out)
    _recording(lines, 20)
    proc.send_signal(signal.SIGTERM)
    err = lines.rest()
    assert proc.returncode == 0, err
    assert read_log(out).frame("/rig/sample").height >= 20


def test_sigkill_then_recover_keeps_what_was_flushed(sim, tmp_path):
    """kill -9 loses at most the samples after the last flush: samples the logger reported a whole
    status period (5 s) before the kill — five flush intervals — are in the recovered file."""
    port = sim(speed=10.0)
    out = tmp_path / "kill.mcap"
    proc, lines = _logging(port, "interactions", out)
    first = _recording(lines, 1)
    lines.wait(RECORDING)  # the next status line: 5 s later
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    part = out.with_name(out.name + ".part")
    assert part.exists() and not out.exists()
    # a new logger with the same -o must not truncate the killed one's recording
    kept = part.read_bytes()
    r = subprocess.run(_log_cmd(port, "interactions", out), capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        f"rigtwin: error: {part}: exists: the recording of another logger, running or stopped "
        "(`rigtwin logs recover` salvages it); remove it or pass --force"]
    assert part.read_bytes() == kept and not out.exists()
    fixed = tmp_path / "fixed.mcap"
    result = recover(part, fixed)
    assert result.exit_code in (0, 3)
    sample = read_log(fixed).frame("/rig/sample")
    assert sample["k"].to_list() == list(range(sample.height)), "a gap-free prefix"
    assert sample.height >= first


def test_corrupt_line_records_with_counted_losses(sim, tmp_path):
    port = sim("--corrupt-rate", "1e-3", seed=3)
    out = tmp_path / "noisy.mcap"
    r = subprocess.run(_log_cmd(port, "interactions", out, "--duration", "60"), capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    data = read_log(out)
    sample = data.frame("/rig/sample")
    n = 1200
    crc_events = _events(data, "crc_error") + _events(data, "frame_error")
    gaps = _events(data, "gap")
    missing = sum(g["count"] for g in gaps)
    assert crc_events, "a 1e-3 bit-flip rate over ~60 kB must corrupt some frames"
    assert sample.height + missing == n  # every sample is either recorded or counted as missing
    assert 0.8 * n < sample.height < n
    ks = sample["k"].to_numpy()
    assert np.all(np.diff(ks) > 0)  # no duplicates, no sample accepted out of order


def test_drop_after_gives_logged_gap_and_resumes(sim, tmp_path):
    port = sim("--drop-after", "1.0", "--drop-pause", "1.0", speed=20.0)
    out = tmp_path / "drop.mcap"
    r = subprocess.run(_log_cmd(port, "interactions", out, "--duration", "100"), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    data = read_log(out)
    assert _events(data, "disconnect") and _events(data, "reconnect")
    gaps = _events(data, "gap")
    assert gaps and gaps[0]["count"] > 5
    sample = data.frame("/rig/sample")
    ks = sample["k"].to_numpy()
    assert ks[-1] == 1999  # resumed and ran to the end
    assert sample.height + sum(g["count"] for g in gaps) == 2000


@pytest.mark.parametrize("args, pattern", [
    (["--port", "/dev/does-not-exist", "--experiment", "interactions"], r"/dev/does-not-exist: no such serial port"),
    (["--port", "PTY", "--experiment", "nope.yaml"], r"nope.yaml: no such design file"),
])
def test_logger_errors_are_one_line(sim, tmp_path, args, pattern):
    import re

    args = [a if a != "PTY" else sim() for a in args]
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", "log", *args, "-o", str(tmp_path / "x.mcap"), "-q"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and re.search(pattern, lines[0]), r.stderr
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "x.mcap.part").exists()


def test_no_answer_to_handshake(tmp_path):
    """A pty nobody answers on: the logger gives up with a clear error."""
    master, slave = os.openpty()
    try:
        port = os.ttyname(slave)
        r = subprocess.run([sys.executable, "-m", "pipeline.cli", "log", "--port", port, "--experiment", "interactions",
                            "-o", str(tmp_path / "x.mcap"), "-q"], capture_output=True, text=True, timeout=60)
    finally:
        os.close(master)
        os.close(slave)
    assert r.returncode == 2
    assert "no answer to the handshake" in r.stderr and port in r.stderr
    assert not (tmp_path / "x.mcap").exists()


def test_dump_truth_round_trips(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", "sim-rig", "--dump-truth"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    from pipeline.plants.base import dump_params, load_params
    from pipeline.plants.ce150 import CE150TruthParams

    path = tmp_path / "truth.yaml"
    path.write_text(r.stdout)
    params = load_params(CE150TruthParams, path, str(path))
    assert params == CE150TruthParams() and dump_params(params) == r.stdout


def test_parameter_upload_over_the_pty(sim):
    """Chunked upload of controller gains: every chunk acknowledged, the blob CRC checked."""
    import json as _json
    import zlib

    import serial

    from pipeline.rig import protocol as p

    port = sim()
    ser = serial.Serial(port, timeout=0.05)
    enc, dec = p.Encoder(), p.FrameDecoder()

    def ask(msg, timeout=3.0):
        seq = enc.next_seq
        ser.write(enc.encode(msg))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for reply, _ in dec.feed(ser.read(ser.in_waiting or 1)):
                if isinstance(reply, p.Ack) and reply.ack_seq == seq:
                    return reply
                if isinstance(reply, p.Nack) and reply.nack_seq == seq:
                    return reply
        raise AssertionError(f"no answer to {msg}")

    ser.write(enc.encode(p.Hello(protocol_version=p.PROTOCOL_VERSION, session_id=5, host="t")))  # open a session
    deadline = time.monotonic() + 10
    while not any(isinstance(m, p.DeviceInfo) for m, _ in dec.feed(ser.read(ser.in_waiting or 1))):
        assert time.monotonic() < deadline, "no DeviceInfo"
    blob = _json.dumps({"kp_psi": 0.25, "ki_psi": 0.1, "kd_psi": 0.2}).encode()
    chunks = [blob[i:i + 16] for i in range(0, len(blob), 16)]
    assert len(chunks) > 2
    assert isinstance(ask(p.ParamBegin(upload_id=7, kind=0, total_len=len(blob), crc32=zlib.crc32(blob))), p.Ack)
    for i, c in enumerate(chunks):
        assert isinstance(ask(p.ParamChunk(upload_id=7, offset=16 * i, data=c)), p.Ack)
    assert isinstance(ask(p.ParamEnd(upload_id=7)), p.Ack)
    # a wrong whole-blob CRC is refused with the CRC code
    assert isinstance(ask(p.ParamBegin(upload_id=8, kind=0, total_len=len(blob), crc32=zlib.crc32(blob) ^ 1)), p.Ack)
    for i, c in enumerate(chunks):
        ask(p.ParamChunk(upload_id=8, offset=16 * i, data=c))
    nack = ask(p.ParamEnd(upload_id=8))
    assert isinstance(nack, p.Nack) and nack.code == p.NackCode.CRC
    # gains that are not the controller's are refused naming the key
    bad = _json.dumps({"kp_psii": 1.0}).encode()
    ask(p.ParamBegin(upload_id=9, kind=0, total_len=len(bad), crc32=zlib.crc32(bad)))
    ask(p.ParamChunk(upload_id=9, offset=0, data=bad))
    nack = ask(p.ParamEnd(upload_id=9))
    assert isinstance(nack, p.Nack) and nack.code == p.NackCode.BAD_VALUE and "kp_psii" in nack.detail
    # docs/protocol.md 7.6: a retransmitted chunk is taken again, a gap or a chunk past total_len is
    # Nack(LENGTH), ParamEnd before every byte is Nack(LENGTH) and a repeated ParamEnd gets its answer again
    assert isinstance(ask(p.ParamBegin(upload_id=10, kind=0, total_len=len(blob), crc32=zlib.crc32(blob))), p.Ack)
    assert isinstance(ask(p.ParamChunk(upload_id=10, offset=0, data=chunks[0])), p.Ack)
    assert isinstance(ask(p.ParamChunk(upload_id=10, offset=0, data=chunks[0])), p.Ack)  # its Ack was lost
    gap = ask(p.ParamChunk(upload_id=10, offset=32, data=chunks[2]))
    assert isinstance(gap, p.Nack) and gap.code == p.NackCode.LENGTH
    past = ask(p.ParamChunk(upload_id=10, offset=16, data=blob[16:] + b"x"))
    assert isinstance(past, p.Nack) and past.code == p.NackCode.LENGTH
    early = ask(p.ParamEnd(upload_id=10))
    assert isinstance(early, p.Nack) and early.code == p.NackCode.LENGTH and early.detail == ask(p.ParamEnd(upload_id=10)).detail
    assert isinstance(ask(p.ParamBegin(upload_id=11, kind=0, total_len=0, crc32=0)), p.Nack)  # nothing to upload
    # a controller image whose plant field is empty: the device's loader refuses it, naming the field
    from pipeline.control.image import IMAGE_VERSION

    image = (b"RTCI" + IMAGE_VERSION.to_bytes(2, "little") + b"\x02\x02" + (50_000).to_bytes(4, "little") + bytes(56)
             + bytes(4))
    image += zlib.crc32(image).to_bytes(4, "little")
    assert isinstance(ask(p.ParamBegin(upload_id=12, kind=1, total_len=len(image), crc32=zlib.crc32(image))), p.Ack)
    assert isinstance(ask(p.ParamChunk(upload_id=12, offset=0, data=image)), p.Ack)
    refused = ask(p.ParamEnd(upload_id=12))
    assert isinstance(refused, p.Nack) and refused.code == p.NackCode.BAD_VALUE, refused
    assert refused.detail.startswith("image: plant: refused by the device's loader"), refused.detail
    # mode 4 without an active image: BAD_STATE
    start = ask(p.StartExperiment(experiment_id=99, mode=4, ts_us=50_000, n_samples=10, u_fixed=0.0, lock_angle=0.0))
    assert isinstance(start, p.Nack) and start.code == p.NackCode.BAD_STATE and "no controller image" in start.detail
    ser.close()


def test_protocol_version_mismatch(tmp_path):
    """A device that answers the handshake with another protocol version: a clear error."""
    import threading

    from pipeline.rig import protocol as p

    master, slave = os.openpty()
    import tty

    tty.setraw(slave)
    stop = threading.Event()

    def device():
        dec, enc = p.FrameDecoder(), p.Encoder()
        os.set_blocking(master, False)
        while not stop.is_set():
            try:
                data = os.read(master, 4096)
            except (BlockingIOError, OSError):
                time.sleep(0.01)
                continue
            for msg, _ in dec.feed(data):
                if isinstance(msg, p.Hello):
                    os.write(master, enc.encode(p.DeviceInfo(
                        protocol_version=6, firmware="future", device_id="x", ts_us=50_000, counts_per_rev_psi=4096,
                        counts_per_rev_phi=4096, psi_zero_count=0, phi_zero_count=0, max_rate_hz=1000, capabilities=0,
                        boot_id=1, experiment_id=0)))

    t = threading.Thread(target=device, daemon=True)
    t.start()
    try:
        r = subprocess.run([sys.executable, "-m", "pipeline.cli", "log", "--port", os.ttyname(slave), "--experiment",
                            "interactions", "-o", str(tmp_path / "x.mcap"), "-q"], capture_output=True, text=True, timeout=60)
    finally:
        stop.set()
        t.join(timeout=2)
        os.close(master)
        os.close(slave)
    assert r.returncode == 2
    assert "protocol version mismatch: the device speaks version 6" in r.stderr and "speaks 5" in r.stderr
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "x.mcap.part").exists()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sim_rig_ends_cleanly_on_signals(tmp_path, sig):
    proc, port = start_sim_rig(0, None, speed=1.0, link_dir=tmp_path)
    assert os.path.islink(port) and os.path.exists(port)
    proc.send_signal(sig)
    proc.wait(timeout=10)
    assert proc.returncode == 0, proc.stderr.read()
    assert not os.path.lexists(port)  # the port's symlink is gone
    assert "Traceback" not in proc.stderr.read()


# --- sessions: a recording holds only its own samples (docs/protocol.md 7.1) --------------------


def _own_samples_only(data, n_per_segment: int | None = None) -> None:
    """Every recorded sample is of this recording: its reference is the one this logger sent for
    that k (an orphaned experiment follows another logger's references), k rises by 1 from 0."""
    sample, ref = data.frame("/rig/sample"), data.frame("/rig/reference")
    for seg in sorted(set(sample["segment"].to_list())):
        s = sample.filter(sample["segment"] == seg)
        r = ref.filter(ref["segment"] == seg)
        sent = dict(zip(r["k"].to_list(), zip(r["psi_ref"].to_list(), r["phi_ref"].to_list())))
        ks = s["k"].to_list()
        assert ks == sorted(set(ks)) and ks[0] == 0
        if n_per_segment is not None:
            assert ks == list(range(n_per_segment))
        # the device applies the latest reference with index <= k: the first samples may still
        # hold the previous one, from k = 1 on each sample's reference was sent for some k' <= k
        got = list(zip(s["psi_ref"].to_list(), s["phi_ref"].to_list()))
        values = set(sent.values())
        assert all(np.allclose(g, min(values, key=lambda v: abs(v[0] - g[0]) + abs(v[1] - g[1])), atol=1e-6)
                   for g in got[1:])


def test_a_killed_loggers_orphan_is_never_recorded(sim, tmp_path):
    """kill -9 a logger mid-experiment (the device goes on streaming it), then record again on the
    same port: the new handshake ends the orphan, its samples are dropped, the new file holds only
    its own experiment, complete."""
    port = sim(speed=2.0)
    first, lines = _logging(port, "interactions", tmp_path / "first.mcap")
    _recording(lines, 20)
    os.kill(first.pid, signal.SIGKILL)
    first.wait(timeout=10)
    out = tmp_path / "second.mcap"
    r = subprocess.run(_log_cmd(port, "elevation", out, "--duration", "5"), capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    data = read_log(out)
    _own_samples_only(data, n_per_segment=100)
    assert _events(data, "gap") == []
    assert np.allclose(data.frame("/rig/sample")["u_t"].to_numpy(), 0.03, atol=1e-6)  # elevation's u_T0 throughout


def test_a_restarted_rig_is_a_device_restart_and_a_gap(tmp_path):
    """The virtual rig is killed mid-experiment and a new one takes its port: the logger's
    reconnect sees another boot id, records a device_restart event and the rest of the segment as
    a gap, and never records the new device's samples as the old run's."""
    link = tmp_path / "rigs"
    link.mkdir()
    rig, port = start_sim_rig(0, None, speed=2.0, link_dir=link)
    second = None
    try:
        out = tmp_path / "restart.mcap"
        proc, lines = _logging(port, "interactions", out, "--duration", "60")
        _recording(lines, 20)
        rig.kill()
        rig.wait(timeout=10)
        lines.wait(r"waiting for the rig")
        second, port2 = start_sim_rig(1, None, speed=2.0, link_dir=link)
        assert port2 == port
        err = lines.rest(timeout_s=120)
        assert proc.returncode == 0, err
    finally:
        stop_sim_rig(rig)
        if second is not None:
            stop_sim_rig(second)
    data = read_log(out)
    restarts = _events(data, "device_restart")
    assert len(restarts) == 1 and "restarted" in restarts[0]["detail"]
    sample = data.frame("/rig/sample")
    gaps = _events(data, "gap")
    assert sample.height + sum(g["count"] for g in gaps) == 1200  # every sample recorded or counted missing
    assert sample["k"].to_list() == list(range(sample.height))  # the old run's prefix, nothing after
    _own_samples_only(data)


def test_two_loggers_on_one_port(sim, tmp_path):
    """The second logger is refused at once with one line naming the first one's pid, and the first
    recording is not disturbed."""
    port = sim(speed=2.0)
    out = tmp_path / "first.mcap"
    first, lines = _logging(port, "interactions", out)
    _recording(lines, 10)
    r = subprocess.run(_log_cmd(port, "elevation", tmp_path / "second.mcap"), capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and f"the port is in use (pid {first.pid})" in err[0], r.stderr
    assert not (tmp_path / "second.mcap").exists() and not (tmp_path / "second.mcap.part").exists()
    _recording(lines, 40)  # still recording after the refusal
    first.send_signal(signal.SIGINT)
    assert lines.rest() and first.returncode == 0
    data = read_log(out)
    bad = [e for e in _events(data) if e["kind"] in ("gap", "crc_error", "frame_error")]
    assert bad == [], bad
    _own_samples_only(data)


def test_sigterm_while_waiting_for_the_rig_finalizes(sim, tmp_path):
    """The rig vanishes for longer than anyone waits: SIGTERM during the reconnect backoff ends the
    wait, the file is finalised with what was recorded, exit 0."""
    port = sim("--drop-after", "1.0", "--drop-pause", "60", speed=5.0)
    out = tmp_path / "waiting.mcap"
    proc, lines = _logging(port, "interactions", out)
    lines.wait(r"waiting for the rig on .* \(attempt \d+\)")
    proc.send_signal(signal.SIGTERM)
    err = lines.rest(timeout_s=10)  # the backoff's sleeps end at once on the stop request
    assert proc.returncode == 0, err
    assert out.exists() and not out.with_name(out.name + ".part").exists()
    data = read_log(out)
    assert _events(data, "disconnect") and any("stopped by the user" in e["detail"] for e in _events(data, "stop"))
    assert data.frame("/rig/sample").height > 0


def test_input_excitation_is_added_to_the_onboard_controller_output(sim, tmp_path):
    """Protocol 7.10 end to end: the logger sends the design's PRBS as Excitation frames (one per
    change, recorded on /rig/excitation), and the device applies exactly clip(controller + offset):
    the data-collection controller replayed on the recorded angles and references, plus the held
    offset, gives every recorded input to float32 rounding."""
    import dataclasses

    from pipeline.experiments.controller import DataCollectionController
    from pipeline.experiments.designs import load_design, plan
    from pipeline.plants.ce150 import CE150Nominal

    port = sim()
    out = tmp_path / "interactions.mcap"
    r = subprocess.run(_log_cmd(port, "interactions", out, "--duration", "20"), capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    data = read_log(out)
    sample, exc = data.frame("/rig/sample"), data.frame("/rig/excitation")
    n = sample.height
    planned = plan(dataclasses.replace(load_design("interactions")[0], duration_s=20.0))[0].excitation
    ks = exc["k"].to_numpy()
    changes = np.flatnonzero(np.r_[True, np.any(planned[1:] != planned[:-1], axis=1)])
    assert np.array_equal(ks, changes) and 0 < len(ks) < n / 2  # one frame per PRBS change, not per sample
    held = np.zeros((n, 2))
    for k, du_m, du_t in zip(ks, exc["du_m"].to_numpy(), exc["du_t"].to_numpy()):
        held[k:] = (du_m, du_t)
    assert np.allclose(held, planned, atol=1e-8)
    ctrl = DataCollectionController(CE150Nominal(), 0.05)
    cols = [sample[c].to_numpy() for c in ("psi", "phi", "psi_ref", "phi_ref", "u_m", "u_t")]
    expected = np.array([ctrl.step(float(a), float(b), float(c), float(d), 0, 0.0) for a, b, c, d in zip(*cols[:4])])
    expected = np.clip(expected + held, -1.0, 1.0)
    applied = np.stack(cols[4:], axis=1)
    assert np.max(np.abs(applied - expected)) < 1e-6
    assert np.max(np.abs(applied - np.clip(expected - held, -1, 1))) > 0.04  # the offset is really there


def test_a_link_waiting_for_its_rig_does_not_lock_the_pty_that_reuses_its_number(tmp_path, monkeypatch):
    """pipeline.rig.link: the port as named stays locked while a lost rig is awaited, the device it
    resolved to does not — a pseudo-terminal's number goes to the next one opened, and another rig's
    logger must get it (the restarted-rig test and a study ran side by side and collided on exactly
    this). The waiting link takes the name's new device when the name comes back."""
    import threading

    from pipeline.rig.link import LinkError, PortInUseError, SerialLink

    monkeypatch.setenv("RIGTWIN_LOCK_DIR", str(tmp_path / "locks"))
    master, slave = os.openpty()
    dead = os.ttyname(slave)
    name = tmp_path / "rig"
    name.symlink_to(dead)
    waiting = SerialLink(str(name))
    with pytest.raises(PortInUseError):  # the same device by another name, while open
        SerialLink(dead)
    name.unlink()  # the rig is gone, and its name with it
    waiting.close()  # as after LinkLost: the port is closed, the locks stay
    os.close(slave)
    os.close(master)
    stop, result, trying = threading.Event(), {}, threading.Event()

    def reopen() -> None:
        try:
            result["attempts"] = waiting.reopen(deadline_s=60, stop=stop, attempt=lambda n: trying.set())
        except LinkError as exc:
            result["error"] = exc

    thread = threading.Thread(target=reopen, daemon=True)
    thread.start()
    assert trying.wait(30)  # the link is waiting for its rig
    m2, s2 = os.openpty()  # the lowest free number: usually the dead one's (not when another test took it)
    m3 = s3 = -1
    try:
        other = SerialLink(os.ttyname(s2))  # another rig's logger is not refused by the waiting link
        m3, s3 = os.openpty()
        name.symlink_to(os.ttyname(s3))  # the restarted rig takes the name
        thread.join(timeout=60)
        assert not thread.is_alive() and "error" not in result, result
        assert os.path.realpath(name) == os.ttyname(s3) and waiting.is_open
        other.release()
        waiting.release()
    finally:
        stop.set()
        for fd in (s2, m2, s3, m3):
            if fd >= 0:
                os.close(fd)

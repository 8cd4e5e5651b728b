"""Host in the loop (protocol version 5, docs/protocol.md 7.8) against the real virtual rig over a pty.

* run_host_loop in lockstep (sim-rig --speed 0): every sample answered, the input the host
  sent for sample k is what the device applied at k + 1 (after its clipping), no sample late,
  and the MCAP holds the same samples and inputs as the returned arrays.
* The watchdog at real time (--speed 1): a raw host answers the first samples and then goes
  silent; the device holds the last input with HOST_LATE for ceil(0.25 s / Ts) - 1 samples and
  then switches the inputs off and ends the experiment with reason WATCHDOG. The test waits for
  frames, never for a fixed time.
* Inputs outside a mode-3 experiment and inputs for samples not sent yet are refused.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from pipeline.logs.reader import read_log
from pipeline.rig import protocol as p
from pipeline.rig.hostloop import run_host_loop
from pipeline.rig.logger import LoggerError
from pipeline.rig.process import start_sim_rig, stop_sim_rig

pytestmark = pytest.mark.slow


@pytest.fixture
def sim(tmp_path):
    started = []

    def start(speed: float = 0.0, seed: int = 0) -> str:
        proc, port = start_sim_rig(seed, None, speed=speed, link_dir=tmp_path)
        started.append(proc)
        return port

    yield start
    for proc in started:
        stop_sim_rig(proc)


def test_host_loop_in_lockstep_applies_each_input_one_sample_later(sim, tmp_path) -> None:
    port = sim(speed=0.0)
    n = 120
    ref = np.column_stack([np.full(n, 0.2), np.full(n, 0.1)])
    sent: dict[int, tuple[float, float]] = {}

    def step(y: np.ndarray, r: np.ndarray) -> np.ndarray:  # a proportional law around the hover input
        u = np.array([0.45 + 1.5 * (r[0] - y[0]), 2.0 * (r[1] - y[1])])
        sent[len(sent)] = (float(np.float32(u[0])), float(np.float32(u[1])))
        return u

    out = tmp_path / "loop.mcap"
    res = run_host_loop(port, step, ref, out, ts=0.05, name="p-law", install_signals=False)
    assert res.late == 0 and res.stats.frames_lost == 0 and res.stats.crc_errors == 0
    assert np.isfinite(res.y).all() and res.u.shape == (n, 2)
    assert tuple(res.u[0]) == (0.0, 0.0)  # sample 0: rotors from rest
    for k in range(n - 1):  # the device clips to its hardware range; otherwise Input(k) is u(k + 1)
        assert res.u[k + 1, 0] == pytest.approx(min(max(sent[k][0], -1.0), 1.0), abs=1e-6), k
    assert not np.allclose(res.y[-1], res.y[0])  # the plant moved under the host's inputs
    data = read_log(out)
    samples, inputs = data.frame("/rig/sample"), data.frame("/rig/input")
    assert samples.height == n and inputs.height == n - 1
    np.testing.assert_allclose(samples["psi"].to_numpy(), res.y[:, 0])
    np.testing.assert_allclose(inputs["u_m"].to_numpy(), [sent[k][0] for k in range(n - 1)], rtol=1e-6)
    assert samples["psi_ref"].to_numpy()[-1] == pytest.approx(0.2)
    with pytest.raises(LoggerError, match="reference: expected"):
        run_host_loop(port, step, ref[:, :1], tmp_path / "bad.mcap", ts=0.05, install_signals=False)


def _open(port: str):
    import serial

    ser = serial.Serial(port, timeout=0.05)
    enc, dec = p.Encoder(), p.FrameDecoder()

    def frames(deadline_s: float = 10.0):
        deadline = time.monotonic() + deadline_s
        while time.monotonic() < deadline:
            yield from dec.feed(ser.read(ser.in_waiting or 1))
        raise AssertionError("the device went silent")

    ser.write(enc.encode(p.Hello(protocol_version=p.PROTOCOL_VERSION, session_id=9, host="test")))
    info = next(m for m, _ in frames() if isinstance(m, p.DeviceInfo))
    return ser, enc, frames, info


def test_watchdog_switches_the_inputs_off_when_the_host_goes_silent(sim) -> None:
    port = sim(speed=1.0)
    ser, enc, frames, info = _open(port)
    assert info.capabilities & p.Capability.HOST_INPUT and info.protocol_version == 5
    ser.write(enc.encode(p.Input(k=0, u_m=0.5, u_t=0.0)))  # no experiment: refused
    start = p.StartExperiment(experiment_id=77, mode=3, ts_us=50_000, n_samples=0, u_fixed=0.0, lock_angle=0.0)
    ser.write(enc.encode(start))
    answered, samples, stop, nacks = 4, [], None, []
    for msg, _ in frames():
        if isinstance(msg, p.Nack):
            nacks.append(msg)
        if isinstance(msg, p.Sample) and msg.experiment_id == 77:
            samples.append(msg)
            if msg.k < answered:
                ser.write(enc.encode(p.Input(k=msg.k, u_m=0.6, u_t=-0.1 * msg.k)))
            if msg.k == answered:  # an input for a sample not sent yet is refused
                ser.write(enc.encode(p.Input(k=msg.k + 3, u_m=0.6, u_t=0.0)))
        if isinstance(msg, p.StopExperiment) and msg.experiment_id == 77:
            stop = msg
            break
    ser.close()
    assert stop.reason == p.StopReason.WATCHDOG
    watchdog = math.ceil(p.WATCHDOG_S / 0.05 - 1e-9)
    late = [s for s in samples if s.flags & p.SampleFlags.HOST_LATE]
    # a sample answered in time applies the input from the next sample on; at real time on a busy
    # machine one of the first may be late, so only the answered ones are checked
    for s in samples[1:answered + 1]:
        if not s.flags & p.SampleFlags.HOST_LATE:
            assert (s.u_m, s.u_t) == pytest.approx((0.6, -0.1 * (s.k - 1)), abs=1e-6)
    # after the host went silent: the last input held with HOST_LATE, then the inputs off and the
    # stop — the run of late samples at the end is one short of the watchdog
    run = 0
    while run < len(samples) and samples[-1 - run].flags & p.SampleFlags.HOST_LATE:
        run += 1
    assert run == watchdog - 1 and len(late) >= run and len(samples) > run
    before = samples[-1 - run]
    assert all((s.u_m, s.u_t) == (before.u_m, before.u_t) for s in samples[-run:])
    assert samples[-1].k <= answered + watchdog
    codes = [n.code for n in nacks]
    assert p.NackCode.BAD_STATE in codes and p.NackCode.BAD_VALUE in codes


def test_the_rig_over_the_protocol_is_the_truth_with_one_sample_of_delay(sim, tmp_path) -> None:
    """The virtual rig in lockstep, driven over the pty, gives bit for bit what the truth plant
    gives in a plain loop in which each input (rounded to float32, as the Input message carries
    it) acts one sample after the measurement it answers: the protocol path adds the host's
    computation delay and nothing else."""
    from pipeline.plants.ce150 import CE150TruthParams, TruthRig

    port = sim(speed=0.0, seed=3)
    n = 200
    ref = np.column_stack([0.3 * np.sin(np.arange(n) * 0.05), 0.2 * np.cos(np.arange(n) * 0.03)])

    def law(y: np.ndarray, r: np.ndarray) -> np.ndarray:
        return np.clip(np.array([0.5 + 2.0 * (r[0] - y[0]), 1.5 * (r[1] - y[1])]), -1.0, 1.0)

    res = run_host_loop(port, law, ref, tmp_path / "truth.mcap", ts=0.05, install_signals=False)
    rig = TruthRig(CE150TruthParams(), seed=3, ts=0.05)
    rig.reset()
    counts, y, u, pending = np.zeros((n, 2), dtype=np.int64), np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(2)
    for k in range(n):
        counts[k] = rig.read_encoders()
        y[k] = rig.counts_to_rad(*counts[k])
        u[k] = rig.apply(pending)
        pending = law(res.y[k], ref[k]).astype(np.float32).astype(float)
        rig.advance()
    recorded = read_log(tmp_path / "truth.mcap").frame("/rig/sample")
    np.testing.assert_array_equal(recorded[["enc_psi", "enc_phi"]].to_numpy(), counts)  # the same encoder counts
    np.testing.assert_allclose(res.y, y, rtol=0, atol=1e-12)  # the host's count-to-angle conversion
    np.testing.assert_allclose(res.u, u, rtol=0, atol=1e-7)  # Sample.u_* are float32 too
    assert np.ptp(y[:, 0]) > 0.05  # the plant did move


def test_excitation_is_refused_outside_modes_0_to_2_and_when_not_finite(sim) -> None:
    """Protocol 7.10 over the raw protocol: in IDLE and in a mode-3 experiment an Excitation gets
    Nack(BAD_STATE); in mode 0 a non-finite one Nack(BAD_VALUE) and the offset in effect stays:
    every input is the controller's output (replayed on the samples) plus (0.2, -0.2)."""
    from pipeline.experiments.controller import DataCollectionController
    from pipeline.plants.ce150 import CE150Nominal

    port = sim()
    ser, enc, frames, _info = _open(port)
    stream = frames(30.0)

    def until(done):
        got = []
        for msg, _ in stream:
            got.append(msg)
            if done(msg):
                return got

    def start(eid: int, mode: int) -> bytes:
        return enc.encode(p.StartExperiment(experiment_id=eid, mode=mode, ts_us=50_000, n_samples=3, u_fixed=0.0,
                                            lock_angle=0.0))

    ser.write(enc.encode(p.Excitation(k=0, du_m=0.1, du_t=0.0)))  # IDLE
    idle = [m for m in until(lambda m: isinstance(m, p.Nack)) if isinstance(m, p.Nack)]
    ser.write(start(5, 3) + enc.encode(p.Excitation(k=0, du_m=0.1, du_t=0.0)))  # host input
    host = [m for m in until(lambda m: isinstance(m, p.Nack)) if isinstance(m, p.Nack)]
    ser.write(enc.encode(p.StopExperiment(experiment_id=5, reason=0)))
    until(lambda m: isinstance(m, p.StopExperiment) and m.experiment_id == 5)
    ser.write(start(6, 0) + enc.encode(p.Excitation(k=0, du_m=0.2, du_t=-0.2))
              + enc.encode(p.Excitation(k=1, du_m=math.nan, du_t=0.0))
              + b"".join(enc.encode(p.Reference(k=k, psi_ref=0.0, phi_ref=0.0)) for k in range(3)))
    run = until(lambda m: isinstance(m, p.StopExperiment) and m.experiment_id == 6)
    ser.close()
    assert [n.code for n in idle] == [p.NackCode.BAD_STATE] and "mode 0, 1 or 2" in idle[0].detail
    assert [n.code for n in host] == [p.NackCode.BAD_STATE]
    nacks = [m for m in run if isinstance(m, p.Nack)]
    assert [n.code for n in nacks] == [p.NackCode.BAD_VALUE] and "finite" in nacks[0].detail
    samples = [m for m in run if isinstance(m, p.Sample) and m.experiment_id == 6]
    assert [s.k for s in samples] == [0, 1, 2]
    ctrl = DataCollectionController(CE150Nominal(), 0.05)
    for s in samples:
        psi, phi = (2 * math.pi * (c - z) / cpr for c, z, cpr in ((s.enc_psi, _info.psi_zero_count,
                    _info.counts_per_rev_psi), (s.enc_phi, _info.phi_zero_count, _info.counts_per_rev_phi)))
        u = np.clip(np.add(ctrl.step(psi, phi, 0.0, 0.0, 0, 0.0), (0.2, -0.2)), -1, 1)
        assert (s.u_m, s.u_t) == pytest.approx(tuple(u), abs=1e-6)

"""Benchmark: the logger at 1,000 samples/s (issue 3, section 7).

Starts ``rigtwin sim-rig --speed 50`` (Ts = 0.05 s, so 1,000 samples/s of wall time) and
records with ``rigtwin log`` for 60 s (``--quick``: 15 s), both as separate processes over a real
pty. Prints the achieved sample rate, lost frames (sequence gaps and sample gaps), CRC errors and
the CPU use of each process; the last line is one JSON object. Target: 0 lost frames at 1 kHz on
a 2-core machine.

Baseline measured in the same run: the sim-rig streaming into a plain reader that only drains
the pty (no decoding, no MCAP), to show what the logger itself costs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pipeline.logs.reader import read_log
from pipeline.rig.process import start_sim_rig, stop_sim_rig

SPEED = 50.0  # x real time at Ts = 0.05 s (20 samples/s) -> 1,000 samples/s


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks


def run_logger(seconds: float, tmp: Path) -> dict:
    sim, port = start_sim_rig(0, None, speed=SPEED, link_dir=tmp)
    out = tmp / "bench.mcap"
    try:
        t0 = time.perf_counter()
        log = subprocess.Popen([sys.executable, "-m", "pipeline.cli", "log", "--port", port, "--experiment",
                                "interactions", "--duration", str(seconds * SPEED), "-o", str(out), "-q"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        cpu_sim = cpu_log = 0.0
        while log.poll() is None:
            try:
                cpu_sim, cpu_log = _cpu_s(sim.pid), _cpu_s(log.pid)
            except (FileNotFoundError, ProcessLookupError):
                pass
            time.sleep(0.2)
        wall = time.perf_counter() - t0
        err = log.stderr.read()
        if log.returncode != 0:
            raise SystemExit(f"logger failed: {err}")
    finally:
        stop_sim_rig(sim)
    data = read_log(out)
    sample = data.frame("/rig/sample")
    ev = data.frame("/rig/event").to_dicts()
    expected = int(round(seconds * SPEED / 0.05))
    gap_samples = sum(e["count"] for e in ev if e["kind"] == "gap")
    crc = sum(1 for e in ev if e["kind"] in ("crc_error", "frame_error"))
    t = sample["log_time_ns"].to_numpy()
    span = (t[-1] - t[0]) / 1e9 if len(t) > 1 else float("nan")
    return {"samples": sample.height, "expected": expected, "lost": expected - sample.height,
            "gap_samples": gap_samples, "crc_errors": crc, "rate_hz": (sample.height - 1) / span,
            "wall_s": wall, "cpu_logger_s": cpu_log, "cpu_sim_s": cpu_sim, "summary": err.strip().splitlines()[-1]}


def run_drain(seconds: float, tmp: Path) -> dict:
    """Baseline: the same sim-rig stream read by a loop that only drains bytes and counts frames."""
    from pipeline.rig import protocol as p

    sim, port = start_sim_rig(0, None, speed=SPEED, link_dir=tmp)
    try:
        import serial

        ser = serial.Serial(port, timeout=0.05)
        enc = p.Encoder()
        ser.write(enc.encode(p.Hello(protocol_version=p.PROTOCOL_VERSION, session_id=1, host="bench")))
        n = int(round(seconds * SPEED / 0.05))
        ser.write(enc.encode(p.StartExperiment(experiment_id=1, mode=0, ts_us=50_000, n_samples=n, u_fixed=0.0,
                                               lock_angle=0.0)))
        t0 = time.perf_counter()
        cpu0 = time.process_time()
        frames = 0
        last_hb = 0.0
        while time.perf_counter() - t0 < seconds + 2:
            data = ser.read(ser.in_waiting or 1)
            frames += data.count(b"\x00")
            if time.perf_counter() - last_hb > 0.5:  # the device stops without a sign of life
                last_hb = time.perf_counter()
                ser.write(enc.encode(p.Heartbeat(time_us=int(last_hb * 1e6))))
            if frames >= n + 2:
                break
        wall = time.perf_counter() - t0
        cpu = time.process_time() - cpu0
        ser.close()
    finally:
        stop_sim_rig(sim)
    return {"frames": frames, "wall_s": wall, "cpu_s": cpu}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="15 s instead of 60 s")
    args = ap.parse_args()
    seconds = 15.0 if args.quick else 60.0
    with tempfile.TemporaryDirectory() as tmp:
        base = run_drain(seconds, Path(tmp))
    with tempfile.TemporaryDirectory() as tmp:
        res = run_logger(seconds, Path(tmp))
    cpu_pct = 100 * res["cpu_logger_s"] / res["wall_s"]
    base_pct = 100 * base["cpu_s"] / base["wall_s"]
    print(f"sim-rig at {SPEED:g}x real time (Ts 0.05 s): 1,000 samples/s for {seconds:g} s")
    print(f"{'':28s} {'samples':>8s} {'lost':>6s} {'rate Hz':>8s} {'CPU %':>6s}")
    print(f"{'drain-only reader (baseline)':28s} {base['frames']:8d} {'-':>6s} {'-':>8s} {base_pct:6.1f}")
    print(f"{'rigtwin log':28s} {res['samples']:8d} {res['lost']:6d} {res['rate_hz']:8.1f} {cpu_pct:6.1f}")
    print(f"sim-rig CPU: {100 * res['cpu_sim_s'] / res['wall_s']:.1f} %; logger: {res['summary']}")
    print(f"target: 0 lost frames at 1 kHz -> {'met' if res['lost'] == 0 and res['crc_errors'] == 0 else 'NOT met'}")
    print(json.dumps({"bench": "logger", "seconds": seconds, "rate_hz": round(res["rate_hz"], 1),
                      "samples": res["samples"], "expected": res["expected"], "lost_frames": res["lost"],
                      "crc_errors": res["crc_errors"], "logger_cpu_percent": round(cpu_pct, 1),
                      "sim_cpu_percent": round(100 * res["cpu_sim_s"] / res["wall_s"], 1),
                      "drain_cpu_percent": round(base_pct, 1),
                      "ratio_cpu_vs_drain": round(cpu_pct / base_pct, 2) if base_pct > 0 else None}))


if __name__ == "__main__":
    main()

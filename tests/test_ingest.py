"""Ingest: MCAP logs -> tables on the Ts grid (pipeline.datasets.ingest, docs/datasets.md).

Every log here is a real MCAP file written in the test with the project's writer and the rig's
stream declarations (:func:`write_rig_log`), produced by the generator, or a committed ROS 2 bag
(tests/fixtures/mcap/real). Expected counts follow from the gap policy in docs/datasets.md.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from pipeline.config import from_mapping
from pipeline.logs.params import LogsParams
from pipeline.datasets import DatasetError, IngestMap, IngestParams, ingest_log
from pipeline.errors import ConfigError
from pipeline.logs.conventions import fixed_stream
from pipeline.logs.writer import LogWriter
from pipeline.rig import streams as s
from pipeline.rig.protocol import SampleFlags

REAL = Path(__file__).parent / "fixtures" / "mcap" / "real" / "ros2+rosbag2"
CDR_TEST = REAL / "rosbag2_tests/resources/mcap/cdr_test/cdr_test_0.mcap"
SEEK_BAG = REAL / "rosbag2_transport/test/resources/mcap/test_bag_for_seek/test_bag_for_seek_0.mcap"
TALKER = REAL / "rosbag2_py/test/resources/mcap/talker/talker.mcap"

T0 = 1_700_000_000_000_000_000
RUNNING = int(SampleFlags.RUNNING)


def rig_signals(k: np.ndarray, segment: int) -> dict[str, np.ndarray]:
    """Smooth test signals; psi/phi before quantisation to encoder counts."""
    return {
        "psi": 0.3 * np.sin(0.05 * k + segment),
        "phi": 1.0 * np.cos(0.03 * k - segment),
        "u_m": 0.5 + 0.001 * k + 0.1 * segment,
        "u_t": -0.2 + 0.002 * k,
        "psi_ref": 0.01 * k,
        "phi_ref": -0.02 * k + segment,
    }


def write_rig_log(
    path: Path,
    *,
    n: int = 100,
    segments: int = 1,
    ts: float = 0.05,
    source: str = "rig",
    name: str = "interactions",
    drop: set[tuple[int, int]] = frozenset(),
    reconnect_before: set[tuple[int, int]] = frozenset(),
    tail_gap: dict[int, int] | None = None,
    duplicate: set[tuple[int, int]] = frozenset(),
    fault: set[tuple[int, int]] = frozenset(),
    locked_psi_segments: set[int] = frozenset(),
    nan_at: tuple[str, int] | None = None,
    device_period: float | None = None,
    device_ts_us: int | None = None,
    angle_offset_counts: float = 0.0,
    cpr: int = 4096,
    zero: int = 512,
    metadata: bool = True,
    with_sim: bool = False,
) -> dict[tuple[int, int], dict[str, float]]:
    """A rig-like log with ``segments`` segments of ``n`` samples; returns what was logged, by
    (segment, k). ``drop``: samples lost; ``reconnect_before``: disconnect + reconnect events
    just before that sample; ``tail_gap``: segment -> samples lost at its end (recorded as a
    gap event); ``duplicate``: samples logged twice (the copy with other values);
    ``fault``: samples with the FAULT flag."""
    logged: dict[tuple[int, int], dict[str, float]] = {}
    scale = cpr / (2 * math.pi)
    with LogWriter(path) as w:
        ch = w.add_fixed_stream(s.TOPIC_SAMPLE, s.SAMPLE)
        ev = w.add_json_stream(s.TOPIC_EVENT, s.EVENT)
        sim = w.add_fixed_stream(s.TOPIC_SIM_STATE, s.SIM_STATE) if with_sim else None
        if metadata:
            w.add_metadata("experiment", {"name": name, "mode": "interactions", "seed": "0", "ts": repr(ts),
                                          "segments": str(segments), "samples_per_segment": str(n), "source": source})
            w.add_metadata("device", {"counts_per_rev_psi": str(cpr), "counts_per_rev_phi": str(cpr),
                                      "psi_zero_count": str(zero), "phi_zero_count": "0",
                                      "ts_us": str(device_ts_us if device_ts_us is not None else round(ts * 1e6))})
        for seg in range(segments):
            total = n + (tail_gap or {}).get(seg, 0)
            k_all = np.arange(total)
            sig = rig_signals(k_all, seg)
            for k in range(total):
                t_ns = T0 + (seg * 10 * total + k) * int(round(ts * 1e9))
                if with_sim:
                    w.write(sim, t_ns, s.SIM_STATE.encode_values(k, seg, 0.1 * k, sig["psi"][k], 0.0, 0.2 * k, 0.0,
                                                                 sig["phi"][k]), sequence=k)
                if k >= n:
                    continue
                if (seg, k) in reconnect_before:
                    w.write(ev, t_ns - 2, s.EVENT.encode({"kind": "disconnect", "detail": "cable", "k": -1,
                                                          "segment": seg, "count": 0}))
                    w.write(ev, t_ns - 1, s.EVENT.encode({"kind": "reconnect", "detail": "back", "k": -1,
                                                          "segment": seg, "count": 0}))
                if (seg, k) in drop:
                    continue
                enc_psi = int(round(sig["psi"][k] * scale)) + zero
                enc_phi = int(round(sig["phi"][k] * scale))
                psi = 2 * math.pi * (enc_psi - zero + angle_offset_counts) / cpr
                phi = 2 * math.pi * enc_phi / cpr
                flags = RUNNING
                if seg in locked_psi_segments:
                    flags |= int(SampleFlags.PSI_LOCKED)
                if (seg, k) in fault:
                    flags |= int(SampleFlags.FAULT)
                dev_t = k * (device_period if device_period is not None else ts)
                row = {"psi": psi, "phi": phi, "u_m": sig["u_m"][k], "u_t": sig["u_t"][k],
                       "psi_ref": sig["psi_ref"][k], "phi_ref": sig["phi_ref"][k], "enc_psi": enc_psi,
                       "enc_phi": enc_phi, "flags": flags}
                if nan_at is not None and nan_at[1] == k and seg == 0:
                    row[nan_at[0]] = float("nan")
                w.write(ch, t_ns, s.SAMPLE.encode_values(
                    k, seg, flags, dev_t, row["psi"], row["phi"], enc_psi, enc_phi, row["u_m"], row["u_t"],
                    row["psi_ref"], row["phi_ref"]), sequence=k)
                logged[(seg, k)] = row
                if (seg, k) in duplicate:
                    w.write(ch, t_ns + 1, s.SAMPLE.encode_values(
                        k, seg, flags, dev_t, row["psi"] + 1.0, row["phi"], enc_psi, enc_phi, 9.0, 9.0,
                        row["psi_ref"], row["phi_ref"]), sequence=k)
            if tail_gap and seg in tail_gap:
                w.write(ev, T0 + (seg * 10 * total + n) * int(round(ts * 1e9)), s.EVENT.encode(
                    {"kind": "gap", "detail": "device went idle", "k": n, "segment": seg, "count": tail_gap[seg]}))
    return logged


def _row(table: pl.DataFrame, seg: int, k: int) -> dict:
    rows = table.filter((pl.col("segment") == seg) & (pl.col("k") == k))
    assert rows.height == 1, f"expected one row for segment {seg} k {k}, got {rows.height}"
    return rows.row(0, named=True)


# --- the table ------------------------------------------------------------------------------
def test_clean_rig_log_schema_and_grid(tmp_path):
    path = tmp_path / "clean.mcap"
    logged = write_rig_log(path, n=60)
    r = ingest_log(path)
    assert r.metrics == {"samples": 60, "gaps": 0, "interpolated": 0, "dropped": 0, "logged": 60, "duplicates": 0,
                         "unusable": 0, "runs": 1, "segments": 1}
    assert r.ts == 0.05 and r.source == "rig" and r.experiment == "interactions" and r.log == "clean"
    assert dict(r.table.schema) == {
        "log": pl.Utf8, "source": pl.Utf8, "experiment": pl.Utf8, "segment": pl.Int32, "run": pl.Int32,
        "k": pl.Int64, "t": pl.Float64, "psi": pl.Float64, "phi": pl.Float64, "u_m": pl.Float64, "u_t": pl.Float64,
        "psi_ref": pl.Float64, "phi_ref": pl.Float64, "psi_locked": pl.Boolean, "phi_locked": pl.Boolean,
        "quality": pl.Utf8}
    assert r.table["k"].to_list() == list(range(60))
    np.testing.assert_array_equal(r.table["t"].to_numpy(), np.arange(60) * 0.05)
    assert set(r.table["quality"]) == {"ok"} and set(r.table["run"]) == {0}
    assert r.table["u_m"].to_list() == [logged[(0, k)]["u_m"] for k in range(60)]
    assert r.units["psi"] == "rad" and r.units["u_m"] == "MU" and r.units["t"] == "s"
    assert r.inputs == ("u_m", "u_t") and r.outputs == ("psi", "phi")
    assert len(r.sha256) == 64


def test_log_name_can_be_given(tmp_path):
    path = tmp_path / "interactions.mcap"
    write_rig_log(path, n=10)
    r = ingest_log(path, log="raw.virtual.interactions")
    assert set(r.table["log"]) == {"raw.virtual.interactions"} and r.log == "raw.virtual.interactions"
    assert r.dataset().provenance.sources[0].name == "raw.virtual.interactions"


def test_rig_angles_are_recomputed_from_encoder_counts(tmp_path):
    # the logged angle is 0.4 counts off the counts (within tolerance): the table uses the counts
    path = tmp_path / "enc.mcap"
    logged = write_rig_log(path, n=50, zero=512, angle_offset_counts=0.4)
    table = ingest_log(path).table
    expected = [2 * math.pi * (logged[(0, k)]["enc_psi"] - 512) / 4096 for k in range(50)]
    assert table["psi"].to_list() == expected
    assert table["psi"].to_list() != [logged[(0, k)]["psi"] for k in range(50)]


def test_encoder_counts_that_disagree_with_angles_raise(tmp_path):
    path = tmp_path / "badenc.mcap"
    write_rig_log(path, n=20, angle_offset_counts=3.0)
    with pytest.raises(DatasetError, match=r"badenc\.mcap: /rig/sample\.psi: .*enc_psi.* by 3 counts.*at most 1"):
        ingest_log(path)


def test_short_gaps_interpolated_long_gaps_dropped(tmp_path):
    path = tmp_path / "gaps.mcap"
    drop = {(0, 10), (0, 20), (0, 21), (0, 30), (0, 31), (0, 32), *((0, k) for k in range(50, 60))}
    logged = write_rig_log(path, n=100, drop=drop)
    r = ingest_log(path, IngestParams(max_interp_samples=2))
    # gaps: 1 + 2 samples filled, 3 + 10 samples dropped (a new run after each)
    assert (r.metrics["gaps"], r.metrics["interpolated"], r.metrics["dropped"], r.metrics["runs"]) == (4, 3, 13, 3)
    assert r.metrics["samples"] == r.table.height == 100 - 16 + 3
    t = r.table
    ks = set(t["k"].to_list())
    assert not ks & {30, 31, 32, *range(50, 60)}
    assert t.filter(pl.col("quality") == "interpolated")["k"].to_list() == [10, 20, 21]
    row = _row(t, 0, 10)
    assert row["psi"] == pytest.approx((logged[(0, 9)]["psi"] + logged[(0, 11)]["psi"]) / 2, abs=1e-15)
    assert row["psi_ref"] == pytest.approx((logged[(0, 9)]["psi_ref"] + logged[(0, 11)]["psi_ref"]) / 2, abs=1e-15)
    assert row["u_m"] == logged[(0, 9)]["u_m"] and row["u_t"] == logged[(0, 9)]["u_t"]  # inputs held
    r21 = _row(t, 0, 21)
    assert r21["phi"] == pytest.approx(logged[(0, 19)]["phi"] + 2 / 3 * (logged[(0, 22)]["phi"] - logged[(0, 19)]["phi"]),
                                       abs=1e-15)
    assert r21["u_m"] == logged[(0, 19)]["u_m"]
    runs = {k: run for k, run in zip(t["k"], t["run"])}
    assert {runs[0], runs[29]} == {0} and {runs[33], runs[49]} == {1} and {runs[60], runs[99]} == {2}

    none = ingest_log(path, IngestParams(max_interp_samples=0))
    assert (none.metrics["gaps"], none.metrics["interpolated"], none.metrics["dropped"], none.metrics["runs"]) == (4, 0, 16, 5)
    assert set(none.table["quality"]) == {"ok"}


def test_reconnect_starts_a_new_run_and_is_never_interpolated(tmp_path):
    path = tmp_path / "reconnect.mcap"
    # one lost sample before a reconnect (would be filled otherwise) and a reconnect without loss
    write_rig_log(path, n=100, drop={(0, 40)}, reconnect_before={(0, 41), (0, 70)})
    r = ingest_log(path)
    assert (r.metrics["gaps"], r.metrics["interpolated"], r.metrics["dropped"], r.metrics["runs"]) == (1, 0, 1, 3)
    t = r.table
    assert 40 not in t["k"].to_list()
    assert _row(t, 0, 39)["run"] == 0 and _row(t, 0, 41)["run"] == 1 and _row(t, 0, 69)["run"] == 1
    assert _row(t, 0, 70)["run"] == 2


def test_segments_leading_and_trailing_losses(tmp_path):
    path = tmp_path / "segs.mcap"
    # segment 0 loses its last 5 samples (a gap event), segment 1 its first 2 (no left neighbour)
    write_rig_log(path, n=40, segments=2, tail_gap={0: 5}, drop={(1, 0), (1, 1)}, locked_psi_segments={1})
    r = ingest_log(path)
    assert (r.metrics["gaps"], r.metrics["interpolated"], r.metrics["dropped"], r.metrics["runs"]) == (2, 0, 7, 2)
    t = r.table
    assert t.height == 40 + 38 and t["segment"].unique().sort().to_list() == [0, 1]
    assert t.filter(pl.col("segment") == 1)["k"].min() == 2
    assert set(t.filter(pl.col("segment") == 0)["run"]) == {0} and set(t.filter(pl.col("segment") == 1)["run"]) == {1}
    assert not t.filter(pl.col("segment") == 0)["psi_locked"].any()
    assert t.filter(pl.col("segment") == 1)["psi_locked"].all() and not t["phi_locked"].any()
    np.testing.assert_allclose(t.filter(pl.col("segment") == 1)["t"].to_numpy(), np.arange(2, 40) * 0.05)


def test_duplicates_and_fault_samples(tmp_path):
    path = tmp_path / "dup.mcap"
    logged = write_rig_log(path, n=30, duplicate={(0, 5)}, fault={(0, 7)})
    r = ingest_log(path)
    assert (r.metrics["logged"], r.metrics["duplicates"], r.metrics["unusable"]) == (31, 1, 1)
    # the fault sample counts as missing: one sample, filled
    assert (r.metrics["gaps"], r.metrics["interpolated"], r.metrics["dropped"], r.metrics["samples"]) == (1, 1, 0, 30)
    assert _row(r.table, 0, 5)["u_m"] == logged[(0, 5)]["u_m"]  # the first copy counts
    assert _row(r.table, 0, 7)["quality"] == "interpolated"


def test_generator_log_has_truth_columns(tmp_path):
    from pipeline.experiments.designs import load_design
    from pipeline.logs.reader import read_log
    from pipeline.experiments.generated import write_generated_log

    design, text = load_design("interactions")
    design = dataclasses.replace(design, duration_s=10.0)
    path = tmp_path / "gen_000.mcap"
    n = write_generated_log(path, design, text, (0.3, 0.6), 4096, LogsParams())
    r = ingest_log(path)
    assert r.source == "generated" and r.table.height == n == 200 and r.metrics["dropped"] == 0
    truth = read_log(path).frame(s.TOPIC_SIM_STATE)
    for c in ("omega_m", "psi", "dpsi", "omega_t", "dphi", "phi"):
        assert r.table[f"true_{c}"].to_list() == truth[c].to_list()
    assert r.units["true_dpsi"] == "rad/s"
    # generated angles keep their continuous (noisy) values, not the quantised counts
    assert r.table["psi"].to_list() == read_log(path).frame(s.TOPIC_SAMPLE)["psi"].to_list()


def test_sim_state_joined_on_segment_and_k(tmp_path):
    path = tmp_path / "sim.mcap"
    write_rig_log(path, n=30, segments=2, with_sim=True, source="generator", drop={(1, 4)})
    t = ingest_log(path).table
    assert _row(t, 1, 4)["quality"] == "interpolated"
    assert _row(t, 1, 4)["true_omega_m"] == pytest.approx(0.4)  # the logged truth, not an interpolation
    assert _row(t, 0, 29)["true_omega_t"] == pytest.approx(0.2 * 29)


# --- bad input ------------------------------------------------------------------------------
def test_ts_that_disagrees_with_the_samples_raises(tmp_path):
    path = tmp_path / "ts.mcap"
    write_rig_log(path, n=20, ts=0.05, device_period=0.1)
    with pytest.raises(DatasetError, match=r"ts\.mcap: /rig/sample\.device_time: the samples are 0\.1 s apart.*"
                                           r"expected Ts = 0\.05 s"):
        ingest_log(path)


def test_inconsistent_ts_metadata_raises(tmp_path):
    path = tmp_path / "meta.mcap"
    write_rig_log(path, n=20, ts=0.05, device_ts_us=20000)
    with pytest.raises(DatasetError, match=r"meta\.mcap: metadata experiment\.ts = 0\.05 s but device\.ts_us = 20000 us"):
        ingest_log(path)


@pytest.mark.parametrize("field", ["psi", "u_t", "phi_ref"])
def test_nan_in_measured_values_raises(tmp_path, field):
    path = tmp_path / "nan.mcap"
    write_rig_log(path, n=30, nan_at=(field, 17))
    with pytest.raises(DatasetError, match=rf"nan\.mcap: /rig/sample\.{field}: 1 NaN.*segment 0 k 17"):
        ingest_log(path)


def test_log_without_sample_topic_raises(tmp_path):
    path = tmp_path / "nosample.mcap"
    with LogWriter(path) as w:
        ch = w.add_json_stream(s.TOPIC_EVENT, s.EVENT)
        w.write(ch, T0, s.EVENT.encode({"kind": "start", "detail": "x"}))
    with pytest.raises(DatasetError, match=r"nosample\.mcap: no topic /rig/sample \(topics: \['/rig/event'\]\).*ingest\.map"):
        ingest_log(path)


def test_empty_experiment_and_missing_metadata_raise(tmp_path):
    empty = tmp_path / "empty.mcap"
    write_rig_log(empty, n=0)
    with pytest.raises(DatasetError, match=r"empty\.mcap: empty experiment: /rig/sample has no samples"):
        ingest_log(empty)
    bare = tmp_path / "bare.mcap"
    write_rig_log(bare, n=5, metadata=False)
    with pytest.raises(DatasetError, match=r"bare\.mcap: no 'experiment' metadata record"):
        ingest_log(bare)
    unnamed = tmp_path / "unnamed.mcap"
    write_rig_log(unnamed, n=5, name=" ")
    with pytest.raises(DatasetError, match=r"unnamed\.mcap: metadata experiment\.name"):
        ingest_log(unnamed)


def test_dataset_error_is_a_value_error():
    from pipeline.errors import RigtwinError

    assert issubclass(DatasetError, RigtwinError) and issubclass(DatasetError, ValueError)


# --- other tools' logs: ingest.map ------------------------------------------------------------
def test_ingest_map_on_a_ros2_bag():
    params = IngestParams(map={"cdr_test_*.mcap": IngestMap(
        ts=0.05, experiment="cdr", columns={"value": "/test_topic:int32_value", "x": "/test_topic:float64_value"})})
    r = ingest_log(CDR_TEST, params)
    # 3 messages about 50 ms apart (49.96 and 50.39 ms): three grid points, each near a message
    assert r.source == "external" and r.experiment == "cdr" and r.ts == 0.05
    assert r.table["value"].to_list() == [123.0, 123.0, 123.0] and r.table["k"].to_list() == [0, 1, 2]
    assert set(r.table["quality"]) == {"ok"}
    assert r.metrics["samples"] == 3 and r.metrics["dropped"] == 0 and r.metrics["gaps"] == 0
    assert r.table.columns == ["log", "source", "experiment", "segment", "run", "k", "t", "value", "x", "quality"]


def test_ingest_map_resamples_linearly_within_the_gap_limit():
    # topic1 has int32_value 1..5 at 1.0, 1.1, ... 1.4 s; on a 50 ms grid every other point is a midpoint
    spec = IngestMap(ts=0.05, experiment="seek", columns={"y": "topic1:int32_value"})
    r = ingest_log(SEEK_BAG, IngestParams(map={"test_bag_for_seek*": spec}))
    assert r.table["y"].to_list() == [1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0]
    assert r.table["quality"].to_list() == ["ok", "interpolated"] * 4 + ["ok"]
    assert (r.metrics["gaps"], r.metrics["interpolated"], r.metrics["dropped"]) == (4, 4, 0)
    strict = ingest_log(SEEK_BAG, IngestParams(max_interp_samples=0, map={"test_bag_for_seek*": spec}))
    assert strict.table["y"].to_list() == [1.0, 2.0, 3.0, 4.0, 5.0] and strict.table["k"].to_list() == [0, 2, 4, 6, 8]
    assert (strict.metrics["dropped"], strict.metrics["runs"]) == (4, 5)


def test_ingest_map_errors_name_file_and_field():
    def run(columns, pattern="cdr_test_*"):
        return ingest_log(CDR_TEST, IngestParams(map={pattern: IngestMap(ts=0.05, experiment="x", columns=columns)}))

    with pytest.raises(DatasetError, match=r"cdr_test_0\.mcap: ingest\.map\['cdr_test_\*'\]\.columns: no topic '/imu'"):
        run({"a": "/imu:x"})
    with pytest.raises(DatasetError, match=r"cdr_test_0\.mcap: .*columns\.a: /test_topic has no field 'nope'"):
        run({"a": "/test_topic:nope"})
    with pytest.raises(DatasetError, match=r"talker\.mcap: .*columns\.a: /topic:data: expected a numeric field"):
        ingest_log(TALKER, IngestParams(map={"talker.mcap": IngestMap(ts=0.5, experiment="x", columns={"a": "/topic:data"})}))


IMU = fixed_stream("flight_msgs/msg/Imu", [("gyro_x", "float64", "rad/s"), ("accel_z", "float64", "m/s^2")])
CMD = fixed_stream("flight_msgs/msg/Cmd", [("collective", "float64", "1")])


def write_flight_log(path: Path, *, nan_at: int | None = None) -> None:
    """/imu at 100 Hz (samples 30-31 and 60-69 lost), /cmd at 100 Hz 4 ms later."""
    with LogWriter(path) as w:
        imu = w.add_fixed_stream("/imu", IMU)
        cmd = w.add_fixed_stream("/cmd", CMD)
        for i in range(200):
            t = T0 + i * 10_000_000
            if i not in (30, 31) and not 60 <= i < 70:
                g = 0.5 + 2.0 * i * 0.01
                w.write(imu, t, IMU.encode(gyro_x=float("nan") if i == nan_at else g, accel_z=9.81))
            w.write(cmd, t + 4_000_000, CMD.encode(collective=float(i)))


def test_ingest_map_on_a_synthetic_flight_log(tmp_path):
    path = tmp_path / "flight_001.mcap"
    write_flight_log(path)
    raw = {"ingest": {"max_interp_samples": 2, "map": {"flight_*.mcap": {
        "ts": 0.01, "experiment": "hover", "columns": {"gyro": "/imu:gyro_x", "collective": "/cmd:collective"},
        "inputs": ["collective"], "units": {"gyro": "rad/s"}}}}}
    params = from_mapping(IngestParams, raw["ingest"], "params.yaml: ingest")
    r = ingest_log(path, params)
    # the grid starts at the later first message (cmd, +4 ms) and ends at the earlier last (imu, 1.99 s)
    assert r.metrics == {"samples": 189, "gaps": 2, "interpolated": 2, "dropped": 10, "logged": 388,
                         "duplicates": 0, "unusable": 0, "runs": 2, "segments": 1}
    t = r.table
    assert t.filter(pl.col("quality") == "interpolated")["k"].to_list() == [30, 31]
    assert not set(t["k"].to_list()) & set(range(60, 70))
    np.testing.assert_allclose(t["gyro"].to_numpy(), 0.5 + 2.0 * (0.004 + 0.01 * t["k"].to_numpy()), atol=1e-12)
    assert t["collective"].to_list() == [float(k) for k in t["k"]]  # held: the command at or before
    assert t["run"].to_list() == [0] * 60 + [1] * 129
    assert r.inputs == ("collective",) and r.outputs == ("gyro",) and r.units["gyro"] == "rad/s"
    ds = r.dataset()
    assert ds.ts == 0.01 and ds.provenance.sources[0].name == "flight_001"

    bad = tmp_path / "flight_002.mcap"
    write_flight_log(bad, nan_at=120)
    with pytest.raises(DatasetError, match=r"flight_002\.mcap: .*columns\.gyro: /imu:gyro_x: 1 NaN.*measured values"):
        ingest_log(bad, params)


def test_ingest_params_are_strict():
    with pytest.raises(ConfigError, match=r"params\.yaml: ingest\.max_interp: unknown key"):
        from_mapping(IngestParams, {"max_interp": 2}, "params.yaml: ingest")
    with pytest.raises(ConfigError, match=r"columns\.x: expected 'TOPIC:field\.path'"):
        from_mapping(IngestParams, {"map": {"*.mcap": {"ts": 0.01, "experiment": "e", "columns": {"x": "imu"}}}},
                     "params.yaml: ingest")
    with pytest.raises(ConfigError, match=r"ingest\.max_interp_samples: expected >= 0"):
        IngestParams(max_interp_samples=-1)
    with pytest.raises(ConfigError, match=r"columns\.k: the name is reserved"):
        IngestMap(ts=0.01, experiment="e", columns={"k": "/a:b"})


def test_first_matching_map_entry_wins(tmp_path):
    a = IngestMap(ts=0.01, experiment="a", columns={"x": "/a:x"})
    b = IngestMap(ts=0.02, experiment="b", columns={"x": "/b:x"})
    params = IngestParams(map={"flight_*.mcap": a, "*.mcap": b})
    assert params.map_for(tmp_path / "flight_1.mcap") == ("flight_*.mcap", a)
    assert params.map_for(tmp_path / "other.mcap") == ("*.mcap", b)
    assert IngestParams(map={"lab/*.mcap": a}).map_for(Path("/data/lab/x.mcap")) == ("lab/*.mcap", a)
    assert IngestParams().map_for(tmp_path / "x.mcap") is None

"""``rigtwin logs import --format ulog``: a real PX4 log (tests/fixtures/ulog, NOTICE.md) -> MCAP.

Reference values are pyulog's own parse of the same file (``pyulog.ULog``): message counts, every
field's array (compared bit for bit, dtype included) and timestamps. The fixture is parsed and
imported once per module; the CLI cases run the console script's code in this process
(:func:`pipeline.cli.main`, as tests/test_cli_safety.py does), so the one-line errors and exit
codes are the real ones.
"""

from __future__ import annotations

import hashlib
import json
import struct
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from mcap.reader import make_reader
from pyulog import ULog
from test_cli_safety import cli, one_error

from pipeline.cli import PARTIAL
from pipeline.errors import LogError, LogNotFoundError, OutputExistsError, UnknownTopicError
from pipeline.logs.importer import ros2_field_name
from pipeline.logs.reader import read_log
from pipeline.logs.ulog import NotUlogError, import_ulog, mcap_topic, schema_name

FIXTURE = Path(__file__).parent / "fixtures" / "ulog" / "sample_log_small.ulg"
FIXTURE_SHA256 = "68d1020f688109f027dba08d2950247cc0ae34aaefdcf37e4a7d60838f3e1aa3"  # NOTICE.md
CUT = 100_000  # bytes kept of the fixture for the truncated case




@pytest.fixture(scope="module")
def ulog() -> ULog:
    return ULog(str(FIXTURE))


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    out = tmp_path_factory.mktemp("ulog") / "flight.mcap"
    result = import_ulog(FIXTURE, out)
    return result, read_log(out)


def test_fixture_is_the_one_notice_describes():
    assert hashlib.sha256(FIXTURE.read_bytes()).hexdigest() == FIXTURE_SHA256


def test_every_topic_instance_is_a_stream_with_pyulog_counts(ulog, imported):
    result, data = imported
    want = {mcap_topic(d.name, d.multi_id): len(d.data["timestamp"]) for d in ulog.data_list}
    assert "/px4/actuator_controls_0" in result.streams and "/px4/vehicle_attitude" in result.streams
    assert "/px4/actuator_outputs_1" in result.streams  # multi_id 1
    assert result.streams == want and sorted(data.topics) == sorted(want)
    assert (len(result.streams), result.messages) == (70, 14_604)
    assert {t: d.frame.height for t, d in data.topics.items()} == want
    assert result.skipped == [] and result.out_of_order == {} and not result.partial and result.problems == []
    assert result.duration_s == pytest.approx((1_194_367_328 - 20_309_082) / 1e6)
    assert data.topics["/px4/actuator_controls_0"].schema_name == "px4_msgs/msg/ActuatorControls0"
    assert {d.decoder for d in data.topics.values()} == {"fast"}
    assert schema_name("vehicle_angular_velocity") == "px4_msgs/msg/VehicleAngularVelocity"


def test_values_equal_pyulog_bit_for_bit(ulog, imported):
    _, data = imported
    compared = 0
    for d in ulog.data_list:
        frame = data.frame(mcap_topic(d.name, d.multi_id))
        assert not [c for c in frame.columns if "padding" in c], d.name
        for fd in d.field_data:
            if "_padding" in fd.field_name:
                continue
            want = d.data[fd.field_name]
            got = frame[ros2_field_name(fd.field_name)].to_numpy()
            assert got.dtype == want.dtype, (d.name, fd.field_name)
            bits = f"u{want.itemsize}"
            assert np.array_equal(got.view(bits), want.view(bits)), (d.name, fd.field_name)
            compared += 1
    assert compared > 1000
    frame = data.frame("/px4/actuator_controls_0")
    assert frame.columns[3:] == ["timestamp", "timestamp_sample", *(f"control_{i}" for i in range(8))]
    assert "heartbeats_0_timestamp" in data.frame("/px4/telemetry_status").columns
    assert data.frame("/px4/vehicle_status")["arming_state"].dtype == pl.UInt8
    assert data.frame("/px4/telemetry_status")["flow_control"].dtype == pl.Int8  # ULog bool: int8, as pyulog


def test_log_time_is_the_timestamp_in_nanoseconds(ulog, imported):
    _, data = imported
    for name in ("actuator_controls_0", "vehicle_attitude", "mission", "test_motor"):
        t_us = ulog.get_dataset(name).data["timestamp"]
        frame = data.frame(mcap_topic(name))
        assert np.array_equal(frame["log_time_ns"].to_numpy(), t_us.astype(np.uint64) * np.uint64(1000))
        assert np.array_equal(frame["timestamp"].to_numpy(), t_us)


def test_units_only_where_known(imported):
    _, data = imported
    assert data.topics["/px4/vehicle_angular_velocity"].units == {"timestamp": "us", "timestamp_sample": "us"}
    assert data.topics["/px4/vehicle_attitude"].units == {"timestamp": "us"}


def test_metadata_records(ulog, imported):
    result, data = imported
    meta = dict(data.metadata)
    assert list(meta) == ["rigtwin", "ulog", "ulog_parameters", "ulog_messages"]
    u = meta["ulog"]
    assert u["sha256"] == FIXTURE_SHA256 == result.sha256 and u["source"] == "sample_log_small.ulg"
    assert (u["pyulog_version"], u["file_version"], u["start_timestamp_us"]) == ("1.3.0", "1", "20309082")
    assert u["info.ver_hw"] == "CUBEPILOT_CUBEORANGE" and u["info.ver_sw_release"] == "17498624"
    assert (u["dropouts"], u["dropouts_total_ms"]) == ("1", "30")
    assert json.loads(u["topics"]) == list(result.streams)
    assert u["truncated_at_byte"] == "" and u["file_corruption"] == "false"
    assert "boot_console_output" in "".join(k for k in u if k.startswith("info_multiple."))
    params = meta["ulog_parameters"]
    assert len(params) == len(ulog.initial_parameters) == 980
    assert all(params[k] == repr(v) for k, v in ulog.initial_parameters.items())
    messages = json.loads(meta["ulog_messages"]["messages"])
    assert messages == [{"timestamp_us": m.timestamp, "level": "INFO", "text": m.message} for m in ulog.logged_messages]
    assert messages[0]["text"] == "[commander] Takeoff detected"
    channel = data.topics["/px4/actuator_controls_0"]
    assert channel.schema_encoding == "ros2msg" and channel.message_encoding == "cdr"


def test_import_is_reproducible(imported, tmp_path):
    result, _ = imported
    again = import_ulog(FIXTURE, tmp_path / "again.mcap")
    assert again.path.read_bytes() == result.path.read_bytes()


def test_topic_selection(tmp_path):
    res = import_ulog(FIXTURE, tmp_path / "two.mcap", topics=["actuator_controls_0", "vehicle_attitude"])
    assert list(res.streams) == ["/px4/actuator_controls_0", "/px4/vehicle_attitude"]
    assert sorted(read_log(res.path).topics) == ["/px4/actuator_controls_0", "/px4/vehicle_attitude"]
    res = import_ulog(FIXTURE, tmp_path / "outputs.mcap", topics=["actuator_outputs"])  # every instance
    assert res.streams == {"/px4/actuator_outputs": 65, "/px4/actuator_outputs_1": 65}


def test_unknown_topic_names_it_and_lists_the_topics(capsys, tmp_path):
    with pytest.raises(UnknownTopicError, match=r"no uORB topic 'vehicle_atitude' .*topics: .*vehicle_attitude"):
        import_ulog(FIXTURE, tmp_path / "x.mcap", topics=["vehicle_attitude", "vehicle_atitude"])
    code, _, err = cli(capsys, "logs", "import", FIXTURE, "--format", "ulog", "-o", tmp_path / "x.mcap",
                       "--topic", "vehicle_atitude")
    one_error(code, err, "sample_log_small.ulg: no uORB topic 'vehicle_atitude'", "actuator_controls_0")
    assert list(tmp_path.iterdir()) == []


def test_not_a_ulog_is_one_line(capsys, tmp_path):
    fake = tmp_path / "fake.ulg"
    fake.write_bytes(b"t,y\n0,1\n1,2\n")
    code, _, err = cli(capsys, "logs", "import", fake, "--format", "ulog", "-o", tmp_path / "x.mcap")
    one_error(code, err, "fake.ulg: not a ULog file: expected the magic bytes ULog\\x01\\x12\\x35 "
              "(hex 55 4c 6f 67 01 12 35), got b't,y\\n0,1\\n1,2\\n'")
    with pytest.raises(NotUlogError, match="an empty file"):
        (tmp_path / "empty.ulg").write_bytes(b"")
        import_ulog(tmp_path / "empty.ulg", tmp_path / "x.mcap")
    code, _, err = cli(capsys, "logs", "import", tmp_path / "nope.ulg", "--format", "ulog", "-o", tmp_path / "x.mcap")
    one_error(code, err, "nope.ulg: no such file")
    with pytest.raises(LogNotFoundError):
        import_ulog(tmp_path / "nope.ulg", tmp_path / "x.mcap")
    # the magic, then garbage: pyulog fails (here: it seeks before the start of the file)
    garbage = tmp_path / "garbage.ulg"
    garbage.write_bytes(FIXTURE.read_bytes()[:16] + b"\xff" * 64)
    code, _, err = cli(capsys, "logs", "import", garbage, "--format", "ulog", "-o", tmp_path / "x.mcap")
    one_error(code, err, "garbage.ulg: cannot parse as a ULog (pyulog 1.3.0): ")
    # the header and the flag-bits message only: a valid ULog without data is an error, not an empty log
    bare = tmp_path / "bare.ulg"
    bare.write_bytes(FIXTURE.read_bytes()[:16 + 3 + 40])
    code, _, err = cli(capsys, "logs", "import", bare, "--format", "ulog", "-o", tmp_path / "x.mcap")
    one_error(code, err, "bare.ulg: no uORB topic with data to import")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bare.ulg", "empty.ulg", "fake.ulg", "garbage.ulg"]


def test_existing_output_is_refused_unless_force(capsys, tmp_path):
    out = tmp_path / "flight.mcap"
    out.write_bytes(b"keep me")
    before = out.stat().st_mtime_ns
    code, _, err = cli(capsys, "logs", "import", FIXTURE, "--format", "ulog", "-o", out)
    one_error(code, err, f"{out}: exists (pass --force to replace it)")
    assert out.read_bytes() == b"keep me" and out.stat().st_mtime_ns == before
    with pytest.raises(OutputExistsError):
        import_ulog(FIXTURE, out)
    code, stdout, err = cli(capsys, "logs", "import", FIXTURE, "--format", "ulog", "-o", out, "--force",
                            "--topic", "vehicle_attitude")
    assert code == 0 and err == "", err
    assert stdout.strip() == f"imported 1 streams, 1298 messages, 1174.1 s of ULog (sample_log_small.ulg) into {out}"
    assert read_log(out).frame("/px4/vehicle_attitude").height == 1298


def test_a_failed_write_leaves_no_output_and_the_old_one_intact(tmp_path, monkeypatch):
    from pipeline.logs.writer import LogWriter

    out = tmp_path / "flight.mcap"
    out.write_bytes(b"old")
    calls = []

    def failing(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt  # Ctrl-C midway: LogWriter's own `with` would keep the file
        return original(self, *args, **kwargs)

    original = LogWriter.write_fixed
    monkeypatch.setattr(LogWriter, "write_fixed", failing)
    with pytest.raises(KeyboardInterrupt):
        import_ulog(FIXTURE, out, force=True)
    assert out.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["flight.mcap"]


def test_truncated_log_imports_its_readable_part_and_says_so(capsys, tmp_path):
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(FIXTURE.read_bytes()[:CUT])
    want = ULog(str(cut))  # pyulog reads up to the cut without complaint
    res = import_ulog(cut, tmp_path / "api.mcap")
    assert res.partial and res.truncated_at == 99_737 and not res.corrupt
    assert res.streams == {mcap_topic(d.name, d.multi_id): len(d.data["timestamp"]) for d in want.data_list}
    assert 0 < res.messages < 14_604 and "truncated: the message at byte 99737 runs past the end" in res.problems[0]
    assert dict(read_log(res.path).metadata)["ulog"]["truncated_at_byte"] == "99737"
    code, stdout, err = cli(capsys, "logs", "import", cut, "--format", "ulog", "-o", tmp_path / "cli.mcap")
    assert code == PARTIAL and "Traceback" not in err
    assert f"imported {len(res.streams)} streams, {res.messages} messages" in stdout
    lines = err.strip().splitlines()
    assert lines[0].startswith("problem: truncated: the message at byte 99737")
    assert lines[-1] == f"rigtwin: warning: {cut}: damaged ULog: imported its readable part, {res.messages} messages"
    assert (tmp_path / "cli.mcap").read_bytes() == res.path.read_bytes()


def _patch_timestamp(raw: bytes, topic: str, index: int, delta_us: int) -> bytes:
    """``raw`` with the timestamp of ``topic``'s data message number ``index`` moved by ``delta_us``
    (ULog: 16-byte header, then messages of uint16 size, uint8 type, payload; 'A' subscribes a
    msg_id to a name, 'D' is msg_id + the fields, timestamp first)."""
    buf, pos, msg_id, seen = bytearray(raw), 16, None, 0
    while pos + 3 <= len(buf):
        size, kind = struct.unpack_from("<HB", buf, pos)
        body = pos + 3
        if kind == ord("A") and bytes(buf[body + 3:body + size]).decode() == topic:
            msg_id = struct.unpack_from("<H", buf, body + 1)[0]
        elif kind == ord("D") and msg_id is not None and struct.unpack_from("<H", buf, body)[0] == msg_id:
            if seen == index:
                t = struct.unpack_from("<Q", buf, body + 2)[0]
                struct.pack_into("<Q", buf, body + 2, t + delta_us)
                return bytes(buf)
            seen += 1
        pos = body + size
    raise AssertionError(f"no data message {index} of {topic}")


def test_decreasing_timestamps_keep_file_order_and_are_reported(capsys, tmp_path):
    src = tmp_path / "jumbled.ulg"
    src.write_bytes(_patch_timestamp(FIXTURE.read_bytes(), "vehicle_attitude", 10, -50_000))
    t_us = ULog(str(src)).get_dataset("vehicle_attitude").data["timestamp"]
    assert int(np.count_nonzero(np.diff(t_us.astype(np.int64)) < 0)) == 1
    code, _, err = cli(capsys, "logs", "import", src, "--format", "ulog", "-o", tmp_path / "j.mcap",
                       "--topic", "vehicle_attitude", "--topic", "sensor_combined")
    assert code == 0 and err.strip() == ("problem: /px4/vehicle_attitude: 1 messages with a timestamp smaller than "
                                         "the one before (kept in file order)")
    with open(tmp_path / "j.mcap", "rb") as fh:  # the file keeps the log's order
        stored = [m.log_time for _, ch, m in make_reader(fh).iter_messages(log_time_order=False)
                  if ch.topic == "/px4/vehicle_attitude"]
    assert stored == (t_us.astype(np.uint64) * np.uint64(1000)).tolist()
    frame = read_log(tmp_path / "j.mcap").frame("/px4/vehicle_attitude")  # the reader sorts (stable)
    assert np.array_equal(frame["timestamp"].to_numpy(), np.sort(t_us, kind="stable"))


def test_topic_option_per_format(capsys, tmp_path):
    src = tmp_path / "in.csv"
    src.write_text("t,y\n0,1\n1,2\n")
    code, _, err = cli(capsys, "logs", "import", src, "--format", "csv", "-o", tmp_path / "a.mcap",
                       "--topic", "/a", "--topic", "/b")
    one_error(code, err, "--topic: --format csv writes one topic, expected at most one --topic, got 2: /a, /b")
    code, _, err = cli(capsys, "logs", "import", src, "--format", "csv", "-o", tmp_path / "a.mcap", "--topic", "/a")
    assert code == 0 and read_log(tmp_path / "a.mcap").frame("/a")["y"].to_list() == [1.0, 2.0], err
    code, _, err = cli(capsys, "logs", "import", FIXTURE, "--format", "ulog", "-o", tmp_path / "u.mcap",
                       "--column", "x", "--missing", "drop")
    one_error(code, err, "--column, --missing: apply to --format csv and mat only, not ulog")
    code, _, err = cli(capsys, "logs", "import", FIXTURE, "--format", "bag", "-o", tmp_path / "u.mcap")
    assert code == 2 and "expected csv, mat or ulog, got 'bag'" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mcap", "in.csv"]


def test_library_errors_are_log_errors(tmp_path):
    with pytest.raises(LogError, match="topics: expected at least one uORB topic name"):
        import_ulog(FIXTURE, tmp_path / "x.mcap", topics=[])
    assert not (tmp_path / "x.mcap").exists()

"""The rig serial protocol (pipeline.rig.protocol) against docs/protocol.md and known vectors.

Everything runs on real bytes. Expected values come from outside the module where possible:
the CRC-32/ISO-HDLC check value of the CRC catalogue, the COBS examples of the Wikipedia article
(the paper's encoding rule), the field tables and the worked example of docs/protocol.md, and
``struct`` for float32 rounding.
"""

from __future__ import annotations

import dataclasses
import math
import re
import struct
import zlib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.errors import RigtwinError
from pipeline.rig.protocol import (
    MAX_CHUNK,
    MAX_FRAME,
    MESSAGE_TYPES,
    PROTOCOL_VERSION,
    WATCHDOG_S,
    Ack,
    Capability,
    DecoderStats,
    DeviceInfo,
    Encoder,
    ExperimentMode,
    Fault,
    FrameDecoder,
    Heartbeat,
    Hello,
    Input,
    Lock,
    Nack,
    NackCode,
    ParamBegin,
    ParamChunk,
    ParamEnd,
    ParamQuery,
    ParamStatus,
    ProtocolError,
    Reference,
    Excitation,
    Sample,
    SampleFlags,
    StartExperiment,
    StopReason,
    StopExperiment,
    cobs_decode,
    cobs_encode,
    crc32,
    decode_frame,
    encode_frame,
)

DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"

U16, U32, U64 = 2**16 - 1, 2**32 - 1, 2**64 - 1
I32_MIN, I32_MAX = -(2**31), 2**31 - 1
F32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]  # 3.4028234663852886e38
F32_TINY = struct.unpack("<f", b"\x01\x00\x00\x00")[0]  # smallest subnormal


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def rounded(msg):
    """msg with every float field rounded to float32 (what a round trip must give)."""
    changes = {f.name: f32(getattr(msg, f.name)) for f in dataclasses.fields(msg) if f.type == "float"}
    return dataclasses.replace(msg, **changes)


def frame_from_payload(payload: bytes) -> bytes:
    """A correctly framed (CRC, COBS, delimiter) frame around arbitrary type|seq|body bytes."""
    return cobs_encode(payload + struct.pack("<I", zlib.crc32(payload))) + b"\x00"


def with_bad_crc(frame: bytes, byte: int = 4) -> bytes:
    """``frame`` with one bit of its decoded byte ``byte`` flipped: valid COBS, wrong CRC."""
    raw = bytearray(cobs_decode(frame[:-1]))
    raw[byte] ^= 0x10
    return cobs_encode(bytes(raw)) + b"\x00"


# --------------------------------------------------------------------------------------------
# Messages: representative and extreme values of every type
# --------------------------------------------------------------------------------------------

REPRESENTATIVE = [
    Hello(PROTOCOL_VERSION, 0x1A2B3C4D, "rigtwin/0.1.0 labpc"),
    DeviceInfo(2, "trms-fw 1.2.0", "0035002A3436511836383938", 1000, 2000, 4096, 512, -77, 1000, 0b11111, 0xC0FFEE, 42),
    StartExperiment(42, 0, 1000, 60000, 0.0, 0.0),
    StartExperiment(43, 1, 2000, 0, 0.35, 0.0),
    StartExperiment(44, 2, 1000, 10, -0.2, 0.1),
    StopExperiment(42, 0),
    StopExperiment(42, 3),
    Reference(0, 0.3, -1.2),
    Excitation(7, 0.05, -0.05),
    Input(41, 0.55, -0.125),
    StartExperiment(45, 3, 50000, 1200, 0.0, 0.0),
    Lock(0, 1, -0.5),
    Lock(1, 0, 0.0),
    Sample(0, 5_000_000, 1000, -2048, 0.31, -0.07, 0.3, -1.2, SampleFlags.RUNNING | SampleFlags.SAT_M),
    ParamBegin(7, 1, 70000, 0xDEADBEEF),
    ParamChunk(7, 512, bytes(range(256)) * 2),
    ParamEnd(7),
    ParamQuery(1),
    ParamStatus(19, 1, 1, 1751, 0x2144DF1C, 1, bytes(range(32)), "lqi"),
    StartExperiment(46, 4, 50000, 1200, 0.0, 0.0),
    Ack(12),
    Nack(13, NackCode.BAD_VALUE, "ts_us 300 below 1000"),
    Fault(2, "over-current main rotor"),
    Heartbeat(123_456_789),
]

EXTREME = [
    Hello(0, 0, ""),
    Hello(U16, U32, "é" * 127 + "a"),  # 255 UTF-8 bytes, multi-byte characters
    DeviceInfo(U16, "x" * 255, "€" * 85, U32, U32, 0, I32_MIN, I32_MAX, U32, U32, U32, U32),
    DeviceInfo(0, "", "", 0, 0, U32, I32_MAX, I32_MIN, 0, 0, 0, 0),
    StartExperiment(U32, 255, U32, U32, F32_MAX, -F32_MAX),
    StartExperiment(0, 0, 0, 0, -0.0, F32_TINY),
    StartExperiment(1, 2, 1, 1, math.inf, -math.inf),
    StopExperiment(U32, 255),
    Reference(U32, 1e-30, -3.141592653589793),
    Excitation(U32, -F32_MAX, F32_TINY),
    Excitation(0, math.inf, -0.0),
    Input(U32, F32_MAX, -F32_TINY),
    Input(0, -0.0, math.inf),
    Lock(255, 255, 1e30),
    Sample(U32, U64, I32_MIN, I32_MAX, F32_MAX, -F32_MAX, F32_TINY, -0.0, U16),
    Sample(0, 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0),
    Sample(1, 2**63, -1, 1, 0.1, 1 / 3, math.pi, -math.e, int(SampleFlags.FAULT)),
    ParamBegin(U16, 255, U32, U32),
    ParamChunk(U16, U32, b"\x00" * MAX_CHUNK),
    ParamChunk(0, 0, b"\xff" * MAX_CHUNK),
    ParamChunk(1, 0, b""),
    ParamEnd(U16),
    ParamQuery(255),
    ParamStatus(U16, 255, 255, U32, U32, U32, b"\xff" * MAX_CHUNK, "é" * 127 + "a"),
    ParamStatus(0, 0, 0, 0, 0, 0, b"", ""),
    Ack(U16, 255),
    Ack(0),
    Nack(U16, 255, "ü" * 127),
    Nack(0, 0, ""),
    Fault(U16, "\x01" * 255),
    Fault(0, ""),
    Heartbeat(U64),
    Heartbeat(0),
]

ALL_MESSAGES = REPRESENTATIVE + EXTREME


def test_every_message_type_is_exercised():
    assert {type(m) for m in REPRESENTATIVE} == set(MESSAGE_TYPES.values())
    assert {type(m) for m in EXTREME} == set(MESSAGE_TYPES.values())


def test_type_codes_and_flag_values_are_the_specified_ones():
    codes = {cls.__name__: cls.TYPE for cls in MESSAGE_TYPES.values()}
    assert codes == {
        "Hello": 0x01, "DeviceInfo": 0x02, "StartExperiment": 0x10, "StopExperiment": 0x11,
        "Reference": 0x12, "Excitation": 0x15, "Input": 0x14, "Lock": 0x13, "Sample": 0x20, "ParamBegin": 0x30, "ParamChunk": 0x31,
        "ParamEnd": 0x32, "ParamQuery": 0x33, "ParamStatus": 0x34, "Ack": 0x40, "Nack": 0x41, "Fault": 0x50, "Heartbeat": 0x60,
    }
    assert {f.name: f.value for f in SampleFlags} == {
        "RUNNING": 1, "PSI_LOCKED": 2, "PHI_LOCKED": 4, "SAT_M": 8, "SAT_T": 16,
        "AT_STOP_PSI": 32, "AT_STOP_PHI": 64, "FAULT": 128, "HOST_LATE": 256}
    assert {c.name: c.value for c in NackCode} == {
        "BAD_STATE": 1, "BAD_VALUE": 2, "CRC": 3, "LENGTH": 4, "UNSUPPORTED": 5, "VERSION": 6}
    assert {r.name: r.value for r in StopReason} == {
        "USER": 0, "COMPLETED": 1, "FAULT": 2, "HOST_LOST": 3, "NEW_SESSION": 4, "WATCHDOG": 5}
    assert {m.name: m.value for m in ExperimentMode} == {"BOTH": 0, "ELEVATION": 1, "AZIMUTH": 2, "HOST": 3,
                                                         "DEPLOYED": 4}
    assert {c.name: c.value for c in Capability}["HOST_INPUT"] == 64
    # 2: the session identity; 3: host-input mode (Input, mode 3, HOST_LATE, WATCHDOG); 4: the deployed
    # controller (ParamQuery / ParamStatus, controller images, mode 4); 5: the input excitation (Excitation)
    assert (PROTOCOL_VERSION, MAX_FRAME, MAX_CHUNK, WATCHDOG_S) == (5, 1024, 512, 0.25)


@pytest.mark.parametrize("msg", ALL_MESSAGES, ids=lambda m: type(m).__name__)
def test_round_trip_encode_frame_decode_frame(msg):
    frame = encode_frame(msg, 0x1234)
    assert frame.endswith(b"\x00") and b"\x00" not in frame[:-1]
    decoded, seq = decode_frame(frame[:-1])
    assert seq == 0x1234
    assert type(decoded) is type(msg)
    assert decoded == rounded(msg)
    assert len(cobs_decode(frame[:-1])) <= MAX_FRAME
    # Frame layout: type, seq LE, body, CRC LE over everything before it.
    raw = cobs_decode(frame[:-1])
    assert raw[0] == msg.TYPE and raw[1:3] == b"\x34\x12"
    assert struct.unpack("<I", raw[-4:])[0] == zlib.crc32(raw[:-4])


def test_nan_survives_a_round_trip():
    msg, _ = decode_frame(encode_frame(Reference(3, math.nan, -math.nan), 0)[:-1])
    assert msg.k == 3 and math.isnan(msg.psi_ref) and math.isnan(msg.phi_ref)


def test_round_trip_through_encoder_and_frame_decoder():
    enc = Encoder()
    stream = b"".join(enc.encode(m) for m in ALL_MESSAGES)
    assert enc.next_seq == len(ALL_MESSAGES)
    dec = FrameDecoder()
    out = dec.feed(stream)
    assert [seq for _, seq in out] == list(range(len(ALL_MESSAGES)))
    assert [m for m, _ in out] == [rounded(m) for m in ALL_MESSAGES]
    assert dec.stats == DecoderStats(frames=len(ALL_MESSAGES), bytes=len(stream))
    assert dec.errors == [] and dec.pending == 0


def test_seq_is_taken_mod_65536_and_encoder_wraps():
    assert decode_frame(encode_frame(Ack(1), 65536 + 7)[:-1])[1] == 7
    assert decode_frame(encode_frame(Ack(1), -1)[:-1])[1] == 65535
    enc = Encoder(first_seq=65534)
    seqs = [decode_frame(enc.encode(Heartbeat(i))[:-1])[1] for i in range(4)]
    assert seqs == [65534, 65535, 0, 1]
    assert enc.next_seq == 2


def test_a_failed_encode_does_not_use_a_sequence_number():
    enc = Encoder()
    enc.encode(Ack(0))
    with pytest.raises(ProtocolError):
        enc.encode(Ack(70000))
    assert enc.next_seq == 1


def test_decode_frame_tolerates_one_trailing_delimiter():
    frame = encode_frame(Heartbeat(5), 9)
    assert decode_frame(frame) == decode_frame(frame[:-1]) == (Heartbeat(5), 9)


def test_sample_flags_property():
    s = Sample(0, 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 1 | 16)
    assert s.sample_flags == SampleFlags.RUNNING | SampleFlags.SAT_T
    assert Nack(1, 4, "").nack_code is NackCode.LENGTH and Nack(1, 99, "").nack_code == 99


@pytest.mark.parametrize("msg, field", [
    (Ack(U16 + 1), "ack_seq"),
    (Sample(-1, 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0), "k"),
    (Sample(0, 2**64, 0, 0, 0.0, 0.0, 0.0, 0.0, 0), "device_time_us"),
    (Sample(0, 0, I32_MAX + 1, 0, 0.0, 0.0, 0.0, 0.0, 0), "enc_psi"),
    (Sample(0, 0, 0, 0, 1e39, 0.0, 0.0, 0.0, 0), "u_m"),  # beyond float32 range
    (Reference(0, "x", 0.0), "psi_ref"),
    (Hello(1, 1, "a" * 256), "host"),
    (Hello(1, 1, "é" * 128), "host"),  # 128 characters but 256 bytes
    (Hello(1, 1, b"bytes"), "host"),
    (ParamChunk(0, 0, b"\x00" * (MAX_CHUNK + 1)), "data"),
    (ParamChunk(0, 0, "text"), "data"),
    (DeviceInfo(1, "fw", "id", 0, 0, 0, I32_MIN - 1, 0, 0, 0, 1, 0), "psi_zero_count"),
])
def test_values_that_do_not_fit_raise_protocol_error_naming_the_field(msg, field):
    with pytest.raises(ProtocolError, match=rf"{type(msg).__name__} field {field}\b") as info:
        encode_frame(msg, 0)
    assert isinstance(info.value, RigtwinError) and isinstance(info.value, ValueError)


def test_non_messages_are_refused():
    with pytest.raises(ProtocolError, match="not a protocol message"):
        encode_frame(("Ack", 1), 0)  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# CRC and COBS vectors
# --------------------------------------------------------------------------------------------


def test_crc_check_value():
    # CRC-32/ISO-HDLC check value from the catalogue of parametrised CRC algorithms
    # (Greg Cook, reveng.sourceforge.io/crc-catalogue/17plus.htm#crc.cat.crc-32-iso-hdlc):
    # width=32 poly=0x04c11db7 init=0xffffffff refin=true refout=true xorout=0xffffffff
    # check=0xcbf43926.
    assert crc32(b"123456789") == 0xCBF43926
    assert crc32(b"") == 0


def test_crc_residue_used_by_the_decoder():
    # docs/protocol.md §3.2: CRC over frame + its own CRC (LE) is the constant 0x2144DF1C.
    for data in (b"", b"\x20\x05\x00", bytes(range(256)) * 3):
        assert zlib.crc32(data + struct.pack("<I", zlib.crc32(data))) == 0x2144DF1C


_SEQ_254 = bytes(range(1, 255))  # 01 02 .. FE
# Examples of the Wikipedia article "Consistent Overhead Byte Stuffing", section "Encoding
# examples" (the trailing 00 delimiter of the article's encoded column is not part of
# cobs_encode's output). They follow S. Cheshire & M. Baker, "Consistent Overhead Byte
# Stuffing", IEEE/ACM Trans. Networking 7(2), 1999.
COBS_VECTORS = [
    (b"\x00", b"\x01\x01"),
    (b"\x00\x00", b"\x01\x01\x01"),
    (b"\x00\x11\x00", b"\x01\x02\x11\x01"),
    (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
    (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
    (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    (_SEQ_254, b"\xff" + _SEQ_254),
    (b"\x00" + _SEQ_254, b"\x01\xff" + _SEQ_254),
    (_SEQ_254 + b"\xff", b"\xff" + _SEQ_254 + b"\x02\xff"),
    (bytes(range(2, 256)) + b"\x00", b"\xff" + bytes(range(2, 256)) + b"\x01\x01"),
    (bytes(range(3, 256)) + b"\x00\x01", b"\xfe" + bytes(range(3, 256)) + b"\x02\x01"),
    (b"", b"\x01"),
]


@pytest.mark.parametrize("data, encoded", COBS_VECTORS, ids=[f"v{i}" for i in range(len(COBS_VECTORS))])
def test_cobs_vectors(data, encoded):
    assert cobs_encode(data) == encoded
    assert cobs_decode(encoded) == data


def test_cobs_decode_accepts_the_papers_trailing_empty_block():
    # The paper's encoder ends 254 non-zero bytes with an extra 01 code; it decodes to nothing.
    assert cobs_decode(b"\xff" + _SEQ_254 + b"\x01") == _SEQ_254


@pytest.mark.parametrize("bad", [b"", b"\x00", b"\x02\x11\x00", b"\x05\x11\x22", b"\x03\x11\x02\x22",
                                 b"\xff" + _SEQ_254[:-1]])
def test_cobs_decode_rejects_invalid_input(bad):
    with pytest.raises(ProtocolError, match="bad COBS"):
        cobs_decode(bad)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=1200))
def test_cobs_round_trip_and_overhead(data):
    encoded = cobs_encode(data)
    assert b"\x00" not in encoded
    assert len(encoded) <= len(data) + len(data) // 254 + 1
    assert cobs_decode(encoded) == data


# --------------------------------------------------------------------------------------------
# docs/protocol.md: worked example and field tables
# --------------------------------------------------------------------------------------------

DOC_SAMPLE = Sample(k=1000, device_time_us=1234567, enc_psi=-1234, enc_phi=5678, u_m=0.25, u_t=-0.125,
                    psi_ref=0.5, phi_ref=-1.0, flags=SampleFlags.RUNNING | SampleFlags.SAT_T, experiment_id=0x12345678)


def _doc_hex(marker: str) -> bytes:
    m = re.search(rf"<!-- worked-example:{marker} -->\s*```text\n(.*?)```", DOC.read_text(), re.S)
    assert m, f"docs/protocol.md lacks the worked-example:{marker} block"
    return bytes.fromhex(m.group(1))


def test_worked_example_of_the_doc_decodes_to_the_documented_sample():
    wire = _doc_hex("frame")
    payload = _doc_hex("payload")
    assert len(wire) == 51 and len(payload) == 49 and wire[-1] == 0
    assert decode_frame(wire[:-1]) == (DOC_SAMPLE, 5)
    assert cobs_decode(wire[:-1]) == payload
    assert encode_frame(DOC_SAMPLE, 5) == wire
    dec = FrameDecoder()
    assert dec.feed(wire) == [(DOC_SAMPLE, 5)]
    # The documented CRC bytes are the CRC of the bytes before them.
    assert payload[-4:] == struct.pack("<I", 0x61E903F9) == struct.pack("<I", zlib.crc32(payload[:-4]))


_DOC_TYPES = {"u8": "B", "u16": "H", "u32": "I", "u64": "Q", "i32": "i", "f32": "f", "str": "S",
              "bytes16": "D"}
_SIZES = {"B": 1, "H": 2, "I": 4, "Q": 8, "i": 4, "f": 4}


def _doc_message_tables() -> dict[str, tuple[int, list[tuple[str, str, str]]]]:
    """{name: (code, [(offset, field, type), ...])} from the '### 0xNN Name' sections."""
    text = DOC.read_text()
    out = {}
    for m in re.finditer(r"^### 0x([0-9A-Fa-f]{2}) (\w+)\n(.*?)(?=^### |^## )", text, re.S | re.M):
        rows = re.findall(r"^\| ([^|]+?) \| (\w+) \| (\w+) \| [^|]* \| [^|]* \|$", m.group(3), re.M)
        out[m.group(2)] = (int(m.group(1), 16), [r for r in rows if r[0] != "offset"])
    return out


def test_doc_field_tables_match_the_messages():
    tables = _doc_message_tables()
    assert set(tables) == {cls.__name__ for cls in MESSAGE_TYPES.values()}
    for cls in MESSAGE_TYPES.values():
        code, rows = tables[cls.__name__]
        assert code == cls.TYPE, cls.__name__
        assert [r[1] for r in rows] == [f.name for f in dataclasses.fields(cls)], cls.__name__
        layout = "".join(_DOC_TYPES[r[2]] for r in rows)
        assert layout == cls._LAYOUT, cls.__name__
        # numeric offsets (everything before the first variable-length field) are exact
        offset = 0
        for (doc_offset, name, _), c in zip(rows, layout):
            if not doc_offset.isdigit():
                break
            assert int(doc_offset) == offset, f"{cls.__name__}.{name}"
            if c in "SD":
                break
            offset += _SIZES[c]


def test_doc_summary_body_sizes_match_the_encoder():
    text = DOC.read_text()
    rows = dict(re.findall(r"^\| `0x[0-9a-f]{2}` \| (\w+) \| [^|]+ \| ([^|]+?) \|", text, re.M))
    assert set(rows) == {cls.__name__ for cls in MESSAGE_TYPES.values()}
    for msg in REPRESENTATIVE:
        body = len(cobs_decode(encode_frame(msg, 0)[:-1])) - 7
        size = rows[type(msg).__name__]
        if size.isdigit():
            assert body == int(size), type(msg).__name__
        else:  # "<fixed> + n": fixed part plus the lengths of strings/data
            fixed = int(size.split("+")[0])
            var = sum(len(v.encode()) if isinstance(v, str) else len(v)
                      for v in (getattr(msg, f.name) for f in dataclasses.fields(msg))
                      if isinstance(v, (str, bytes)))
            assert body == fixed + var, type(msg).__name__


# --------------------------------------------------------------------------------------------
# Bad frames and bad bodies
# --------------------------------------------------------------------------------------------


def _payload(msg, seq=3) -> bytes:
    return cobs_decode(encode_frame(msg, seq)[:-1])[:-4]


@pytest.mark.parametrize("msg, expected", [
    (Sample(0, 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0), 42),
    (StartExperiment(1, 0, 1000, 0, 0.0, 0.0), 21),
    (StopExperiment(1, 0), 5),
    (Reference(0, 0.0, 0.0), 12),
    (Input(0, 0.0, 0.0), 12),
    (Lock(0, 1, 0.0), 6),
    (ParamBegin(1, 0, 10, 0), 11),
    (ParamEnd(1), 2),
    (Ack(1), 3),
    (Heartbeat(1), 8),
])
def test_fixed_bodies_of_the_wrong_length_raise_naming_message_and_lengths(msg, expected):
    name = type(msg).__name__
    payload = _payload(msg)
    assert len(payload) - 3 == expected
    for bad, actual in ((payload[:-1], expected - 1), (payload + b"\x00", expected + 1),
                        (payload[:3], 0)):
        with pytest.raises(ProtocolError, match=rf"^{name} \(type 0x{msg.TYPE:02x}\) body: "
                                                rf"expected {expected} bytes, got {actual}$") as info:
            decode_frame(frame_from_payload(bad))
        assert info.value.nack is NackCode.LENGTH and info.value.seq == 3


@pytest.mark.parametrize("msg, cut, pattern", [
    (Hello(1, 9, "host"), 1, r"Hello \(type 0x01\) body: expected at least 11 bytes \(a length field says 4\), got 10"),
    (Hello(1, 9, "host"), -1, r"Hello \(type 0x01\) body: expected 11 bytes, got 12"),
    (Hello(1, 9, "host"), 10, r"Hello \(type 0x01\) body: expected at least 7 bytes, got 1"),
    (Nack(1, 2, ""), 1, r"Nack \(type 0x41\) body: expected at least 4 bytes, got 3"),
    (DeviceInfo(1, "fw", "id", 1, 2, 3, 4, 5, 6, 7, 8, 9), 1,
     r"DeviceInfo \(type 0x02\) body: expected at least 44 bytes, got 43"),
    (ParamChunk(1, 0, b"abc"), 2, r"ParamChunk \(type 0x31\) body: expected at least 11 bytes "
                                  r"\(a length field says 3\), got 9"),
])
def test_variable_bodies_of_the_wrong_length_raise(msg, cut, pattern):
    payload = _payload(msg)
    bad = payload + b"\x01" if cut < 0 else payload[:-cut]
    with pytest.raises(ProtocolError, match=pattern):
        decode_frame(frame_from_payload(bad))


def test_chunk_longer_than_max_chunk_is_refused_on_decode():
    payload = bytes([0x31, 0, 0]) + struct.pack("<HIH", 1, 0, MAX_CHUNK + 1) + b"\x01" * (MAX_CHUNK + 1)
    with pytest.raises(ProtocolError, match=r"ParamChunk .*data: expected at most 512 bytes, got 513"):
        decode_frame(frame_from_payload(payload))


def test_invalid_utf8_raises_naming_the_message_and_field():
    payload = bytes([0x01, 0, 0]) + struct.pack("<HIB", 2, 7, 2) + b"\xc3\x28"
    with pytest.raises(ProtocolError, match=r"Hello \(type 0x01\) field host: invalid UTF-8") as info:
        decode_frame(frame_from_payload(payload))
    assert info.value.nack is NackCode.BAD_VALUE


def test_unknown_type_crc_cobs_runt_and_oversize_raise():
    with pytest.raises(ProtocolError, match=r"unknown message type 0x7f \(seq 258"):
        decode_frame(frame_from_payload(b"\x7f\x02\x01abc")[:-1])
    with pytest.raises(ProtocolError, match=r"crc mismatch in 15-byte frame"):
        decode_frame(with_bad_crc(encode_frame(Heartbeat(1), 0)))
    with pytest.raises(ProtocolError, match="bad COBS"):
        decode_frame(b"\x09\x01\x02")
    with pytest.raises(ProtocolError, match=r"runt frame: 6 bytes"):
        decode_frame(cobs_encode(b"\x60\x00\x00\x00\x00\x00"))
    with pytest.raises(ProtocolError, match=r"oversize frame"):
        decode_frame(frame_from_payload(b"\x7f\x00\x00" + b"\x01" * (MAX_FRAME - 7 + 1)))
    # exactly MAX_FRAME is not oversize (it fails on its unknown type instead)
    with pytest.raises(ProtocolError, match="unknown message type"):
        decode_frame(frame_from_payload(b"\x7f\x00\x00" + b"\x01" * (MAX_FRAME - 7)))


def test_frame_decoder_counts_each_kind_of_bad_frame_and_continues():
    stream = (with_bad_crc(encode_frame(Heartbeat(1), 0))             # crc
              + b"\x05\x01\x02\x00"                                   # cobs (block beyond end)
              + cobs_encode(b"\x60\x01\x00") + b"\x00"                # runt -> crc
              + frame_from_payload(b"\x7e\x09\x00")                   # unknown type
              + frame_from_payload(b"\x20\x0a\x00" + b"\x01" * 41)   # Sample body 41 bytes
              + frame_from_payload(b"\x7f\x00\x00" + b"\x01" * 1100)  # oversize
              + b"\x00\x00"                                           # empty frames: ignored
              + encode_frame(Heartbeat(2), 1))
    dec = FrameDecoder()
    assert dec.feed(stream) == [(Heartbeat(2), 1)]
    s = dec.stats
    assert (s.frames, s.crc_errors, s.cobs_errors, s.bad_messages, s.oversize) == (1, 2, 1, 2, 1)
    assert s.rejected == 6 and s.bytes == len(stream)
    assert len(dec.errors) == 6
    assert re.fullmatch(r"crc mismatch in 15-byte frame", dec.errors[0])
    assert dec.errors[2] == "runt frame: 3 bytes, too short for type, seq and crc"
    assert "Sample (type 0x20) body: expected 42 bytes, got 41" in dec.errors[4]
    assert dec.rejected == [(0x7E, 9, NackCode.UNSUPPORTED), (0x20, 10, NackCode.LENGTH)]


def test_a_runt_whose_crc_happens_to_match_is_still_a_runt():
    # 00 00 00 00 is "empty data + CRC of empty data (0)": its CRC matches, but it is too short
    # to hold type and seq, so it must not be decoded as a message of type 0x00.
    dec = FrameDecoder()
    assert dec.feed(cobs_encode(b"\x00\x00\x00\x00") + b"\x00") == []
    assert dec.stats.crc_errors == 1 and dec.stats.bad_messages == 0 and dec.rejected == []


def test_frame_decoder_bounds_a_frame_without_delimiter():
    dec = FrameDecoder()
    for _ in range(50):
        assert dec.feed(b"\x55" * 200) == []
        assert dec.pending <= 1029
    assert dec.stats.oversize == 1
    # the rest of the oversize frame up to its delimiter is dropped, then decoding resumes
    assert dec.feed(b"\x55" * 10 + b"\x00" + encode_frame(Ack(4), 0)) == [(Ack(4), 0)]
    assert dec.stats.oversize == 1 and dec.stats.cobs_errors == 0 and dec.stats.crc_errors == 0


def test_frame_decoder_max_frame():
    small = encode_frame(Heartbeat(1), 0)  # 15 decoded bytes
    dec = FrameDecoder(max_frame=15)
    assert dec.feed(small) == [(Heartbeat(1), 0)]
    dec = FrameDecoder(max_frame=14)
    assert dec.feed(small) == []
    assert dec.stats.oversize == 1


def test_frame_decoder_keeps_a_bounded_error_list():
    dec = FrameDecoder(max_errors=10)
    dec.feed(b"\x05\x01\x00" * 100)
    assert dec.stats.cobs_errors == 100 and len(dec.errors) == 10


# --------------------------------------------------------------------------------------------
# Sequence numbers and lost frames
# --------------------------------------------------------------------------------------------


def _frames(seqs, msg=Heartbeat(0)) -> bytes:
    return b"".join(encode_frame(msg, s) for s in seqs)


@pytest.mark.parametrize("seqs, lost", [
    ([0, 1, 2, 3], 0),
    ([0, 1, 4, 5], 2),
    ([65533, 65534, 65535, 0, 1], 0),          # wrap-around is not loss
    ([65534, 1], 2),                            # 65535 and 0 lost across the wrap
    ([10, 10], 0),                              # duplicate: restart
    ([100, 50, 51], 0),                         # older seq: restart
    ([0, 32769], 32768),                        # gap of exactly 32768 is loss
    ([0, 32770], 0),                            # gap 32769: restart
    ([5, 7, 0, 2], 2),                          # 6 lost; restart at 0; 1 lost
])
def test_lost_frames_from_sequence_gaps(seqs, lost):
    dec = FrameDecoder()
    assert [s for _, s in dec.feed(_frames(seqs))] == seqs
    assert dec.stats.lost == lost


def test_lost_counting_spans_feed_calls_and_ignores_bad_frames():
    dec = FrameDecoder()
    dec.feed(_frames([1, 2]))
    dec.feed(with_bad_crc(encode_frame(Heartbeat(0), 3)))  # seq 3 corrupted: 'prev' stays 2
    dec.feed(_frames([4]))
    assert dec.stats.lost == 1 and dec.stats.crc_errors == 1


def test_reset_sequence_starts_a_new_run():
    dec = FrameDecoder()
    dec.feed(_frames([0, 1, 2]))
    dec.reset_sequence()
    dec.feed(_frames([20000, 20001]))  # a gap of 19997 without the reset
    assert dec.stats.lost == 0
    dec.feed(_frames([20003]))
    assert dec.stats.lost == 1
    control = FrameDecoder()
    control.feed(_frames([0, 1, 2, 20000]))
    assert control.stats.lost == 19997


@pytest.mark.parametrize("opener, lost", [
    (DeviceInfo(1, "fw", "id", 1000, 1, 1, 0, 0, 1000, 0, 1, 0), 1),
    (Hello(1, 1, "h"), 1),
    (Heartbeat(0), 1 + 25535),  # control: an ordinary frame at seq 0 after 40000 is a gap
])
def test_hello_and_device_info_start_a_new_run(opener, lost):
    dec = FrameDecoder()
    stream = _frames([39998, 40000]) + encode_frame(opener, 0) + _frames([1, 2])
    assert len(dec.feed(stream)) == 5
    assert dec.stats.lost == lost


def test_reset_drops_a_partial_frame():
    dec = FrameDecoder()
    frame = encode_frame(Ack(1), 5)
    dec.feed(frame[:6])
    dec.reset()
    assert dec.pending == 0
    assert dec.feed(frame) == [(Ack(1), 5)]


def test_decode_100k_sample_frames():
    enc = Encoder()
    n = 100_000
    stream = b"".join(enc.encode(Sample(k, 1000 * k, k % 4096 - 2048, -k, 0.25, -0.5, 0.1, 0.2, 1))
                      for k in range(n))
    dec = FrameDecoder()
    out = []
    for i in range(0, len(stream), 4096):  # typical serial read size
        out += dec.feed(stream[i:i + 4096])
    assert len(out) == n and dec.stats.frames == n and dec.stats.lost == 0
    assert out[-1] == (Sample(n - 1, 1000 * (n - 1), (n - 1) % 4096 - 2048, -(n - 1), 0.25, -0.5,
                              f32(0.1), f32(0.2), 1), (n - 1) & 0xFFFF)
    assert dec.stats.rejected == 0


# --------------------------------------------------------------------------------------------
# Fuzzing the stream decoder
# --------------------------------------------------------------------------------------------

_f32s = st.floats(width=32, allow_nan=False)
_u32 = st.integers(0, U32)
_i32 = st.integers(I32_MIN, I32_MAX)
_text = st.text(max_size=20)

MESSAGES = st.one_of(
    st.builds(Sample, _u32, st.integers(0, U64), _i32, _i32, _f32s, _f32s, _f32s, _f32s, st.integers(0, U16), _u32),
    st.builds(Heartbeat, st.integers(0, U64)),
    st.builds(Reference, _u32, _f32s, _f32s),
    st.builds(Hello, st.integers(0, U16), _u32, _text),
    st.builds(Nack, st.integers(0, U16), st.integers(0, 255), _text),
    st.builds(ParamChunk, st.integers(0, U16), _u32, st.binary(max_size=600).map(lambda b: b[:MAX_CHUNK])),
    st.builds(Ack, st.integers(0, U16), st.just(0)),
)
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _encode_all(msgs, first_seq=0):
    enc = Encoder(first_seq=first_seq)
    frames = [enc.encode(m) for m in msgs]
    sent = [(m, (first_seq + i) & 0xFFFF) for i, m in enumerate(msgs)]
    return frames, sent


def _feed_split(dec, data, cuts):
    out = []
    prev = 0
    for c in sorted(set(cuts)) + [len(data)]:
        out += dec.feed(data[prev:c])
        prev = c
    return out


def _is_subsequence(sub, seq) -> bool:
    it = iter(seq)
    return all(any(x == y for y in it) for x in sub)


@FUZZ
@given(st.binary(max_size=3000), st.lists(st.integers(0, 3000), max_size=10))
def test_fuzz_random_bytes_never_raise_and_resync(garbage, cuts):
    dec = FrameDecoder()
    _feed_split(dec, garbage, [c for c in cuts if c < len(garbage)])
    assert dec.stats.bytes == len(garbage)
    assert dec.pending <= 1029
    frames, sent = _encode_all([Heartbeat(1), Ack(2), Heartbeat(3)])
    out = dec.feed(b"".join(frames))
    # the first frame may join the garbage's unfinished tail; everything after it decodes
    assert out[-2:] == sent[1:]
    assert len(out) <= 3


@FUZZ
@given(st.lists(MESSAGES, min_size=1, max_size=12), st.integers(0, U16), st.data())
def test_fuzz_split_at_random_points_gives_every_message(msgs, first_seq, data):
    frames, sent = _encode_all(msgs, first_seq)
    stream = b"".join(frames)
    cuts = data.draw(st.lists(st.integers(0, len(stream)), max_size=20))
    dec = FrameDecoder()
    out = _feed_split(dec, stream, cuts)
    assert out == [(rounded(m), s) for m, s in sent]
    assert dec.stats.rejected == 0 and dec.stats.lost == 0 and dec.pending == 0


@FUZZ
@given(st.lists(MESSAGES, min_size=2, max_size=10), st.data())
def test_fuzz_bit_flips_never_produce_a_message_that_was_not_sent(msgs, data):
    frames, sent = _encode_all(msgs)
    expected = [(rounded(m), s) for m, s in sent]
    stream = bytearray(b"".join(frames))
    n_flips = data.draw(st.integers(1, 4))
    for _ in range(n_flips):
        bit = data.draw(st.integers(0, len(stream) * 8 - 1))
        stream[bit // 8] ^= 1 << (bit % 8)
    cuts = data.draw(st.lists(st.integers(0, len(stream)), max_size=8))
    dec = FrameDecoder()
    out = _feed_split(dec, bytes(stream), cuts)
    assert _is_subsequence(out, expected)
    assert len(out) >= len(expected) - 2 * n_flips  # a flip spoils at most two frames
    assert dec.stats.frames == len(out)
    # resynchronisation: whatever the damage, a delimiter and a valid frame decode
    assert dec.feed(b"\x00" + encode_frame(Ack(77), 500)) == [(Ack(77), 500)]


@FUZZ
@given(st.lists(MESSAGES, min_size=1, max_size=8), st.lists(MESSAGES, min_size=1, max_size=8), st.data())
def test_fuzz_truncated_stream_then_valid_stream(first, second, data):
    frames1, sent1 = _encode_all(first)
    stream1 = b"".join(frames1)
    cut = data.draw(st.integers(0, len(stream1)))
    ends = [sum(len(f) for f in frames1[:i + 1]) for i in range(len(frames1))]
    complete = sum(1 for e in ends if e <= cut)
    dec = FrameDecoder()
    out1 = dec.feed(stream1[:cut])
    assert out1 == [(rounded(m), s) for m, s in sent1[:complete]]
    # a reconnect: the partial frame is still pending; the new stream's first frame may be lost
    frames2, sent2 = _encode_all(second)
    dec.reset_sequence()
    out2 = dec.feed(b"".join(frames2))
    expected2 = [(rounded(m), s) for m, s in sent2]
    if cut in [0] + ends:  # the cut fell on a frame boundary: nothing is pending
        assert out2 == expected2
    else:
        assert out2 == expected2[1:]
    assert dec.stats.lost == 0


@FUZZ
@given(st.lists(st.lists(MESSAGES, min_size=1, max_size=5), min_size=2, max_size=4), st.binary(max_size=200))
def test_fuzz_concatenated_streams_with_garbage_between(streams, garbage):
    dec = FrameDecoder()
    got = []
    for i, msgs in enumerate(streams):
        frames, sent = _encode_all(msgs, first_seq=1000 * i)
        got.append(dec.feed(garbage + b"\x00" + b"".join(frames)))
        assert got[-1] == [(rounded(m), s) for m, s in sent]
    assert dec.stats.frames == sum(len(s) for s in streams)


def test_stop_reasons_have_one_name_table():
    from pipeline.rig.protocol import StopReason, stop_reason_name

    assert [stop_reason_name(r) for r in StopReason] == ["user", "completed", "fault", "host lost", "new session",
                                                         "watchdog"]
    assert stop_reason_name(200) == "200"  # an unknown code (a newer firmware) is reported as its number


@settings(max_examples=60, deadline=None)
@given(cut=st.integers(min_value=0, max_value=200), chunk=st.integers(min_value=1, max_value=64))
def test_a_stream_joined_mid_frame_drops_the_fragment_without_an_error(cut, chunk):
    """docs/protocol.md section 3: a host opening the port joins the device's stream anywhere (its
    Heartbeats go out whether or not a host listens). The bytes before the first delimiter are the
    tail of a frame, dropped and counted in ``sync_bytes``, or a whole frame, decoded; every frame
    after them is decoded, no error is recorded; a later broken frame is an error as before. Without
    ``sync`` the same tail is a frame error."""
    enc = Encoder()
    stream = b"".join(enc.encode(Heartbeat(1000 * i)) for i in range(20))
    cut = min(cut, len(stream) - 1)
    joined = stream[cut:]
    parts = joined.split(b"\x00")[:-1]
    frag = bool(parts[0]) and not (cut == 0 or stream[cut - 1] == 0)  # joined inside a frame's bytes
    whole = not frag
    d = FrameDecoder(sync=True)
    got = [m for i in range(0, len(joined), chunk) for m in d.feed(joined[i:i + chunk])]
    first_end = len(parts[0])
    expected = sum(1 for q in parts if q) - (1 if frag else 0)
    assert len(got) == expected and d.errors == [] and d.stats.rejected == 0
    assert d.stats.sync_bytes == (first_end + 1 if frag else 0)
    assert [m.time_us for m, _ in got] == [1000 * i for i in range(20 - expected, 20)]
    bad = bytearray(enc.encode(Heartbeat(7)))
    bad[2] ^= 0xFF
    assert d.feed(bytes(bad)) == [] and d.stats.rejected == 1 and len(d.errors) == 1
    if not whole:
        plain = FrameDecoder()
        plain.feed(joined)
        assert plain.stats.rejected == 1 and plain.stats.sync_bytes == 0
    d.reset()  # a fresh connection joins anew
    assert d.feed(stream[5:]) and d.stats.sync_bytes > (0 if whole else first_end + 1) and d.stats.rejected == 1

"""The binary serial protocol between the rig PC (host) and the rig's microcontroller (device).

Contract (the normative description, precise enough to implement the device in C, is
docs/protocol.md; this module is the reference implementation and the two must agree):

* **Frame** = ``COBS(type:u8 | seq:u16 | body | crc32:u32)`` followed by one ``0x00`` delimiter.
  All numbers are little-endian, fields are packed (no padding). ``crc32`` is CRC-32/ISO-HDLC
  (``zlib.crc32``: poly 0x04C11DB7 reflected, init 0xFFFFFFFF, xorout 0xFFFFFFFF, check value
  0xCBF43926) over ``type | seq | body``. A decoded frame (type..crc) is at most
  :data:`MAX_FRAME` bytes.
* **Messages** are frozen dataclasses, one per message type, each with its type code in the class
  attribute ``TYPE``. Strings are ``u8 length + UTF-8``, ``ParamChunk.data`` is
  ``u16 length + bytes`` (at most :data:`MAX_CHUNK`). ``f32`` fields hold Python floats; after a
  round trip they equal the value rounded to IEEE float32.
* :func:`encode_frame` / :func:`decode_frame` convert one message; :class:`Encoder` adds the
  sender's sequence counter (``seq`` wraps at 65536); :class:`FrameDecoder` decodes a byte stream
  of one direction, never raises on bad input, counts every rejected frame in
  :class:`DecoderStats` (and describes it in ``errors``), resynchronises at the next ``0x00`` and
  counts frames lost according to gaps in ``seq``.
* Every problem with bytes or values is a :class:`ProtocolError` (a ``RigtwinError`` and a
  ``ValueError``) whose message names the message type and, for lengths, the expected and the
  actual length.

Nothing here does I/O or keeps time; the link (handshake, acknowledgements, heartbeats) is
:mod:`pipeline.rig.link`, the device side in Python is :mod:`pipeline.rig.virtual`.
"""

from __future__ import annotations

import enum
import struct
import threading
import zlib
from collections.abc import Callable
from dataclasses import dataclass, fields
from operator import attrgetter
from typing import ClassVar, Union

from pipeline.errors import RigtwinError

__all__ = [
    "PROTOCOL_VERSION",
    "MAX_FRAME",
    "MAX_CHUNK",
    "MAX_STRING",
    "HEARTBEAT_INTERVAL_S",
    "LINK_TIMEOUT_S",
    "ACK_TIMEOUT_S",
    "MAX_RETRIES",
    "WATCHDOG_S",
    "ProtocolError",
    "SampleFlags",
    "Capability",
    "NackCode",
    "ExperimentMode",
    "StopReason",
    "Axis",
    "ParamKind",
    "Hello",
    "DeviceInfo",
    "StartExperiment",
    "StopExperiment",
    "Reference",
    "Excitation",
    "Input",
    "Sample",
    "Lock",
    "ParamBegin",
    "ParamChunk",
    "ParamEnd",
    "ParamQuery",
    "ParamStatus",
    "Ack",
    "Nack",
    "Fault",
    "Heartbeat",
    "Message",
    "MESSAGE_TYPES",
    "crc32",
    "cobs_encode",
    "cobs_decode",
    "max_encoded_size",
    "encode_frame",
    "decode_frame",
    "Encoder",
    "DecoderStats",
    "FrameDecoder",
]

#: Version of the protocol in docs/protocol.md; both sides must speak the same one.
PROTOCOL_VERSION: int = 5
#: Largest decoded frame (type byte through CRC) in bytes.
MAX_FRAME: int = 1024
#: Largest ``ParamChunk.data`` in bytes.
MAX_CHUNK: int = 512
#: Largest string (UTF-8 bytes) a ``u8`` length can describe.
MAX_STRING: int = 255
#: Both sides send a Heartbeat this often (seconds).
HEARTBEAT_INTERVAL_S: float = 0.5
#: After this long without a valid frame the peer is considered gone (seconds).
LINK_TIMEOUT_S: float = 2.0
#: The host retransmits a command that got neither Ack nor Nack within this time (seconds).
ACK_TIMEOUT_S: float = 0.25
#: Retransmissions of one command before the host gives up (so 1 + MAX_RETRIES transmissions).
MAX_RETRIES: int = 3
#: Host-input mode: after this much device time without an on-time Input the device switches the
#: inputs off and ends the experiment (StopReason.WATCHDOG); in samples: ceil(WATCHDOG_S / ts).
WATCHDOG_S: float = 0.25

_HEADER = 3  # type:u8 + seq:u16
_TRAILER = 4  # crc32:u32
_MIN_FRAME = _HEADER + _TRAILER
# zlib.crc32 over (data + crc32(data) as u32 LE) is this constant for every data (the CRC's
# residue after the final xor), so a frame is checked with one C call and no slicing.
_CRC_RESIDUE = 0x2144DF1C
_U16 = struct.Struct("<H")
# Hello and DeviceInfo open a session; the sender's seq restarts there (no loss counted).
_SESSION_OPENERS = frozenset((0x01, 0x02))
_U32 = struct.Struct("<I")


class ProtocolError(RigtwinError, ValueError):
    """Bytes or values that violate the protocol (framing, CRC, COBS, message layout, ranges).

    ``type_code`` and ``seq`` are set when the frame itself was intact (its CRC matched) but its
    content could not be decoded; ``nack`` is then the :class:`NackCode` a device answers with.
    """

    def __init__(self, message: str, *, type_code: int | None = None, seq: int | None = None,
                 nack: NackCode | None = None) -> None:
        super().__init__(message)
        self.type_code = type_code
        self.seq = seq
        self.nack = nack


class SampleFlags(enum.IntFlag):
    """Bits of ``Sample.flags`` (bits 8..15 are reserved and sent as 0)."""

    RUNNING = 1  #: an experiment is running
    PSI_LOCKED = 2  #: elevation axis locked
    PHI_LOCKED = 4  #: azimuth axis locked
    SAT_M = 8  #: main-rotor input saturated (requested input was clipped)
    SAT_T = 16  #: tail-rotor input saturated
    AT_STOP_PSI = 32  #: elevation axis at its mechanical end stop
    AT_STOP_PHI = 64  #: azimuth axis at its mechanical end stop
    FAULT = 128  #: a fault is active (inputs are off)
    HOST_LATE = 256  #: host-input mode: no on-time Input for this sample; the previous input is held


class Capability(enum.IntFlag):
    """Bits of ``DeviceInfo.capabilities`` (unknown bits are ignored by the host)."""

    LOCK_PSI = 1  #: the device can lock the elevation axis (Lock axis 0, mode 2)
    LOCK_PHI = 2  #: the device can lock the azimuth axis (Lock axis 1, mode 1)
    PARAM_GAINS = 4  #: accepts parameter uploads of kind 0 (controller gains)
    PARAM_BUNDLE = 8  #: accepts controller images (upload kind 1) and runs them onboard (mode 4)
    PARAM_PLANT = 16  #: accepts parameter uploads of kind 2 (plant/truth; virtual rigs)
    VIRTUAL = 32  #: the device is a simulation, not hardware
    HOST_INPUT = 64  #: runs experiments in mode 3 (the host computes the inputs: Input messages)


class NackCode(enum.IntEnum):
    """``Nack.code``: why a frame was refused."""

    BAD_STATE = 1  #: not allowed in the current state (e.g. ParamBegin while running)
    BAD_VALUE = 2  #: a field is out of range
    CRC = 3  #: whole-blob CRC of a parameter upload does not match
    LENGTH = 4  #: a length is wrong (body length, chunk beyond total_len, missing bytes)
    UNSUPPORTED = 5  #: unknown message type, mode, or parameter kind
    VERSION = 6  #: protocol version not supported


class ExperimentMode(enum.IntEnum):
    """``StartExperiment.mode``."""

    BOTH = 0  #: both axes controlled
    ELEVATION = 1  #: elevation controlled, azimuth locked; tail-rotor input fixed at u_fixed
    AZIMUTH = 2  #: azimuth controlled, elevation locked at lock_angle; main-rotor input u_fixed
    HOST = 3  #: both axes free, the inputs come from the host (Input messages), the onboard controller is off
    DEPLOYED = 4  #: both axes free, the uploaded controller image runs on the device (docs/protocol.md 7.9)


class StopReason(enum.IntEnum):
    """``StopExperiment.reason``."""

    USER = 0
    COMPLETED = 1
    FAULT = 2
    HOST_LOST = 3
    NEW_SESSION = 4  #: a Hello of another session ended it (docs/protocol.md 7.1)
    WATCHDOG = 5  #: host-input mode: no on-time Input for WATCHDOG_S (docs/protocol.md 7.8)


def stop_reason_name(code: int) -> str:
    """A ``StopExperiment.reason`` in words (``"host lost"``); an unknown code as its number."""
    try:
        return StopReason(code).name.lower().replace("_", " ")
    except ValueError:
        return str(code)


class Axis(enum.IntEnum):
    """``Lock.axis``."""

    PSI = 0  #: elevation
    PHI = 1  #: azimuth


class ParamKind(enum.IntEnum):
    """``ParamBegin.kind``."""

    GAINS = 0  #: controller gains
    BUNDLE = 1  #: a controller image (docs/deploy.md): the deployed controller
    PLANT = 2  #: plant / truth parameters (virtual rig)


# --------------------------------------------------------------------------------------------
# Messages. ``_LAYOUT`` lists one code per dataclass field, in order: a struct code (B H I Q b h
# i f ...) or "S" (u8 length + UTF-8) or "D" (u16 length + bytes, at most MAX_CHUNK).
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Hello:
    """Host -> device: opens a session. ``session_id``: chosen by the host (non-zero); a Hello with
    another session than the device's ends its running experiment. ``host``: free text."""

    TYPE: ClassVar[int] = 0x01
    _LAYOUT: ClassVar[str] = "HIS"
    protocol_version: int
    session_id: int
    host: str


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    """Device -> host: the answer to Hello; describes the device."""

    TYPE: ClassVar[int] = 0x02
    _LAYOUT: ClassVar[str] = "HSSIIIiiIIII"
    protocol_version: int
    firmware: str
    device_id: str
    ts_us: int  #: native sample period [us]
    counts_per_rev_psi: int  #: encoder counts per revolution, elevation
    counts_per_rev_phi: int  #: encoder counts per revolution, azimuth
    psi_zero_count: int  #: encoder count at psi = 0 (beam horizontal)
    phi_zero_count: int  #: encoder count at phi = 0
    max_rate_hz: int  #: highest sample rate the device supports [Hz]
    capabilities: int  #: :class:`Capability` bits
    boot_id: int  #: random non-zero id drawn at every device start: a change means the device restarted
    experiment_id: int  #: the experiment running after this Hello (0: none)


@dataclass(frozen=True, slots=True)
class StartExperiment:
    """Host -> device: start sampling (and controlling) from sample k = 0."""

    TYPE: ClassVar[int] = 0x10
    _LAYOUT: ClassVar[str] = "IBIIff"
    experiment_id: int
    mode: int  #: :class:`ExperimentMode`
    ts_us: int  #: sample period [us]
    n_samples: int  #: number of samples, 0 = until stopped
    u_fixed: float  #: constant input of the locked-axis modes (u_T0 in mode 1, u_M0 in mode 2) [MU]
    lock_angle: float  #: elevation the rig is locked at in mode 2 [rad]; ignored otherwise


@dataclass(frozen=True, slots=True)
class StopExperiment:
    """Both ways: host -> device asks to stop; device -> host marks the end of an experiment."""

    TYPE: ClassVar[int] = 0x11
    _LAYOUT: ClassVar[str] = "IB"
    experiment_id: int
    reason: int  #: :class:`StopReason`


@dataclass(frozen=True, slots=True)
class Reference:
    """Host -> device: the reference from sample index ``k`` on."""

    TYPE: ClassVar[int] = 0x12
    _LAYOUT: ClassVar[str] = "Iff"
    k: int
    psi_ref: float  #: [rad]
    phi_ref: float  #: [rad]


@dataclass(frozen=True, slots=True)
class Excitation:
    """Host -> device, modes 0-2: offsets added to the onboard controller's inputs from sample
    ``k`` on (docs/protocol.md 7.10: the identification experiment's input excitation)."""

    TYPE: ClassVar[int] = 0x15
    _LAYOUT: ClassVar[str] = "Iff"
    k: int  #: sample index from which it applies
    du_m: float  #: added to the main-rotor input [MU]
    du_t: float  #: added to the tail-rotor input [MU]


@dataclass(frozen=True, slots=True)
class Input:
    """Host -> device, host-input mode: the inputs the host computed from Sample ``k``; the
    device applies them from sample ``k + 1`` on (docs/protocol.md 7.8)."""

    TYPE: ClassVar[int] = 0x14
    _LAYOUT: ClassVar[str] = "Iff"
    k: int  #: the sample these inputs answer
    u_m: float  #: main-rotor input [MU]
    u_t: float  #: tail-rotor input [MU]


@dataclass(frozen=True, slots=True)
class Lock:
    """Host -> device: lock (``locked=1``, at ``angle``) or unlock an axis."""

    TYPE: ClassVar[int] = 0x13
    _LAYOUT: ClassVar[str] = "BBf"
    axis: int  #: :class:`Axis`
    locked: int  #: 0 or 1
    angle: float  #: [rad]; ignored when unlocking


@dataclass(frozen=True, slots=True)
class Sample:
    """Device -> host: one sample of the rig."""

    TYPE: ClassVar[int] = 0x20
    _LAYOUT: ClassVar[str] = "IQiiffffHI"
    k: int  #: sample index within the experiment
    device_time_us: int  #: device clock at the sampling instant [us]
    enc_psi: int  #: elevation encoder [counts]
    enc_phi: int  #: azimuth encoder [counts]
    u_m: float  #: main-rotor input applied from this sample on [MU]
    u_t: float  #: tail-rotor input applied from this sample on [MU]
    psi_ref: float  #: reference in effect [rad]
    phi_ref: float  #: reference in effect [rad]
    flags: int  #: :class:`SampleFlags` bits
    experiment_id: int = 0  #: the experiment this sample belongs to (0: outside experiments)

    @property
    def sample_flags(self) -> SampleFlags:
        """``flags`` as :class:`SampleFlags`."""
        return SampleFlags(self.flags)


@dataclass(frozen=True, slots=True)
class ParamBegin:
    """Host -> device: announces a parameter upload of ``total_len`` bytes."""

    TYPE: ClassVar[int] = 0x30
    _LAYOUT: ClassVar[str] = "HBII"
    upload_id: int
    kind: int  #: :class:`ParamKind`
    total_len: int  #: [bytes]
    crc32: int  #: CRC-32/ISO-HDLC of the whole blob


@dataclass(frozen=True, slots=True)
class ParamChunk:
    """Host -> device: ``data`` goes to byte ``offset`` of the blob."""

    TYPE: ClassVar[int] = 0x31
    _LAYOUT: ClassVar[str] = "HID"
    upload_id: int
    offset: int  #: [bytes]
    data: bytes  #: at most MAX_CHUNK bytes


@dataclass(frozen=True, slots=True)
class ParamEnd:
    """Host -> device: the upload is complete; the device checks length and CRC."""

    TYPE: ClassVar[int] = 0x32
    _LAYOUT: ClassVar[str] = "H"
    upload_id: int


@dataclass(frozen=True, slots=True)
class ParamQuery:
    """Host -> device: which parameters of ``kind`` are active? Answered by ParamStatus."""

    TYPE: ClassVar[int] = 0x33
    _LAYOUT: ClassVar[str] = "B"
    kind: int  #: :class:`ParamKind`


@dataclass(frozen=True, slots=True)
class ParamStatus:
    """Device -> host: the answer to ParamQuery ``query_seq``: the active parameters of ``kind``."""

    TYPE: ClassVar[int] = 0x34
    _LAYOUT: ClassVar[str] = "HBBIIIDS"
    query_seq: int  #: seq of the ParamQuery answered
    kind: int  #: :class:`ParamKind`
    loaded: int  #: 1: parameters of this kind are active; 0: none (the other fields are 0 / empty)
    length: int  #: [bytes] of the active blob
    crc32: int  #: CRC-32/ISO-HDLC of the active blob
    flags: int  #: kind 1: the image's header flags (bit 0: uploaded with --force)
    digest: bytes  #: kind 1: the image's digest (its header bytes 32..63); other kinds: SHA-256 of the blob
    label: str = ""  #: kind 1: the controller ("lqi"); free text otherwise


@dataclass(frozen=True, slots=True)
class Ack:
    """Both ways (in version 1 only device -> host): the frame ``ack_seq`` was accepted."""

    TYPE: ClassVar[int] = 0x40
    _LAYOUT: ClassVar[str] = "HB"
    ack_seq: int
    code: int = 0  #: always 0 in version 1


@dataclass(frozen=True, slots=True)
class Nack:
    """Both ways (in version 1 only device -> host): the frame ``nack_seq`` was refused."""

    TYPE: ClassVar[int] = 0x41
    _LAYOUT: ClassVar[str] = "HBS"
    nack_seq: int
    code: int  #: :class:`NackCode`
    detail: str = ""

    @property
    def nack_code(self) -> NackCode | int:
        """``code`` as :class:`NackCode` (the plain int when the code is unknown)."""
        try:
            return NackCode(self.code)
        except ValueError:
            return self.code


@dataclass(frozen=True, slots=True)
class Fault:
    """Device -> host: a fault occurred (inputs are switched off)."""

    TYPE: ClassVar[int] = 0x50
    _LAYOUT: ClassVar[str] = "HS"
    code: int
    detail: str = ""


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """Both ways, every HEARTBEAT_INTERVAL_S: the sender is alive."""

    TYPE: ClassVar[int] = 0x60
    _LAYOUT: ClassVar[str] = "Q"
    time_us: int  #: sender's clock [us]


Message = Union[Hello, DeviceInfo, StartExperiment, StopExperiment, Reference, Excitation, Input, Lock, Sample,
                ParamBegin, ParamChunk, ParamEnd, ParamQuery, ParamStatus, Ack, Nack, Fault, Heartbeat]

_CLASSES: tuple[type, ...] = (Hello, DeviceInfo, StartExperiment, StopExperiment, Reference, Excitation, Input, Lock,
                              Sample, ParamBegin, ParamChunk, ParamEnd, ParamQuery, ParamStatus, Ack, Nack, Fault,
                              Heartbeat)
#: Type code -> message class.
MESSAGE_TYPES: dict[int, type] = {cls.TYPE: cls for cls in _CLASSES}


# --------------------------------------------------------------------------------------------
# CRC and COBS
# --------------------------------------------------------------------------------------------


def crc32(data: bytes) -> int:
    """CRC-32/ISO-HDLC (the CRC of zlib, Ethernet, PNG) of ``data``; check value 0xCBF43926."""
    return zlib.crc32(data)


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (Cheshire & Baker 1999). The result contains no 0x00 and has no
    trailing delimiter. A run of 254 non-zero bytes at the very end is not followed by an extra
    ``01`` code byte (as in the paper's and Wikipedia's examples)."""
    out = bytearray()
    segments = bytes(data).split(b"\x00")
    last = len(segments) - 1
    for i, seg in enumerate(segments):
        n = len(seg)
        pos = 0
        while n - pos >= 254:
            out.append(0xFF)
            out += seg[pos:pos + 254]
            pos += 254
        if i == last and pos == n and n > 0:
            break  # data ended exactly after a full 254-byte block: no empty block follows
        out.append(n - pos + 1)
        out += seg[pos:]
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Decode one COBS-encoded frame (without its 0x00 delimiter).

    Raises :class:`ProtocolError` when ``data`` is empty, contains 0x00 or a code byte points
    beyond the end.
    """
    data = bytes(data)
    if not data:
        raise ProtocolError("bad COBS: empty input (the encoding of b'' is b'\\x01')")
    zero = data.find(0)
    if zero >= 0:
        raise ProtocolError(f"bad COBS: 0x00 at byte {zero} of {len(data)}")
    return bytes(_cobs_decode_nozero(data))


def _cobs_decode_nozero(data: bytes) -> bytes | bytearray:
    """COBS decode of input known to hold no 0x00 (e.g. a piece of bytes.split(b"\\x00"))."""
    # Fast path: the decoded frame is the input without its first byte, with every later code
    # byte replaced by 0x00, as long as no block is a full 254-byte (0xFF) block.
    n = len(data)
    buf = bytearray(data)
    code = buf[0]
    p = code
    while p < n:
        if code == 0xFF:
            return _cobs_decode_general(data)
        code = buf[p]
        buf[p] = 0
        p += code
    if p != n:
        raise ProtocolError(f"bad COBS: code byte points {p - n} byte(s) beyond the end of a "
                            f"{n}-byte frame")
    del buf[0]
    return buf


def _cobs_decode_general(data: bytes) -> bytes:
    n = len(data)
    out = []
    i = 0
    while i < n:
        code = data[i]
        j = i + code
        if j > n:
            raise ProtocolError(f"bad COBS: code byte at {i} points {j - n} byte(s) beyond the end "
                                f"of a {n}-byte frame")
        out.append(data[i + 1:j])
        if code != 0xFF and j < n:
            out.append(b"\x00")
        i = j
    return b"".join(out)


def max_encoded_size(n: int) -> int:
    """Upper bound of the COBS encoding of ``n`` bytes (without delimiter)."""
    return n + n // 254 + 1


# --------------------------------------------------------------------------------------------
# Message codecs, built once per class from ``_LAYOUT``.
# --------------------------------------------------------------------------------------------

_Decoder = Callable[[bytes, int], object]


def _length_error(cls: type, expected: str, actual: int, seq: int | None = None,
                  note: str = "") -> ProtocolError:
    return ProtocolError(f"{cls.__name__} (type 0x{cls.TYPE:02x}) body: expected {expected} bytes"
                         f"{note}, got {actual}", type_code=cls.TYPE, seq=seq, nack=NackCode.LENGTH)


class _Codec:
    """Encoder and decoder of one message class."""

    __slots__ = ("cls", "names", "layout", "fixed", "fixed_size", "min_size", "rest_min", "getter",
                 "segments", "frame_struct", "decode")

    def __init__(self, cls: type) -> None:
        self.cls = cls
        self.names = tuple(f.name for f in fields(cls))
        self.layout = cls._LAYOUT
        if len(self.layout) != len(self.names):
            raise TypeError(f"{cls.__name__}: _LAYOUT has {len(self.layout)} codes for "
                            f"{len(self.names)} fields")
        self.getter = attrgetter(*self.names) if len(self.names) > 1 else (
            lambda m, _g=attrgetter(self.names[0]): (_g(m),))
        self.fixed = "S" not in self.layout and "D" not in self.layout
        # segments: runs of struct codes -> Struct, or "S"/"D"
        self.segments: list[struct.Struct | str] = []
        run = ""
        for c in self.layout:
            if c in "SD":
                if run:
                    self.segments.append(struct.Struct("<" + run))
                    run = ""
                self.segments.append(c)
            else:
                run += c
        if run:
            self.segments.append(struct.Struct("<" + run))
        sizes = [s.size if isinstance(s, struct.Struct) else (1 if s == "S" else 2) for s in self.segments]
        self.min_size = sum(sizes)
        # smallest number of body bytes still needed from segment i on (for error messages)
        self.rest_min = [sum(sizes[i:]) for i in range(len(sizes) + 1)]
        if self.fixed:
            body = struct.Struct("<" + self.layout)
            self.fixed_size = body.size
            self.frame_struct = struct.Struct("<BH" + self.layout)
            self.decode = self._make_fixed_decoder(body)
        else:
            self.fixed_size = -1
            self.frame_struct = None
            self.decode = self._decode_variable

    def _make_fixed_decoder(self, body: struct.Struct) -> _Decoder:
        cls, size, unpack = self.cls, body.size + _MIN_FRAME, body.unpack_from

        def decode(raw: bytes, seq: int) -> object:
            if len(raw) != size:
                raise _length_error(cls, str(size - _MIN_FRAME), len(raw) - _MIN_FRAME, seq)
            return cls(*unpack(raw, _HEADER))

        return decode

    def _decode_variable(self, raw: bytes, seq: int) -> object:
        cls = self.cls
        end = len(raw) - _TRAILER
        actual = end - _HEADER
        pos = _HEADER
        values: list[object] = []
        for i, seg in enumerate(self.segments):
            if isinstance(seg, struct.Struct):
                if pos + seg.size > end:
                    raise _length_error(cls, f"at least {pos - _HEADER + self.rest_min[i]}", actual, seq)
                values.extend(seg.unpack_from(raw, pos))
                pos += seg.size
                continue
            width = 1 if seg == "S" else 2
            if pos + width > end:
                raise _length_error(cls, f"at least {pos - _HEADER + self.rest_min[i]}", actual, seq)
            n = raw[pos] if width == 1 else raw[pos] | raw[pos + 1] << 8
            pos += width
            if pos + n > end:
                need = pos - _HEADER + n + self.rest_min[i + 1]
                raise _length_error(cls, f"at least {need}", actual, seq, f" (a length field says {n})")
            chunk = bytes(raw[pos:pos + n])
            pos += n
            name = self.names[len(values)]
            if seg == "S":
                try:
                    values.append(chunk.decode("utf-8"))
                except UnicodeDecodeError as exc:
                    raise ProtocolError(f"{cls.__name__} (type 0x{cls.TYPE:02x}) field {name}: "
                                        f"invalid UTF-8 ({exc.reason} at byte {exc.start} of {n})",
                                        type_code=cls.TYPE, seq=seq, nack=NackCode.BAD_VALUE) from None
            else:
                if n > MAX_CHUNK:
                    raise ProtocolError(f"{cls.__name__} (type 0x{cls.TYPE:02x}) field {name}: "
                                        f"expected at most {MAX_CHUNK} bytes, got {n}",
                                        type_code=cls.TYPE, seq=seq, nack=NackCode.LENGTH)
                values.append(chunk)
        if pos != end:
            raise _length_error(cls, str(pos - _HEADER), actual, seq)
        return cls(*values)

    def encode_payload(self, msg: object, seq: int) -> bytes:
        """type | seq | body (without CRC)."""
        values = self.getter(msg)
        try:
            if self.frame_struct is not None:
                return self.frame_struct.pack(self.cls.TYPE, seq, *values)
            parts = [bytes((self.cls.TYPE, seq & 0xFF, seq >> 8))]
            i = 0
            for seg in self.segments:
                if isinstance(seg, struct.Struct):
                    k = len(seg.format) - 1
                    parts.append(seg.pack(*values[i:i + k]))
                    i += k
                    continue
                value = values[i]
                if seg == "S":
                    if not isinstance(value, str):
                        raise self._value_error(i, f"expected str, got {type(value).__name__}")
                    b = value.encode("utf-8")
                    if len(b) > MAX_STRING:
                        raise self._value_error(i, f"expected at most {MAX_STRING} UTF-8 bytes, got "
                                                   f"{len(b)}", NackCode.LENGTH)
                    parts.append(bytes((len(b),)))
                else:
                    if not isinstance(value, (bytes, bytearray, memoryview)):
                        raise self._value_error(i, f"expected bytes, got {type(value).__name__}")
                    b = bytes(value)
                    if len(b) > MAX_CHUNK:
                        raise self._value_error(i, f"expected at most {MAX_CHUNK} bytes, got {len(b)}",
                                                NackCode.LENGTH)
                    parts.append(_U16.pack(len(b)))
                parts.append(b)
                i += 1
            return b"".join(parts)
        except (struct.error, OverflowError, TypeError) as exc:
            raise self._find_bad_field(values, exc) from None

    def _value_error(self, index: int, text: str, nack: NackCode = NackCode.BAD_VALUE) -> ProtocolError:
        return ProtocolError(f"{self.cls.__name__} field {self.names[index]}: {text}",
                             type_code=self.cls.TYPE, nack=nack)

    def _find_bad_field(self, values: tuple, exc: Exception) -> ProtocolError:
        for i, (code, value) in enumerate(zip(self.layout, values)):
            if code in "SD":
                continue
            try:
                struct.pack("<" + code, value)
            except (struct.error, OverflowError, TypeError) as e:
                return self._value_error(i, f"{value!r} does not fit {_CODE_NAMES[code]} ({e})")
        return ProtocolError(f"{self.cls.__name__}: cannot encode ({exc})", type_code=self.cls.TYPE)


_CODE_NAMES = {"B": "u8", "b": "i8", "H": "u16", "h": "i16", "I": "u32", "i": "i32", "Q": "u64",
               "q": "i64", "f": "f32", "d": "f64"}
_CODECS: dict[type, _Codec] = {cls: _Codec(cls) for cls in _CLASSES}
_DECODERS: dict[int, _Decoder] = {cls.TYPE: _CODECS[cls].decode for cls in _CLASSES}


def _codec_of(msg: object) -> _Codec:
    try:
        return _CODECS[type(msg)]
    except KeyError:
        raise ProtocolError(f"not a protocol message: {type(msg).__name__}") from None


# --------------------------------------------------------------------------------------------
# Frames
# --------------------------------------------------------------------------------------------


def encode_frame(msg: Message, seq: int) -> bytes:
    """The complete frame of ``msg`` with sequence number ``seq`` (taken mod 65536), including
    the trailing 0x00 delimiter. Raises :class:`ProtocolError` for a value that does not fit
    its field (naming the field)."""
    payload = _codec_of(msg).encode_payload(msg, seq & 0xFFFF)
    return cobs_encode(payload + _U32.pack(zlib.crc32(payload))) + b"\x00"


def _decode_raw(raw: bytes | bytearray) -> tuple[Message, int]:
    """Decode one COBS-decoded frame (type..crc). Raises ProtocolError."""
    n = len(raw)
    if n < _MIN_FRAME:
        raise ProtocolError(f"runt frame: {n} bytes, expected at least {_MIN_FRAME}")
    if n > MAX_FRAME:
        raise ProtocolError(f"oversize frame: {n} bytes, expected at most {MAX_FRAME}")
    if zlib.crc32(raw) != _CRC_RESIDUE:
        raise ProtocolError(f"crc mismatch in {n}-byte frame")
    seq = raw[1] | raw[2] << 8
    dec = _DECODERS.get(raw[0])
    if dec is None:
        raise ProtocolError(f"unknown message type 0x{raw[0]:02x} (seq {seq}, {n}-byte frame)",
                            type_code=raw[0], seq=seq, nack=NackCode.UNSUPPORTED)
    return dec(raw, seq), seq


def decode_frame(frame: bytes) -> tuple[Message, int]:
    """Decode one COBS-encoded frame without its delimiter (one trailing 0x00 is tolerated) into
    ``(message, seq)``. Raises :class:`ProtocolError` for bad COBS, a runt or oversize frame, a
    CRC mismatch, an unknown type or a body that does not fit its type."""
    frame = bytes(frame)
    if frame.endswith(b"\x00"):
        frame = frame[:-1]
    if len(frame) > max_encoded_size(MAX_FRAME):
        raise ProtocolError(f"oversize frame: {len(frame)} encoded bytes, expected at most "
                            f"{max_encoded_size(MAX_FRAME)}")
    return _decode_raw(cobs_decode(frame))


class Encoder:
    """Encodes the messages of one sender, numbering them 0, 1, ..., 65535, 0, ...

    Thread-safe: each call of :meth:`encode` takes exactly one sequence number.
    """

    def __init__(self, first_seq: int = 0) -> None:
        self._seq = first_seq & 0xFFFF
        self._lock = threading.Lock()

    @property
    def next_seq(self) -> int:
        """The sequence number the next :meth:`encode` will use."""
        return self._seq

    def encode(self, msg: Message) -> bytes:
        """The frame of ``msg`` (with delimiter); the counter advances only if encoding works."""
        with self._lock:
            frame = encode_frame(msg, self._seq)
            self._seq = (self._seq + 1) & 0xFFFF
            return frame


@dataclass
class DecoderStats:
    """Counters of a :class:`FrameDecoder`."""

    frames: int = 0  #: good frames returned
    crc_errors: int = 0  #: CRC mismatch, or too short (< 7 bytes) to carry type, seq and CRC
    cobs_errors: int = 0  #: invalid COBS
    oversize: int = 0  #: more than max_frame decoded bytes between two delimiters
    bad_messages: int = 0  #: intact frame (CRC ok) with unknown type or a body that does not fit
    lost: int = 0  #: frames missing according to sequence-number gaps
    bytes: int = 0  #: bytes fed
    #: bytes dropped before the first delimiter of a stream joined mid-frame (``sync=True``; not an error)
    sync_bytes: int = 0

    @property
    def rejected(self) -> int:
        """All frames thrown away: crc_errors + cobs_errors + oversize + bad_messages."""
        return self.crc_errors + self.cobs_errors + self.oversize + self.bad_messages


class FrameDecoder:
    """Streaming decoder of one direction of the link.

    :meth:`feed` takes bytes in pieces of any size and returns every good ``(message, seq)`` in
    order. A bad frame is counted in ``stats``, described in ``errors`` (the last ``max_errors``
    descriptions are kept) and skipped; decoding resumes after the next 0x00. Empty frames
    (consecutive delimiters) are ignored. Intact frames whose content cannot be decoded are also
    listed in ``rejected`` as ``(type_code, seq, NackCode)`` so that a device can answer them
    with a Nack (the caller empties that list; it keeps at most ``max_errors`` entries).

    ``sync=True`` (a host opening a port): the stream may be joined mid-frame (the device sends
    whether or not a host listens), so the bytes before the first delimiter are a whole frame or the
    tail of one. A whole frame is decoded; a tail is dropped and counted in ``stats.sync_bytes``,
    not as an error. :meth:`reset` (a fresh connection) joins anew.

    Sequence numbers: after the first good frame, a frame whose seq is not the previous one + 1
    (mod 65536) adds the gap ``(seq - prev - 1) mod 65536`` to ``stats.lost`` when that gap is
    at most 32768; a larger gap (a repeated or older seq) is a restart of the sender and counts
    nothing. A Hello or DeviceInfo starts a new run (the sender resets its counter on a new
    session), as does :meth:`reset_sequence`.
    """

    def __init__(self, max_frame: int = MAX_FRAME, *, max_errors: int = 1000, sync: bool = False) -> None:
        if not _MIN_FRAME <= max_frame:
            raise ProtocolError(f"max_frame must be at least {_MIN_FRAME}, got {max_frame}")
        self.max_frame = max_frame
        self.max_errors = max_errors
        self.stats = DecoderStats()
        self.errors: list[str] = []
        self.rejected: list[tuple[int, int, NackCode]] = []
        self._max_encoded = max_encoded_size(max_frame)
        self._buf = b""
        self._discarding = False
        self._prev_seq: int | None = None
        self._sync = self._joining = sync

    def reset_sequence(self) -> None:
        """Forget the last sequence number: the next frame starts a new run (no loss counted)."""
        self._prev_seq = None

    def reset(self) -> None:
        """Drop any partial frame and forget the sequence (a fresh connection)."""
        self._buf = b""
        self._discarding = False
        self._prev_seq = None
        self._joining = self._sync

    @property
    def pending(self) -> int:
        """Bytes of an incomplete frame held until its delimiter arrives."""
        return len(self._buf)

    def _error(self, text: str) -> None:
        errors = self.errors
        errors.append(text)
        if len(errors) > self.max_errors:
            del errors[0]

    def _whole_frame(self, part: bytes) -> bool:
        """Whether ``part`` (between delimiters, encoded) is a whole frame of a known type with its CRC."""
        if len(part) > self._max_encoded:
            return False
        try:
            raw = _cobs_decode_nozero(part)
        except ProtocolError:
            return False
        return (_MIN_FRAME <= len(raw) <= self.max_frame and zlib.crc32(raw) == _CRC_RESIDUE
                and raw[0] in _DECODERS)

    def feed(self, data: bytes) -> list[tuple[Message, int]]:
        """Decode the frames completed by ``data``; never raises for any input bytes."""
        stats = self.stats
        stats.bytes += len(data)
        if self._discarding:  # the rest of an oversize frame, up to its delimiter
            zero = data.find(0)
            if zero < 0:
                return []
            data = data[zero + 1:]
            self._discarding = False
        buf = self._buf + data if self._buf else bytes(data)
        parts = buf.split(b"\x00")
        tail = parts.pop()
        if len(tail) > self._max_encoded:
            stats.oversize += 1
            self._error(f"oversize frame: more than {self._max_encoded} bytes without a delimiter, "
                        f"discarded up to the next 0x00")
            tail = b""
            self._discarding = True
        self._buf = tail
        if self._joining and parts:  # the first delimiter since the stream was joined
            self._joining = False
            if parts[0] and not self._whole_frame(parts[0]):
                stats.sync_bytes += len(parts[0]) + 1
                parts[0] = b""
        out: list[tuple[Message, int]] = []
        append = out.append
        max_encoded = self._max_encoded
        max_frame = self.max_frame
        decoders = _DECODERS
        crc = zlib.crc32
        prev = self._prev_seq
        good = 0
        for part in parts:
            if not part:
                continue
            n = len(part)
            if n > max_encoded:
                stats.oversize += 1
                self._error(f"oversize frame: {n} encoded bytes > {max_encoded}")
                continue
            try:
                raw = _cobs_decode_nozero(part)
            except ProtocolError as exc:
                stats.cobs_errors += 1
                self._error(str(exc))
                continue
            m = len(raw)
            if m > max_frame:
                stats.oversize += 1
                self._error(f"oversize frame: {m} bytes > {max_frame}")
                continue
            if m < _MIN_FRAME:
                stats.crc_errors += 1
                self._error(f"runt frame: {m} bytes, too short for type, seq and crc")
                continue
            if crc(raw) != _CRC_RESIDUE:
                stats.crc_errors += 1
                self._error(f"crc mismatch in {m}-byte frame")
                continue
            seq = raw[1] | raw[2] << 8
            dec = decoders.get(raw[0])
            try:
                if dec is None:
                    raise ProtocolError(f"unknown message type 0x{raw[0]:02x} (seq {seq}, {m}-byte "
                                        f"frame)", type_code=raw[0], seq=seq, nack=NackCode.UNSUPPORTED)
                msg = dec(raw, seq)
            except ProtocolError as exc:
                stats.bad_messages += 1
                self._error(str(exc))
                if len(self.rejected) < self.max_errors:
                    self.rejected.append((raw[0], seq, exc.nack or NackCode.BAD_VALUE))
                continue
            if prev is not None and raw[0] not in _SESSION_OPENERS:
                gap = (seq - prev - 1) & 0xFFFF
                if gap and gap <= 32768:
                    stats.lost += gap
            prev = seq
            good += 1
            append((msg, seq))
        self._prev_seq = prev
        stats.frames += good
        return out

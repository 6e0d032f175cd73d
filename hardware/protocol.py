"""Wire protocol of the TACTER rig, version 1 (normative text: ``hardware/PROTOCOL.md``).

Payload layout (little-endian)::

    u8 version | u8 type | u16 seq | body ...

framed by :mod:`hardware.framing` (COBS, CRC-16/CCITT big-endian, 0x00 delimiter). Every
message type is a frozen dataclass here with ``encode_body()`` / ``decode_body()``;
:func:`encode` and :class:`StreamDecoder` do the framing. Values on the wire are in device units
(encoder counts, counts/s, volts); :mod:`hardware.conversions` maps them to SI.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass, field
from typing import ClassVar

from hardware.framing import DELIMITER, FramingError, frame_packet, unframe_packet

PROTOCOL_MAJOR = 1
PROTOCOL_MINOR = 0
MAX_PAYLOAD = 250            # bytes before the CRC; larger packets are rejected
MAX_ENCODED = MAX_PAYLOAD + 2 + 2 + 1   # payload + CRC + COBS overhead (one code byte / 254)
MAX_AXES = 8
MAX_SENSORS = 8
MAX_TEXT = 64

_HEADER = struct.Struct("<BBH")


class MsgType(enum.IntEnum):
    HELLO = 0x01
    VERSION = 0x02
    SETPOINT = 0x10
    HEARTBEAT = 0x11
    STOP = 0x12
    ESTOP = 0x13
    CLEAR = 0x14
    FRAME = 0x20
    FAULT = 0x21
    ACK = 0x22


class DeviceState(enum.IntEnum):
    """State machine of the device (PROTOCOL.md, State machine)."""

    IDLE = 0        # after power-up: motors hold, setpoints refused until HELLO
    ACTIVE = 1      # following setpoints
    HOLD = 2        # holding position after STOP (a new SETPOINT resumes)
    FAULT = 3       # holding after a fault (watchdog, tension ceiling); CLEAR re-arms
    ESTOP = 4       # motors disabled, latched; CLEAR re-arms


class AxisMode(enum.IntEnum):
    KEEP = 0        # leave this axis' setpoint as it is
    POSITION = 1    # value = target position, counts
    VELOCITY = 2    # value = target velocity, counts/s


class FaultCode(enum.IntEnum):
    """Fault codes shared by device and host; ``fault_flags`` bit = code - 1."""

    HOST_WATCHDOG = 1       # device: no host message for heartbeat_timeout -> hold
    DEVICE_WATCHDOG = 2     # host: no frame for frame_timeout -> stop (host-side only)
    ESTOP = 3
    TRAVEL_LIMIT = 4
    SPEED_LIMIT = 5
    TENSION_LIMIT = 6
    STALL = 7
    SLACK = 8
    COMMAND_REJECTED = 9
    PROTOCOL = 10
    SENSOR_RANGE = 11
    DRIVER = 12
    SENSOR = 13             # device / host: implausible sensor (non-finite, negative, stuck,
                            # encoder out of travel or jumping, time backwards, unknown state)
    TRACKER = 14            # host only: the tip tracker failed during a run (link lost, silent)


class Severity(enum.IntEnum):
    INFO = 0
    WARNING = 1     # clamped or refused command, the rig carries on
    FAULT = 2       # the rig holds until clear_faults()
    ESTOP = 3       # motors disabled


class AckStatus(enum.IntEnum):
    OK = 0
    REJECTED_STATE = 1      # not accepted in the current state (IDLE, FAULT, ESTOP)
    REJECTED_LIMIT = 2      # beyond a device limit (travel, speed)
    BAD_REQUEST = 3         # wrong axis count, unknown mode
    STALE_SEQ = 4           # replayed or out-of-order seq: refused and counted


NO_AXIS = 0xFF


def _check_u(value: int, bits: int, name: str) -> int:
    if not isinstance(value, int) or not 0 <= value < (1 << bits):
        raise ValueError(f"{name} must be an unsigned {bits}-bit integer, got {value!r}")
    return value


@dataclass(frozen=True)
class Hello:
    """host -> device: open a session. The device answers VERSION and goes ACTIVE."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO
    _S: ClassVar[struct.Struct] = struct.Struct("<BBHH")
    proto_major: int = PROTOCOL_MAJOR
    proto_minor: int = PROTOCOL_MINOR
    heartbeat_timeout_ms: int = 200
    frame_rate_hz: int = 0          # requested stream rate; 0 = device default

    def encode_body(self) -> bytes:
        return self._S.pack(self.proto_major, self.proto_minor, self.heartbeat_timeout_ms,
                            self.frame_rate_hz)

    @classmethod
    def decode_body(cls, b: bytes) -> Hello:
        return cls(*cls._S.unpack(b))


@dataclass(frozen=True)
class Version:
    """device -> host: answer to HELLO."""

    TYPE: ClassVar[MsgType] = MsgType.VERSION
    _S: ClassVar[struct.Struct] = struct.Struct("<BBBBBBBxHH16s")
    proto_major: int
    proto_minor: int
    fw_major: int
    fw_minor: int
    fw_patch: int
    n_axes: int
    n_sensors: int
    frame_rate_hz: int
    heartbeat_timeout_ms: int
    device_id: str = ""

    def encode_body(self) -> bytes:
        did = self.device_id.encode("ascii", "replace")[:16]
        return self._S.pack(self.proto_major, self.proto_minor, self.fw_major, self.fw_minor,
                            self.fw_patch, self.n_axes, self.n_sensors, self.frame_rate_hz,
                            self.heartbeat_timeout_ms, did)

    @classmethod
    def decode_body(cls, b: bytes) -> Version:
        *vals, did = cls._S.unpack(b)
        return cls(*vals, device_id=did.rstrip(b"\x00").decode("ascii", "replace"))


@dataclass(frozen=True)
class Setpoint:
    """host -> device: per-axis setpoints. ``modes[i]`` is an :class:`AxisMode`, ``values[i]``
    counts (position) or counts/s (velocity). ``command_id`` is echoed in FRAME."""

    TYPE: ClassVar[MsgType] = MsgType.SETPOINT
    _S: ClassVar[struct.Struct] = struct.Struct("<IB")
    _A: ClassVar[struct.Struct] = struct.Struct("<Bi")
    command_id: int
    modes: tuple[int, ...]
    values: tuple[int, ...]

    def encode_body(self) -> bytes:
        if len(self.modes) != len(self.values) or not 0 < len(self.modes) <= MAX_AXES:
            raise ValueError("modes and values must have the same length, 1..8")
        out = bytearray(self._S.pack(_check_u(self.command_id, 32, "command_id"),
                                     len(self.modes)))
        for m, v in zip(self.modes, self.values, strict=True):
            out += self._A.pack(int(m), int(v))
        return bytes(out)

    @classmethod
    def decode_body(cls, b: bytes) -> Setpoint:
        cid, n = cls._S.unpack_from(b)
        if n == 0 or n > MAX_AXES or len(b) != cls._S.size + n * cls._A.size:
            raise struct.error("bad SETPOINT length")
        pairs = [cls._A.unpack_from(b, cls._S.size + i * cls._A.size) for i in range(n)]
        return cls(cid, tuple(p[0] for p in pairs), tuple(p[1] for p in pairs))


@dataclass(frozen=True)
class Heartbeat:
    """host -> device, every 50 ms: keeps the device's host watchdog from firing."""

    TYPE: ClassVar[MsgType] = MsgType.HEARTBEAT
    _S: ClassVar[struct.Struct] = struct.Struct("<I")
    host_time_ms: int = 0

    def encode_body(self) -> bytes:
        return self._S.pack(self.host_time_ms & 0xFFFFFFFF)

    @classmethod
    def decode_body(cls, b: bytes) -> Heartbeat:
        return cls(*cls._S.unpack(b))


@dataclass(frozen=True)
class Stop:
    """host -> device: hold every axis at its present position (state HOLD)."""

    TYPE: ClassVar[MsgType] = MsgType.STOP

    def encode_body(self) -> bytes:
        return b""

    @classmethod
    def decode_body(cls, b: bytes) -> Stop:
        if b:
            raise struct.error("STOP has no body")
        return cls()


@dataclass(frozen=True)
class Estop:
    """host -> device: disable the motors now (state ESTOP, latched until CLEAR)."""

    TYPE: ClassVar[MsgType] = MsgType.ESTOP
    _S: ClassVar[struct.Struct] = struct.Struct("<B")
    reason: int = 0

    def encode_body(self) -> bytes:
        return self._S.pack(self.reason)

    @classmethod
    def decode_body(cls, b: bytes) -> Estop:
        return cls(*cls._S.unpack(b))


@dataclass(frozen=True)
class Clear:
    """host -> device: clear latched faults / estop; the device goes to HOLD."""

    TYPE: ClassVar[MsgType] = MsgType.CLEAR
    _S: ClassVar[struct.Struct] = struct.Struct("<H")
    mask: int = 0xFFFF

    def encode_body(self) -> bytes:
        return self._S.pack(self.mask)

    @classmethod
    def decode_body(cls, b: bytes) -> Clear:
        return cls(*cls._S.unpack(b))


@dataclass(frozen=True)
class Frame:
    """device -> host, streamed at frame_rate_hz: one sensor frame in device units."""

    TYPE: ClassVar[MsgType] = MsgType.FRAME
    _S: ClassVar[struct.Struct] = struct.Struct("<QIIBBBxHH")
    device_time_us: int
    frame_seq: int
    command_id: int
    state: int
    limit_flags: int
    fault_flags: int
    counts: tuple[int, ...]
    signals: tuple[float, ...]      # V, float32 on the wire

    def encode_body(self) -> bytes:
        na, ns = len(self.counts), len(self.signals)
        if na > MAX_AXES or ns > MAX_SENSORS:
            raise ValueError("too many axes or sensors")
        return (self._S.pack(self.device_time_us, self.frame_seq, self.command_id, self.state,
                             na, ns, self.limit_flags, self.fault_flags)
                + struct.pack(f"<{na}i{ns}f", *self.counts, *self.signals))

    @classmethod
    def decode_body(cls, b: bytes) -> Frame:
        t, fs, cid, st, na, ns, lim, flt = cls._S.unpack_from(b)
        if na > MAX_AXES or ns > MAX_SENSORS or len(b) != cls._S.size + 4 * (na + ns):
            raise struct.error("bad FRAME length")
        vals = struct.unpack_from(f"<{na}i{ns}f", b, cls._S.size)
        return cls(t, fs, cid, st, lim, flt, tuple(vals[:na]), tuple(vals[na:]))


@dataclass(frozen=True)
class Fault:
    """device -> host: a fault report (also set in FRAME.fault_flags while active)."""

    TYPE: ClassVar[MsgType] = MsgType.FAULT
    _S: ClassVar[struct.Struct] = struct.Struct("<QBBBxf")
    device_time_us: int
    code: int
    axis: int = NO_AXIS
    severity: int = Severity.FAULT
    value: float = 0.0
    text: str = ""

    def encode_body(self) -> bytes:
        txt = self.text.encode("utf-8")[:MAX_TEXT]
        return self._S.pack(self.device_time_us, self.code, self.axis, self.severity,
                            self.value) + txt

    @classmethod
    def decode_body(cls, b: bytes) -> Fault:
        vals = cls._S.unpack_from(b)
        txt = b[cls._S.size:]
        if len(txt) > MAX_TEXT:
            raise struct.error("FAULT text too long")
        return cls(*vals, text=txt.decode("utf-8", "replace"))


@dataclass(frozen=True)
class Ack:
    """device -> host: answer to SETPOINT, STOP, ESTOP and CLEAR."""

    TYPE: ClassVar[MsgType] = MsgType.ACK
    _S: ClassVar[struct.Struct] = struct.Struct("<BHBI")
    acked_type: int
    acked_seq: int
    status: int = AckStatus.OK
    command_id: int = 0

    def encode_body(self) -> bytes:
        return self._S.pack(self.acked_type, self.acked_seq, self.status, self.command_id)

    @classmethod
    def decode_body(cls, b: bytes) -> Ack:
        return cls(*cls._S.unpack(b))


Message = Hello | Version | Setpoint | Heartbeat | Stop | Estop | Clear | Frame | Fault | Ack
MESSAGE_CLASSES: dict[int, type] = {c.TYPE: c for c in
                                    (Hello, Version, Setpoint, Heartbeat, Stop, Estop, Clear,
                                     Frame, Fault, Ack)}


def encode_payload(msg, seq: int) -> bytes:
    """Message -> payload bytes (header + body, before CRC and COBS)."""
    payload = _HEADER.pack(PROTOCOL_MAJOR, int(msg.TYPE), seq & 0xFFFF) + msg.encode_body()
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    return payload


def encode(msg, seq: int) -> bytes:
    """Message -> wire bytes (COBS frame with CRC and trailing 0x00)."""
    return frame_packet(encode_payload(msg, seq))


class DecodeError(ValueError):
    """A payload whose header, type or body is invalid. ``kind`` names the counter."""

    def __init__(self, kind: str, message: str):
        self.kind = kind
        super().__init__(message)


def decode_payload(payload: bytes) -> tuple[int, object]:
    """Payload (CRC already checked) -> (seq, message). Raises :class:`DecodeError`."""
    if len(payload) < _HEADER.size:
        raise DecodeError("bad_length", "payload shorter than its header")
    version, mtype, seq = _HEADER.unpack_from(payload)
    if version != PROTOCOL_MAJOR:
        raise DecodeError("bad_version", f"protocol version {version}, expected "
                          f"{PROTOCOL_MAJOR}")
    cls = MESSAGE_CLASSES.get(mtype)
    if cls is None:
        raise DecodeError("unknown_type", f"unknown message type 0x{mtype:02x}")
    try:
        return seq, cls.decode_body(payload[_HEADER.size:])
    except (struct.error, ValueError) as exc:
        raise DecodeError("bad_length", f"{cls.__name__}: {exc}") from None


def decode(wire: bytes) -> tuple[int, object]:
    """One wire packet (with or without the trailing 0x00) -> (seq, message)."""
    if wire.endswith(DELIMITER):
        wire = wire[:-1]
    try:
        payload = unframe_packet(wire)
    except FramingError as exc:
        raise DecodeError("bad_crc" if "CRC" in str(exc) else "bad_cobs", str(exc)) from None
    return decode_payload(payload)


@dataclass
class DecoderStats:
    """Counters of a :class:`StreamDecoder`. ``bad_frames`` is the sum of every reject."""

    ok: int = 0
    bad_cobs: int = 0
    bad_crc: int = 0
    bad_length: int = 0
    bad_version: int = 0
    unknown_type: int = 0
    oversized: int = 0
    bytes_in: int = 0
    by_type: dict = field(default_factory=dict)

    @property
    def bad_frames(self) -> int:
        return (self.bad_cobs + self.bad_crc + self.bad_length + self.bad_version
                + self.unknown_type + self.oversized)


class StreamDecoder:
    """Incremental decoder: feed arbitrary byte chunks, get whole messages back.

    Never raises on bad input: every rejected packet increments one counter in ``stats``.
    A packet longer than :data:`MAX_ENCODED` is dropped up to the next delimiter (``oversized``).
    Empty packets (two delimiters in a row) are ignored silently: senders may use a leading 0x00
    to resynchronise.
    """

    def __init__(self, max_encoded: int = MAX_ENCODED):
        self.stats = DecoderStats()
        self._buf = bytearray()
        self._discarding = False
        self._max = max_encoded

    def feed(self, data: bytes) -> list[tuple[int, object]]:
        """Consume ``data``; return the (seq, message) pairs completed by it, in order."""
        self.stats.bytes_in += len(data)
        out = []
        start = 0
        while True:
            end = data.find(0, start)
            if end < 0:
                piece = data[start:]
                if not self._discarding:
                    self._buf += piece
                    if len(self._buf) > self._max:
                        self._buf.clear()
                        self._discarding = True
                return out
            piece = data[start:end]
            start = end + 1
            if self._discarding:
                self._discarding = False
                self.stats.oversized += 1
                continue
            self._buf += piece
            packet = bytes(self._buf)
            self._buf.clear()
            if not packet:
                continue
            if len(packet) > self._max:
                self.stats.oversized += 1
                continue
            try:
                seq, msg = decode(packet)
            except DecodeError as exc:
                setattr(self.stats, exc.kind, getattr(self.stats, exc.kind) + 1)
                continue
            self.stats.ok += 1
            name = type(msg).__name__
            self.stats.by_type[name] = self.stats.by_type.get(name, 0) + 1
            out.append((seq, msg))

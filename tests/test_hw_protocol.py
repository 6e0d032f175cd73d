"""Wire protocol: framing, every message type round trip, fuzzing of the stream decoder."""

from __future__ import annotations

import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hardware import framing, protocol
from hardware.protocol import (
    Ack,
    Clear,
    Estop,
    Fault,
    Frame,
    Heartbeat,
    Hello,
    Setpoint,
    Stop,
    StreamDecoder,
    Version,
)

EVERY_MESSAGE = [
    Hello(1, 0, 200, 1000),
    Version(1, 0, 2, 3, 4, 4, 3, 1000, 200, "tacter-emu"),
    Setpoint(42, (1, 2, 0, 1), (11915, -5958, 0, 2**31 - 1)),
    Heartbeat(123456),
    Stop(),
    Estop(7),
    Clear(0x00FF),
    Frame(2**40 + 5, 99, 42, 1, 0b10_0000_01, 0b100, (1, -2, 2**31 - 1, -(2**31)),
          (0.25, 1.5, -0.125)),
    Fault(123456789, protocol.FaultCode.STALL, 2, protocol.Severity.FAULT, 0.5, "inner stalled"),
    Ack(0x10, 65535, protocol.AckStatus.REJECTED_LIMIT, 42),
]


def test_every_message_type_is_covered():
    assert {type(m) for m in EVERY_MESSAGE} == set(protocol.MESSAGE_CLASSES.values())


@pytest.mark.parametrize("msg", EVERY_MESSAGE, ids=lambda m: type(m).__name__)
def test_round_trip(msg):
    wire = protocol.encode(msg, seq=513)
    assert wire.endswith(b"\x00") and b"\x00" not in wire[:-1]
    seq, back = protocol.decode(wire)
    assert seq == 513 and back == msg
    dec = StreamDecoder()
    assert dec.feed(wire) == [(513, msg)] and dec.stats.bad_frames == 0


def test_byte_layout_of_a_heartbeat_by_hand():
    # payload = version 1, type 0x11, seq 0x0102 LE, host_time 0x0A0B0C0D LE
    payload = bytes([1, 0x11, 0x02, 0x01, 0x0D, 0x0C, 0x0B, 0x0A])
    assert protocol.encode_payload(Heartbeat(0x0A0B0C0D), 0x0102) == payload
    crc = framing.crc16(payload)
    raw = payload + crc.to_bytes(2, "big")
    # no zero byte in raw -> COBS is one block: code = len + 1
    assert 0 not in raw
    assert protocol.encode(Heartbeat(0x0A0B0C0D), 0x0102) == bytes([len(raw) + 1]) + raw + b"\0"
    # CRC of payload + big-endian CRC is zero (non-reflected CRC property, PROTOCOL.md)
    assert framing.crc16(raw) == 0
    assert protocol.encode(Heartbeat(0x0A0B0C0D), 0x0102).hex(" ") == \
        "0b 01 11 02 01 0d 0c 0b 0a e9 b1 00"   # PROTOCOL.md, worked example


def test_crc_check_value():
    assert framing.crc16(b"123456789") == 0x29B1


@pytest.mark.parametrize("data, enc", [
    (b"\x00", b"\x01\x01"),
    (b"\x00\x00", b"\x01\x01\x01"),
    (b"\x00\x11\x00", b"\x01\x02\x11\x01"),
    (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
    (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
    (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255))),
    (bytes(range(0, 255)), b"\x01\xff" + bytes(range(1, 255))),
    (bytes(range(1, 256)), b"\xff" + bytes(range(1, 255)) + b"\x02\xff"),
])
def test_cobs_reference_vectors(data, enc):
    # the examples of Cheshire & Baker's COBS as tabulated on its Wikipedia page
    assert framing.cobs_encode(data) == enc
    assert framing.cobs_decode(enc) == data


@given(st.binary(max_size=700))
def test_cobs_round_trip(data):
    enc = framing.cobs_encode(data)
    assert 0 not in enc
    assert framing.cobs_decode(enc) == data


def test_stream_decoder_counts_each_kind_of_bad_frame():
    good = protocol.encode(Heartbeat(1), 1)
    dec = StreamDecoder()
    flipped = bytearray(good)
    flipped[3] ^= 0x40
    if flipped[3] == 0:
        flipped[3] = 0x41
    bad_version = framing.frame_packet(bytes([9, 0x11, 0, 0, 1, 2, 3, 4]))
    unknown = framing.frame_packet(bytes([1, 0x7E, 0, 0]))
    short_body = framing.frame_packet(bytes([1, 0x11, 0, 0, 1]))
    oversized = b"\x05" * (protocol.MAX_ENCODED + 10) + b"\x00"
    out = dec.feed(bytes(flipped) + bad_version + unknown + short_body + oversized + good)
    s = dec.stats
    assert out == [(1, Heartbeat(1))]
    assert (s.bad_crc, s.bad_version, s.unknown_type, s.bad_length, s.oversized) == (1, 1, 1, 1, 1)
    assert s.bad_frames == 5 and s.ok == 1


def test_stream_decoder_reassembles_byte_by_byte():
    wire = b"".join(protocol.encode(m, i) for i, m in enumerate(EVERY_MESSAGE))
    dec = StreamDecoder()
    got = []
    for b in wire:
        got += dec.feed(bytes([b]))
    assert [m for _, m in got] == EVERY_MESSAGE


def test_encoder_refuses_bad_fields():
    with pytest.raises(ValueError):
        Setpoint(1, (1, 1), (1,)).encode_body()
    with pytest.raises(struct.error):
        Setpoint(1, (1,), (2**31,)).encode_body()
    with pytest.raises(ValueError):
        Setpoint(-1, (1,), (0,)).encode_body()


_wire_messages = st.lists(st.sampled_from(EVERY_MESSAGE), max_size=8).map(
    lambda ms: [protocol.encode(m, i) for i, m in enumerate(ms)])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(packets=_wire_messages, junk=st.binary(max_size=600), data=st.data())
def test_fuzz_corrupted_stream_never_crashes(packets, junk, data):
    """Good packets with corruption, truncation, junk and random chunking: the decoder never
    raises, never returns a message that was not sent, and accounts for every packet."""
    stream = bytearray()
    must_arrive = 0          # intact packets that start right after a delimiter
    boundary = True
    for p in packets:
        mode = data.draw(st.sampled_from(["keep", "flip", "truncate", "junk"]))
        if mode == "keep":
            stream += p
            must_arrive += boundary
            boundary = True
        elif mode == "flip":
            q = bytearray(p)
            i = data.draw(st.integers(0, len(q) - 2))
            q[i] ^= data.draw(st.integers(1, 255))
            stream += q
            boundary = True
        elif mode == "truncate":
            cut = data.draw(st.integers(0, len(p) - 1))
            stream += p[:cut]
            boundary = boundary if cut == 0 else False
        else:
            stream += junk
            boundary = junk.endswith(b"\x00") if junk else boundary
    stream += b"\x00"    # let any trailing partial packet end
    dec = StreamDecoder()
    got = []
    pos = 0
    while pos < len(stream):
        k = data.draw(st.integers(1, 64))
        got += dec.feed(bytes(stream[pos:pos + k]))
        pos += k
    sent = [protocol.decode(p)[1] for p in packets]
    for _, m in got:
        assert m in sent
    assert dec.stats.ok == len(got)
    # every intact packet that was not glued onto preceding garbage comes through
    assert len(got) >= must_arrive
    assert dec.stats.ok + dec.stats.bad_frames <= stream.count(b"\x00")


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=4000))
def test_fuzz_random_bytes(raw):
    dec = StreamDecoder()
    dec.feed(raw)
    dec.feed(b"\x00")
    assert dec.stats.bytes_in == len(raw) + 1
    # every non-empty delimited packet is either decoded or counted as bad
    packets = [p for p in raw.split(b"\x00") if p]
    assert dec.stats.ok + dec.stats.bad_frames == len(packets)


@settings(max_examples=100, deadline=None)
@given(st.binary(min_size=protocol.MAX_ENCODED + 1, max_size=3000).filter(lambda b: 0 not in b))
def test_fuzz_oversized_then_good(raw):
    good = protocol.encode(Stop(), 7)
    dec = StreamDecoder()
    out = dec.feed(raw + b"\x00" + good)
    assert out == [(7, Stop())]
    assert dec.stats.oversized == 1

"""Byte framing of the wire protocol: COBS and CRC-16/CCITT (see ``PROTOCOL.md``).

A packet on the wire is ``COBS(payload + crc16_be(payload)) + b"\\x00"``: COBS (Cheshire and
Baker 1999) removes every zero byte so that 0x00 delimits packets; the CRC is CRC-16/CCITT-FALSE
(polynomial 0x1021, initial value 0xFFFF, no reflection, no final xor), which is
``binascii.crc_hqx(payload, 0xFFFF)``, appended big-endian (so the CRC of payload + CRC is 0).
"""

from __future__ import annotations

import binascii

DELIMITER = b"\x00"


class FramingError(ValueError):
    """A packet whose COBS encoding or CRC is invalid (counted by the stream decoder)."""


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (check value of b"123456789" is 0x29B1)."""
    return binascii.crc_hqx(data, 0xFFFF)


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (canonical form; the result contains no zero byte, no delimiter)."""
    out = bytearray()
    parts = bytes(data).split(b"\x00")
    last = len(parts) - 1
    for i, chunk in enumerate(parts):
        full_blocks = False
        while len(chunk) >= 254:
            out.append(0xFF)
            out += chunk[:254]
            chunk = chunk[254:]
            full_blocks = True
        if i == last and full_blocks and not chunk:
            break                       # a trailing 254-byte block needs no closing code
        out.append(len(chunk) + 1)
        out += chunk
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Decode one COBS block (without the delimiter). Raises :class:`FramingError`."""
    out = bytearray()
    i, n = 0, len(data)
    if n == 0:
        raise FramingError("empty COBS packet")
    while i < n:
        code = data[i]
        if code == 0:
            raise FramingError(f"zero byte inside COBS packet at {i}")
        end = i + code
        if end > n:
            raise FramingError("COBS block runs past the end of the packet")
        block = data[i + 1:end]
        if 0 in block:
            raise FramingError("zero byte inside COBS packet")
        out += block
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def frame_packet(payload: bytes) -> bytes:
    """payload -> wire bytes: COBS(payload + CRC16 big-endian) + delimiter."""
    return cobs_encode(payload + crc16(payload).to_bytes(2, "big")) + DELIMITER


def unframe_packet(encoded: bytes) -> bytes:
    """COBS block (delimiter removed) -> payload, checking the CRC. Raises FramingError."""
    raw = cobs_decode(encoded)
    if len(raw) < 3:
        raise FramingError(f"packet too short ({len(raw)} bytes)")
    if crc16(raw[:-2]) != int.from_bytes(raw[-2:], "big"):
        raise FramingError("CRC mismatch")
    return raw[:-2]

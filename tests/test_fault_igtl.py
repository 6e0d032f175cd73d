"""A hostile OpenIGTLink server: malformed messages are logged, never printed to the terminal,
and a header announcing a 2 GB body does not stall the bridge (issue 19, finding 9)."""

from __future__ import annotations

import logging
import socket
import struct
import time

import numpy as np
import pytest

pyigtl = pytest.importorskip("pyigtl")

from tacter_ctrl.control.igtl_bridge import BODY_TIMEOUT_S, IGTLBridge  # noqa: E402

HEADER = struct.Struct(">H12s20sQQ")          # version, type, device, timestamp, body size


def _header(kind: bytes, device: bytes, size: int) -> bytes:
    return HEADER.pack(1, kind, device, 0, size) + b"\0" * 8     # + CRC


def _accept(srv, timeout=5.0):
    srv.settimeout(timeout)
    conn, _ = srv.accept()
    conn.settimeout(0.02)
    return conn


def _wait_for(conn_box, srv, needle: bytes, timeout: float) -> float | None:
    """Seconds until ``needle`` arrives from the bridge (following its reconnects)."""
    t0, buf = time.monotonic(), b""
    while time.monotonic() - t0 < timeout:
        try:
            d = conn_box[0].recv(65536)
        except TimeoutError:
            continue
        if not d:
            conn_box[0].close()
            conn_box[0] = _accept(srv)
            continue
        buf += d
        if needle in buf:
            return time.monotonic() - t0
    return None


def test_hostile_server_is_logged_not_printed_and_does_not_stall(capfd, caplog):
    caplog.set_level(logging.WARNING, logger="tacter.igtl")
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen(2)
        port = srv.getsockname()[1]
        with IGTLBridge("127.0.0.1", port) as br:
            box = [_accept(srv)]
            # 1) a TRANSFORM whose 7-byte body cannot unpack (48 bytes expected)
            box[0].sendall(_header(b"TRANSFORM", b"Bad", 7) + b"\x01" * 7)
            # 2) then a good POINT target: the stream is still aligned after the bad one
            point = pyigtl.PointMessage(positions=[[1.0, 2.0, 3.0]], device_name="TACTER_Target")
            box[0].sendall(point.pack())
            t0 = time.monotonic()
            got = []
            while not got and time.monotonic() - t0 < 3:
                got = br.poll_targets()
                time.sleep(0.01)
            assert len(got) == 1 and np.allclose(got[0], [1e-3, 2e-3, 3e-3])
            assert br.malformed == 1
            # 3) a header announcing a 2 GB body: dropped at once, state still goes out
            box[0].sendall(_header(b"TRANSFORM", b"Huge", 2 << 30))
            time.sleep(0.05)
            br.send_state(np.eye(4))
            dt = _wait_for(box, srv, b"TACTER_Tip", timeout=3.0)
            assert dt is not None and dt < BODY_TIMEOUT_S, dt     # pyigtl alone: 5 s
            assert br.dropped == 1
            box[0].close()
    out, err = capfd.readouterr()
    assert "Traceback" not in err and err.strip() == "", err       # nothing on the terminal
    text = "\n".join(r.getMessage() for r in caplog.records)
    assert "malformed TRANSFORM from 'Bad'" in text and "2147483648-byte body" in text

"""OpenIGTLink tracker on loopback against a pyigtl server standing in for PlusServer: header
timestamps, mm -> m, explicit gaps (skipped samples, TransformStatus, a silent tool), and the
typed faults (server gone, a server that sends nothing, no server at all)."""

import signal
import socket
import time

import numpy as np
import pytest

pyigtl = pytest.importorskip("pyigtl")

from hardware.errors import RigFault, TrackerError, TrackerFault  # noqa: E402
from hardware.igtl_tracker import IGTLTracker  # noqa: E402

RATE = 40.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def servers():
    """Factory of pyigtl servers on free loopback ports (pyigtl's server serves one client in
    its life); stopped and their signal handlers undone afterwards."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    made = []

    def make():
        port = _free_port()
        made.append(pyigtl.OpenIGTLinkServer(port=port, local_server=True))
        return made[-1], port
    try:
        yield make
    finally:
        for srv in made:
            srv.stop()
        for s, h in saved.items():
            signal.signal(s, h)


@pytest.fixture
def server(servers):
    return servers()


def _pose(k: int) -> np.ndarray:
    th = 0.01 * k
    M = np.eye(4)
    M[:3, :3] = [[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]]
    M[:3, 3] = [10.0 + k, -5.0, 120.0 + 0.5 * k]          # mm
    return M


def _send(srv, k, t0, device="TipToTracker", status=None, matrix=None):
    msg = pyigtl.TransformMessage(_pose(k) if matrix is None else matrix,
                                  timestamp=t0 + k / RATE, device_name=device)
    if status is not None:
        msg.header_version = 2
        msg.metadata = {"TransformStatus": status}
    srv.send_message(msg, wait=False)


def _collect(tr, n, timeout=3.0):
    out = []
    t_end = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < t_end:
        out += tr.read()
        time.sleep(0.005)
    return out


def test_stream_timestamps_units_and_gaps(server):
    srv, port = server
    t0 = time.time() - 0.3
    _send(srv, 0, t0)
    tr = IGTLTracker("127.0.0.1", port, rate_hz=RATE, stale_after=10.0)
    with tr:
        assert tr.clock == "header"
        for k in (1, 2, 5):                      # 3 and 4 missing: two gap frames
            _send(srv, k, t0)
        _send(srv, 6, t0, status="INVALID")      # PLUS: tool out of view
        bad = _pose(7)
        bad[:3, :3] *= 2.0                        # not a rotation
        _send(srv, 7, t0, matrix=bad)
        _send(srv, 8, t0, device="OtherToTracker")   # another tool: ignored
        _send(srv, 9, t0)
        frames = _collect(tr, 10)
    nums = [f.frame_number for f in frames]
    assert nums == list(range(10)), nums
    valid = {f.frame_number for f in frames if f.valid}
    assert valid == {0, 1, 2, 5, 9}
    offset = time.time() - time.monotonic()
    for f in frames:
        if f.valid:
            k = f.frame_number
            np.testing.assert_allclose(f.position, _pose(k)[:3, 3] * 1e-3, atol=1e-6)
            np.testing.assert_allclose(f.rotation, _pose(k)[:3, :3], atol=1e-6)
            assert abs(f.t + offset - (t0 + k / RATE)) < 5e-3          # header time
            assert f.received >= f.t
        else:
            assert np.all(np.isnan(f.position))
    gap_t = [f.t for f in frames if f.frame_number in (3, 4)]
    np.testing.assert_allclose(np.array(gap_t) + offset, [t0 + 3 / RATE, t0 + 4 / RATE],
                               atol=5e-3)


def test_silent_tool_becomes_gaps_then_link_timeout_faults(server):
    srv, port = server
    t0 = time.time()
    _send(srv, 0, t0)
    with IGTLTracker("127.0.0.1", port, rate_hz=RATE, timeout=0.4) as tr:
        time.sleep(0.2)
        frames = tr.read()
        assert frames[0].valid and len(frames) >= 5          # 0.2 s of gaps at 40 Hz
        assert not any(f.valid for f in frames[1:])
        assert [f.frame_number for f in frames] == list(range(len(frames)))
        time.sleep(0.3)
        with pytest.raises(TrackerFault, match="nothing received"):
            tr.read()
        with pytest.raises(RigFault):                         # latched: a run holds
            tr.read()


def test_server_gone_is_a_fault_within_0_3_s(server):
    srv, port = server
    t0 = time.time()
    _send(srv, 0, t0)
    with IGTLTracker("127.0.0.1", port, rate_hz=RATE) as tr:
        tr.read()
        srv.stop()
        t_stop = time.monotonic()
        with pytest.raises(TrackerFault, match="link lost"):
            while time.monotonic() - t_stop < 2.0:
                tr.read()
                time.sleep(0.005)
        assert time.monotonic() - t_stop < 0.3


def test_no_server_and_silent_server_are_one_line_errors(servers):
    srv, port = servers()
    with pytest.raises(TrackerError, match="cannot connect") as ei:
        IGTLTracker("127.0.0.1", _free_port(), connect_timeout=0.3).connect()
    assert "\n" not in str(ei.value)
    with pytest.raises(TrackerError, match="sent no TRANSFORM 'TipToTracker'") as ei:
        IGTLTracker("127.0.0.1", port, connect_timeout=0.5).connect()
    srv, port = servers()
    _send(srv, 0, time.time(), device="StylusToTracker")
    with pytest.raises(TrackerError, match="StylusToTracker"):    # names what it saw
        IGTLTracker("127.0.0.1", port, connect_timeout=0.5).connect()
    with pytest.raises(TrackerError, match="port"):
        IGTLTracker("127.0.0.1", 70000)


def test_untrusted_header_clock_falls_back_to_receipt_time(server):
    srv, port = server
    t0 = time.time() - 3600.0                         # another computer, clock an hour off
    _send(srv, 0, t0)
    with IGTLTracker("127.0.0.1", port, rate_hz=RATE, latency=0.01) as tr:
        assert tr.clock == "receipt"
        f = _collect(tr, 1)[0]
        assert f.valid and abs(f.received - 0.01 - f.t) < 1e-9
        assert abs(f.t - time.monotonic()) < 1.0


def test_a_sample_that_arrives_after_its_gap_still_comes_out(server):
    """A host late to read (a loaded machine) reports a silent tool's samples as gaps; when
    the samples then arrive they come out after their gap frames, with their own times (they
    were dropped as 'already reported': a sixth of the samples at 100 ms control ticks)."""
    srv, port = server
    t0 = time.time()
    _send(srv, 0, t0)
    with IGTLTracker("127.0.0.1", port, rate_hz=RATE, stale_after=0.05) as tr:
        time.sleep(0.15)
        first = tr.read()                        # sample 0, then gaps up to now
        assert first[0].valid and len(first) >= 4 and not any(f.valid for f in first[1:])
        for k in (1, 2, 3):                      # the samples of frames 1-3 arrive late
            _send(srv, k, t0)
        late = [f for f in _collect(tr, 20, timeout=0.5) if f.valid]
        assert [f.frame_number for f in late] == [1, 2, 3]
        offset = time.time() - time.monotonic()
        for f in late:
            np.testing.assert_allclose(f.position, _pose(f.frame_number)[:3, 3] * 1e-3,
                                       atol=1e-6)
            assert abs(f.t + offset - (t0 + f.frame_number / RATE)) < 5e-3
        assert tr.late_samples == 3
        _send(srv, 2, t0)                        # a repeat is still dropped
        assert not [f for f in _collect(tr, 1, timeout=0.2) if f.valid]

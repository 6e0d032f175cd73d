"""Conformance of the device emulator to ``hardware/PROTOCOL.md``, rule by rule, on the wire.

The emulator (:class:`hardware.emulator.DeviceEmulator` over a real pseudo-terminal, serving in
real time) is driven with raw bytes; every packet it sends is checked to be the canonical
encoding of what it decodes to (COBS, CRC, layout: byte for byte), and each rule of the spec is
one test below. Rules -> tests:

* 1 framing: bad CRC / COBS / version / type / length dropped and counted
  (``test_s1_bad_packets...``), empty packets and resync 0x00, oversize runs; CRC check value,
  COBS vectors and the worked example are in ``test_hw_protocol.py``.
* 2 seq: stale SETPOINT/CLEAR refused with STALE_SEQ and counted, wrap-around, stale
  HEARTBEAT does not re-arm, STOP never refused.
* HELLO: VERSION field by field, wrong major stays IDLE, IDLE/HOLD/FAULT -> HOLD, ESTOP stays,
  ACTIVE stays, watchdog and rate ranges (0 = default), streaming at the reported rate.
* SETPOINT: refused in IDLE / ESTOP (ACK 1), HOLD -> ACTIVE with the id echoed in FRAMEs,
  clamped with ACK 2 and a WARNING report, wrong axis count / mode ACK 3, velocity stops at the
  travel limit with its flag and one report.
* HEARTBEAT: no answer, keeps the watchdog; host watchdog -> FAULT, flag, report, streaming.
* STOP (always ACK 0), ESTOP (latched, report, coasting), CLEAR (mask, -> HOLD).
* FRAME: layout, frame_seq +1, dropped frames still counted; SENSOR (code 13) holds.
* Host-side rules (device watchdog, fail safe, frame shape) are in ``test_hw_serial.py`` and
  ``test_fault_hw_serial.py``."""

from __future__ import annotations

import math
import os
import sys
import threading
import time

import numpy as np
import pytest
from tolerances_hw import CONFORMANCE_ANSWER_S

from hardware import protocol
from hardware.emulator import DeviceEmulator, open_pty
from hardware.framing import frame_packet
from hardware.plants import StiffnessPlant
from hardware.protocol import (
    AckStatus,
    AxisMode,
    DeviceState,
    FaultCode,
    Severity,
)
from hardware.sim_device import SimDevice

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="needs Linux ptys")

ANSWER_S = CONFORMANCE_ANSWER_S


@pytest.fixture(scope="module")
def cfg(rig_cfg):
    return rig_cfg


class Link:
    """The test plays the host on the pty slave; the emulator serves the master in a thread."""

    def __init__(self, cfg, robot, **dev):
        self.master, self.slave, _ = open_pty()
        os.set_blocking(self.slave, False)
        self.dev = SimDevice(cfg, StiffnessPlant(robot), heartbeat_timeout=0.2, **dev)
        self.emu = DeviceEmulator(self.dev, self.master)
        self.stop = threading.Event()
        self.th = threading.Thread(target=self.emu.serve, kwargs={"stop": self.stop},
                                   daemon=True)
        self.th.start()
        self.seq = 0
        self.buf = bytearray()
        self.rx: list[tuple[int, object]] = []

    def close(self):
        self.stop.set()
        self.th.join(5)
        os.close(self.master)
        os.close(self.slave)

    def send(self, msg, seq: int | None = None) -> int:
        if seq is None:
            seq, self.seq = self.seq, (self.seq + 1) & 0xFFFF
        os.write(self.slave, protocol.encode(msg, seq))
        return seq

    def send_raw(self, data: bytes) -> None:
        os.write(self.slave, data)

    def pump(self) -> None:
        try:
            data = os.read(self.slave, 65536)
        except BlockingIOError:
            return
        self.buf += data
        while (end := self.buf.find(0)) >= 0:
            raw = bytes(self.buf[:end + 1])
            del self.buf[:end + 1]
            if raw == b"\x00":
                continue
            seq, msg = protocol.decode(raw)
            # byte for byte: the device's packet is the canonical encoding of its content
            assert protocol.encode(msg, seq) == raw
            self.rx.append((seq, msg))

    def wait(self, pred, timeout: float = ANSWER_S):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.pump()
            v = pred()
            if v:
                return v
            time.sleep(0.002)
        raise AssertionError("no such answer from the device in time")

    def messages(self, cls, start: int = 0) -> list:
        return [m for _, m in self.rx[start:] if isinstance(m, cls)]

    def answer(self, cls, start: int):
        return self.wait(lambda: (ms := self.messages(cls, start)) and ms[0])

    def ack(self, seq: int, start: int) -> protocol.Ack:
        return self.wait(lambda: next((m for m in self.messages(protocol.Ack, start)
                                       if m.acked_seq == seq), None))

    def frame(self, start: int | None = None) -> protocol.Frame:
        n = len(self.rx) if start is None else start
        return self.answer(protocol.Frame, n)

    def hello(self, **kw) -> protocol.Version:
        """HELLO (a 1 s watchdog unless asked: the test sends no heartbeats between steps,
        and a loaded machine may take longer than 200 ms between them)."""
        kw.setdefault("heartbeat_timeout_ms", 1000)
        n = len(self.rx)
        self.send(protocol.Hello(**kw))
        return self.answer(protocol.Version, n)


@pytest.fixture
def link(cfg, robot):
    lk = Link(cfg, robot)
    yield lk
    lk.close()


def setpoint(cid, n, **axes):
    modes, vals = [0] * n, [0] * n
    for i, (m, v) in axes.items():
        modes[int(i[1:])], vals[int(i[1:])] = m, v
    return protocol.Setpoint(cid, tuple(modes), tuple(vals))


# -- 1. Framing ------------------------------------------------------------------------------
def test_s1_bad_packets_are_dropped_and_the_device_carries_on(link):
    good = protocol.encode_payload(protocol.Hello(), 0)
    bad_crc = bytearray(frame_packet(good))
    bad_crc[3] ^= 0x40
    wrong_version = frame_packet(bytes([2]) + good[1:])
    unknown_type = frame_packet(good[:1] + bytes([0x7F]) + good[2:])
    wrong_length = frame_packet(good + b"\x01")
    for pkt in (bytes(bad_crc), wrong_version, unknown_type, wrong_length, b"\x05\x01\x02"):
        link.send_raw(pkt if pkt.endswith(b"\x00") else pkt + b"\x00")
    time.sleep(0.1)
    link.pump()
    assert link.rx == []                                # nothing answered, nothing streamed
    st = link.emu.decoder.stats
    assert (st.bad_version, st.unknown_type, st.bad_length) == (1, 1, 1)
    assert st.bad_cobs + st.bad_crc == 2                # the flipped bit and the garbage
    v = link.hello()                                    # and the next good packet works
    assert v.proto_major == 1


def test_s1_empty_packets_and_a_leading_resync_zero_are_ignored(link):
    link.send_raw(b"\x00\x00\x00")
    v = link.hello()
    assert v.n_axes == 6
    assert link.emu.decoder.stats.bad_frames == 0


def test_s1_oversized_run_is_discarded_and_counted(link):
    link.send_raw(b"\x01" * 600 + b"\x00")
    v = link.hello()
    assert v.proto_major == 1 and link.emu.decoder.stats.oversized == 1


# -- HELLO / VERSION -------------------------------------------------------------------------
def test_hello_answers_version_field_by_field(link, cfg):
    v = link.hello(heartbeat_timeout_ms=200, frame_rate_hz=1000)
    assert v == protocol.Version(1, 0, 0, 1, 0, len(cfg.axes), 3, 1000, 200, "tacter-emu")
    assert link.dev.state == DeviceState.HOLD
    link.frame()                                        # streaming started


def test_hello_with_wrong_major_answers_version_and_stays_idle(link):
    v = link.hello(proto_major=2)
    assert v.proto_major == 1
    time.sleep(0.1)
    link.pump()
    assert link.dev.state == DeviceState.IDLE
    assert link.messages(protocol.Frame) == []          # no streaming started
    n = len(link.rx)
    seq = link.send(setpoint(1, 6, a0=(AxisMode.POSITION, 100)))
    assert link.ack(seq, n).status == AckStatus.REJECTED_STATE


@pytest.mark.parametrize("state, after", [(DeviceState.HOLD, DeviceState.HOLD),
                                          (DeviceState.FAULT, DeviceState.HOLD),
                                          (DeviceState.ESTOP, DeviceState.ESTOP)])
def test_hello_state_transitions(link, state, after):
    link.hello()
    if state == DeviceState.FAULT:
        link.dev.heartbeat_timeout = 0.05
        link.wait(lambda: link.dev.state == DeviceState.FAULT)    # host watchdog -> FAULT
    elif state == DeviceState.ESTOP:
        n = len(link.rx)
        link.ack(link.send(protocol.Estop(0)), n)
    link.hello()
    assert link.dev.state == after


def test_hello_while_active_keeps_active(link):
    link.hello()
    n = len(link.rx)
    link.ack(link.send(setpoint(1, 6, a3=(AxisMode.VELOCITY, 100))), n)
    assert link.dev.state == DeviceState.ACTIVE
    link.hello()
    assert link.dev.state == DeviceState.ACTIVE


@pytest.mark.parametrize("asked, used", [(0, 200), (10, 50), (49, 50), (50, 50), (1000, 1000),
                                         (1001, 1000), (65535, 1000)])
def test_hello_watchdog_request_is_clamped_and_reported(link, asked, used):
    assert link.hello(heartbeat_timeout_ms=asked).heartbeat_timeout_ms == used
    assert link.dev.heartbeat_timeout == pytest.approx(used * 1e-3)


def test_hello_zero_watchdog_after_another_means_default(link):
    assert link.hello(heartbeat_timeout_ms=900).heartbeat_timeout_ms == 900
    assert link.hello(heartbeat_timeout_ms=0).heartbeat_timeout_ms == 200


@pytest.mark.parametrize("asked, used", [(0, 1000), (1, 50), (500, 500), (65535, 1000)])
def test_hello_frame_rate_is_clamped_and_reported(link, asked, used):
    assert link.hello(frame_rate_hz=asked).frame_rate_hz == used


def test_frames_stream_at_the_reported_rate(link):
    link.hello(frame_rate_hz=200, heartbeat_timeout_ms=1000)
    n = len(link.rx)
    frames = link.wait(lambda: (fs := link.messages(protocol.Frame, n)) and len(fs) > 40 and fs,
                       5.0)
    # device time between frames (a loaded host may make the emulator skip time ahead, so
    # the median spacing is the rate it streams at)
    dts = np.diff([f.device_time_us for f in frames])
    assert np.median(dts) == pytest.approx(1e6 / 200, rel=0.05)


# -- SETPOINT --------------------------------------------------------------------------------
def test_setpoint_refused_in_idle(link):
    n = len(link.rx)
    seq = link.send(setpoint(7, 6, a0=(AxisMode.POSITION, 100)))
    assert link.ack(seq, n) == protocol.Ack(0x10, seq, AckStatus.REJECTED_STATE, 7)


def test_setpoint_accepted_in_hold_goes_active_and_is_echoed(link):
    link.hello(heartbeat_timeout_ms=1000)
    n = len(link.rx)
    seq = link.send(setpoint(42, 6, a0=(AxisMode.POSITION, 600)))
    assert link.ack(seq, n) == protocol.Ack(0x10, seq, AckStatus.OK, 42)
    f = link.wait(lambda: next((m for m in link.messages(protocol.Frame, n)
                                if m.command_id == 42), None))
    assert f.state == DeviceState.ACTIVE
    link.wait(lambda: abs(link.dev.counts[0] - 600) <= 1)
    assert abs(link.frame().counts[0] - 600) <= 1


@pytest.mark.parametrize("mode, value, code", [(AxisMode.POSITION, 10**8, FaultCode.TRAVEL_LIMIT),
                                               (AxisMode.VELOCITY, 10**7, FaultCode.SPEED_LIMIT)])
def test_setpoint_beyond_a_limit_is_clamped_acked_2_and_reported(link, mode, value, code):
    link.hello()
    n = len(link.rx)
    seq = link.send(setpoint(3, 6, a3=(mode, value)))
    assert link.ack(seq, n).status == AckStatus.REJECTED_LIMIT
    rep = link.answer(protocol.Fault, n)
    assert (rep.code, rep.severity, rep.axis) == (code, Severity.WARNING, 3)
    assert link.dev.state == DeviceState.ACTIVE            # still applied, clamped


@pytest.mark.parametrize("msg", [protocol.Setpoint(1, (1,) * 5, (0,) * 5),
                                 protocol.Setpoint(1, (1, 1, 1, 1, 1, 9), (0,) * 6)])
def test_setpoint_with_wrong_axis_count_or_mode_is_bad_request(link, msg):
    link.hello()
    n = len(link.rx)
    seq = link.send(msg)
    assert link.ack(seq, n).status == AckStatus.BAD_REQUEST


def test_velocity_mode_stops_at_the_travel_limit_flags_and_reports_it(cfg, robot):
    hi = cfg.axes[3].max
    lk = Link(cfg, robot, initial_positions={"inner_translation": hi - 0.1e-3})
    try:
        lk.hello(heartbeat_timeout_ms=1000)
        n = len(lk.rx)
        lk.ack(lk.send(setpoint(1, 6, a3=(AxisMode.VELOCITY, 5958))), n)
        rep = lk.wait(lambda: next((m for m in lk.messages(protocol.Fault, n)
                                    if m.code == FaultCode.TRAVEL_LIMIT), None), 3.0)
        assert rep.severity == Severity.WARNING and rep.axis == 3
        time.sleep(0.2)
        f = lk.frame()
        assert f.limit_flags >> 7 & 1                       # bit 2i+1, i = 3
        assert lk.dev.x[3] <= hi + 1 / cfg.counts_per_meter  # never past the soft limit
        assert len([m for m in lk.messages(protocol.Fault, n)
                    if m.code == FaultCode.TRAVEL_LIMIT]) == 1
    finally:
        lk.close()


# -- HEARTBEAT and the host watchdog ----------------------------------------------------------
def test_heartbeat_has_no_answer(link):
    link.hello()
    n = len(link.rx)
    link.send(protocol.Heartbeat(5))
    time.sleep(0.05)
    link.pump()
    assert [m for _, m in link.rx[n:] if not isinstance(m, protocol.Frame)] == []


def test_host_watchdog_holds_faults_reports_and_keeps_streaming(link):
    link.hello(heartbeat_timeout_ms=100)
    n = len(link.rx)
    link.ack(link.send(setpoint(1, 6, a3=(AxisMode.VELOCITY, 3000))), n)
    t0 = time.monotonic()
    rep = link.wait(lambda: next((m for m in link.messages(protocol.Fault, n)
                                  if m.code == FaultCode.HOST_WATCHDOG), None))
    assert 0.09 <= time.monotonic() - t0
    assert rep.severity == Severity.FAULT
    f = link.frame()
    assert f.state == DeviceState.FAULT and f.fault_flags & 1
    n = len(link.rx)
    link.ack(link.send(protocol.Clear(0xFFFF)), n)          # only CLEAR (or HELLO) leaves
    assert link.dev.state == DeviceState.HOLD and link.dev.fault_flags == 0


def test_heartbeats_keep_the_watchdog_from_firing(link):
    # 30 ms beats against a 400 ms watchdog: the margin absorbs a loaded machine's late
    # wake-ups (a 100 ms watchdog was missed at load 15); firing is tested above at 100 ms.
    link.hello(heartbeat_timeout_ms=400)
    for _ in range(15):
        link.send(protocol.Heartbeat(0))
        time.sleep(0.03)
    assert link.dev.state == DeviceState.HOLD


# -- STOP, ESTOP, CLEAR ----------------------------------------------------------------------
def test_stop_holds_and_always_acks_ok(link):
    n = len(link.rx)
    seq = link.send(protocol.Stop())                        # even in IDLE
    assert link.ack(seq, n) == protocol.Ack(0x12, seq, AckStatus.OK, 0)
    link.hello()
    n = len(link.rx)
    link.ack(link.send(setpoint(1, 6, a3=(AxisMode.VELOCITY, 3000))), n)
    seq = link.send(protocol.Stop())
    assert link.ack(seq, n).status == AckStatus.OK
    assert link.dev.state == DeviceState.HOLD


def test_estop_latches_reports_and_clear_rearms(link):
    link.hello()
    n = len(link.rx)
    seq = link.send(protocol.Estop(1))
    assert link.ack(seq, n) == protocol.Ack(0x13, seq, AckStatus.OK, 0)
    rep = link.answer(protocol.Fault, n)
    assert (rep.code, rep.severity, rep.value) == (FaultCode.ESTOP, Severity.ESTOP, 1.0)
    f = link.frame()
    assert f.state == DeviceState.ESTOP and f.fault_flags >> 2 & 1
    n = len(link.rx)
    assert link.ack(link.send(setpoint(2, 6, a0=(1, 5))), n).status == \
        AckStatus.REJECTED_STATE
    seq = link.send(protocol.Clear(0xFFFF))
    assert link.ack(seq, n) == protocol.Ack(0x14, seq, AckStatus.OK, 0)
    f = link.frame()
    assert f.state == DeviceState.HOLD and f.fault_flags == 0


def test_clear_mask_clears_only_its_flags(link):
    link.hello()
    n = len(link.rx)
    link.ack(link.send(protocol.Estop(0)), n)
    link.ack(link.send(setpoint(2, 6, a0=(1, 10**8))), n)   # refused: no TRAVEL flag
    link.ack(link.send(protocol.Clear(0x0001)), n)          # HOST_WATCHDOG bit only
    assert link.dev.fault_flags >> 2 & 1                    # ESTOP flag still set
    assert link.dev.state == DeviceState.HOLD


# -- FRAME layout ----------------------------------------------------------------------------
def test_frame_layout(link, cfg):
    link.hello()
    link.pump()
    raw_frames = []
    n = len(link.rx)
    f = link.frame(n)
    body = f.encode_body()
    assert len(body) == 24 + 4 * len(cfg.axes) + 4 * 3
    assert body[17] == len(cfg.axes) and body[18] == 3 and body[19] == 0
    assert f.state == DeviceState.HOLD and f.command_id == 0
    assert all(math.isfinite(s) for s in f.signals)
    frames = link.wait(lambda: (fs := link.messages(protocol.Frame, n)) and len(fs) > 20 and fs)
    seqs = [m.frame_seq for m in frames]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))        # +1 per frame
    times = [m.device_time_us for m in frames]
    assert times == sorted(times)
    del raw_frames


# -- Sequence numbers ------------------------------------------------------------------------
def test_replayed_and_out_of_order_setpoints_are_refused_and_counted(link):
    link.hello()                                            # seq 0
    n = len(link.rx)
    s1 = link.send(setpoint(1, 6, a0=(1, 1000)), seq=5)     # a gap is fine
    assert link.ack(s1, n).status == AckStatus.OK
    n = len(link.rx)
    link.send(setpoint(2, 6, a0=(1, 2000)), seq=5)          # replay
    link.wait(lambda: len(link.messages(protocol.Ack, n)) == 1)
    link.send(setpoint(3, 6, a0=(1, 3000)), seq=4)          # out of order
    acks = link.wait(lambda: (a := link.messages(protocol.Ack, n)) and len(a) == 2 and a)
    assert [(a.acked_seq, a.status, a.command_id) for a in acks] == \
        [(5, AckStatus.STALE_SEQ, 2), (4, AckStatus.STALE_SEQ, 3)]
    def rejections():
        return [m for m in link.messages(protocol.Fault, n)
                if m.code == FaultCode.COMMAND_REJECTED]

    link.wait(lambda: len(rejections()) == 2)       # the reports may trail their ACKs
    reps = rejections()
    assert len(reps) == 2 and reps[0].severity == Severity.WARNING
    assert link.emu.stale_seq == 2
    assert link.dev.targets[0] == 1000 and link.dev.command_id == 1     # not applied


def test_seq_wraps_around(link):
    link.hello(heartbeat_timeout_ms=1000)
    link.send(protocol.Hello(heartbeat_timeout_ms=1000), seq=65534)    # new session at 65534
    n = len(link.rx)
    assert link.ack(link.send(setpoint(1, 6, a0=(1, 10)), seq=65535), n).status == 0
    assert link.ack(link.send(setpoint(2, 6, a0=(1, 20)), seq=0), n).status == 0
    n = len(link.rx)
    assert link.ack(link.send(setpoint(3, 6, a0=(1, 30)), seq=65535), n).status == \
        AckStatus.STALE_SEQ


def test_stale_heartbeat_does_not_rearm_but_stop_is_never_refused(link):
    link.hello(heartbeat_timeout_ms=100)
    link.send(protocol.Heartbeat(0), seq=10)
    n = len(link.rx)
    link.ack(link.send(setpoint(1, 6, a3=(2, 3000)), seq=11), n)
    for _ in range(8):                                      # replays of an old heartbeat
        link.send(protocol.Heartbeat(0), seq=10)
        time.sleep(0.03)
    assert link.dev.state == DeviceState.FAULT              # the watchdog fired anyway
    n = len(link.rx)
    seq = link.send(protocol.Stop(), seq=3)                 # stale, but STOP is always taken
    assert link.ack(seq, n).status == AckStatus.OK


# -- Sensor plausibility (code 13) -----------------------------------------------------------
@pytest.mark.parametrize("kind", ["sensor_nan", "sensor_dead", "sensor_stuck"])
def test_device_holds_on_an_implausible_sensor(cfg, robot, kind):
    lk = Link(cfg, robot)
    try:
        lk.hello(heartbeat_timeout_ms=1000)
        n = len(lk.rx)
        lk.ack(lk.send(setpoint(1, 6, a0=(AxisMode.POSITION, 12000))), n)   # ~2 mm: taut
        lk.wait(lambda: lk.dev.T_robot[0] > 0.5, 3.0)
        lk.dev.inject(kind, "outer")
        if kind == "sensor_stuck":
            lk.ack(lk.send(setpoint(2, 6, a0=(AxisMode.POSITION, 0))), n)   # moves, reads same
        rep = lk.wait(lambda: next((m for m in lk.messages(protocol.Fault, n)
                                    if m.code == FaultCode.SENSOR), None), 3.0)
        assert rep.severity == Severity.FAULT and rep.axis == 0
        f = lk.frame()
        assert f.state == DeviceState.FAULT and f.fault_flags >> 12 & 1
        n = len(lk.rx)
        assert lk.ack(lk.send(setpoint(3, 6, a0=(1, 100))), n).status == \
            AckStatus.REJECTED_STATE
    finally:
        lk.close()


def test_device_to_host_types_sent_to_the_device_are_bad_requests(link):
    n = len(link.rx)
    seq = link.send(protocol.Ack(0x10, 0, 0, 0))
    assert link.ack(seq, n) == protocol.Ack(0x22, seq, AckStatus.BAD_REQUEST, 0)


def test_estop_disables_the_drivers_at_once(link):
    link.hello(heartbeat_timeout_ms=1000)
    n = len(link.rx)
    link.ack(link.send(setpoint(1, 6, a3=(AxisMode.VELOCITY, 5958))), n)
    link.wait(lambda: link.dev.v[3] > 0.5e-3, 2.0)
    link.ack(link.send(protocol.Estop(0)), n)
    # no controlled deceleration: the drive reference drops to zero at the next 1 ms step
    link.wait(lambda: link.dev.v_ref[3] == 0.0, 0.05)
    assert link.dev.state == DeviceState.ESTOP
    time.sleep(0.15)                                    # the motor spins down (time constant)
    x = link.dev.x[3]
    time.sleep(0.1)
    assert abs(link.dev.x[3] - x) < 1e-6


def test_frames_the_link_cannot_take_are_dropped_and_counted_in_frame_seq(link):
    link.hello(heartbeat_timeout_ms=1000)
    link.frame()
    for _ in range(20):                                 # the host stops reading
        link.send(protocol.Heartbeat(0))
        time.sleep(0.1)
    assert link.emu.frames_dropped > 0

    def gaps():
        seqs = [m.frame_seq for m in link.messages(protocol.Frame)]
        return [b - a for a, b in zip(seqs, seqs[1:], strict=False) if b - a != 1]
    assert min(link.wait(gaps, 5.0)) > 1                # lost frames show as seq gaps

"""Fault injection on the serial link (issue 19): a hostile or broken device and failing host
threads. The emulator serves a pty in a thread of this process and records what reaches the
device, with its arrival time, so "the device saw STOP within 50 ms" is measured on the wire."""

from __future__ import annotations

import os
import select
import sys
import threading
import time

import pytest
from tolerances_hw import FAILSAFE_STOP_S, PTY_TIMEOUT_S

from hardware import protocol
from hardware.emulator import DeviceEmulator, open_pty
from hardware.errors import LinkFault, ProtocolError
from hardware.plants import StiffnessPlant
from hardware.protocol import DeviceState, FaultCode, MsgType, StreamDecoder
from hardware.rig_config import rig_config
from hardware.serial_rig import SerialRig
from hardware.sim_device import SimDevice

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="needs Linux ptys")


class RecordingEmulator(DeviceEmulator):
    """The emulator, recording every host packet (arrival time, type), able to slip a packet
    of the test's choice into its output stream (a hostile device or a man in the middle)."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.rx: list[tuple[float, int]] = []
        self.inject: bytes | None = None
        self.inject_t: float | None = None

    def handle(self, seq, msg):
        self.rx.append((time.monotonic(), msg.TYPE))
        super().handle(seq, msg)

    def _flush(self):
        if self.inject is not None:
            self._out += self.inject
            self.inject = None
            self.inject_t = time.monotonic()
        return super()._flush()

    def first_after(self, t0: float, *types) -> float | None:
        return next((t for t, ty in list(self.rx) if t >= t0 and ty in types), None)


@pytest.fixture
def bench(robot):
    cfg = rig_config(robot)
    master, slave, path = open_pty()
    dev = SimDevice(cfg, StiffnessPlant(robot), heartbeat_timeout=0.2)
    emu = RecordingEmulator(dev, master)
    stop = threading.Event()
    th = threading.Thread(target=emu.serve, kwargs={"stop": stop}, daemon=True)
    th.start()
    yield emu, dev, path
    stop.set()
    th.join(5)
    os.close(master)
    os.close(slave)


def wait_for(pred, timeout=PTY_TIMEOUT_S):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if (v := pred()):
            return v
        time.sleep(0.002)
    raise AssertionError("condition not met in time")


def assert_failed_safe(rig, emu, dev, t0, what):
    """STOP on the wire within 50 ms, heartbeats stopped, a latched typed fault that every
    call raises, and the device holding."""
    t_stop = wait_for(lambda: emu.first_after(t0, MsgType.STOP, MsgType.ESTOP), 2.0)
    assert t_stop - t0 <= FAILSAFE_STOP_S, f"{what}: STOP after {(t_stop - t0) * 1e3:.1f} ms"
    time.sleep(0.15)
    late = [t for t, ty in emu.rx if ty == MsgType.HEARTBEAT and t > t_stop + 0.06]
    assert late == [], f"{what}: heartbeats kept going"
    wait_for(lambda: dev.state in (DeviceState.HOLD, DeviceState.FAULT), 2.0)
    x = dev.counts.copy()
    time.sleep(0.2)
    assert abs(int(dev.counts[3]) - int(x[3])) <= 2            # it holds
    with pytest.raises(LinkFault) as exc:
        rig.read()
    assert exc.value.event.code == FaultCode.PROTOCOL
    with pytest.raises(LinkFault):
        rig.command(positions={"outer": 1e-4})
    assert rig.fault is exc.value.event
    assert any(e.code == FaultCode.PROTOCOL for e in rig.events())


def moving_rig(robot, path, cls=SerialRig):
    rig = cls(path, robot)
    rig.connect()
    rig.command(velocities={"inner_translation": 0.5e-3})
    wait_for(lambda: rig.read().state == DeviceState.ACTIVE)
    return rig


@pytest.mark.parametrize("n_axes, n_sensors", [(5, 3), (7, 3), (6, 2), (6, 0)])
def test_frame_with_wrong_shape_stops_the_device(bench, robot, n_axes, n_sensors):
    emu, dev, path = bench
    rig = moving_rig(robot, path)
    try:
        bad = protocol.Frame(int(dev.t * 1e6), 1, 0, 1, 0, 0, (0,) * n_axes, (0.25,) * n_sensors)
        emu.inject = protocol.encode(bad, 999)
        wait_for(lambda: emu.inject_t, 2.0)
        assert_failed_safe(rig, emu, dev, emu.inject_t, "bad frame")
        assert "FRAME with" in str(rig.fault.message)
    finally:
        rig.close()


class HeartbeatFails(SerialRig):
    """Fault injection into the heartbeat thread: its 5th message raises."""

    n = 0
    fail_t: float | None = None

    def _heartbeat_message(self):
        self.n += 1
        if self.n == 5:
            self.fail_t = time.monotonic()
            raise RuntimeError("injected heartbeat fault")
        return super()._heartbeat_message()


class ReaderFails(SerialRig):
    """Fault injection into the reader thread: dispatching the 300th packet raises."""

    n = 0
    fail_t: float | None = None

    def _dispatch(self, seq, msg):
        self.n += 1
        if self.n == 300:
            self.fail_t = time.monotonic()
            raise RuntimeError("injected reader fault")
        super()._dispatch(seq, msg)


@pytest.mark.parametrize("cls", [HeartbeatFails, ReaderFails])
def test_an_exception_in_any_rig_thread_stops_the_device(bench, robot, cls):
    emu, dev, path = bench
    rig = moving_rig(robot, path, cls)
    try:
        t0 = wait_for(lambda: rig.fail_t, 5.0)
        assert_failed_safe(rig, emu, dev, t0, cls.__name__)
        assert "injected" in rig.fault.message
    finally:
        rig.close()
    # a new session revives the rig
    with SerialRig(path, robot) as again:
        assert again.read().state in (DeviceState.HOLD, DeviceState.FAULT)


def test_bad_frame_during_hello_is_a_protocol_error(robot):
    cfg = rig_config(robot)
    master, slave, path = open_pty()
    os.set_blocking(master, True)
    stop = threading.Event()
    got = []

    def device():
        dec = StreamDecoder()
        while not stop.is_set():
            r, _, _ = select.select([master], [], [], 0.01)
            if not r:
                continue
            for _, msg in dec.feed(os.read(master, 4096)):
                got.append(msg)
                if isinstance(msg, protocol.Hello):
                    os.write(master, protocol.encode(
                        protocol.Frame(0, 1, 0, 2, 0, 0, (0,) * 5, (0.25,) * 3), 0))
                    os.write(master, protocol.encode(
                        protocol.Version(1, 0, 0, 1, 0, len(cfg.axes), 3, 1000, 200, "x"), 1))

    th = threading.Thread(target=device, daemon=True)
    th.start()
    try:
        with pytest.raises(ProtocolError, match="FRAME with 5 axes"):
            SerialRig(path, robot, hello_timeout=1.0).connect()
        time.sleep(0.05)
        assert any(isinstance(m, protocol.Stop) for m in got)      # it stopped the device
    finally:
        stop.set()
        th.join(5)
        os.close(master)
        os.close(slave)


def test_device_that_clamps_the_watchdog_is_refused(bench, robot):
    emu, dev, path = bench
    emu.device.hello = _clamping_hello(emu.device.hello)
    with pytest.raises(ProtocolError, match="watchdog"):
        SerialRig(path, robot).connect()


def _clamping_hello(hello):
    def h(proto_major=1, heartbeat_timeout_ms=None, frame_rate_hz=None):
        return hello(proto_major, 1000, frame_rate_hz)       # a device that arms 1 s
    return h

"""SerialRig against the device emulator over a pseudo-terminal, and against a scripted device
that checks the host's bytes one by one."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import pytest
from bench_fixtures import served, slowed
from tolerances_hw import (
    MIN_FRAME_RATE_HZ,
    PTY_TIMEOUT_S,
    RATE_WINDOW_S,
    WATCHDOG_S,
    WATCHDOG_SLACK_S,
)

from hardware import protocol
from hardware.emulator import open_pty
from hardware.errors import DeviceTimeout, RigFault, SerialPortError
from hardware.protocol import DeviceState, FaultCode, StreamDecoder
from hardware.rig_config import rig_config
from hardware.serial_rig import SerialRig
from tacter_ctrl.robot_file import load_robot

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="needs Linux ptys")


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture
def emulator():
    """`tacter rig-emulator --pty` in its own process (bounded: --duration, --idle-exit)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "tacter_ctrl.cli.main", "rig-emulator", "--pty", "--truth",
         "stiffness", "--duration", "90", "--idle-exit", "10"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = proc.stdout.readline().strip()
        assert line.startswith("PTY "), line
        yield proc, line.split(" ", 1)[1]
    finally:
        proc.send_signal(signal.SIGCONT)
        proc.kill()
        proc.wait(timeout=10)


def wait_for(pred, timeout=PTY_TIMEOUT_S, period=0.005):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(period)
    raise AssertionError("condition not met in time")


def test_commands_arrive_and_frames_stream(emulator, robot):
    _, path = emulator
    with SerialRig(path, robot) as rig:
        assert rig.version.device_id == "tacter-emu"
        n0 = rig.frames_received
        wait_for(lambda: rig.frames_received - n0 > 200)
        t_start = time.monotonic()
        wait_for(lambda: time.monotonic() - t_start > RATE_WINDOW_S + 0.1)
        rate = rig.frame_rate(RATE_WINDOW_S)
        assert rate >= MIN_FRAME_RATE_HZ, rate
        # frame numbers are consecutive over the window: nothing lost on the link
        assert rig.decoder_stats.bad_frames == 0
        cmd = rig.command(positions={"outer": 0.4e-3, "inner_translation": 0.3e-3})
        f = wait_for(lambda: (fr := rig.read()).command_id == cmd.command_id and fr)
        assert f.state == DeviceState.ACTIVE
        cpm = rig.cfg.counts_per_meter
        f = wait_for(lambda: abs(rig.read().counts[0] - round(0.4e-3 * cpm)) <= 2 and
                     abs(rig.read().counts[3] - round(0.3e-3 * cpm)) <= 2 and rig.read())
        assert f.tensions[0] > 0.0        # the stiffness plant pulls back on the outer tendon
        rig.stop()
        wait_for(lambda: rig.read().state == DeviceState.HOLD)


def test_heartbeat_loss_makes_device_hold(emulator, robot):
    _, path = emulator
    with SerialRig(path, robot) as rig:
        rig.command(velocities={"inner_translation": 0.5e-3})
        wait_for(lambda: rig.read().state == DeviceState.ACTIVE)
        rig.events()
        rig.heartbeat_enabled = False
        t0 = time.monotonic()
        wait_for(lambda: rig.read().state == DeviceState.FAULT)
        assert time.monotonic() - t0 < WATCHDOG_S + WATCHDOG_SLACK_S
        assert time.monotonic() - t0 >= WATCHDOG_S * 0.9
        f = rig.read()
        assert FaultCode.HOST_WATCHDOG in f.faults
        evs = wait_for(lambda: [e for e in rig.events() if e.code == FaultCode.HOST_WATCHDOG])
        assert evs[0].source == "device"
        # the device holds: the translation stops (after its deceleration) and stays
        time.sleep(0.3)
        x1 = rig.read().counts[3]
        time.sleep(0.3)
        assert abs(rig.read().counts[3] - x1) <= 2
        with pytest.raises(RigFault):
            rig.command(positions={"outer": 1e-4})
        rig.heartbeat_enabled = True
        rig.clear_faults()
        wait_for(lambda: rig.read().state == DeviceState.HOLD and rig.read().fault_flags == 0)
        rig.command(positions={"outer": 1e-4})
        wait_for(lambda: rig.read().state == DeviceState.ACTIVE)


def test_device_silence_makes_host_stop(emulator, robot):
    proc, path = emulator
    with SerialRig(path, robot) as rig:
        rig.command(velocities={"inner_translation": 0.5e-3})
        wait_for(lambda: rig.read().state == DeviceState.ACTIVE)
        rig.events()
        proc.send_signal(signal.SIGSTOP)            # the device freezes: no more frames
        t0 = time.monotonic()
        try:
            def timed_out():
                try:
                    rig.read()
                except DeviceTimeout:
                    return True
                return False
            wait_for(timed_out)
            assert time.monotonic() - t0 < WATCHDOG_S + WATCHDOG_SLACK_S
            evs = [e for e in rig.events() if e.code == FaultCode.DEVICE_WATCHDOG]
            assert evs and "STOP" in evs[0].message
            with pytest.raises(RigFault):
                rig.command(positions={"outer": 1e-4})
        finally:
            proc.send_signal(signal.SIGCONT)
        # the device wakes up, reads the host's STOP and holds
        wait_for(lambda: _state_or_none(rig) in (DeviceState.HOLD, DeviceState.FAULT))
        rig.heartbeat_enabled = True
        rig.clear_faults()
        assert rig.fault is None


def _state_or_none(rig):
    try:
        return rig.read().state
    except DeviceTimeout:
        return None


class ScriptedDevice:
    """A device played by the test on a pty master: records the host's packets verbatim."""

    def __init__(self, cfg):
        self.master, self.slave, self.path = open_pty()
        os.set_blocking(self.master, True)
        self.cfg = cfg
        self.raw = bytearray()
        self.decoder = StreamDecoder()
        self.messages = []
        self.stop = threading.Event()
        self.seq = 0
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def send(self, msg):
        os.write(self.master, protocol.encode(msg, self.seq))
        self.seq += 1

    def frame(self, cid=0, state=DeviceState.HOLD):
        n, ns = len(self.cfg.axes), len(self.cfg.tension_sensor.sensors)
        self.send(protocol.Frame(self.seq * 1000, self.seq, cid, int(state), 0, 0,
                                 (0,) * n, (0.25,) * ns))

    def run(self):
        import select
        deadline = time.monotonic() + PTY_TIMEOUT_S
        while not self.stop.is_set() and time.monotonic() < deadline:
            r, _, _ = select.select([self.master], [], [], 0.002)
            if r:
                data = os.read(self.master, 4096)
                self.raw += data
                for seq, msg in self.decoder.feed(data):
                    self.messages.append((seq, msg))
                    if isinstance(msg, protocol.Hello):
                        self.send(protocol.Version(1, 0, 0, 1, 0, len(self.cfg.axes), 3, 1000, 200,
                                                   "script"))
                    elif isinstance(msg, protocol.Setpoint):
                        self.send(protocol.Ack(0x10, seq, 0, msg.command_id))
                    elif isinstance(msg, protocol.Clear | protocol.Stop | protocol.Estop):
                        self.send(protocol.Ack(int(msg.TYPE), seq, 0, 0))
            self.frame()

    def close(self):
        self.stop.set()
        self.thread.join(5)
        os.close(self.master)
        os.close(self.slave)


def test_host_bytes_exactly(robot):
    cfg = rig_config(robot)
    dev = ScriptedDevice(cfg)
    try:
        rig = SerialRig(dev.path, robot)
        with rig:
            rig.command(positions={"outer": 1e-3}, velocities={"inner_translation": -0.5e-3})
            rig.stop()
        # the session opens with a resync 0x00 then HELLO with seq 0, byte for byte
        hello = protocol.encode(protocol.Hello(1, 0, 200, 1000), 0)
        assert bytes(dev.raw[:1 + len(hello)]) == b"\x00" + hello
        msgs = [m for _, m in dev.messages if not isinstance(m, protocol.Heartbeat)]
        assert msgs[0] == protocol.Hello(1, 0, 200, 1000)
        # 1 mm = 5958.4 counts -> 5958; -0.5 mm/s = -2979.2 counts/s -> -2979; KEEP for others
        assert msgs[1] == protocol.Setpoint(1, (1, 0, 0, 2, 0, 0), (5958, 0, 0, -2979, 0, 0))
        assert isinstance(msgs[2], protocol.Stop)
        assert isinstance(msgs[-1], protocol.Stop)          # close() stops the rig
        seqs = [s for s, _ in dev.messages]
        assert seqs == list(range(len(seqs)))               # one counter over every packet
        assert any(isinstance(m, protocol.Heartbeat) for _, m in dev.messages)
    finally:
        dev.close()


def test_missing_port_is_actionable(robot):
    with pytest.raises(SerialPortError, match="no such serial port"):
        SerialRig("/dev/does-not-exist-tacter", robot).connect()


def test_constructor_does_not_open_the_port(robot):
    rig = SerialRig("/dev/does-not-exist-tacter", robot)     # no error until connect()
    assert not rig.connected



def test_a_new_session_after_a_gap_starts_clean(emulator, robot):
    """Host A closes; the device keeps streaming into the pty and its host watchdog fires in
    the gap; host B's session must not inherit any of it: no fault and no event (a queued
    FAULT of the gap, or a backlog of A's frames that starves B's watchdogs, used to hold B)."""
    _, path = emulator
    for session in range(3):
        with SerialRig(path, robot) as rig:
            t0 = rig.read().t
            time.sleep(0.3)
            assert rig.fault is None, (session, rig.fault)
            assert rig.events() == [], session
            assert rig.read().t > t0
        time.sleep(WATCHDOG_S * 2)      # the device's host watchdog fires in the gap


def test_an_emulator_behind_real_time_keeps_the_link_served(robot):
    """A device loop at half real time (2 ms a 1 ms step) is always catching up. The link
    must stay served meanwhile: the host gets FRAMEs and the device reads the heartbeats, so
    neither watchdog fires (a 200-step catch-up went 400 ms without either, and the device
    held a host that had sent every heartbeat)."""
    from hardware.plants import StiffnessPlant
    from hardware.sim_device import SimDevice

    dev = slowed(SimDevice(rig_config(robot), StiffnessPlant(robot), heartbeat_timeout=None),
                 0.002)
    with served(dev) as srv, SerialRig(srv.path, robot) as rig:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.5:
            time.sleep(0.05)
            assert rig.fault is None, rig.fault
        assert not [e for e in rig.events() if e.severity >= 2]
        assert dev.state != DeviceState.FAULT

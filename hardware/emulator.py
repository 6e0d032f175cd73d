"""Device emulator: a :class:`~hardware.sim_device.SimDevice` served over a file descriptor.

``tacter rig-emulator --pty`` opens a pseudo-terminal (``os.openpty``), prints the path of its
slave side (``PTY /dev/pts/N``) and serves the protocol of ``PROTOCOL.md`` on the master side
in real time, so that :class:`hardware.serial_rig.SerialRig` is exercised byte for byte.

The device clock follows the wall clock (``time.monotonic``); the simulation steps in ``dt``
and streams one FRAME per ``1 / frame_rate`` of device time. When the host does not read, the
pty buffer fills and frames are dropped (counted), never blocking the device loop.
"""

from __future__ import annotations

import errno
import os
import select
import time
import tty

from hardware import protocol
from hardware.protocol import AckStatus, MsgType, StreamDecoder
from hardware.sim_device import SimDevice


def open_pty() -> tuple[int, int, str]:
    """(master fd, slave fd, slave path), slave in raw mode (no echo, no line editing)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


class DeviceEmulator:
    """Serve ``device`` on ``fd`` (non-blocking, e.g. a pty master).

    Parameters
    ----------
    device : SimDevice — its ``heartbeat_timeout`` is the host watchdog (200 ms default here).
    fd : int — read/write file descriptor.
    frame_rate : Hz of FRAME streaming (default the rig file's, 1 kHz).
    max_catch_up : steps run in one go when the loop fell behind (then time skips ahead).
    """

    def __init__(self, device: SimDevice, fd: int, *, frame_rate: float | None = None,
                 max_catch_up: int = 200):
        self.device = device
        if device.heartbeat_timeout is None:
            device.heartbeat_timeout = device.cfg.safety.heartbeat_timeout
        self.fd = fd
        self.frame_rate = frame_rate or device.cfg.frame_rate
        self.decoder = StreamDecoder()
        self.seq = 0
        self.streaming = False
        self.frames_sent = 0
        self.frames_dropped = 0
        self.max_catch_up = max_catch_up
        self._out = bytearray()
        self.last_host_wall = None
        self.host_seq: int | None = None    # seq of the last accepted host packet
        self.stale_seq = 0                  # replayed / out-of-order host packets refused

    def _send(self, msg) -> None:
        self._out += protocol.encode(msg, self.seq)
        self.seq = (self.seq + 1) & 0xFFFF

    def _flush(self) -> bool:
        """Write what is queued; True if everything went out."""
        while self._out:
            try:
                n = os.write(self.fd, self._out)
            except BlockingIOError:
                return False
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EAGAIN):
                    return False
                raise
            del self._out[:n]
        return True

    def _fresh(self, seq: int) -> bool:
        """True if ``seq`` is newer than the last accepted host packet (serial-number
        arithmetic mod 2^16: 1 <= seq - last < 32768), so replays and reordering are refused."""
        if self.host_seq is None:
            return True
        return 1 <= (seq - self.host_seq) % 65536 < 32768

    def handle(self, seq: int, msg) -> None:
        """Apply one host message to the device (PROTOCOL.md, sections 2 and 3)."""
        d = self.device
        t = msg.TYPE
        self.last_host_wall = time.monotonic()
        if t == MsgType.HELLO:
            v = d.hello(msg.proto_major, msg.heartbeat_timeout_ms, msg.frame_rate_hz)
            if msg.proto_major == protocol.PROTOCOL_MAJOR:
                self.streaming = True
                self.frame_rate = float(v.frame_rate_hz)
                self.host_seq = seq                 # a new session starts its own count
            self._send(protocol.Version(v.proto_major, v.proto_minor, v.fw_major, v.fw_minor,
                                        v.fw_patch, v.n_axes, v.n_sensors, v.frame_rate_hz,
                                        v.heartbeat_timeout_ms, "tacter-emu"))
            return
        if t in (MsgType.STOP, MsgType.ESTOP):
            pass                                    # stopping is always safe: never refused
        elif not self._fresh(seq):
            self.stale_seq += 1
            if t in (MsgType.SETPOINT, MsgType.CLEAR):
                d._fault(protocol.FaultCode.COMMAND_REJECTED, protocol.Severity.WARNING,
                         value=seq, text=f"stale seq {seq} refused")
                cid = msg.command_id if t == MsgType.SETPOINT else 0
                self._send(protocol.Ack(int(t), seq, int(AckStatus.STALE_SEQ), cid))
            return                                  # a stale HEARTBEAT does not re-arm
        if self._fresh(seq):
            self.host_seq = seq
        d.host_seen()
        if t == MsgType.SETPOINT:
            st = d.setpoint(msg.command_id, msg.modes, msg.values)
            self._send(protocol.Ack(int(t), seq, int(st), msg.command_id))
        elif t == MsgType.STOP:
            self._send(protocol.Ack(int(t), seq, int(d.stop())))
        elif t == MsgType.ESTOP:
            self._send(protocol.Ack(int(t), seq, int(d.estop(msg.reason))))
        elif t == MsgType.CLEAR:
            self._send(protocol.Ack(int(t), seq, int(d.clear(msg.mask))))
        elif t == MsgType.HEARTBEAT:
            pass
        else:                                   # device-to-host types sent to the device
            self._send(protocol.Ack(int(t), seq, int(AckStatus.BAD_REQUEST)))

    def serve(self, duration: float | None = None, stop=None, idle_exit: float | None = None):
        """Run until ``duration`` s passed, ``stop.is_set()``, or no host byte for
        ``idle_exit`` s after the first one. Returns the number of frames sent."""
        d = self.device
        wall0 = time.monotonic()
        dev0 = d.t
        frame_period = 1.0 / self.frame_rate
        next_frame = d.t
        while True:
            now = time.monotonic()
            if duration is not None and now - wall0 >= duration:
                break
            if stop is not None and stop.is_set():
                break
            if (idle_exit is not None and self.last_host_wall is not None
                    and now - self.last_host_wall > idle_exit):
                break
            # read whatever the host sent
            try:
                data = os.read(self.fd, 4096)
            except BlockingIOError:
                data = b""
            except OSError as exc:
                if exc.errno != errno.EIO:       # EIO: no process has the slave open
                    raise
                data = b""
            if data:
                for seq, msg in self.decoder.feed(data):
                    self.handle(seq, msg)
                frame_period = 1.0 / self.frame_rate
            # advance the simulation to the wall clock
            target = dev0 + (now - wall0)
            steps = 0
            while d.t + d.dt <= target + 1e-9 and steps < self.max_catch_up:
                d.step()
                steps += 1
                for f in d.pop_faults():
                    self._send(f)
                if self.streaming and d.t + 1e-9 >= next_frame:
                    next_frame += frame_period
                    if next_frame < d.t:
                        next_frame = d.t + frame_period
                    if len(self._out) < 16384:
                        self._send(d.frame())
                        self.frames_sent += 1
                    else:
                        self.frames_dropped += 1
                        d.frame_seq = (d.frame_seq + 1) & 0xFFFFFFFF
            if d.t + d.dt <= target and steps >= self.max_catch_up:
                dev0 += target - d.t            # fell too far behind: skip ahead
            self._flush()
            # wait for input or the next step
            wait = max(0.0, (d.t + d.dt) - (dev0 + time.monotonic() - wall0))
            try:
                select.select([self.fd], [], [], min(wait, 0.005))
            except (OSError, ValueError):
                break
        self._flush()
        return self.frames_sent


def serve_pty(device: SimDevice, *, duration: float | None = None, idle_exit: float | None =
              None, frame_rate: float | None = None, announce=print, link: str | None = None):
    """Open a pty, announce its path (``PTY <path>``), serve until done. Returns frames sent."""
    master, slave, path = open_pty()
    try:
        if link:
            if os.path.lexists(link):
                os.unlink(link)
            os.symlink(path, link)
        announce(f"PTY {path}")
        emu = DeviceEmulator(device, master, frame_rate=frame_rate)
        return emu.serve(duration=duration, idle_exit=idle_exit)
    finally:
        if link and os.path.islink(link):
            os.unlink(link)
        os.close(master)
        os.close(slave)

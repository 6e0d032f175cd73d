"""SerialRig: the bench rig over a serial port, speaking ``PROTOCOL.md`` (pyserial).

::

    with SerialRig("/dev/ttyACM0", robot) as rig:      # HELLO, VERSION, heartbeat thread
        rig.command(positions={"outer": 1e-3})
        frame = rig.read()

A reader thread decodes the FRAME stream (every frame is safety-checked and logged); a
heartbeat thread sends HEARTBEAT every 50 ms. If no FRAME arrives for ``frame_timeout``
(200 ms) the host sends STOP, queues a DEVICE_WATCHDOG fault event, and ``read()`` /
``command()`` raise :class:`~hardware.errors.DeviceTimeout` until the stream resumes and
``clear_faults()`` is called.
"""

from __future__ import annotations

import collections
import math
import threading
import time

import numpy as np

from hardware import protocol
from hardware.conversions import fault_event_from_wire, rig_frame_from_wire
from hardware.errors import DeviceTimeout, ProtocolError, RigFault, SerialPortError
from hardware.frames import FaultEvent
from hardware.interfaces import Rig
from hardware.protocol import AckStatus, AxisMode, FaultCode, MsgType, Severity, StreamDecoder
from hardware.rig_config import RigConfig, rig_config


def open_serial(port: str, baudrate: int, timeout: float):
    """Open ``port`` with pyserial (URLs such as ``loop://`` work); actionable errors."""
    try:
        import serial
    except ImportError:                                  # pragma: no cover - a dependency
        raise SerialPortError("pyserial is not installed: pip install pyserial") from None
    try:
        return serial.serial_for_url(port, baudrate=baudrate, timeout=timeout,
                                     write_timeout=1.0)
    except serial.SerialException as exc:
        text = str(exc)
        if "Permission denied" in text or "Errno 13" in text:
            raise SerialPortError(
                f"{port}: permission denied. Add yourself to the port's group "
                f"(Linux: sudo usermod -aG dialout $USER, then log in again)") from None
        if "No such file" in text or "Errno 2" in text or "could not open" in text:
            raise SerialPortError(f"{port}: no such serial port. Is the rig plugged in? "
                                  "List ports with: python -m serial.tools.list_ports") from None
        if "busy" in text.lower() or "Errno 16" in text:
            raise SerialPortError(f"{port}: port busy (another program has it open)") from None
        raise SerialPortError(f"{port}: {text}") from None


class SerialRig(Rig):
    """Rig on a serial link.

    Parameters
    ----------
    port : str — device path (``/dev/ttyACM0``, a pty path) or pyserial URL.
    robot : Robot or None; cfg : RigConfig or None (one of them).
    baudrate : int (ignored by USB CDC and ptys).
    heartbeat_period : s (50 ms). frame_timeout : s (default the rig file's, 200 ms).
    hello_timeout : s to wait for VERSION. ack_timeout : s to wait for an ACK.
    log, policy : see :class:`Rig`.

    ``heartbeat_enabled`` (attribute) can be set False to simulate a host that hangs
    (diagnostics and tests of the device's watchdog).
    """

    def __init__(self, port: str, robot=None, cfg: RigConfig | None = None, *,
                 baudrate: int = 1_000_000, heartbeat_period: float = 0.05,
                 frame_timeout: float | None = None, hello_timeout: float = 2.0,
                 ack_timeout: float = 1.0, log=None, policy: str | None = None):
        if cfg is None:
            if robot is None:
                raise ValueError("SerialRig needs a robot or a RigConfig")
            cfg = rig_config(robot)
        super().__init__(cfg, log=log, policy=policy)
        self.port = port
        self.baudrate = baudrate
        self.heartbeat_period = heartbeat_period
        self.frame_timeout = frame_timeout or cfg.safety.frame_timeout
        self.hello_timeout = hello_timeout
        self.ack_timeout = ack_timeout
        self.heartbeat_enabled = True
        self.decoder = StreamDecoder()
        self.version: protocol.Version | None = None
        self._ser = None
        self._seq = 0
        self._wlock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._frame = None
        self._frame_wall = math.nan
        self._acks: dict[int, protocol.Ack] = {}
        self._ack_cv = threading.Condition()
        self._timed_out = False
        self.frame_times: collections.deque = collections.deque(maxlen=20000)
        self.frames_received = 0
        self.reader_error: BaseException | None = None

    # -- link -------------------------------------------------------------------------------
    def _write(self, msg) -> int:
        with self._wlock:
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFFFF
            self._ser.write(protocol.encode(msg, seq))
            return seq

    def _open(self) -> None:
        self._ser = open_serial(self.port, self.baudrate, timeout=0.01)
        try:
            self._ser.reset_input_buffer()
            self._ser.write(b"\x00")
            self._hello()
        except BaseException:
            self._ser.close()
            raise
        self._stop.clear()
        for target, name in ((self._reader, "rig-reader"), (self._heartbeat, "rig-heartbeat")):
            th = threading.Thread(target=target, name=name, daemon=True)
            th.start()
            self._threads.append(th)
        deadline = time.monotonic() + self.hello_timeout
        while self._frame is None and time.monotonic() < deadline:
            time.sleep(0.005)
        if self._frame is None:
            self._close()
            raise DeviceTimeout(f"{self.port}: the device answered HELLO but sends no FRAMEs")

    def _hello(self) -> None:
        hb = int(round(self.cfg.safety.heartbeat_timeout * 1e3))
        self._write(protocol.Hello(heartbeat_timeout_ms=hb,
                                   frame_rate_hz=int(round(self.cfg.frame_rate))))
        deadline = time.monotonic() + self.hello_timeout
        while time.monotonic() < deadline:
            data = self._ser.read(max(1, self._ser.in_waiting))
            for _, msg in self.decoder.feed(data):
                if isinstance(msg, protocol.Version):
                    self.version = msg
                elif isinstance(msg, protocol.Frame):
                    self._take_frame(msg)
            if self.version is not None:
                break
        v = self.version
        if v is None:
            raise DeviceTimeout(f"{self.port}: no VERSION answer to HELLO within "
                                f"{self.hello_timeout:.1f} s (wrong port, or firmware not "
                                "running?)")
        if v.proto_major != protocol.PROTOCOL_MAJOR:
            raise ProtocolError(f"{self.port}: device speaks protocol {v.proto_major}."
                                f"{v.proto_minor}, host {protocol.PROTOCOL_MAJOR}."
                                f"{protocol.PROTOCOL_MINOR}; update the firmware")
        if v.n_axes != len(self.cfg.axes) or v.n_sensors != len(self.cfg.tension_sensor.sensors):
            raise ProtocolError(f"{self.port}: device has {v.n_axes} axes and {v.n_sensors} "
                                f"sensors, the robot file {len(self.cfg.axes)} and "
                                f"{len(self.cfg.tension_sensor.sensors)}")

    def _close(self) -> None:
        try:
            if self._ser is not None and self._ser.is_open:
                self._write(protocol.Stop())
        except Exception:   # noqa: BLE001 - closing anyway
            pass
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        self._threads.clear()
        if self._ser is not None:
            self._ser.close()

    def _heartbeat(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            if self.heartbeat_enabled:
                try:
                    self._write(protocol.Heartbeat(int(time.monotonic() * 1e3) & 0xFFFFFFFF))
                except Exception as exc:   # noqa: BLE001 - port gone: the reader reports it
                    self.reader_error = exc
                    return
            next_t += self.heartbeat_period
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def _reader(self) -> None:
        ser = self._ser
        try:
            while not self._stop.is_set():
                data = ser.read(max(1, ser.in_waiting))
                if data:
                    for seq, msg in self.decoder.feed(data):
                        self._dispatch(seq, msg)
                self._check_silence()
        except Exception as exc:   # noqa: BLE001 - surfaced by read()
            self.reader_error = exc

    def _take_frame(self, msg) -> None:
        now = time.monotonic()
        frame = rig_frame_from_wire(msg, self.cfg, host_time=now)
        self._frame = frame
        self._frame_wall = now
        self.frames_received += 1
        self.frame_times.append(now)
        return frame

    def _dispatch(self, seq: int, msg) -> None:
        t = msg.TYPE
        if t == MsgType.FRAME:
            frame = self._take_frame(msg)
            if self._timed_out:
                self._timed_out = False
            self._on_frame(frame)
        elif t == MsgType.FAULT:
            self._take_events([fault_event_from_wire(msg, self.cfg, "device")])
        elif t == MsgType.ACK:
            with self._ack_cv:
                self._acks[msg.acked_seq] = msg
                if len(self._acks) > 256:
                    self._acks.pop(next(iter(self._acks)))
                self._ack_cv.notify_all()
        elif t == MsgType.VERSION:
            self.version = msg

    def _check_silence(self) -> None:
        if self._timed_out or self._frame is None:
            return
        age = time.monotonic() - self._frame_wall
        if age > self.frame_timeout:
            try:
                self._write(protocol.Stop())
            except Exception:   # noqa: BLE001 - the event says what happened
                pass
            ev = FaultEvent(t=self.now(), code=FaultCode.DEVICE_WATCHDOG, severity=Severity.FAULT,
                            message=f"no frame from the device for {age * 1e3:.0f} ms; host "
                                    "sent STOP", value=age, limit=self.frame_timeout,
                            source="host")
            with self._ev_lock:
                self._events.append(ev)
                if self.recorder is not None:
                    self.recorder.event(ev)
                if self._latched is None:
                    self._latched = ev
            # Only now do read()/command() raise: the event is already there to be read.
            self._timed_out = True

    def _wait_ack(self, seq: int) -> protocol.Ack:
        deadline = time.monotonic() + self.ack_timeout
        with self._ack_cv:
            while seq not in self._acks:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise DeviceTimeout(f"{self.port}: no ACK within {self.ack_timeout:.1f} s")
                self._ack_cv.wait(left)
            return self._acks.pop(seq)

    # -- Rig hooks --------------------------------------------------------------------------
    def _latest(self):
        if self.reader_error is not None:
            raise SerialPortError(f"{self.port}: link failed: {self.reader_error}")
        if self._timed_out:
            raise DeviceTimeout(f"{self.port}: no frame from the device for more than "
                                f"{self.frame_timeout * 1e3:.0f} ms; the host stopped the rig",
                                self._latched)
        return self._frame

    def _send_setpoint(self, command_id, modes, values) -> None:
        cpu = self.cfg.axis_counts_per_unit
        vals = tuple(0 if m == AxisMode.KEEP else int(round(float(v) * c))
                     for m, v, c in zip(modes, values, cpu, strict=True))
        seq = self._write(protocol.Setpoint(command_id, tuple(int(m) for m in modes), vals))
        ack = self._wait_ack(seq)
        if ack.status == AckStatus.REJECTED_STATE:
            raise RigFault(f"{self.port}: device refused the setpoint in state "
                           f"{self._frame.state.name}; call clear_faults()")
        if ack.status == AckStatus.BAD_REQUEST:
            raise ProtocolError(f"{self.port}: device rejected the setpoint as malformed")

    def _send_stop(self) -> None:
        self._write(protocol.Stop())

    def _send_estop(self, reason: int) -> None:
        self._write(protocol.Estop(reason))

    def _send_clear(self) -> None:
        seq = self._write(protocol.Clear(0xFFFF))
        self._wait_ack(seq)

    def clear_faults(self) -> None:
        """Clear latched faults; after a device timeout only once frames flow again."""
        self._require()
        if self._timed_out:
            raise DeviceTimeout(f"{self.port}: the device is still silent")
        super().clear_faults()

    def now(self) -> float:
        """Device clock estimate, s: last frame's time plus the time since it arrived."""
        f = self._frame
        if f is None:
            return 0.0
        return f.t + (time.monotonic() - self._frame_wall)

    def wait(self, seconds: float) -> None:
        time.sleep(seconds)

    def frame_rate(self, window: float = 1.0) -> float:
        """Frames per second received over the last ``window`` seconds (host clock)."""
        ts = np.array(self.frame_times)
        if len(ts) < 2:
            return 0.0
        ts = ts[ts >= ts[-1] - window]
        span = ts[-1] - ts[0]
        return (len(ts) - 1) / span if span > 0 else 0.0

    @property
    def decoder_stats(self) -> protocol.DecoderStats:
        return self.decoder.stats

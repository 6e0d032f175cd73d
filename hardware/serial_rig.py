"""SerialRig: the bench rig over a serial port, speaking ``PROTOCOL.md`` (pyserial).

::

    with SerialRig("/dev/ttyACM0", robot) as rig:      # HELLO, VERSION, heartbeat thread
        rig.command(positions={"outer": 1e-3})
        frame = rig.read()

A reader thread decodes the FRAME stream (every frame is validated against the session's
VERSION axis and sensor counts, safety-checked and logged); a heartbeat thread sends HEARTBEAT
every 50 ms. If no FRAME arrives for ``frame_timeout`` (200 ms) the host sends STOP, queues a
DEVICE_WATCHDOG fault event, and ``read()`` / ``command()`` raise
:class:`~hardware.errors.DeviceTimeout` until the stream resumes and ``clear_faults()`` is
called.

Fail safe: any exception in either thread (a malformed FRAME, a dead port, a bug) stops the
heartbeats, sends STOP to the device at once (the device's own watchdog holds it anyway when
the STOP is lost), latches a typed fault (:class:`~hardware.errors.LinkFault`, code PROTOCOL)
and makes every later ``read()`` / ``command()`` raise it. Only a new ``connect()`` after
``close()`` revives the rig.
"""

from __future__ import annotations

import collections
import math
import threading
import time

import numpy as np

from hardware import protocol
from hardware.conversions import fault_event_from_wire, rig_frame_from_wire
from hardware.errors import (
    DeviceTimeout,
    LinkFault,
    ProtocolError,
    RigConfigError,
    RigFault,
    SerialPortError,
)
from hardware.frames import FaultEvent
from hardware.interfaces import Rig
from hardware.protocol import AckStatus, AxisMode, FaultCode, MsgType, Severity, StreamDecoder
from hardware.rig_config import RigConfig, frame_wire_bytes, rig_config
from hardware.safety import validate_frame_shape

#: Host-clock window of :meth:`SerialRig.clock_offset`, s: 100 frames at 1 kHz (several of the
#: bursts a loaded host reads them in), so one with a near-minimal transport delay; short,
#: because the estimate lags a device clock falling behind by its rate times the window: the
#: emulator on a loaded machine falls ~0.1 s per s behind (10 ms of lag), 0.45 s per s in
#: the test that starves it on purpose (45 ms).
CLOCK_WINDOW_S = 0.1


def _cfg_source(robot) -> str:
    return getattr(robot, "source", "<rig>") if robot is not None else "<rig>"


def open_serial(port: str, baudrate: int, timeout: float):
    """Open ``port`` with pyserial (URLs such as ``loop://`` work); actionable errors."""
    try:
        import serial
    except ImportError:                                  # pragma: no cover - a dependency
        raise SerialPortError("pyserial is not installed: pip install pyserial") from None
    # a device path is locked (flock) so a second program gets "port busy", not a share of
    # the byte stream; URLs (loop://, socket://) have no lock
    extra = {} if "://" in port else {"exclusive": True}
    try:
        return serial.serial_for_url(port, baudrate=baudrate, timeout=timeout,
                                     write_timeout=1.0, **extra)
    except serial.SerialException as exc:
        text = str(exc)
        if "Permission denied" in text or "Errno 13" in text:
            raise SerialPortError(
                f"{port}: permission denied. Add yourself to the port's group "
                f"(Linux: sudo usermod -aG dialout $USER, then log in again)") from None
        if "No such file" in text or "Errno 2" in text or "could not open" in text:
            raise SerialPortError(f"{port}: no such serial port. Is the rig plugged in? "
                                  "List ports with: python -m serial.tools.list_ports") from None
        if ("busy" in text.lower() or "Errno 16" in text or "exclusively lock" in text
                or "Errno 11" in text):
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
        need = cfg.frame_rate * frame_wire_bytes(len(cfg.axes), len(cfg.tension_sensor.sensors))
        if baudrate and need * 10 > 0.8 * baudrate:
            raise RigConfigError("frame_rate_hz", f"{cfg.frame_rate:g} Hz of FRAMEs needs "
                                 f"{need * 10 / 0.8:.0f} baud, the port runs {baudrate}",
                                 _cfg_source(robot))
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
        # (host time, device t - host time) of the frames of the last CLOCK_WINDOW_S, kept
        # decreasing in offset (a sliding-window maximum): see clock_offset()
        self._clock: collections.deque = collections.deque()
        self._clock_offset = math.nan
        self.reader_error: BaseException | None = None
        self._failed = threading.Event()     # a thread failed: heartbeats stop for good
        self.fail_time: float | None = None  # time.monotonic() of the failure

    # -- link -------------------------------------------------------------------------------
    def _write(self, msg) -> int:
        if self._failed.is_set() and not isinstance(msg, protocol.Stop | protocol.Estop):
            raise self._dead or LinkFault(f"{self.port}: the link failed")
        with self._wlock:
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFFFF
            self._ser.write(protocol.encode(msg, seq))
            return seq

    def _open(self) -> None:
        self._ser = open_serial(self.port, self.baudrate, timeout=0.01)
        self._clock.clear()                 # a new session: a new device clock
        self._clock_offset = math.nan
        try:
            self._ser.reset_input_buffer()
            self._ser.write(b"\x00")
            self._hello()
        except BaseException:
            try:
                self._ser.write(protocol.encode(protocol.Stop(), self._seq))
            except Exception:   # noqa: BLE001 - closing anyway
                pass
            self._ser.close()
            raise
        self._stop.clear()
        self._failed.clear()
        self._dead = None
        self.reader_error = None
        for target, name in ((self._reader, "rig-reader"), (self._heartbeat, "rig-heartbeat")):
            th = threading.Thread(target=self._guarded, args=(target, name), name=name,
                                  daemon=True)
            th.start()
            self._threads.append(th)
        deadline = time.monotonic() + self.hello_timeout
        while self._frame is None and time.monotonic() < deadline and self._dead is None:
            time.sleep(0.005)
        if self._dead is not None:
            self._close()
            raise self._dead
        if self._frame is None:
            self._close()
            raise DeviceTimeout(f"{self.port}: the device answered HELLO but sends no FRAMEs")

    def _hello(self) -> None:
        hb = int(round(self.cfg.safety.heartbeat_timeout * 1e3))
        self._write(protocol.Hello(heartbeat_timeout_ms=hb,
                                   frame_rate_hz=int(round(self.cfg.frame_rate))))
        deadline = time.monotonic() + self.hello_timeout
        self.version = None
        while time.monotonic() < deadline:
            data = self._ser.read(max(1, self._ser.in_waiting))
            for _, msg in self.decoder.feed(data):
                if isinstance(msg, protocol.Version):
                    self.version = msg
                elif isinstance(msg, protocol.Frame) and self.version is None:
                    # before the VERSION: the previous session's (queued while no host
                    # read); checked (a wrong shape is a ProtocolError) but not kept
                    validate_frame_shape(msg, len(self.cfg.axes),
                                         len(self.cfg.tension_sensor.sensors), self.port)
                elif isinstance(msg, protocol.Frame):
                    self._take_frame(msg)       # validated: a wrong shape is ProtocolError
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
        if v.heartbeat_timeout_ms != hb:
            raise ProtocolError(f"{self.port}: device arms a {v.heartbeat_timeout_ms} ms host "
                                f"watchdog, the rig file asks for {hb} ms (outside the "
                                "device's range?)")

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

    def _guarded(self, target, name: str) -> None:
        """Run a thread's loop; any exception ends in :meth:`_fail` (STOP, latched fault)."""
        try:
            target()
        except BaseException as exc:   # noqa: BLE001 - every failure must stop the device
            self._fail(exc, name)

    def _fail(self, exc: BaseException, where: str) -> None:
        """Fail safe: heartbeats off, STOP on the wire now, a latched PROTOCOL fault, and
        every later read()/command() raises it."""
        if self._failed.is_set():
            return
        self._failed.set()                  # the heartbeat loop sends nothing from now on
        self.fail_time = time.monotonic()
        self.reader_error = exc
        try:
            with self._wlock:
                seq = self._seq
                self._seq = (self._seq + 1) & 0xFFFF
                self._ser.write(protocol.encode(protocol.Stop(), seq))
                self._ser.flush()
            sent = "host sent STOP"
        except Exception:   # noqa: BLE001 - port gone: the device's watchdog holds it
            sent = "STOP could not be sent; the device's watchdog holds it"
        msg = f"{self.port}: {where} thread failed ({type(exc).__name__}: {exc}); {sent}"
        ev = FaultEvent(t=self.now(), code=FaultCode.PROTOCOL, severity=Severity.FAULT,
                        message=msg, source="host")
        fault = LinkFault(msg, ev)
        with self._ev_lock:
            self._events.append(ev)
            if self.recorder is not None:
                try:
                    self.recorder.event(ev)
                except Exception:   # noqa: BLE001 - the log must not stop the fail-safe
                    pass
            self._latched = ev
            self._dead = fault
        self._stop.set()
        with self._ack_cv:
            self._ack_cv.notify_all()

    def _heartbeat(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set() and not self._failed.is_set():
            if self.heartbeat_enabled:
                self._write(self._heartbeat_message())
            next_t += self.heartbeat_period
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def _heartbeat_message(self) -> protocol.Heartbeat:
        return protocol.Heartbeat(int(time.monotonic() * 1e3) & 0xFFFFFFFF)

    def _reader(self) -> None:
        ser = self._ser
        while not self._stop.is_set():
            data = ser.read(max(1, ser.in_waiting))
            if data:
                for seq, msg in self.decoder.feed(data):
                    self._dispatch(seq, msg)
            self._check_silence()

    def _take_frame(self, msg):
        now = time.monotonic()
        v = self.version
        n_axes = v.n_axes if v is not None else len(self.cfg.axes)
        n_sens = v.n_sensors if v is not None else len(self.cfg.tension_sensor.sensors)
        validate_frame_shape(msg, n_axes, n_sens, self.port)
        frame = rig_frame_from_wire(msg, self.cfg, host_time=now)
        self._frame = frame
        self._frame_wall = now
        self.frames_received += 1
        self.frame_times.append(now)
        off, clk = frame.t - now, self._clock
        while clk and clk[-1][1] <= off:
            clk.pop()
        clk.append((now, off))
        while clk[0][0] < now - CLOCK_WINDOW_S:
            clk.popleft()
        self._clock_offset = clk[0][1]
        return frame

    def _dispatch(self, seq: int, msg) -> None:
        t = msg.TYPE
        if t == MsgType.FRAME:
            frame = self._take_frame(msg)
            if self._timed_out:
                self._timed_out = False
            self._on_frame(frame, msg.state)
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
        if age > self.frame_timeout and self._ser.in_waiting == 0:
            # (bytes waiting: the device spoke, this host was late to read -- a stalled
            # host, not a silent device; the next read takes them)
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
                if self._dead is not None:
                    raise self._dead
                left = deadline - time.monotonic()
                if left <= 0:
                    raise DeviceTimeout(f"{self.port}: no ACK within {self.ack_timeout:.1f} s")
                self._ack_cv.wait(left)
            return self._acks.pop(seq)

    # -- Rig hooks --------------------------------------------------------------------------
    def _latest(self):
        if self._dead is not None:
            raise self._dead
        if self._timed_out:
            raise DeviceTimeout(f"{self.port}: no frame from the device for more than "
                                f"{self.frame_timeout * 1e3:.0f} ms; the host stopped the rig",
                                self._latched)
        return self._frame

    def _send_setpoint(self, command_id, modes, values, wait: bool = True) -> None:
        cpu = self.cfg.axis_counts_per_unit
        vals = tuple(0 if m == AxisMode.KEEP else int(round(float(v) * c))
                     for m, v, c in zip(modes, values, cpu, strict=True))
        seq = self._write(protocol.Setpoint(command_id, tuple(int(m) for m in modes), vals))
        if not wait:
            return
        # The ACK is awaited here (18 ms median, 53 ms p95 of a 45 ms control tick through the
        # emulator with two CPU burners beside it). Checking it at the next command instead
        # kept the control thread holding the GIL: on a 2-core machine at load 7+ the
        # heartbeat thread then went 200-310 ms without it and the device held
        # (HOST_WATCHDOG, 3 of 8 loaded runs against 0 of 8 with the wait).
        ack = self._wait_ack(seq)
        if ack.status == AckStatus.STALE_SEQ:
            raise ProtocolError(f"{self.port}: device refused the setpoint as replayed or out "
                                "of order (seq); is another host on the link?")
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

    def clock_offset(self) -> float:
        """Device clock minus this host's ``time.monotonic()``, s (NaN before a frame).

        The largest ``frame.t - receipt time`` over the frames received in the last
        :data:`CLOCK_WINDOW_S` s: the frame with the least transport delay. The window is
        short because the device clock can fall behind the host's: the rig emulator drops the
        time it could not catch up on a loaded machine (3 s over a 30 s run with two CPU
        burners beside it on 2 cores). A maximum over the last 200 tracker reads (4-10 s at
        the 20-50 ticks/s of such a machine) put tracker samples up to 1.4 s after the rig's
        newest frame, and the closed loop dropped 90 % of them.
        """
        return self._clock_offset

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

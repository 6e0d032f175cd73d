"""The two hardware interfaces every upper layer talks to: :class:`Rig` and :class:`Tracker`.

A rig is used like this (any implementation; the simulator is the default)::

    with SimulatedRig.from_robot_file() as rig:          # connect() ... close()
        rig.command(positions={"outer": 2e-3})           # m (tendon stroke / translation)
        rig.wait(0.5)                                    # s: simulated or real time
        frame = rig.read()                               # RigFrame, SI
        for ev in rig.events():                          # FaultEvent, typed
            ...

Constructors never talk to a device; ``connect()`` does. Safety checks run in
:meth:`Rig.command` (before the implementation sees the command) and on every frame.
"""

from __future__ import annotations

import abc
import collections
import math
import threading
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from hardware.errors import NotConnectedError, RigFault
from hardware.frames import FaultEvent, RigCommand, RigFrame, TrackerFrame
from hardware.protocol import AxisMode, DeviceState, FaultCode, Severity
from hardware.rig_config import RigConfig
from hardware.safety import SafetySupervisor


def _open_log(log):
    if log is None:
        return None
    if isinstance(log, str | Path):
        from hardware.telemetry import TelemetryRecorder
        return TelemetryRecorder(log)
    return log


def _close_session(dev) -> None:
    """Close a connected rig or tracker: its ``_close()``, then its log, whatever happens."""
    if not dev._connected:
        return
    try:
        dev._close()
    finally:
        dev._connected = False
        if dev.recorder is not None:
            dev.recorder.close()
            dev.recorder = None


class Rig(abc.ABC):
    """A tendon-drive rig: axes with encoders, tension sensors, a safety layer, a log.

    Parameters
    ----------
    cfg : RigConfig — axes, conversions, limits.
    log : path, TelemetryRecorder or None — telemetry of the session (frames, commands,
        events); a path opens an mcap log at ``connect()``.
    policy : ``"clamp"`` / ``"refuse"`` / None (rig file's ``safety.on_violation``).
    """

    def __init__(self, cfg: RigConfig, *, log=None, policy: str | None = None):
        self.cfg = cfg
        self.axes = cfg.axis_names
        self._log_arg = log
        self.recorder = None
        self.safety = SafetySupervisor(cfg, policy, source="host")
        self._events: collections.deque[FaultEvent] = collections.deque(maxlen=10000)
        self._latched: FaultEvent | None = None
        self._connected = False
        self._next_command_id = 1
        self._lock = threading.RLock()      # serialises commands (may wait for the device)
        self._ev_lock = threading.RLock()   # events, latch and safety state (never waits)
        self._dead: RigFault | None = None  # a rig thread failed: every call raises this

    # -- implementation hooks ---------------------------------------------------------------
    @abc.abstractmethod
    def _open(self) -> None:
        """Open the device / start the simulation."""

    @abc.abstractmethod
    def _close(self) -> None:
        """Release the device."""

    @abc.abstractmethod
    def _latest(self) -> RigFrame:
        """The newest frame (already safety-checked by the implementation)."""

    @abc.abstractmethod
    def _send_setpoint(self, command_id: int, modes, values, wait: bool = True) -> None:
        """Send setpoints (modes (n_axes,) AxisMode, values (n_axes,) m or m/s, clamped);
        ``wait`` False: do not wait for the device's answer (safety requests from a frame)."""

    @abc.abstractmethod
    def _send_stop(self) -> None:
        """Hold every axis at its present position."""

    @abc.abstractmethod
    def _send_estop(self, reason: int) -> None:
        """Disable the motors."""

    @abc.abstractmethod
    def _send_clear(self) -> None:
        """Clear latched faults on the device."""

    @abc.abstractmethod
    def now(self) -> float:
        """Rig clock, s (simulated time for a simulated rig)."""

    @abc.abstractmethod
    def wait(self, seconds: float) -> None:
        """Let ``seconds`` of rig time pass (simulated rigs: advance, faster than real time)."""

    # -- public API ---------------------------------------------------------------------------
    def connect(self) -> Rig:
        """Open the rig (and its log). Returns self. Idempotent."""
        if self._connected:
            return self
        self.recorder = _open_log(self._log_arg)
        if self.recorder is not None:
            self.recorder.metadata({"axes": ",".join(self.axes),
                                    "sensor_axes": ",".join(self.axes[i]
                                                            for i in self.cfg.sensor_axes),
                                    "rig": type(self).__name__})
        self.safety.new_session()
        try:
            self._open()
        except BaseException:
            if self.recorder is not None:
                self.recorder.close()
                self.recorder = None
            raise
        self._connected = True
        return self

    def close(self) -> None:
        """Hold, release the device and finish the log. Idempotent."""
        _close_session(self)

    @property
    def connected(self) -> bool:
        return self._connected

    def __enter__(self) -> Rig:
        return self.connect()

    def __exit__(self, *exc) -> None:
        self.close()

    def _require(self) -> None:
        if not self._connected:
            raise NotConnectedError(f"{type(self).__name__} is not connected; call connect() "
                                    "or use it as a context manager")
        if self._dead is not None:
            raise self._dead

    def read(self) -> RigFrame:
        """The newest sensor frame (SI units, see :class:`RigFrame`)."""
        self._require()
        return self._latest()

    def command(self, positions: Mapping[str, float] | None = None,
                velocities: Mapping[str, float] | None = None) -> RigCommand:
        """Send position (m) and/or velocity (m/s) setpoints for some axes.

        Axes not named keep their present setpoint. Every check of :class:`SafetySupervisor`
        runs first: a clamp is logged as a WARNING event; a refusal raises
        :class:`~hardware.errors.SafetyViolation` (also logged).

        Raises
        ------
        RigFault
            The rig holds after a fault (call :meth:`clear_faults`), or is in estop.
        SafetyViolation
            Refused by the safety layer. KeyError for an unknown axis.
        """
        self._require()
        positions = dict(positions or {})
        velocities = dict(velocities or {})
        both = set(positions) & set(velocities)
        if both:
            raise ValueError(f"axis {sorted(both)[0]!r} given both a position and a velocity")
        n = len(self.axes)
        modes = [AxisMode.KEEP] * n
        values = np.zeros(n)
        for name, v in positions.items():
            i = self.cfg.axis_index(name)
            modes[i], values[i] = AxisMode.POSITION, float(v)
        for name, v in velocities.items():
            i = self.cfg.axis_index(name)
            modes[i], values[i] = AxisMode.VELOCITY, float(v)
        with self._lock:
            if self._latched is not None:
                raise RigFault(f"rig holds after a fault ({self._latched.code.name}: "
                               f"{self._latched.message}); call clear_faults() first",
                               self._latched)
            frame = self._latest()
            if frame.state == DeviceState.ESTOP:
                raise RigFault("rig is in estop; call clear_faults() to re-arm")
            with self._ev_lock:
                try:
                    applied = self.safety.check_command(modes, values, frame.positions,
                                                        frame.t)
                finally:
                    self._take_events(self.safety.drain())
            cid = self._next_command_id
            self._next_command_id += 1
            self._send_setpoint(cid, modes, applied)
            cmd = RigCommand(cid, self.now(), self.axes, tuple(modes),
                             tuple(float(x) for x in applied), tuple(float(x) for x in values))
            if self.recorder is not None:
                self.recorder.command(cmd)
            return cmd

    def stop(self) -> None:
        """Hold every axis where it is (a new command resumes)."""
        self._require()
        with self._lock:
            self._send_stop()
            with self._ev_lock:
                self.safety.hold(self._latest().positions)
            self._log_simple("stop")

    def estop(self, reason: int = 0) -> None:
        """Emergency stop: motors disabled, latched until :meth:`clear_faults`. After a rig
        thread failed, the ESTOP is still sent (best effort) before the fault is raised."""
        if self._connected and self._dead is not None:
            try:
                self._send_estop(reason)
            except Exception:   # noqa: BLE001 - the link is gone; the fault says so
                pass
            raise self._dead
        self._require()
        with self._lock:
            self._send_estop(reason)
            with self._ev_lock:
                self.safety.hold(self._latest().positions)
            self._log_simple("estop")

    def clear_faults(self) -> None:
        """Clear a latched fault or estop (after fixing its cause); the rig holds."""
        self._require()
        with self._lock:
            self._send_clear()
            with self._ev_lock:
                self._latched = None
                self.safety.hold(self._latest().positions)
            self._log_simple("clear")

    def latch_fault(self, code: FaultCode, message: str) -> FaultEvent:
        """Hold for a fault found outside the rig (e.g. :attr:`FaultCode.TRACKER`: the tracker
        the loop closes on failed): a host FAULT event with ``message`` (one line, for a
        person) is queued, logged and latched like the rig's own, and the rig stops (a
        ``stop`` in the log). Returns the event; :meth:`clear_faults` after fixing the cause.
        """
        self._require()
        with self._lock:
            ev = FaultEvent(t=self.now(), code=code, severity=Severity.FAULT, message=message,
                            source="host")
            self._take_events([ev])
            self.stop()
            return ev

    def events(self) -> list[FaultEvent]:
        """Fault and safety events since the last call, oldest first."""
        with self._ev_lock:
            out = list(self._events)
            self._events.clear()
            return out

    @property
    def fault(self) -> FaultEvent | None:
        """The latched fault the rig holds for, or None."""
        return self._latched

    # -- helpers for implementations ----------------------------------------------------------
    def _log_simple(self, kind: str) -> None:
        if self.recorder is not None:
            n = len(self.axes)
            self.recorder.command(RigCommand(0, self.now(), self.axes, (AxisMode.KEEP,) * n,
                                             (math.nan,) * n, (math.nan,) * n, kind=kind))

    def _take_events(self, events: list[FaultEvent]) -> None:
        """Queue events, log them, and hold + latch on a FAULT (or worse)."""
        if not events:
            return
        with self._ev_lock:
            for ev in events:
                self._events.append(ev)
                if self.recorder is not None:
                    self.recorder.event(ev)
            worst = max(events, key=lambda e: e.severity)
            if worst.severity >= Severity.FAULT and self._latched is None and self._connected:
                self._latched = worst
                self._send_stop()
                self.safety.hold(self._latest().positions)

    def _on_frame(self, frame: RigFrame, raw_state: int | None = None) -> None:
        """Run the frame checks and log the frame (implementations call this per frame);
        send the safety layer's requests (tendon back-off, soft-limit stop) at once."""
        if self.recorder is not None:
            self.recorder.frame(frame)
        with self._ev_lock:
            self._take_events(self.safety.check_frame(frame, raw_state))
            req = self.safety.take_requests()
            if req and self._connected and frame.state != DeviceState.ESTOP:
                n = len(self.axes)
                modes = [AxisMode.KEEP] * n
                values = np.zeros(n)
                for i, x in req.items():
                    modes[i], values[i] = AxisMode.POSITION, x
                    self.safety.modes[i] = AxisMode.POSITION
                    self.safety.targets[i] = x
                cid = self._next_command_id
                self._next_command_id += 1
                self._send_setpoint(cid, modes, values, wait=False)
                if self.recorder is not None:
                    vals = tuple(float(x) for x in values)
                    self.recorder.command(RigCommand(cid, frame.t, self.axes, tuple(modes),
                                                     vals, vals, kind="safety"))


class Tracker(abc.ABC):
    """A tip-pose tracker (EM tracker, simulator).

    ``read()`` returns every sample since the previous call, oldest first; a sample the tracker
    missed is a :class:`TrackerFrame` with ``valid=False`` (an explicit gap, never skipped).
    """

    rate_hz: float = 40.0

    def __init__(self, *, log=None):
        self._log_arg = log
        self.recorder = None
        self._connected = False

    @abc.abstractmethod
    def _open(self) -> None: ...

    @abc.abstractmethod
    def _close(self) -> None: ...

    @abc.abstractmethod
    def _read(self) -> list[TrackerFrame]: ...

    def connect(self) -> Tracker:
        """Start tracking. Returns self. Idempotent."""
        if self._connected:
            return self
        self.recorder = _open_log(self._log_arg)
        self._open()
        self._connected = True
        return self

    def close(self) -> None:
        """Stop tracking and release the device. Idempotent."""
        _close_session(self)

    def __enter__(self) -> Tracker:
        return self.connect()

    def __exit__(self, *exc) -> None:
        self.close()

    def read(self) -> list[TrackerFrame]:
        """Samples since the last call (gaps included as ``valid=False`` frames)."""
        if not self._connected:
            raise NotConnectedError(f"{type(self).__name__} is not connected; call connect()")
        frames = self._read()
        if self.recorder is not None:
            for f in frames:
                self.recorder.tracker(f)
        return frames

    def latest(self) -> TrackerFrame | None:
        """Newest valid sample among those read now (consumes them like :meth:`read`)."""
        valid = [f for f in self.read() if f.valid]
        return valid[-1] if valid else None

"""Errors of the hardware layer (rigs, trackers, wire protocol, telemetry).

Every class derives from :class:`tacter_ctrl.errors.TacterError`, so the CLI prints the message
without a traceback. Faults that happen while a rig runs are also delivered as
:class:`hardware.frames.FaultEvent` records (see :meth:`hardware.interfaces.Rig.events`); the
exceptions below are raised when a caller must not carry on as if nothing happened.
"""

from __future__ import annotations

from tacter_ctrl.errors import TacterError


class HardwareError(TacterError):
    """Base class of every hardware-layer error."""


class RigConfigError(HardwareError):
    """The ``rig:`` block of a robot file is missing a key or has an unusable value."""

    def __init__(self, field: str, problem: str, source: str = "<rig>"):
        self.field, self.problem, self.source = field, problem, source
        super().__init__(f"{source}: rig.{field}: {problem}")


class NotConnectedError(HardwareError):
    """A rig or tracker was used before ``connect()`` / after ``close()``."""


class RigFault(HardwareError):
    """The rig is in a fault state (estop, watchdog hold, stall, slack, tension ceiling).

    ``event`` is the :class:`~hardware.frames.FaultEvent` that caused it (or ``None``).
    Call ``clear_faults()`` on the rig after fixing the cause.
    """

    def __init__(self, message: str, event=None):
        self.event = event
        super().__init__(message)


class SafetyViolation(RigFault):
    """A command was refused because it breaks a safety limit (travel, speed, tension)."""


class DeviceTimeout(RigFault):
    """The device sent nothing (no frame) within the watchdog time, or did not answer."""


class LinkFault(RigFault):
    """A rig thread failed (malformed frame, dead port, a bug): the host sent STOP, stopped its
    heartbeats and every later call raises this. ``close()`` and ``connect()`` again."""


class ProtocolError(HardwareError):
    """A malformed wire message, a protocol-version mismatch or an unexpected reply."""


class SerialPortError(HardwareError):
    """A serial port that cannot be opened (missing, busy, or no permission)."""


class TrackerError(HardwareError):
    """A tracker that cannot be started or read (missing library, ROM file, port)."""


class TrackerFault(TrackerError, RigFault):
    """A running tracker failed (link lost, receiver thread error, silent link): latched by
    the tracker and raised by every later ``read()``. It is a :class:`RigFault` too, so a run
    engine that holds on rig faults holds on it. ``close()`` and ``connect()`` again."""


class TelemetryError(HardwareError):
    """A telemetry log that cannot be written or read."""

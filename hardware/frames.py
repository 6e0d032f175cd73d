"""What rigs and trackers hand back: frozen, SI-unit records.

``RigFrame``      one sensor frame of a rig (encoders, tension sensors, flags).
``RigCommand``    one setpoint command as applied (after safety checks).
``FaultEvent``    a typed fault or safety event (never a silent clamp).
``TrackerFrame``  one tip-pose sample of a tracker, or an explicit gap (``valid`` False).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hardware.protocol import AxisMode, DeviceState, FaultCode, Severity

__all__ = ["RigFrame", "RigCommand", "FaultEvent", "TrackerFrame", "AxisMode", "DeviceState",
           "FaultCode", "Severity"]


@dataclass(frozen=True)
class RigFrame:
    """One sensor frame of a rig.

    Attributes
    ----------
    t : float, s — rig clock (simulated time, or device time for a serial rig).
    seq : int — frame number from the rig (consecutive; gaps mean lost frames).
    axes : tuple of str — axis names, in order.
    counts : (n_axes,) int64 — encoder counts.
    positions : (n_axes,) float, m — tendon stroke or tube translation from the counts.
    signals : (n_sensors,) float, V — tension-sensor amplifier outputs.
    forces : (n_sensors,) float, N — force on each sensor (calibrated).
    tensions : (n_sensors,) float, N — tendon tension, ``F / (2 sin 2 gamma)``.
    sensor_axes : tuple of str — axis of each tension sensor.
    state : DeviceState.
    limit_flags : int — bit 2i: axis i at its lower limit, bit 2i+1: at its upper limit.
    fault_flags : int — bit (code - 1) set for each active :class:`FaultCode`.
    command_id : int — id of the last command the rig applied.
    host_time : float, s — ``time.monotonic()`` when the host got it (NaN for simulated rigs).
    """

    t: float
    seq: int
    axes: tuple[str, ...]
    counts: np.ndarray
    positions: np.ndarray
    signals: np.ndarray
    forces: np.ndarray
    tensions: np.ndarray
    sensor_axes: tuple[str, ...]
    state: DeviceState = DeviceState.ACTIVE
    limit_flags: int = 0
    fault_flags: int = 0
    command_id: int = 0
    host_time: float = float("nan")

    def position(self, axis: str) -> float:
        """Position of one axis, m."""
        return float(self.positions[self.axes.index(axis)])

    def tension(self, axis: str) -> float:
        """Tension measured on one tendon axis, N (KeyError if it has no sensor)."""
        try:
            return float(self.tensions[self.sensor_axes.index(axis)])
        except ValueError:
            raise KeyError(f"axis {axis!r} has no tension sensor; sensors: "
                           f"{', '.join(self.sensor_axes)}") from None

    def at_lower_limit(self, i: int) -> bool:
        return bool(self.limit_flags >> (2 * i) & 1)

    def at_upper_limit(self, i: int) -> bool:
        return bool(self.limit_flags >> (2 * i + 1) & 1)

    @property
    def faults(self) -> tuple[FaultCode, ...]:
        """Active fault codes."""
        return tuple(c for c in FaultCode if self.fault_flags >> (int(c) - 1) & 1)

    def to_dict(self) -> dict:
        """JSON-ready dict (SI; used by the telemetry log)."""
        return {"t": self.t, "seq": self.seq, "axes": list(self.axes),
                "counts": [int(c) for c in self.counts],
                "positions": [float(x) for x in self.positions],
                "signals": [float(x) for x in self.signals],
                "forces": [float(x) for x in self.forces],
                "tensions": [float(x) for x in self.tensions],
                "sensor_axes": list(self.sensor_axes), "state": int(self.state),
                "limit_flags": self.limit_flags, "fault_flags": self.fault_flags,
                "command_id": self.command_id,
                "host_time": None if self.host_time != self.host_time else self.host_time}


@dataclass(frozen=True)
class RigCommand:
    """A setpoint command as the rig applied it.

    modes : (n_axes,) AxisMode per axis (KEEP: unchanged); values : (n_axes,) float,
    m (position) or m/s (velocity); t : float, s, rig clock; requested : the values asked for
    before any safety clamp (same shape), so a clamp is visible in the log.
    """

    command_id: int
    t: float
    axes: tuple[str, ...]
    modes: tuple[AxisMode, ...]
    values: tuple[float, ...]
    requested: tuple[float, ...]
    kind: str = "setpoint"          # "setpoint", "stop", "estop", "clear"

    def to_dict(self) -> dict:
        return {"command_id": self.command_id, "t": self.t, "kind": self.kind,
                "axes": list(self.axes), "modes": [int(m) for m in self.modes],
                "values": list(self.values), "requested": list(self.requested)}


@dataclass(frozen=True)
class FaultEvent:
    """A typed fault or safety event.

    t : s, rig clock; code : FaultCode; severity : Severity; axis : axis name or None;
    value : the offending number in SI (tension N, position m, speed m/s; NaN if none);
    limit : the limit it broke (SI; NaN if none); message : what happened, for a person;
    source : ``"host"``, ``"device"`` or ``"sim"``.
    """

    t: float
    code: FaultCode
    severity: Severity
    message: str
    axis: str | None = None
    value: float = float("nan")
    limit: float = float("nan")
    source: str = "host"

    def to_dict(self) -> dict:
        def num(x):
            return None if x != x else float(x)
        return {"t": self.t, "code": self.code.name, "severity": self.severity.name,
                "message": self.message, "axis": self.axis, "value": num(self.value),
                "limit": num(self.limit), "source": self.source}


@dataclass(frozen=True)
class TrackerFrame:
    """One tracker sample. A missing sample is a frame with ``valid=False`` (explicit gap).

    t : float, s — when the sample was measured (tracker clock, latency removed if known).
    frame_number : int — the tracker's own counter (consecutive; a gap frame keeps its number,
        and a sample that arrives late comes after the gap frame of its number).
    position : (3,) float, m — sensor position in the tracker frame (NaN if not valid).
    rotation : (3, 3) float — sensor orientation (NaN if not valid or a 5-DoF sensor's roll).
    quality : float — the tracker's error indicator (RMS, m for the simulator; NDI's own
      indicator for Aurora); NaN when not valid.
    valid : bool; tool : str — sensor name; received : s, tracker clock when delivered.
    """

    t: float
    frame_number: int
    position: np.ndarray
    rotation: np.ndarray
    quality: float
    valid: bool = True
    tool: str = "tip"
    received: float = float("nan")
    extra: dict = field(default_factory=dict, compare=False)

    def to_dict(self) -> dict:
        def arr(a):
            return [None if x != x else float(x) for x in np.ravel(a)]
        return {"t": self.t, "frame_number": self.frame_number, "position": arr(self.position),
                "rotation": arr(self.rotation),
                "quality": None if self.quality != self.quality else float(self.quality),
                "valid": self.valid, "tool": self.tool,
                "received": None if self.received != self.received else self.received}

"""Unit conversions between what the rig's electronics see and SI quantities: one place only.

* Encoder counts <-> carriage travel (tendon stroke or tube translation), m::

      counts_per_meter = encoder_counts_per_motor_rev * gear_ratio / lead_screw_pitch
                       = 12 * 297.92 / 0.6 mm = 5.958e6 counts/m  (0.1678 um per count)

* Tension-sensor signal (V at the amplifier output) -> force on the sensor -> tendon tension::

      F_B = gain_n_per_v * (signal - offset_v)           (per-sensor calibration)
      T   = F_B / (2 sin(2 gamma))                       (paper eq. baseStroke; 0.515 F_B at 52 deg)

All functions take and return numpy arrays or floats (vectorised); shapes are preserved.
"""

from __future__ import annotations

import math

import numpy as np

from hardware.rig_config import RigConfig, SensorCalibration


def counts_to_meters(counts, cfg: RigConfig) -> np.ndarray:
    """Encoder counts -> carriage travel, m. counts : (...,) int or float."""
    return np.asarray(counts, dtype=float) / cfg.counts_per_meter


def meters_to_counts(x, cfg: RigConfig) -> np.ndarray:
    """Carriage travel, m -> nearest whole encoder count, (...,) int64."""
    return np.rint(np.asarray(x, dtype=float) * cfg.counts_per_meter).astype(np.int64)


def force_to_tension(force, gamma: float) -> np.ndarray:
    """Force on the sensor F_B, N -> tendon tension T = F_B / (2 sin 2 gamma), N."""
    return np.asarray(force, dtype=float) / (2.0 * math.sin(2.0 * gamma))


def tension_to_force(tension, gamma: float) -> np.ndarray:
    """Tendon tension T, N -> force on the sensor F_B = 2 sin(2 gamma) T, N."""
    return np.asarray(tension, dtype=float) * (2.0 * math.sin(2.0 * gamma))


def signal_to_force(signal, cal: SensorCalibration) -> np.ndarray:
    """Amplifier output, V -> force on the sensor, N: ``gain * (signal - offset)``."""
    return cal.gain * (np.asarray(signal, dtype=float) - cal.offset)


def force_to_signal(force, cal: SensorCalibration) -> np.ndarray:
    """Force on the sensor, N -> amplifier output, V (inverse of :func:`signal_to_force`)."""
    return np.asarray(force, dtype=float) / cal.gain + cal.offset


def signals_to_forces(signals, cfg: RigConfig) -> np.ndarray:
    """(n_sensors,) V -> (n_sensors,) N with each sensor's calibration."""
    s = np.asarray(signals, dtype=float)
    sensors = cfg.tension_sensor.sensors
    if s.shape != (len(sensors),):
        raise ValueError(f"signals must have shape ({len(sensors)},), got {s.shape}")
    offs = np.array([c.offset for c in sensors])
    gains = np.array([c.gain for c in sensors])
    return gains * (s - offs)


def signals_to_tensions(signals, cfg: RigConfig) -> np.ndarray:
    """(n_sensors,) V -> (n_sensors,) tendon tensions, N."""
    return force_to_tension(signals_to_forces(signals, cfg), cfg.tension_sensor.gamma)


def tensions_to_signals(tensions, cfg: RigConfig) -> np.ndarray:
    """(n_sensors,) N of tension -> (n_sensors,) V (the simulator's ideal sensor)."""
    t = np.asarray(tensions, dtype=float)
    sensors = cfg.tension_sensor.sensors
    if t.shape != (len(sensors),):
        raise ValueError(f"tensions must have shape ({len(sensors)},), got {t.shape}")
    offs = np.array([c.offset for c in sensors])
    gains = np.array([c.gain for c in sensors])
    return tension_to_force(t, cfg.tension_sensor.gamma) / gains + offs


def rig_frame_from_wire(msg, cfg: RigConfig, host_time: float = float("nan")):
    """A wire :class:`~hardware.protocol.Frame` (device units) -> :class:`RigFrame` (SI).

    The one path from device units to SI, used by the serial rig and the simulated rig alike.
    """
    from hardware.frames import RigFrame
    from hardware.protocol import DeviceState

    counts = np.asarray(msg.counts, dtype=np.int64)
    signals = np.asarray(msg.signals, dtype=float)
    forces = signals_to_forces(signals, cfg)
    try:
        state = DeviceState(msg.state)
    except ValueError:
        state = DeviceState.FAULT
    return RigFrame(
        t=msg.device_time_us * 1e-6, seq=msg.frame_seq, axes=cfg.axis_names, counts=counts,
        positions=counts / cfg.axis_counts_per_unit, signals=signals, forces=forces,
        tensions=force_to_tension(forces, cfg.tension_sensor.gamma),
        sensor_axes=tuple(s.axis for s in cfg.tension_sensor.sensors), state=state,
        limit_flags=msg.limit_flags, fault_flags=msg.fault_flags, command_id=msg.command_id,
        host_time=host_time)


def fault_event_from_wire(msg, cfg: RigConfig, source: str = "device"):
    """A wire :class:`~hardware.protocol.Fault` -> :class:`FaultEvent` (value in SI)."""
    from hardware.frames import FaultEvent
    from hardware.protocol import NO_AXIS, FaultCode, Severity

    try:
        code = FaultCode(msg.code)
    except ValueError:
        code = FaultCode.DRIVER
    try:
        sev = Severity(msg.severity)
    except ValueError:
        sev = Severity.FAULT
    axis = cfg.axis_names[msg.axis] if msg.axis != NO_AXIS and msg.axis < len(cfg.axes) \
        else None
    value = float(msg.value)
    if code in (FaultCode.TRAVEL_LIMIT, FaultCode.SPEED_LIMIT, FaultCode.STALL):
        cpu = cfg.axis_counts_per_unit
        value /= cpu[msg.axis] if msg.axis < len(cpu) else cfg.counts_per_meter
    elif code == FaultCode.HOST_WATCHDOG:
        value *= 1e-3
    text = msg.text or code.name.lower().replace("_", " ")
    return FaultEvent(t=msg.device_time_us * 1e-6, code=code, severity=sev,
                      message=f"device: {text}", axis=axis, value=value, source=source)

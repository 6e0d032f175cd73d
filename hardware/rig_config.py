"""The ``rig:`` block of a robot file as a frozen dataclass (SI units inside).

The robot loader passes ``robot.rig`` through untouched as a plain dict (mm, rpm, degrees, N,
V); this module is the one place that parses it. Keys (``*`` = required)::

    rig:
      gear_ratio*: 297.92                  # motor turns per output (lead-screw) turn
      encoder_counts_per_motor_rev*: 12    # counts per motor turn (after quadrature decoding)
      lead_screw_pitch_mm*: 0.6            # carriage travel per output turn
      motor_max_speed_rpm*: 100            # output shaft
      max_acceleration_rpm_per_s*: 400     # output shaft
      translation_travel_mm*: 30
      axes*: [outer, inner_left, inner_right, inner_translation, base_insertion, base_roll]
      base_stage: {insertion_travel_mm: [0, 40], insertion_lead_mm: 2.0,      # base-stage axes
                   insertion_max_speed_mm_per_s: 5, roll_range_deg: [-180, 180],
                   roll_counts_per_deg: 100, roll_max_speed_deg_per_s: 20}
      frame_rate_hz: 1000                  # sensor-frame stream of the device
      tendon_min_stroke_mm: -0.5           # how far a tendon axis may go below its taut zero
      tension_sensor*:
        gamma_deg*: 52                     # routing angle, T = F / (2 sin 2 gamma)
        range_n*: 15                       # force-sensor full scale (force on the sensor, N)
        amplifier_gain*: 13
        lowpass_hz*: 20                    # RC low-pass after the amplifier
        sensitivity_mv_per_n: 12.24        # bare sensor output per newton
        offset_v: 0.25                     # amplifier output at zero force (potentiometer)
        noise_mv: 2.0                      # RMS noise at the amplifier output (simulation)
        sensors: [{axis: outer, offset_v: 0.25, gain_n_per_v: 6.29}, ...]   # per-sensor cal.
      drive_train: {compliance_um_per_n: 25, backlash_um: 8, friction: 0.06,
                    hysteresis_stroke_um: 40, time_constant_ms: 15, position_gain_per_s: 25}
      safety: {tension_ceiling_n: null, heartbeat_timeout_ms: 200, frame_timeout_ms: 200,
               stall_time_ms: 300, stall_distance_um: 3, stall_error_um: 20,
               stall_distance_counts: null, stall_error_counts: null,
               slack_stroke_mm: 1.0, slack_tension_n: 0.05, collapse_fraction: 0.5,
               collapse_window_ms: 50, collapse_min_n: 0.5, on_violation: clamp}

An axis named like a tendon of the robot drives that tendon's stroke; an axis named
``<tube>_translation`` translates that tube; ``base_insertion`` (linear, m) and ``base_roll``
(rotary, rad) drive the base stage, scaled by ``base_stage`` (their own encoder scale, speed and
acceleration; an axis's unit is m, or rad for ``base_roll``). Per-sensor ``offset_v`` /
``gain_n_per_v`` are the calibration: ``F = gain_n_per_v * (signal_v - offset_v)``; when absent
they follow from ``sensitivity_mv_per_n`` and ``amplifier_gain``.

Limits are limits: every safety number is bounded by a physical or rated value and refused
beyond it (one-line :class:`~hardware.errors.RigConfigError` naming the key):

* ``tension_ceiling_n`` in (0, min(sensor full scale as tension, each sensed tendon's
  ``max_tension``)]; ``range_n`` <= :data:`SENSOR_RATED_FORCE_N` (the FSS015's 15 N, 7.7 N of
  tension); the sensor's full-scale signal must stay below the ADC rail
  (:data:`ADC_RAIL_V`), and each calibration gain within a factor
  :data:`CAL_GAIN_FACTOR` of the datasheet gain;
* ``heartbeat_timeout_ms``, ``frame_timeout_ms``, ``stall_time_ms`` in
  :data:`WATCHDOG_RANGE_MS` ([50, 1000] ms, the device's accepted range, PROTOCOL.md);
* ``frame_rate_hz`` in [:data:`MIN_FRAME_RATE_HZ`, what the reference link carries]
  (:func:`max_frame_rate`: 80 % of a 1 Mbaud 8N1 link for FRAMEs of this axis and sensor
  count) and at least 5 frames per ``frame_timeout_ms``;
* the motor's speed (``motor_max_speed_rpm * gear_ratio``) <= :data:`MOTOR_RATED_RPM`;
  acceleration reaches that speed in no less than 10 ms;
* every axis' travel in encoder counts inside the wire's i32 (and ``tendon_min_stroke_mm``
  no further below zero than the shortest tendon stroke); base roll within +-180 deg;
* stall thresholds in encoder counts of each axis (``stall_error_counts`` above the device's
  one-count position dead band plus one count of quantisation; default: the um values on the
  tendon drive's encoder, 18 and 119 counts); slack and collapse thresholds inside the sensor
  range.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hardware.errors import RigConfigError

AXIS_TENDON = "tendon"
AXIS_TRANSLATION = "translation"
AXIS_BASE_INSERTION = "base_insertion"
AXIS_BASE_ROLL = "base_roll"
_TRANSLATION_SUFFIX = "_translation"

# Rated and physical bounds of the safety numbers (see the module docstring).
SENSOR_RATED_FORCE_N = 15.0         # Honeywell FSS015 full scale (7.7 N of tension at 52 deg)
ADC_RAIL_V = 3.3                    # amplifier output / ADC input range is 0..3.3 V
CAL_GAIN_FACTOR = 2.0               # a per-sensor gain further off the datasheet is a typo
WATCHDOG_RANGE_MS = (50.0, 1000.0)  # host/device watchdogs the device accepts (PROTOCOL.md)
MIN_FRAME_RATE_HZ = 50.0            # slowest FRAME stream the device serves (PROTOCOL.md)
MAX_DEVICE_FRAME_RATE_HZ = 1000.0   # fastest (one FRAME per 1 ms control step)
REFERENCE_BAUD = 1_000_000          # reference link (8N1: 10 bits a byte)
LINK_SHARE = 0.8                    # share of the link FRAMEs may use (ACKs, FAULTs, slack)
MOTOR_RATED_RPM = 33_000.0          # micro metal gearmotor's no-load motor speed at 12 V
                                    # (ASSUMPTION, Pololu HPCB class); output rpm * gear ratio
MIN_TIME_TO_SPEED_S = 0.01          # a gearmotor cannot reach full speed in less than 10 ms
BASE_RATED_SPEED_MM_S = 10.0        # base insertion stage (ASSUMPTION: its rating)
BASE_RATED_ROLL_DEG_S = 180.0       # base roll stage (ASSUMPTION: its rating)
I32_MAX = 2**31 - 1
STALL_DEAD_BAND_COUNTS = 1          # the device's position-loop dead band


def frame_wire_bytes(n_axes: int, n_sensors: int) -> int:
    """Bytes of one FRAME on the wire (header, body, CRC, COBS code bytes, delimiter)."""
    payload = 4 + 24 + 4 * (n_axes + n_sensors)
    raw = payload + 2
    return raw + 1 + raw // 254 + 1


def max_frame_rate(n_axes: int, n_sensors: int, baud: int = REFERENCE_BAUD) -> float:
    """Fastest FRAME stream, Hz, that ``LINK_SHARE`` of a ``baud`` 8N1 link carries."""
    return LINK_SHARE * baud / 10.0 / frame_wire_bytes(n_axes, n_sensors)

_TOP_REQUIRED = {"gear_ratio", "encoder_counts_per_motor_rev", "lead_screw_pitch_mm",
                 "motor_max_speed_rpm", "max_acceleration_rpm_per_s", "translation_travel_mm",
                 "axes", "tension_sensor"}
_TOP_OPTIONAL = {"frame_rate_hz", "tendon_min_stroke_mm", "drive_train", "safety", "base_stage"}
_BASE_KEYS = {"insertion_travel_mm", "insertion_lead_mm", "insertion_max_speed_mm_per_s",
              "roll_range_deg", "roll_counts_per_deg", "roll_max_speed_deg_per_s"}
_SENSOR_REQUIRED = {"gamma_deg", "range_n", "amplifier_gain", "lowpass_hz"}
_SENSOR_OPTIONAL = {"sensitivity_mv_per_n", "offset_v", "noise_mv", "sensors"}
_DRIVE_KEYS = {"compliance_um_per_n", "backlash_um", "friction", "hysteresis_stroke_um",
               "time_constant_ms", "position_gain_per_s"}
_SAFETY_KEYS = {"tension_ceiling_n", "heartbeat_timeout_ms", "frame_timeout_ms", "stall_time_ms",
                "stall_distance_um", "stall_error_um", "stall_distance_counts",
                "stall_error_counts", "slack_stroke_mm", "slack_tension_n",
                "collapse_fraction", "collapse_window_ms", "collapse_min_n", "on_violation"}


@dataclass(frozen=True)
class SensorCalibration:
    """One tension sensor: which axis it sits on and its signal -> force calibration.

    ``force = gain * (signal - offset)``: signal in V (amplifier output), force in N on the
    sensor, gain in N/V, offset in V.
    """

    axis: str
    offset: float
    gain: float


@dataclass(frozen=True)
class TensionSensorConfig:
    """Three-pulley tension sensor (paper, Tendon Tension Force Sensor). SI units.

    gamma : rad, routing angle; range : N of force on the sensor (full scale);
    amplifier_gain : V/V; lowpass_hz : Hz; sensitivity : V/N of the bare sensor;
    noise : V RMS at the amplifier output; sensors : per-sensor calibrations.
    """

    gamma: float
    range: float
    amplifier_gain: float
    lowpass_hz: float
    sensitivity: float
    offset: float
    noise: float
    sensors: tuple[SensorCalibration, ...]

    @property
    def tension_per_force(self) -> float:
        """T / F_B = 1 / (2 sin 2 gamma) (0.515 at 52 degrees)."""
        return 1.0 / (2.0 * math.sin(2.0 * self.gamma))

    @property
    def tension_range(self) -> float:
        """Tension at the sensor's full-scale force, N (7.7 N for a 15 N sensor)."""
        return self.range * self.tension_per_force

    @property
    def nominal_gain(self) -> float:
        """N of sensor force per V of amplifier output (1 / (sensitivity * amplifier_gain))."""
        return 1.0 / (self.sensitivity * self.amplifier_gain)


@dataclass(frozen=True)
class AxisConfig:
    """One actuated axis. ``kind`` is ``"tendon"`` (stroke), ``"translation"``,
    ``"base_insertion"`` (m) or ``"base_roll"`` (rad).

    target : tendon or tube name it drives (the kind for base axes); min, max : travel limits,
    m (rad for base_roll); max_tension : N (tendon axes; inf otherwise);
    counts_per_unit : encoder counts per m (per rad), None: the rig's ``counts_per_meter``;
    max_speed : m/s (rad/s), None: the rig's; max_acceleration : m/s^2 (rad/s^2), None: the
    rig's.
    """

    name: str
    kind: str
    target: str
    min: float
    max: float
    max_tension: float = math.inf
    counts_per_unit: float | None = None
    max_speed: float | None = None
    max_acceleration: float | None = None


@dataclass(frozen=True)
class DriveTrainConfig:
    """Drive train between motor carriage and robot (used by the simulated rig).

    compliance : m/N (carriage, sensor pulleys, sheath; beyond the wire stretch in the model);
    backlash : m (play of the lead-screw nut and tendon routing);
    friction : dimensionless capstan-like ratio, the sensor reads T (1 +- friction) when moving;
    hysteresis_stroke : m of motion over which friction changes sign;
    time_constant : s, motor speed response; position_gain : 1/s, position loop gain.
    """

    compliance: float = 25e-6
    backlash: float = 8e-6
    friction: float = 0.06
    hysteresis_stroke: float = 40e-6
    time_constant: float = 0.015
    position_gain: float = 25.0


@dataclass(frozen=True)
class SafetyConfig:
    """Limits and detector thresholds of :mod:`hardware.safety` (SI units).

    tension_ceiling : N or None (None: min of sensor range and each tendon's max_tension);
    stall_distance_counts, stall_error_counts : encoder counts of each axis (the stall check
    works per axis in counts, so a rotary axis gets a meaningful threshold);
    on_violation : ``"clamp"`` (clamp and log a fault event) or ``"refuse"`` (raise and log).
    """

    tension_ceiling: float | None = None
    heartbeat_timeout: float = 0.2
    frame_timeout: float = 0.2
    stall_time: float = 0.3
    stall_distance: float = 3e-6
    stall_error: float = 20e-6
    stall_distance_counts: float = 18.0
    stall_error_counts: float = 119.0
    slack_stroke: float = 1.0e-3
    slack_tension: float = 0.05
    collapse_fraction: float = 0.5
    collapse_window: float = 0.05
    collapse_min: float = 0.5
    on_violation: str = "clamp"


@dataclass(frozen=True)
class RigConfig:
    """Parsed ``rig:`` block. SI units; ``axes`` resolved against the robot when given.

    gear_ratio : motor turns per output turn; counts_per_motor_rev : encoder counts per motor
    turn; lead : m per output turn; max_speed : m/s of carriage; max_acceleration : m/s^2;
    translation_travel : m; frame_rate : Hz; tendon_min_stroke : m (<= 0).
    """

    gear_ratio: float
    counts_per_motor_rev: float
    lead: float
    max_speed: float
    max_acceleration: float
    translation_travel: float
    axes: tuple[AxisConfig, ...]
    tension_sensor: TensionSensorConfig
    drive_train: DriveTrainConfig
    safety: SafetyConfig
    frame_rate: float = 1000.0
    tendon_min_stroke: float = -0.5e-3

    @property
    def axis_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.axes)

    @property
    def counts_per_output_rev(self) -> float:
        """Encoder counts per lead-screw turn (3575.04 for TACTER)."""
        return self.counts_per_motor_rev * self.gear_ratio

    @property
    def counts_per_meter(self) -> float:
        """Encoder counts per metre of carriage travel (5.958e6; 0.168 um per count)."""
        return self.counts_per_output_rev / self.lead

    @property
    def axis_counts_per_unit(self):
        """(n_axes,) float: encoder counts per axis unit (m, or rad for base_roll)."""
        import numpy as np

        return np.array([a.counts_per_unit or self.counts_per_meter for a in self.axes])

    @property
    def axis_max_speed(self):
        """(n_axes,) float: speed limit per axis, m/s (rad/s)."""
        import numpy as np

        return np.array([a.max_speed or self.max_speed for a in self.axes])

    @property
    def axis_max_acceleration(self):
        """(n_axes,) float: acceleration limit per axis, m/s^2 (rad/s^2)."""
        import numpy as np

        return np.array([a.max_acceleration or self.max_acceleration for a in self.axes])

    def axis_index(self, name: str) -> int:
        """Index of axis ``name``; KeyError naming the known axes otherwise."""
        for i, a in enumerate(self.axes):
            if a.name == name:
                return i
        raise KeyError(f"unknown axis {name!r}; known: {', '.join(self.axis_names)}")

    @property
    def sensor_axes(self) -> tuple[int, ...]:
        """Axis index of each tension sensor, (n_sensors,)."""
        return tuple(self.axis_index(s.axis) for s in self.tension_sensor.sensors)

    def tension_ceiling(self, axis: str) -> float:
        """Tension ceiling of a tendon axis, N: safety override, else min(sensor, tendon)."""
        if self.safety.tension_ceiling is not None:
            return self.safety.tension_ceiling
        ax = self.axes[self.axis_index(axis)]
        return min(self.tension_sensor.tension_range, ax.max_tension)


def _num(d: Mapping, key: str, where: str, default: Any = None, *, positive: bool = False,
         allow_none: bool = False, source: str = "<rig>") -> Any:
    if key not in d:
        if default is None and not allow_none:
            raise RigConfigError(f"{where}{key}", "missing; add it to the robot file", source)
        return default
    v = d[key]
    if v is None and allow_none:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise RigConfigError(f"{where}{key}", f"must be a finite number, got {v!r}", source)
    if positive and v <= 0:
        raise RigConfigError(f"{where}{key}", f"must be > 0, got {v!r}", source)
    return float(v)


def _within(field: str, v: float, lo: float, hi: float, why: str, source: str,
            unit: str = "") -> float:
    """``v`` (file units) inside [lo, hi], else a one-line error naming ``field`` and why."""
    if not lo <= v <= hi:
        u = f" {unit}" if unit else ""
        raise RigConfigError(field, f"{v!r}{u} is outside [{lo:g}, {hi:g}]{u} ({why})", source)
    return v


def _keys(d: Any, where: str, required: set, optional: set, source: str) -> Mapping:
    if not isinstance(d, Mapping):
        raise RigConfigError(where.rstrip("."), f"must be a mapping, got {type(d).__name__}",
                             source)
    # unknown keys first: a misspelled key is also a missing one, and the typo is the news
    unknown = sorted(set(d) - required - optional)
    if unknown:
        import difflib

        known = ", ".join(sorted(required | optional))
        close = difflib.get_close_matches(str(unknown[0]), sorted(required | optional), n=1)
        hint = f"did you mean {close[0]}? " if close else ""
        raise RigConfigError(f"{where}{unknown[0]}", f"unknown key; {hint}known: {known}",
                             source)
    missing = sorted(required - set(d))
    if missing:
        raise RigConfigError(f"{where}{missing[0]}", "missing; add it to the robot file", source)
    return d


def rig_config_from_dict(rig: Mapping[str, Any], robot=None, source: str = "<rig>") -> RigConfig:
    """Parse a ``rig:`` block (file units) into a :class:`RigConfig` (SI).

    Parameters
    ----------
    rig : mapping, the raw block (``robot.rig``).
    robot : tacter_ctrl.robot.Robot or None
        Resolves tendon axes (max stroke, max tension) and translation axes (tube range).
        Without it, tendon axes get a 7 mm stroke and an unlimited tension.
    source : str, for messages.

    Raises
    ------
    RigConfigError
        Missing or invalid key, or an axis that names neither a tendon nor ``<tube>_translation``.
    """
    d = _keys(rig, "", _TOP_REQUIRED, _TOP_OPTIONAL, source)
    gear = _num(d, "gear_ratio", "", positive=True, source=source)
    cpr = _num(d, "encoder_counts_per_motor_rev", "", positive=True, source=source)
    lead = _num(d, "lead_screw_pitch_mm", "", positive=True, source=source) * 1e-3
    rpm = _num(d, "motor_max_speed_rpm", "", positive=True, source=source)
    rpm_s = _num(d, "max_acceleration_rpm_per_s", "", positive=True, source=source)
    travel = _num(d, "translation_travel_mm", "", positive=True, source=source) * 1e-3
    rate = _num(d, "frame_rate_hz", "", 1000.0, positive=True, source=source)
    min_stroke = _num(d, "tendon_min_stroke_mm", "", -0.5, source=source) * 1e-3
    if min_stroke > 0:
        raise RigConfigError("tendon_min_stroke_mm", "must be <= 0", source)
    _within("motor_max_speed_rpm", rpm, 0.0, MOTOR_RATED_RPM / gear,
            f"the motor's rated {MOTOR_RATED_RPM:.0f} rpm over the gear ratio {gear:g}",
            source, "rpm")
    _within("max_acceleration_rpm_per_s", rpm_s, 0.0, rpm / MIN_TIME_TO_SPEED_S,
            f"a gearmotor needs >= {MIN_TIME_TO_SPEED_S * 1e3:.0f} ms to reach full speed",
            source, "rpm/s")

    axes_raw = d["axes"]
    if not isinstance(axes_raw, list | tuple) or not axes_raw or \
            not all(isinstance(a, str) for a in axes_raw):
        raise RigConfigError("axes", "must be a non-empty list of axis names", source)
    if len(set(axes_raw)) != len(axes_raw):
        raise RigConfigError("axes", "axis names must be unique", source)
    base = _base_stage(d.get("base_stage", {}), rpm_s / rpm, cpr * gear, source)
    axes = []
    for name in axes_raw:
        if name in base:
            axes.append(base[name])
        else:
            axes.append(_axis(name, robot, travel, min_stroke, source))
    cpm_drive = cpr * gear / lead
    _check_axes(axes, travel, min_stroke, cpm_drive, rpm / 60.0 * lead, source)
    tension = _tension_sensor(d["tension_sensor"], axes, source)
    sensors = tension.sensors
    drive = _drive_train(d.get("drive_train", {}), source)
    safety = _safety(d.get("safety", {}), axes, tension, cpm_drive, source)
    frame_timeout = safety.frame_timeout
    n_sens = len(sensors)
    rate_hi = min(MAX_DEVICE_FRAME_RATE_HZ, max_frame_rate(len(axes), n_sens))
    rate_lo = max(MIN_FRAME_RATE_HZ, 5.0 / frame_timeout)
    _within("frame_rate_hz", rate, rate_lo, rate_hi, f"at least 5 frames per "
            f"frame_timeout_ms, at most what a 1 Mbaud link carries for {len(axes)} axes and "
            f"{n_sens} sensors (and the device's 1 kHz)", source, "Hz")
    # output-shaft rpm -> carriage m/s
    return RigConfig(
        gear_ratio=gear, counts_per_motor_rev=cpr, lead=lead,
        max_speed=rpm / 60.0 * lead, max_acceleration=rpm_s / 60.0 * lead,
        translation_travel=travel, axes=tuple(axes), tension_sensor=tension, drive_train=drive,
        safety=safety, frame_rate=rate, tendon_min_stroke=min_stroke)


def _check_axes(axes, travel: float, min_stroke: float, cpm_drive: float,
                drive_speed: float, source: str) -> None:
    """Travel and speed of every axis fit the wire's i32; the slack stroke is inside travel."""
    if travel * cpm_drive > I32_MAX:
        raise RigConfigError("translation_travel_mm", f"{travel * 1e3:g} mm does not fit the "
                             "wire's i32 positions", source)
    tendon_strokes = [a.max for a in axes if a.kind == AXIS_TENDON]
    if tendon_strokes:
        _within("tendon_min_stroke_mm", min_stroke * 1e3, -min(tendon_strokes) * 1e3, 0.0,
                "no further below taut zero than the shortest tendon stroke", source, "mm")
    for a in axes:
        cpu = a.counts_per_unit or cpm_drive
        reach = max(abs(a.min), abs(a.max)) * cpu
        if reach > I32_MAX:
            key = {AXIS_BASE_INSERTION: "base_stage.insertion_travel_mm",
                   AXIS_BASE_ROLL: "base_stage.roll_range_deg",
                   AXIS_TRANSLATION: "translation_travel_mm"}.get(a.kind,
                                                                  "tendon_min_stroke_mm")
            raise RigConfigError(key, f"axis {a.name}: travel of {reach:.3g} counts does not "
                                 "fit the wire's i32 positions", source)
        if (a.max_speed or drive_speed) * cpu > I32_MAX:
            raise RigConfigError("motor_max_speed_rpm", f"axis {a.name}: speed does not fit "
                                 "the wire's i32 counts/s", source)


def _tension_sensor(raw, axes, source: str) -> TensionSensorConfig:
    """``tension_sensor`` block -> :class:`TensionSensorConfig` (rated range, rails, gains)."""
    ts = _keys(raw, "tension_sensor.", _SENSOR_REQUIRED, _SENSOR_OPTIONAL,
               source)
    w = "tension_sensor."
    gamma = math.radians(_num(ts, "gamma_deg", w, source=source))
    if not 0 < gamma < math.pi / 2 or math.sin(2 * gamma) < 1e-3:
        raise RigConfigError(f"{w}gamma_deg", "must be between 0 and 90 degrees (exclusive)",
                             source)
    sens = _num(ts, "sensitivity_mv_per_n", w, 12.24, positive=True, source=source) * 1e-3
    amp = _num(ts, "amplifier_gain", w, positive=True, source=source)
    offset = _num(ts, "offset_v", w, 0.25, source=source)
    nominal_gain = 1.0 / (sens * amp)
    sensors_raw = ts.get("sensors")
    tendon_axes = [a.name for a in axes if a.kind == AXIS_TENDON]
    if sensors_raw is None:
        sensors = tuple(SensorCalibration(a, offset, nominal_gain) for a in tendon_axes)
    else:
        if not isinstance(sensors_raw, list | tuple):
            raise RigConfigError(f"{w}sensors", "must be a list of {axis, offset_v, gain_n_per_v}",
                                 source)
        sensors = []
        for i, s in enumerate(sensors_raw):
            sw = f"{w}sensors[{i}]."
            s = _keys(s, sw, {"axis"}, {"offset_v", "gain_n_per_v"}, source)
            if s["axis"] not in tendon_axes:
                raise RigConfigError(f"{sw}axis", f"must be a tendon axis: {tendon_axes}", source)
            sensors.append(SensorCalibration(
                s["axis"], _num(s, "offset_v", sw, offset, source=source),
                _num(s, "gain_n_per_v", sw, nominal_gain, positive=True, source=source)))
        sensors = tuple(sensors)
    range_n = _within(f"{w}range_n", _num(ts, "range_n", w, positive=True, source=source),
                      0.0, SENSOR_RATED_FORCE_N, "the force sensor's rated full scale", source,
                      "N")
    if range_n <= 0:
        raise RigConfigError(f"{w}range_n", "must be > 0", source)
    for i, c in enumerate(sensors):
        sw = f"{w}sensors[{i}]." if sensors_raw is not None else w
        _within(f"{sw}offset_v", c.offset, 0.0, ADC_RAIL_V, "the amplifier's output range",
                source, "V")
        _within(f"{sw}gain_n_per_v", c.gain, nominal_gain / CAL_GAIN_FACTOR,
                nominal_gain * CAL_GAIN_FACTOR, "within a factor "
                f"{CAL_GAIN_FACTOR:g} of the datasheet gain 1/(sensitivity * amplifier_gain)",
                source, "N/V")
        full = range_n / c.gain + c.offset
        if full > ADC_RAIL_V:
            raise RigConfigError(f"{sw}gain_n_per_v", f"full scale {range_n:g} N reads "
                                 f"{full:.2f} V, beyond the {ADC_RAIL_V} V ADC rail: the "
                                 "tension ceiling could not be seen", source)
    return TensionSensorConfig(
        gamma=gamma, range=range_n,
        amplifier_gain=amp, lowpass_hz=_num(ts, "lowpass_hz", w, positive=True, source=source),
        sensitivity=sens, offset=offset,
        noise=_num(ts, "noise_mv", w, 2.0, source=source) * 1e-3, sensors=sensors)


def _drive_train(raw, source: str) -> DriveTrainConfig:
    """``drive_train`` block (simulation parameters) -> :class:`DriveTrainConfig`."""
    dt = _keys(raw, "drive_train.", set(), _DRIVE_KEYS, source)
    base = DriveTrainConfig()
    w = "drive_train."
    return DriveTrainConfig(
        compliance=_num(dt, "compliance_um_per_n", w, base.compliance * 1e6,
                        source=source) * 1e-6,
        backlash=_num(dt, "backlash_um", w, base.backlash * 1e6, source=source) * 1e-6,
        friction=_num(dt, "friction", w, base.friction, source=source),
        hysteresis_stroke=_num(dt, "hysteresis_stroke_um", w, base.hysteresis_stroke * 1e6,
                               positive=True, source=source) * 1e-6,
        time_constant=_num(dt, "time_constant_ms", w, base.time_constant * 1e3, positive=True,
                           source=source) * 1e-3,
        position_gain=_num(dt, "position_gain_per_s", w, base.position_gain, positive=True,
                           source=source))


def _safety(raw, axes, tension: TensionSensorConfig, cpm_drive: float,
            source: str) -> SafetyConfig:
    """``safety`` block -> :class:`SafetyConfig`, every number inside its rated bound."""
    sensors = tension.sensors
    tendon_strokes = [a.max for a in axes if a.kind == AXIS_TENDON]
    sf = _keys(raw, "safety.", set(), _SAFETY_KEYS, source)
    b = SafetyConfig()
    w = "safety."
    ceiling = _num(sf, "tension_ceiling_n", w, None, allow_none=True, source=source)
    t_range = tension.tension_range
    rated = min([t_range] + [a.max_tension for a in axes if a.kind == AXIS_TENDON
                             and a.name in {c.axis for c in sensors}])
    if ceiling is not None:
        _within(f"{w}tension_ceiling_n", ceiling, 0.0, rated, "the tension sensor's full "
                f"scale ({t_range:.2f} N of tension) and each tendon's max_tension", source, "N")
        if ceiling <= 0:
            raise RigConfigError(f"{w}tension_ceiling_n", "must be > 0", source)
    policy = sf.get("on_violation", b.on_violation)
    if policy not in ("clamp", "refuse"):
        raise RigConfigError(f"{w}on_violation", "must be 'clamp' or 'refuse'", source)

    def ms(key, default_s, lo=WATCHDOG_RANGE_MS[0], hi=WATCHDOG_RANGE_MS[1],
           why="the watchdog range the device accepts"):
        v = _num(sf, key, w, default_s * 1e3, positive=True, source=source)
        return _within(f"{w}{key}", v, lo, hi, why, source, "ms") * 1e-3

    def um(key, default_m):
        return _num(sf, key, w, default_m * 1e6, positive=True, source=source) * 1e-6

    stall_distance = um("stall_distance_um", b.stall_distance)
    stall_error = um("stall_error_um", b.stall_error)
    # the stall check works in counts of each axis; the um keys are on the tendon drive
    sd_c = _num(sf, "stall_distance_counts", w, None, allow_none=True, source=source)
    se_c = _num(sf, "stall_error_counts", w, None, allow_none=True, source=source)
    sd_c = round(stall_distance * cpm_drive) if sd_c is None else sd_c
    se_c = round(stall_error * cpm_drive) if se_c is None else se_c
    floor = STALL_DEAD_BAND_COUNTS + 1
    key_d = "stall_distance_counts" if "stall_distance_counts" in sf else "stall_distance_um"
    key_e = "stall_error_counts" if "stall_error_counts" in sf else "stall_error_um"
    _within(f"{w}{key_d}", sd_c, floor, 1e5, f"at least {floor} encoder counts (one count of "
            "quantisation plus the position loop's dead band)", source, "counts")
    _within(f"{w}{key_e}", se_c, floor + 1, 1e6, "above the device's one-count position dead "
            "band and quantisation, or it demands motion the device never makes", source,
            "counts")
    slack_stroke = _num(sf, "slack_stroke_mm", w, b.slack_stroke * 1e3, positive=True,
                        source=source)
    if tendon_strokes:
        _within(f"{w}slack_stroke_mm", slack_stroke, 0.0, max(tendon_strokes) * 1e3,
                "no longer than the longest tendon stroke", source, "mm")
    slack_tension = _within(f"{w}slack_tension_n", _num(
        sf, "slack_tension_n", w, b.slack_tension, positive=True, source=source), 0.0,
        0.1 * t_range, "at most a tenth of the sensor's tension range", source, "N")
    collapse_min = _within(f"{w}collapse_min_n", _num(
        sf, "collapse_min_n", w, b.collapse_min, positive=True, source=source), 0.0, t_range,
        "inside the sensor's tension range", source, "N")
    collapse_fraction = _within(f"{w}collapse_fraction", _num(
        sf, "collapse_fraction", w, b.collapse_fraction, positive=True, source=source), 0.0,
        1.0, "a fraction of the tension", source)
    heartbeat = ms("heartbeat_timeout_ms", b.heartbeat_timeout)
    frame_timeout = ms("frame_timeout_ms", b.frame_timeout)
    return SafetyConfig(
        tension_ceiling=ceiling,
        heartbeat_timeout=heartbeat,
        frame_timeout=frame_timeout,
        stall_time=ms("stall_time_ms", b.stall_time),
        stall_distance=stall_distance,
        stall_error=stall_error,
        stall_distance_counts=float(sd_c),
        stall_error_counts=float(se_c),
        slack_stroke=slack_stroke * 1e-3,
        slack_tension=slack_tension,
        collapse_fraction=collapse_fraction,
        collapse_window=ms("collapse_window_ms", b.collapse_window, 10.0, 1000.0,
                           "a window of the tension history"),
        collapse_min=collapse_min,
        on_violation=policy)


def _base_stage(raw, accel_per_speed: float, counts_per_turn: float,
                source: str) -> dict[str, AxisConfig]:
    """Axis configs of the base stage (``base_insertion``, ``base_roll``) from ``base_stage``.

    Defaults: insertion 0..40 mm on a 2 mm lead screw with the tendon drive's motor (counts per
    turn), 5 mm/s; roll -180..180 deg at 100 counts per degree, 20 deg/s. Acceleration keeps
    the tendon drive's ratio to speed.
    """
    w = "base_stage."
    b = _keys(raw, w, set(), _BASE_KEYS, source)

    def pair(key, default):
        v = b.get(key, default)
        if not isinstance(v, list | tuple) or len(v) != 2 or \
                not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v) or \
                not v[0] < v[1]:
            raise RigConfigError(f"{w}{key}", f"must be [min, max] with min < max, got {v!r}",
                                 source)
        return float(v[0]), float(v[1])

    lo, hi = pair("insertion_travel_mm", [0.0, 40.0])
    lead = _num(b, "insertion_lead_mm", w, 2.0, positive=True, source=source) * 1e-3
    v_ins = _num(b, "insertion_max_speed_mm_per_s", w, 5.0, positive=True, source=source) * 1e-3
    _within(f"{w}insertion_max_speed_mm_per_s", v_ins * 1e3, 0.0, BASE_RATED_SPEED_MM_S,
            "the base stage's rated speed (ASSUMPTION)", source, "mm/s")
    rlo, rhi = pair("roll_range_deg", [-180.0, 180.0])
    _within(f"{w}roll_range_deg", rlo, -180.0, 180.0, "at most half a turn either way", source,
            "deg")
    _within(f"{w}roll_range_deg", rhi, -180.0, 180.0, "at most half a turn either way", source,
            "deg")
    cpd = _num(b, "roll_counts_per_deg", w, 100.0, positive=True, source=source)
    v_roll = math.radians(_within(f"{w}roll_max_speed_deg_per_s", _num(
        b, "roll_max_speed_deg_per_s", w, 20.0, positive=True, source=source), 0.0,
        BASE_RATED_ROLL_DEG_S, "the roll stage's rated speed (ASSUMPTION)", source,
        "deg/s"))
    cpm = counts_per_turn / lead            # the tendon drive's motor on the stage lead screw
    return {
        AXIS_BASE_INSERTION: AxisConfig(AXIS_BASE_INSERTION, AXIS_BASE_INSERTION,
                                        AXIS_BASE_INSERTION, lo * 1e-3, hi * 1e-3,
                                        counts_per_unit=cpm, max_speed=v_ins,
                                        max_acceleration=accel_per_speed * v_ins),
        AXIS_BASE_ROLL: AxisConfig(AXIS_BASE_ROLL, AXIS_BASE_ROLL, AXIS_BASE_ROLL,
                                   math.radians(rlo), math.radians(rhi),
                                   counts_per_unit=cpd * 180.0 / math.pi, max_speed=v_roll,
                                   max_acceleration=accel_per_speed * v_roll)}


def _axis(name: str, robot, travel: float, min_stroke: float, source: str) -> AxisConfig:
    if name.endswith(_TRANSLATION_SUFFIX):
        tube = name[: -len(_TRANSLATION_SUFFIX)]
        lo, hi = 0.0, travel
        if robot is not None:
            if tube not in robot.tube_names:
                raise RigConfigError("axes", f"{name!r}: no tube {tube!r} in the robot "
                                     f"(tubes: {', '.join(robot.tube_names)})", source)
            t = robot.tubes[robot.tube_index(tube)]
            lo, hi = max(lo, t.translation[0]), min(hi, t.translation[1])
        return AxisConfig(name, AXIS_TRANSLATION, tube, lo, hi)
    if robot is None:
        return AxisConfig(name, AXIS_TENDON, name, min_stroke, 7e-3)
    if name not in robot.tendon_names:
        raise RigConfigError("axes", f"{name!r} is neither a tendon of the robot "
                             f"({', '.join(robot.tendon_names)}) nor '<tube>_translation'",
                             source)
    td = robot.tendons[robot.tendon_index(name)]
    return AxisConfig(name, AXIS_TENDON, name, min_stroke, td.max_stroke, td.max_tension)


def rig_config(robot) -> RigConfig:
    """:class:`RigConfig` of a loaded robot (``robot.rig`` resolved against its tendons)."""
    if not robot.rig:
        raise RigConfigError("", "the robot file has no rig: block", robot.source)
    return rig_config_from_dict(robot.rig, robot, source=robot.source)

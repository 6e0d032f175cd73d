"""The simulated rig hardware: motors, drive train, tension sensors, device state machine.

:class:`SimDevice` is what a rig's microcontroller plus mechanics would be. It speaks device
units (encoder counts, counts/s, volts) and the state machine of ``PROTOCOL.md``, so the same
object serves :class:`hardware.sim_rig.SimulatedRig` (in-process) and the pty emulator
(``tacter rig-emulator``). The robot it pulls on is a *plant* (:mod:`hardware.plants`): the
Cosserat model with perturbed parameters, or a cheap stiffness surrogate.

Per step of ``dt`` (default 1 ms):

* motors: position loop on the *encoder* (quantised), speed and acceleration limits, first-order
  speed response (time constant), hard travel stops; estop coasts; injected jams hold still.
* drive train per tendon: backlash (play operator), series compliance (carriage, pulleys,
  sheath), friction with hysteresis (the sensor reads ``T (1 + friction h)``, ``h`` moves
  between -1 and 1 over ``hysteresis_stroke`` of motion).
* sensors: ``F = 2 sin(2 gamma) T``, true per-sensor gain and offset differing from the
  calibration in the rig file, white noise, 20 Hz first-order RC low-pass, 0..3.3 V rails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hardware import protocol
from hardware.protocol import AckStatus, AxisMode, DeviceState, FaultCode, Severity
from hardware.rig_config import (
    ADC_RAIL_V,
    AXIS_BASE_INSERTION,
    AXIS_BASE_ROLL,
    AXIS_TENDON,
    AXIS_TRANSLATION,
    MAX_DEVICE_FRAME_RATE_HZ,
    MIN_FRAME_RATE_HZ,
    STALL_DEAD_BAND_COUNTS,
    WATCHDOG_RANGE_MS,
    RigConfig,
)
from hardware.safety import StuckDetector

FW_VERSION = (0, 1, 0)
DEFAULT_HEARTBEAT_MS = 200
DEFAULT_FRAME_RATE_HZ = 1000
SENSOR_FAULTS = ("sensor_nan", "sensor_dead", "sensor_stuck")


def clamp_watchdog_ms(requested: int) -> int:
    """HELLO's heartbeat_timeout_ms -> the watchdog the device uses (PROTOCOL.md: 0 is the
    default 200 ms, others are clamped into [50, 1000] ms)."""
    if requested == 0:
        return DEFAULT_HEARTBEAT_MS
    return int(min(max(requested, WATCHDOG_RANGE_MS[0]), WATCHDOG_RANGE_MS[1]))


def clamp_frame_rate(requested: int) -> int:
    """HELLO's frame_rate_hz -> the rate the device streams (0: 1000 Hz; else [50, 1000])."""
    if requested == 0:
        return DEFAULT_FRAME_RATE_HZ
    return int(min(max(requested, MIN_FRAME_RATE_HZ), MAX_DEVICE_FRAME_RATE_HZ))


@dataclass(frozen=True)
class SensorErrors:
    """How far the simulated sensors are from their calibration (seeded draw per sensor).

    gain_rel : relative RMS error of the true gain; offset : V RMS error of the true offset.
    """

    gain_rel: float = 0.02
    offset: float = 0.003


DEFAULT_SENSOR_ERRORS = SensorErrors()


class SimDevice:
    """Simulated rig electronics and mechanics, in device units.

    Parameters
    ----------
    cfg : RigConfig
    plant : object with ``tensions(strokes, translations) -> (n_tendons,) N`` and
        ``update_pose(...)`` (see :mod:`hardware.plants`); tendon order = ``plant.tendon_names``.
    seed : int — noise and calibration-error draws.
    dt : s — step.
    sensor_errors : SensorErrors.
    heartbeat_timeout : s or None — host watchdog on the device clock (None: off).
    """

    def __init__(self, cfg: RigConfig, plant, *, seed: int = 0, dt: float = 1e-3,
                 sensor_errors: SensorErrors = DEFAULT_SENSOR_ERRORS,
                 heartbeat_timeout: float | None = None,
                 initial_positions: dict[str, float] | None = None):
        if not dt > 0:
            raise ValueError("dt must be > 0 s")
        self.cfg = cfg
        self.plant = plant
        self.dt = float(dt)
        self.rng = np.random.default_rng(seed)
        n = len(cfg.axes)
        self.n_axes = n
        self.cpm = cfg.axis_counts_per_unit          # (n_axes,) counts per m (per rad)
        self.t = 0.0
        self.frame_seq = 0
        self.command_id = 0
        self.state = DeviceState.IDLE
        self.fault_flags = 0
        self.heartbeat_timeout = heartbeat_timeout
        self._last_host = None
        self.faults: list[protocol.Fault] = []
        self._lo = np.array([a.min for a in cfg.axes])
        self._hi = np.array([a.max for a in cfg.axes])
        self.x = np.zeros(n)
        for name, v in (initial_positions or {}).items():
            self.x[cfg.axis_index(name)] = v
        self.v = np.zeros(n)
        self.v_ref = np.zeros(n)
        self.modes = np.full(n, int(AxisMode.POSITION))
        self.targets = self._counts(self.x).astype(float)     # counts or counts/s
        self.jammed = np.zeros(n, bool)
        dtc = cfg.drive_train
        self.kp = dtc.position_gain
        self.tau = dtc.time_constant
        self.vmax = cfg.axis_max_speed               # (n_axes,)
        self.amax = cfg.axis_max_acceleration
        # tendon axes and their plant index
        self.tendon_axes = [i for i, a in enumerate(cfg.axes) if a.kind == AXIS_TENDON]
        self.translation_axes = [i for i, a in enumerate(cfg.axes)
                                 if a.kind == AXIS_TRANSLATION]
        kinds = [a.kind for a in cfg.axes]
        self._base_ins = kinds.index(AXIS_BASE_INSERTION) if AXIS_BASE_INSERTION in kinds \
            else None
        self._base_roll = kinds.index(AXIS_BASE_ROLL) if AXIS_BASE_ROLL in kinds else None
        names = list(plant.tendon_names)
        self._plant_index = [names.index(cfg.axes[i].target) for i in self.tendon_axes]
        nt = len(names)
        self.play = self.x[self.tendon_axes].copy()     # play-operator output, m
        self.h = np.zeros(len(self.tendon_axes))        # friction hysteresis state
        self.T_robot = np.zeros(nt)                     # tension at the robot, N
        self.snapped = np.zeros(nt, bool)
        # sensors
        ts = cfg.tension_sensor
        self.sensor_axes = list(cfg.sensor_axes)
        self._sensor_tendon = [self.tendon_axes.index(i) for i in self.sensor_axes]
        cal_gain = np.array([s.gain for s in ts.sensors])
        cal_off = np.array([s.offset for s in ts.sensors])
        ns = len(ts.sensors)
        self.true_gain = cal_gain * (1 + sensor_errors.gain_rel * self.rng.standard_normal(ns))
        self.true_offset = cal_off + sensor_errors.offset * self.rng.standard_normal(ns)
        self._f_per_t = 2.0 * math.sin(2.0 * ts.gamma)
        self.noise = ts.noise
        self.alpha = 1.0 - math.exp(-2 * math.pi * ts.lowpass_hz * self.dt)
        self.signals = self.true_offset.copy()
        self.sensor_range = ts.range
        self._cal_offset = cal_off
        self.sensor_fault = [None] * ns                 # injected: None or a SENSOR_FAULTS
        self._stuck_value = np.zeros(ns)
        self._stuck = [StuckDetector() for _ in range(ns)]
        self._sensor_bad = np.zeros(ns, bool)
        self._vel_limit_reported = np.zeros(n, bool)
        self.frame_rate = int(round(cfg.frame_rate))
        self._update_plant()

    # -- helpers ----------------------------------------------------------------------------
    def _counts(self, x) -> np.ndarray:
        return np.rint(np.asarray(x) * self.cpm).astype(np.int64)

    @property
    def counts(self) -> np.ndarray:
        """(n_axes,) int64: encoder counts (quantised true position)."""
        return self._counts(self.x)

    def _fault(self, code, severity, axis=protocol.NO_AXIS, value=0.0, text=""):
        self.fault_flags |= 1 << (int(code) - 1)
        self.faults.append(protocol.Fault(int(self.t * 1e6), int(code), axis, int(severity),
                                          float(value), text[:protocol.MAX_TEXT]))

    def _hold_here(self) -> None:
        """Hold where each axis comes to rest decelerating at the acceleration limit."""
        self.modes[:] = AxisMode.POSITION
        rest = self.x + self.v_ref * np.abs(self.v_ref) / (2 * self.amax) + self.v * self.tau
        rest = np.clip(rest, self._lo, self._hi)
        self.targets = np.rint(rest * self.cpm)

    def pop_faults(self) -> list[protocol.Fault]:
        out, self.faults = self.faults, []
        return out

    # -- host requests (device units) -------------------------------------------------------
    def host_seen(self) -> None:
        """A valid host packet arrived: re-arm the host watchdog."""
        self._last_host = self.t

    def hello(self, proto_major: int = protocol.PROTOCOL_MAJOR,
              heartbeat_timeout_ms: int | None = None,
              frame_rate_hz: int | None = None) -> protocol.Version:
        """HELLO (PROTOCOL.md): a wrong ``proto_major`` changes nothing (IDLE stays IDLE);
        otherwise IDLE/HOLD/FAULT -> HOLD (not from ESTOP; ACTIVE stays ACTIVE), the host
        watchdog is (re)armed with the clamped request and the frame rate set. ``None``
        requests (in-process rigs) keep the present watchdog and rate."""
        if proto_major == protocol.PROTOCOL_MAJOR:
            self.host_seen()
            if heartbeat_timeout_ms is not None:
                self.heartbeat_timeout = clamp_watchdog_ms(heartbeat_timeout_ms) * 1e-3
            if frame_rate_hz is not None:
                self.frame_rate = clamp_frame_rate(frame_rate_hz)
            if self.state in (DeviceState.IDLE, DeviceState.HOLD, DeviceState.FAULT):
                self._hold_here()
                self.state = DeviceState.HOLD
        hb = 0 if self.heartbeat_timeout is None else int(round(self.heartbeat_timeout * 1e3))
        return protocol.Version(protocol.PROTOCOL_MAJOR, protocol.PROTOCOL_MINOR, *FW_VERSION,
                                self.n_axes, len(self.sensor_axes), self.frame_rate, hb,
                                "tacter-sim")

    def setpoint(self, command_id: int, modes, values) -> AckStatus:
        """SETPOINT: modes (n_axes,) AxisMode ints, values (n_axes,) counts or counts/s."""
        if len(modes) != self.n_axes or len(values) != self.n_axes or \
                any(m not in (0, 1, 2) for m in modes):
            return AckStatus.BAD_REQUEST
        if self.state not in (DeviceState.ACTIVE, DeviceState.HOLD):
            return AckStatus.REJECTED_STATE
        status = AckStatus.OK
        vmax_c = self.vmax * self.cpm
        for i, (m, v) in enumerate(zip(modes, values, strict=True)):
            if m == AxisMode.KEEP:
                continue
            v = float(v)
            if m == AxisMode.POSITION:
                lo, hi = self._lo[i] * self.cpm[i], self._hi[i] * self.cpm[i]
                if v < math.floor(lo) or v > math.ceil(hi):
                    self._fault(FaultCode.TRAVEL_LIMIT, Severity.WARNING, i, v,
                                f"axis {i} setpoint clamped to travel")
                    v = min(max(v, lo), hi)
                    status = AckStatus.REJECTED_LIMIT
            elif abs(v) > vmax_c[i] + 1:
                self._fault(FaultCode.SPEED_LIMIT, Severity.WARNING, i, v,
                            f"axis {i} velocity clamped")
                v = math.copysign(vmax_c[i], v)
                status = AckStatus.REJECTED_LIMIT
            self.modes[i] = m
            self.targets[i] = v
            self._vel_limit_reported[i] = False
        self.command_id = command_id
        self.state = DeviceState.ACTIVE
        return status

    def stop(self) -> AckStatus:
        if self.state in (DeviceState.ACTIVE, DeviceState.HOLD):
            self.state = DeviceState.HOLD
        self._hold_here()
        return AckStatus.OK

    def estop(self, reason: int = 0) -> AckStatus:
        self.state = DeviceState.ESTOP
        self._fault(FaultCode.ESTOP, Severity.ESTOP, value=reason, text="estop")
        return AckStatus.OK

    def clear(self, mask: int = 0xFFFF) -> AckStatus:
        self.fault_flags &= ~mask & 0xFFFF
        if self.state in (DeviceState.FAULT, DeviceState.ESTOP):
            self.state = DeviceState.HOLD
            self.v_ref[:] = 0.0
        self._hold_here()
        return AckStatus.OK

    # -- fault injection (simulation only) --------------------------------------------------
    def inject(self, kind: str, axis: str) -> None:
        """``"jam"``: the axis' mechanics seize (motor stall); ``"snap"``: its tendon breaks
        (tension at the robot 0 from now on); ``"sensor_nan"`` / ``"sensor_dead"`` (signal at
        0 V, an open wire) / ``"sensor_stuck"`` (signal frozen): the axis' tension sensor
        fails; ``"repair"``: undo all of them for the axis."""
        i = self.cfg.axis_index(axis)
        if kind in SENSOR_FAULTS:
            if i not in self.sensor_axes:
                raise ValueError(f"axis {axis!r} has no tension sensor")
            k = self.sensor_axes.index(i)
            self.sensor_fault[k] = kind
            self._stuck_value[k] = self.signals[k]
            return
        if kind == "jam":
            self.jammed[i] = True
        elif kind == "snap":
            if i not in self.tendon_axes:
                raise ValueError(f"axis {axis!r} has no tendon to snap")
            self.snapped[self._plant_index[self.tendon_axes.index(i)]] = True
        elif kind == "repair":
            self.jammed[i] = False
            if i in self.sensor_axes:
                self.sensor_fault[self.sensor_axes.index(i)] = None
            if i in self.tendon_axes:
                self.snapped[self._plant_index[self.tendon_axes.index(i)]] = False
        else:
            raise ValueError(f"unknown fault kind {kind!r}: jam, snap or repair")

    # -- physics ----------------------------------------------------------------------------
    def step(self) -> None:
        """Advance ``dt``."""
        dt = self.dt
        self.t += dt
        if (self.heartbeat_timeout is not None and self._last_host is not None
                and self.state in (DeviceState.ACTIVE, DeviceState.HOLD)
                and self.t - self._last_host > self.heartbeat_timeout):
            self._hold_here()
            self.state = DeviceState.FAULT
            self._fault(FaultCode.HOST_WATCHDOG, Severity.FAULT,
                        value=(self.t - self._last_host) * 1e3,
                        text="no host heartbeat: holding")
        self._motors(dt)
        self._drive_and_sensors(dt)
        self._check_sensors()
        self._report_velocity_limits()

    def _check_sensors(self) -> None:
        """Device-side plausibility: a non-finite signal, one at the 0 V rail (open wire or
        dead sensor; the amplifier's offset keeps a live one above it) or one frozen while its
        tendon moves under load holds the rig (FAULT, code SENSOR) while it lasts."""
        for k, i in enumerate(self.sensor_axes):
            sig = float(self.signals[k])
            T = self.T_robot[self._plant_index[self.tendon_axes.index(i)]]
            bad = (not math.isfinite(sig) or (sig <= 0.0 and self._cal_offset[k] > 0.02)
                   or self._stuck[k].update(self.t, sig, float(self.x[i]),
                                            loaded=T > self.cfg.safety.slack_tension))
            if bad and not self._sensor_bad[k]:
                if self.state in (DeviceState.ACTIVE, DeviceState.HOLD):
                    self._hold_here()
                    self.state = DeviceState.FAULT
                self._fault(FaultCode.SENSOR, Severity.FAULT, i, sig if math.isfinite(sig)
                            else 0.0, f"axis {i} tension signal implausible: holding")
            elif bad and self.state in (DeviceState.ACTIVE, DeviceState.HOLD):
                self._hold_here()                       # CLEARed, still bad: hold again
                self.state = DeviceState.FAULT
                self.fault_flags |= 1 << (int(FaultCode.SENSOR) - 1)
            self._sensor_bad[k] = bad

    def _report_velocity_limits(self) -> None:
        """A velocity axis that reached its travel limit: one TRAVEL_LIMIT WARNING."""
        todo = (self.modes == AxisMode.VELOCITY) & ~self._vel_limit_reported
        if not todo.any():
            return
        flags = self.limit_flags()
        for i in map(int, np.flatnonzero(todo)):
            up = self.targets[i] > 0
            if (up and flags >> (2 * i + 1) & 1) or (not up and self.targets[i] < 0
                                                     and flags >> (2 * i) & 1):
                self._vel_limit_reported[i] = True
                self._fault(FaultCode.TRAVEL_LIMIT, Severity.WARNING, i, float(self.counts[i]),
                            f"axis {i} velocity stopped at its travel limit")

    def _motors(self, dt: float) -> None:
        enc = self.counts.astype(float)
        v_des = np.zeros(self.n_axes)
        pos = self.modes == AxisMode.POSITION
        err = (self.targets - enc) / self.cpm                     # m
        err = np.where(np.abs(err) <= 1.0 / self.cpm, 0.0, err)   # one-count dead band
        # proportional loop, capped so that the axis can stop within its acceleration limit
        # (from where the lagging motor will be: no overshoot of the target)
        v_stop = np.sqrt(2 * self.amax * np.maximum(np.abs(err) - np.abs(self.v) * self.tau,
                                                    0.0))
        v_pos = np.sign(err) * np.minimum(np.minimum(np.abs(err) * self.kp, v_stop), self.vmax)
        v_des = np.where(pos, v_pos, self.targets / self.cpm)
        if self.state == DeviceState.ESTOP:
            v_des[:] = 0.0
        # velocity mode decelerates to stop at the travel limits (no overshoot): the speed
        # toward a limit is capped by what the acceleration limit can still stop, less the
        # motor's lag
        vel = ~pos
        if vel.any():
            room_hi = np.maximum(self._hi - self.x - self.v * self.tau, 0.0)
            room_lo = np.maximum(self.x - self._lo - np.abs(self.v) * self.tau, 0.0)
            v_des = np.where(vel & (v_des > 0),
                             np.minimum(v_des, np.sqrt(2 * self.amax * room_hi)), v_des)
            v_des = np.where(vel & (v_des < 0),
                             np.maximum(v_des, -np.sqrt(2 * self.amax * room_lo)), v_des)
        v_des = np.where((self.x >= self._hi) & (v_des > 0), 0.0, v_des)
        v_des = np.where((self.x <= self._lo) & (v_des < 0), 0.0, v_des)
        dv = np.clip(v_des - self.v_ref, -self.amax * dt, self.amax * dt)
        self.v_ref += dv
        if self.state == DeviceState.ESTOP:
            self.v_ref[:] = 0.0
        self.v += (self.v_ref - self.v) * min(1.0, dt / self.tau)
        self.v[self.jammed] = 0.0
        self.v_ref[self.jammed] = 0.0
        self.x += self.v * dt
        # hard stops 0.2 mm beyond the soft travel
        self.x = np.clip(self.x, self._lo - 2e-4, self._hi + 2e-4)

    def _drive_and_sensors(self, dt: float) -> None:
        dtc = self.cfg.drive_train
        xt = self.x[self.tendon_axes]
        half = 0.5 * dtc.backlash
        old = self.play.copy()
        self.play = np.maximum(xt - half, np.minimum(xt + half, self.play))
        self.h = np.clip(self.h + (self.play - old) / dtc.hysteresis_stroke, -1.0, 1.0)
        self._update_plant()
        # sensors
        T_s = self.T_robot[self._plant_index] * (1.0 + dtc.friction * self.h)
        T_s = T_s[self._sensor_tendon]
        F = self._f_per_t * T_s
        raw = F / self.true_gain + self.true_offset
        raw = raw + self.noise * self.rng.standard_normal(raw.shape)
        self.signals = self.signals + self.alpha * (raw - self.signals)
        self.signals = np.clip(self.signals, 0.0, ADC_RAIL_V)
        for k, f in enumerate(self.sensor_fault):
            if f == "sensor_nan":
                self.signals[k] = math.nan
            elif f == "sensor_dead":
                self.signals[k] = 0.0
            elif f == "sensor_stuck":
                self.signals[k] = self._stuck_value[k]

    def _update_plant(self) -> None:
        names = self.plant.tendon_names
        strokes = np.zeros(len(names))
        comp = self.cfg.drive_train.compliance
        for k, pi in enumerate(self._plant_index):
            strokes[pi] = self.play[k] - comp * self.T_robot[pi]
        trans = {self.cfg.axes[i].target: float(self.x[i]) for i in self.translation_axes}
        if hasattr(self.plant, "set_base"):
            self.plant.set_base(*self.base_pose())
        T = self.plant.tensions(strokes, trans, self.t)
        T = np.where(self.snapped, 0.0, T)
        self.T_robot = T

    def base_pose(self) -> tuple[float, float]:
        """(base insertion m, base roll rad) of the base-stage axes (0 where absent)."""
        ins = float(self.x[self._base_ins]) if self._base_ins is not None else 0.0
        roll = float(self.x[self._base_roll]) if self._base_roll is not None else 0.0
        return ins, roll

    # -- output -----------------------------------------------------------------------------
    def limit_flags(self) -> int:
        c = self.counts
        flags = 0
        # within the position loop's dead band of a limit counts as at it
        lo = np.ceil(self._lo * self.cpm) + STALL_DEAD_BAND_COUNTS
        hi = np.floor(self._hi * self.cpm) - STALL_DEAD_BAND_COUNTS
        for i in range(self.n_axes):
            if c[i] <= lo[i]:
                flags |= 1 << (2 * i)
            if c[i] >= hi[i]:
                flags |= 1 << (2 * i + 1)
        return flags

    def frame(self) -> protocol.Frame:
        """The present sensor frame, in wire units (each call is a new frame: seq + 1)."""
        self.frame_seq = (self.frame_seq + 1) & 0xFFFFFFFF
        return protocol.Frame(int(round(self.t * 1e6)), self.frame_seq,
                              self.command_id, int(self.state), self.limit_flags(),
                              self.fault_flags, tuple(int(c) for c in self.counts),
                              tuple(float(s) for s in self.signals))

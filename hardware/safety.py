"""Safety layer below the planner and controller (shared by every rig).

:class:`SafetySupervisor` checks each command before it reaches the motors (travel limits,
speed limits, tension ceiling) and each sensor frame after it arrives (tension ceiling,
sensor saturation, motor stall, tendon slack). Every clamp or refusal is returned as a
:class:`~hardware.frames.FaultEvent`; nothing is clamped silently. The rig decides what to do
with the events: severity FAULT makes it hold and latch until ``clear_faults()``.

Sensor plausibility (``SENSOR`` faults): a non-finite, off-rail, negative or stuck tension
signal, encoder counts outside the axis' travel or jumping faster than the axis can move,
device time running backwards and an unknown device state latch a fault and refuse motion
while they last. The tension ceiling is *predictive*: a tendon is stopped when the tension it
will reach at rest (stopping distance at the acceleration limit and the sensor and motor lags,
times the measured stiffness) reaches the ceiling less a margin, while the tendon is demanded
to pull; after that stop only releasing commands are accepted until the tension is below 95 %
of the ceiling and the tendon no longer moves up, and a release in progress is never turned
into a new fault. A tension above the ceiling makes the rig back that tendon off until it is
below. Velocity commands are stopped at the
soft travel limits with an event.
"""

from __future__ import annotations

import collections
import math

import numpy as np

from hardware.errors import ProtocolError, SafetyViolation
from hardware.frames import FaultEvent, RigFrame
from hardware.protocol import AxisMode, DeviceState, FaultCode, Severity
from hardware.rig_config import ADC_RAIL_V, AXIS_TENDON, RigConfig

#: The ceiling stop aims at this fraction below the ceiling (sensor gain error, +-2 % RMS).
CEILING_MARGIN = 0.03
#: A tension below -NEGATIVE_FRACTION x the sensor's tension range is a broken sensor.
NEGATIVE_FRACTION = 0.05
#: Encoder counts further than this fraction of the travel span beyond a limit are impossible.
TRAVEL_MARGIN_FRACTION = 0.1
#: A signal bit-identical for this long while its tendon moved STUCK_STROKE under tension.
STUCK_TIME = 0.5
STUCK_STROKE = 0.1e-3
#: Window over which velocity and stiffness near the ceiling are estimated, s.
RATE_WINDOW = 0.03
#: Extra reaction time of the host -> device stop path (a link round trip), s.
STOP_LATENCY = 0.004
_STATES = frozenset(int(s) for s in DeviceState)
#: A signal this far outside the ADC's 0..3.3 V cannot come from the amplifier.
RAIL_SLACK_V = 0.05


def validate_frame_shape(msg, n_axes: int, n_sensors: int, where: str = "device") -> None:
    """Raise :class:`ProtocolError` unless a wire FRAME has ``n_axes`` counts and
    ``n_sensors`` signals (the counts of the session's VERSION / the rig file)."""
    if len(msg.counts) != n_axes or len(msg.signals) != n_sensors:
        raise ProtocolError(f"{where}: FRAME with {len(msg.counts)} axes and "
                            f"{len(msg.signals)} sensors, the session has {n_axes} and "
                            f"{n_sensors}; the link or the firmware is wrong")


class StuckDetector:
    """A signal that stays bit-identical while its axis moves ``stroke`` (m) for ``period`` s.

    ``update(t, signal, position, loaded)`` returns True while the signal is stuck; ``loaded``
    False (tendon slack, where the tension does not change) resets the detector.
    """

    def __init__(self, period: float = STUCK_TIME, stroke: float = STUCK_STROKE):
        self.period, self.stroke = period, stroke
        self._ref: tuple[float, float, float] | None = None     # (t, signal, position)

    def update(self, t: float, signal: float, position: float, loaded: bool = True) -> bool:
        ref = self._ref
        if ref is None or signal != ref[1] or not loaded:
            self._ref = (t, signal, position)
            return False
        return t - ref[0] >= self.period and abs(position - ref[2]) >= self.stroke


class SafetySupervisor:
    """Command and frame checks for one rig configuration.

    Parameters
    ----------
    cfg : RigConfig
    policy : ``"clamp"`` or ``"refuse"`` (default: ``cfg.safety.on_violation``). With clamp a
        command beyond a travel or speed limit is clamped and a WARNING event is returned; with
        refuse :class:`SafetyViolation` is raised (the event is attached and also returned by
        :meth:`drain`).

    Besides events, :meth:`check_frame` may leave *safety requests* (axis index -> position
    setpoint, m) for the rig to send at once (:meth:`take_requests`): a tendon backed off below
    its ceiling, a velocity axis stopped at its soft limit.
    """

    def __init__(self, cfg: RigConfig, policy: str | None = None, source: str = "host"):
        self.cfg = cfg
        self.policy = policy or cfg.safety.on_violation
        if self.policy not in ("clamp", "refuse"):
            raise ValueError("policy must be 'clamp' or 'refuse'")
        self.source = source
        n = len(cfg.axes)
        self._lo = np.array([a.min for a in cfg.axes])
        self._hi = np.array([a.max for a in cfg.axes])
        self._cpu = cfg.axis_counts_per_unit
        self._vmax_axis = cfg.axis_max_speed
        self._amax_axis = cfg.axis_max_acceleration
        self._vmax = cfg.max_speed
        self._sensor_axes = cfg.sensor_axes
        self._ceiling = np.array([cfg.tension_ceiling(cfg.axes[i].name)
                                  for i in self._sensor_axes])
        self._neg = NEGATIVE_FRACTION * cfg.tension_sensor.tension_range
        ts = cfg.tension_sensor
        # the reading lags the tension by the RC low-pass; the motor lags its reference
        self._lag = (1.0 / (2 * math.pi * ts.lowpass_hz) + cfg.drive_train.time_constant
                     + STOP_LATENCY)
        ns = len(self._sensor_axes)
        self._over = np.zeros(ns, bool)
        self._saturated = np.zeros(ns, bool)
        self._stiff = np.zeros(ns)                      # dT/dx near the present stroke, N/m
        self._rate_hist = [collections.deque() for _ in range(ns)]
        self._below = [None] * ns                       # stroke last seen under the ceiling
        self._release_t = np.full(ns, -math.inf)
        # commanded state (for stall detection)
        self.modes = [AxisMode.POSITION] * n
        self.targets = np.full(n, np.nan)
        self._stall_ref: list[tuple[float, float] | None] = [None] * n
        self._limit_stopped = np.zeros(n, bool)
        # slack detection
        self._slack_ref = [None] * ns
        self._slack_reported = np.zeros(ns, bool)
        self._history = [collections.deque() for _ in self._sensor_axes]
        self.sensor_bad: dict[str, str] = {}            # key -> message, while implausible
        span = self._hi - self._lo
        self._travel_lo = self._lo - TRAVEL_MARGIN_FRACTION * span
        self._travel_hi = self._hi + TRAVEL_MARGIN_FRACTION * span
        self._sig_names = [cfg.axes[i].name for i in self._sensor_axes]
        self._sig_keys = [f"signal:{n}" for n in self._sig_names]
        self._encoder_bad = False
        self.new_session()
        self._pending: list[FaultEvent] = []
        self._requests: dict[int, float] = {}

    # -- events ---------------------------------------------------------------------------
    def _event(self, t, code, severity, message, axis=None, value=math.nan, limit=math.nan):
        ev = FaultEvent(t=t, code=code, severity=severity, message=message, axis=axis,
                        value=float(value), limit=float(limit), source=self.source)
        self._pending.append(ev)
        return ev

    def drain(self) -> list[FaultEvent]:
        """Events raised since the last call (in order)."""
        out, self._pending = self._pending, []
        return out

    def new_session(self) -> None:
        """Forget the stream history (a new connection: the device clock may restart)."""
        self._last_t: float | None = None
        self._last_pos: np.ndarray | None = None
        self._stuck = [StuckDetector() for _ in self._sensor_axes]
        self._rate_hist = [collections.deque() for _ in self._sensor_axes]
        self._history = [collections.deque() for _ in self._sensor_axes]

    def take_requests(self) -> dict[int, float]:
        """Position setpoints (axis index -> m) the rig must send now (back-offs, limit stops)."""
        out, self._requests = self._requests, {}
        return out

    # -- commands -------------------------------------------------------------------------
    def check_command(self, modes, values, positions, t: float) -> np.ndarray:
        """Check a setpoint command; return the values to apply, (n_axes,) SI.

        modes : sequence of AxisMode, (n_axes,); values : (n_axes,) m or m/s (ignored for KEEP);
        positions : (n_axes,) m, the latest measured positions; t : s.

        Raises
        ------
        SafetyViolation
            Non-finite value, a stroke increase on a tendon above its tension ceiling, any
            motion while a sensor is implausible (SENSOR), or (policy refuse) a travel or
            speed limit exceeded. The event is also queued.
        """
        cfg = self.cfg
        vals = np.array(values, dtype=float)
        n = len(cfg.axes)
        if vals.shape != (n,) or len(modes) != n:
            raise SafetyViolation(f"command needs {n} axis values, got {vals.shape}")
        if self.sensor_bad and any(m != AxisMode.KEEP for m in modes):
            key, msg = next(iter(self.sensor_bad.items()))
            ev = self._event(t, FaultCode.SENSOR, Severity.WARNING,
                             f"motion refused while a sensor is implausible ({msg})")
            raise SafetyViolation(ev.message, ev)
        out = vals.copy()
        for i, (mode, v) in enumerate(zip(modes, vals, strict=True)):
            if mode == AxisMode.KEEP:
                continue
            ax = cfg.axes[i]
            if not math.isfinite(v):
                ev = self._event(t, FaultCode.COMMAND_REJECTED, Severity.WARNING,
                                 f"{ax.name}: non-finite setpoint {v!r} refused", ax.name, v)
                raise SafetyViolation(ev.message, ev)
            if ax.kind == AXIS_TENDON and i in self._sensor_axes:
                k = self._sensor_axes.index(i)
                increases = (v > positions[i]) if mode == AxisMode.POSITION else (v > 0)
                if self._over[k] and increases:
                    ev = self._event(t, FaultCode.TENSION_LIMIT, Severity.WARNING,
                                     f"{ax.name}: tension at its ceiling "
                                     f"{self._ceiling[k]:.2f} N; only releasing is allowed",
                                     ax.name, v, self._ceiling[k])
                    raise SafetyViolation(ev.message, ev)
            if mode == AxisMode.POSITION:
                lo, hi = self._lo[i], self._hi[i]
                if v < lo or v > hi:
                    lim = lo if v < lo else hi
                    verb = "refused" if self.policy == "refuse" else "clamped"
                    ev = self._event(t, FaultCode.TRAVEL_LIMIT, Severity.WARNING,
                                     f"{ax.name}: position {v * 1e3:.3f} mm beyond travel "
                                     f"[{lo * 1e3:.3f}, {hi * 1e3:.3f}] mm, {verb}",
                                     ax.name, v, lim)
                    if self.policy == "refuse":
                        raise SafetyViolation(ev.message, ev)
                    out[i] = lim
            else:
                vmax = self._vmax_axis[i]
                if abs(v) > vmax:
                    lim = math.copysign(vmax, v)
                    verb = "refused" if self.policy == "refuse" else "clamped"
                    ev = self._event(t, FaultCode.SPEED_LIMIT, Severity.WARNING,
                                     f"{ax.name}: speed {v * 1e3:.3f} mm/s beyond "
                                     f"{vmax * 1e3:.3f} mm/s, {verb}", ax.name, v, vmax)
                    if self.policy == "refuse":
                        raise SafetyViolation(ev.message, ev)
                    out[i] = lim
            self.modes[i] = AxisMode(mode)
            self.targets[i] = out[i]
            self._stall_ref[i] = None
            self._limit_stopped[i] = False
        return out

    def hold(self, positions) -> None:
        """Record that the rig now holds ``positions`` (stop, fault): no motion demanded."""
        self.modes = [AxisMode.POSITION] * len(self.cfg.axes)
        self.targets = np.array(positions, dtype=float)
        self._stall_ref = [None] * len(self.cfg.axes)

    def _set_target(self, i: int, x: float) -> None:
        x = min(max(x, self._lo[i]), self._hi[i])
        self.modes[i] = AxisMode.POSITION
        self.targets[i] = x
        self._stall_ref[i] = None
        self._requests[i] = x

    # -- frames ---------------------------------------------------------------------------
    def _sensor(self, t: float, key: str, bad: bool, message: str, axis=None,
                value=math.nan) -> None:
        """Track one plausibility condition; a SENSOR FAULT event when it turns bad."""
        if bad and key not in self.sensor_bad:
            self.sensor_bad[key] = message
            self._event(t, FaultCode.SENSOR, Severity.FAULT, f"{message}; holding", axis, value)
        elif not bad:
            self.sensor_bad.pop(key, None)

    def check_frame(self, frame: RigFrame, raw_state: int | None = None) -> list[FaultEvent]:
        """Check one frame; return its new events (the caller takes them; :meth:`drain`
        returns only events of :meth:`check_command`). ``raw_state`` is the wire's state
        byte (an unknown state is a SENSOR fault)."""
        start = len(self._pending)
        t = frame.t
        sf = self.cfg.safety
        self._check_plausible(frame, raw_state)
        tens = frame.tensions
        forces = frame.forces
        for k, i in enumerate(self._sensor_axes):
            name = self.cfg.axes[i].name
            T = float(tens[k])
            if f"signal:{name}" in self.sensor_bad or f"encoder:{name}" in self.sensor_bad:
                continue                                    # SENSOR fault already raised
            self._check_ceiling(k, i, name, t, float(frame.positions[i]), T)
            rng = self.cfg.tension_sensor.range
            if forces[k] > rng and not self._saturated[k]:
                self._saturated[k] = True
                self._event(t, FaultCode.SENSOR_RANGE, Severity.WARNING,
                            f"{name}: force sensor saturated ({forces[k]:.2f} N > {rng:.1f} N)",
                            name, forces[k], rng)
            elif self._saturated[k] and forces[k] < 0.95 * rng:
                self._saturated[k] = False
            self._check_slack(k, name, t, frame.positions[i], T, sf)
        if frame.state == DeviceState.ACTIVE and not self.sensor_bad:
            self._check_soft_limits(frame)
            self._check_stall(frame, sf)
        new = self._pending[start:]
        del self._pending[start:]          # handed to the caller, not again by drain()
        return new

    def _check_plausible(self, frame: RigFrame, raw_state: int | None) -> None:
        t = frame.t
        bad = self.sensor_bad
        if raw_state is not None and (raw_state not in _STATES or "state" in bad):
            self._sensor(t, "state", raw_state not in _STATES,
                         f"device reports unknown state {raw_state}", value=raw_state)
        last = self._last_t
        back = last is not None and t < last
        if back or "time" in bad:
            self._sensor(t, "time", back, f"device time ran backwards ({last or 0.0:.6f} s -> "
                         f"{t:.6f} s)", value=t)
        pos = np.asarray(frame.positions, dtype=float)
        wrong = (pos < self._travel_lo) | (pos > self._travel_hi)
        out = wrong.copy()
        if self._last_pos is not None and last is not None:
            dt = max(t - last, 2.0 / self.cfg.frame_rate)
            wrong |= np.abs(pos - self._last_pos) > 2.0 * self._vmax_axis * dt + 4.0 / self._cpu
        if wrong.any() or self._encoder_bad:
            for i, ax in enumerate(self.cfg.axes):
                key = f"encoder:{ax.name}"
                if wrong[i] or key in bad:
                    self._sensor(t, key, bool(wrong[i]),
                                 f"{ax.name}: encoder reads {int(frame.counts[i])} counts "
                                 + ("outside its travel" if out[i] else
                                    "after an impossible jump"), ax.name, pos[i])
            self._encoder_bad = any(k.startswith("encoder:") for k in bad)
        self._last_pos = pos
        if not back:
            self._last_t = t
        slack = self.cfg.safety.slack_tension
        for k, i in enumerate(self._sensor_axes):
            sig = float(frame.signals[k])
            T = float(frame.tensions[k])
            key = self._sig_keys[k]
            if not -RAIL_SLACK_V <= sig <= ADC_RAIL_V + RAIL_SLACK_V:   # NaN fails too
                what = repr(sig) if not math.isfinite(sig) else f"{sig:.3f} V, outside the " \
                    f"0..{ADC_RAIL_V} V an amplifier output can take"
                self._sensor(t, key, True, f"{self._sig_names[k]}: tension signal is {what}",
                             self._sig_names[k], sig)
                continue
            if T < -self._neg:
                self._sensor(t, key, True,
                             f"{self._sig_names[k]}: tension {T:.2f} N is negative beyond "
                             f"-{self._neg:.2f} N (sensor, wire or offset broken)",
                             self._sig_names[k], T)
                continue
            stuck = self._stuck[k].update(t, sig, float(pos[i]), loaded=T > slack)
            if stuck or key in bad:
                self._sensor(t, key, stuck, f"{self._sig_names[k]}: tension signal stuck at "
                             f"{sig:.4f} V while the tendon moved", self._sig_names[k], sig)

    def _check_ceiling(self, k: int, i: int, name: str, t: float, x: float, T: float) -> None:
        """Predictive ceiling: stop where the tension at rest would reach the ceiling less
        CEILING_MARGIN; above the ceiling, back the tendon off until below."""
        ceil = self._ceiling[k]
        h = self._rate_hist[k]
        h.append((t, x, T))
        while h and t - h[0][0] > RATE_WINDOW:
            h.popleft()
        t0, x0, T0 = h[0]
        v = (x - x0) / (t - t0) if t > t0 else 0.0
        if abs(x - x0) * self._cpu[i] >= 5:
            slope = (T - T0) / (x - x0)
            if slope > 0:
                self._stiff[k] = slope
        if T < (1 - CEILING_MARGIN) * ceil:
            self._below[k] = x
        predicted = T
        if v > 0 and self._pulling(i, x):
            predicted = T + self._stiff[k] * (v * v / (2 * self._amax_axis[i]) + v * self._lag)
        if not self._over[k] and (predicted >= (1 - CEILING_MARGIN) * ceil or T > ceil):
            self._over[k] = True
            what = (f"tension {T:.2f} N above the ceiling" if T > ceil else
                    f"tension {T:.2f} N would reach {predicted:.2f} N at rest, the ceiling")
            self._event(t, FaultCode.TENSION_LIMIT, Severity.FAULT,
                        f"{name}: {what} {ceil:.2f} N; holding", name, T, ceil)
        elif self._over[k] and T < 0.95 * ceil and v <= 0:
            # released (or at rest) below 95 %: while it still decelerates upward after a
            # stop, only releasing commands are accepted
            self._over[k] = False
        if T > ceil and t - self._release_t[k] > 0.1:
            # back off: to where it was last under the ceiling, at least by the excess
            back = (T - (1 - 2 * CEILING_MARGIN) * ceil) / max(self._stiff[k], ceil / 2e-3)
            target = x - min(max(back, 20e-6), 0.5e-3)
            if self._below[k] is not None and self._below[k] < x:
                target = min(target, max(self._below[k], x - 0.5e-3))
            self._release_t[k] = t
            self._set_target(i, max(target, self._lo[i]))
            self._event(t, FaultCode.TENSION_LIMIT, Severity.WARNING,
                        f"{name}: backing the tendon off to {target * 1e3:.3f} mm (tension "
                        f"{T:.2f} N > {ceil:.2f} N)", name, T, ceil)

    def _pulling(self, i: int, x: float) -> bool:
        """Whether axis ``i`` (at ``x``, m) is demanded to pull its tendon further: a position
        target above ``x``, a positive velocity, or no target yet. A tendon held or sent back
        (a stop, a fault's hold, a releasing command) is decelerating into a release: its
        predicted overshoot is no reason for a new fault, whose hold would only replace the
        release with a stop where it is (above the ceiling the back-off still acts)."""
        target = self.targets[i]
        if not math.isfinite(target):
            return True
        if self.modes[i] == AxisMode.VELOCITY:
            return target > 0
        return target > x

    def _check_soft_limits(self, frame: RigFrame) -> None:
        """Velocity axes: stop at the soft limit (position setpoint there) with an event."""
        if AxisMode.VELOCITY not in self.modes:
            return
        for i, ax in enumerate(self.cfg.axes):
            if self.modes[i] != AxisMode.VELOCITY or self._limit_stopped[i]:
                continue
            v = self.targets[i]
            if v == 0 or not math.isfinite(v):
                continue
            x = float(frame.positions[i])
            reach = x + v * abs(v) / (2 * self._amax_axis[i]) + v * self._lag
            lim = self._hi[i] if v > 0 else self._lo[i]
            if (v > 0 and reach >= lim) or (v < 0 and reach <= lim):
                self._limit_stopped[i] = True
                self._set_target(i, lim)
                self._event(frame.t, FaultCode.TRAVEL_LIMIT, Severity.WARNING,
                            f"{ax.name}: velocity command stopped at its soft limit "
                            f"{lim * 1e3:.3f} mm", ax.name, x, lim)

    def _check_stall(self, frame: RigFrame, sf) -> None:
        """Per axis, in encoder counts: demanded to move (error above ``stall_error_counts``
        or a velocity), but moved less than ``stall_distance_counts`` in ``stall_time``."""
        t = frame.t
        for i, ax in enumerate(self.cfg.axes):
            x = frame.positions[i]
            cpu = self._cpu[i]
            mode, target = self.modes[i], self.targets[i]
            if mode == AxisMode.POSITION:
                err = target - x
                demand = math.isfinite(target) and abs(err) * cpu > sf.stall_error_counts
                direction = math.copysign(1.0, err)
            else:
                demand = abs(target) > 0.05 * self._vmax_axis[i]
                direction = math.copysign(1.0, target)
            if demand:
                at_limit = (frame.at_upper_limit(i) if direction > 0
                            else frame.at_lower_limit(i))
                demand = not at_limit
            if not demand:
                self._stall_ref[i] = None
                continue
            ref = self._stall_ref[i]
            if ref is None or abs(x - ref[1]) * cpu > sf.stall_distance_counts:
                self._stall_ref[i] = (t, x)
            elif t - ref[0] > sf.stall_time:
                self._stall_ref[i] = (t, x)
                self._event(t, FaultCode.STALL, Severity.FAULT,
                            f"{ax.name}: motor stalled (moved {abs(x - ref[1]) * cpu:.0f} "
                            f"counts in {t - ref[0]:.2f} s while commanded to move); holding",
                            ax.name, x, sf.stall_time)
    def _check_slack(self, k: int, name: str, t: float, x: float, T: float, sf) -> None:
        # (a) pulling without the tension rising
        ref = self._slack_ref[k]
        if ref is None:
            ref = max(x, 0.0)
        if T >= sf.slack_tension:
            ref = x
            self._slack_reported[k] = False
        else:
            ref = min(ref, max(x, 0.0)) if x < ref else ref
            if x - ref > sf.slack_stroke and not self._slack_reported[k]:
                self._slack_reported[k] = True
                self._event(t, FaultCode.SLACK, Severity.FAULT,
                            f"{name}: tendon slack: stroke rose {(x - ref) * 1e3:.2f} mm with "
                            f"tension below {sf.slack_tension:.2f} N; holding", name, T,
                            sf.slack_tension)
        self._slack_ref[k] = ref
        # (b) tension collapsing while the stroke is not released
        h = self._history[k]
        h.append((t, T, x))
        while h and t - h[0][0] > sf.collapse_window:
            h.popleft()
        t0, T0, x0 = max(h, key=lambda r: r[1])
        drop = T0 - T
        if (drop > sf.collapse_min and drop > sf.collapse_fraction * T0
                and x >= x0 - 20e-6):
            h.clear()
            self._event(t, FaultCode.SLACK, Severity.FAULT,
                        f"{name}: tension collapsed from {T0:.2f} N to {T:.2f} N in "
                        f"{(t - t0) * 1e3:.0f} ms without a release (broken or slipped "
                        f"tendon?); holding", name, T, T0)

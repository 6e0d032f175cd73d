"""Safety layer below the planner and controller (shared by every rig).

:class:`SafetySupervisor` checks each command before it reaches the motors (travel limits,
speed limits, tension ceiling) and each sensor frame after it arrives (tension ceiling,
sensor saturation, motor stall, tendon slack). Every clamp or refusal is returned as a
:class:`~hardware.frames.FaultEvent`; nothing is clamped silently. The rig decides what to do
with the events: severity FAULT makes it hold and latch until ``clear_faults()``.

:class:`Watchdog` is the timer of both watchdogs (device: host heartbeat; host: device frames).
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable

import numpy as np

from hardware.errors import SafetyViolation
from hardware.frames import FaultEvent, RigFrame
from hardware.protocol import AxisMode, DeviceState, FaultCode, Severity
from hardware.rig_config import AXIS_TENDON, RigConfig


class Watchdog:
    """Fires when ``kick()`` has not been called for ``timeout`` seconds of ``clock()``.

    ``expired()`` is True once the timeout has passed since the last kick (and stays True
    until the next kick). A watchdog that was never kicked does not fire (``armed`` False).
    """

    def __init__(self, timeout: float, clock: Callable[[], float]):
        if not timeout > 0:
            raise ValueError("watchdog timeout must be > 0 s")
        self.timeout = float(timeout)
        self._clock = clock
        self._last: float | None = None

    def kick(self) -> None:
        self._last = self._clock()

    def disarm(self) -> None:
        self._last = None

    @property
    def armed(self) -> bool:
        return self._last is not None

    def age(self) -> float:
        """Seconds since the last kick (inf if never kicked)."""
        return math.inf if self._last is None else self._clock() - self._last

    def expired(self) -> bool:
        return self._last is not None and self._clock() - self._last > self.timeout


class SafetySupervisor:
    """Command and frame checks for one rig configuration.

    Parameters
    ----------
    cfg : RigConfig
    policy : ``"clamp"`` or ``"refuse"`` (default: ``cfg.safety.on_violation``). With clamp a
        command beyond a travel or speed limit is clamped and a WARNING event is returned; with
        refuse :class:`SafetyViolation` is raised (the event is attached and also returned by
        :meth:`drain`).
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
        self._vmax_axis = cfg.axis_max_speed
        self._vmax = cfg.max_speed
        self._sensor_axes = cfg.sensor_axes
        self._ceiling = np.array([cfg.tension_ceiling(cfg.axes[i].name)
                                  for i in self._sensor_axes])
        self._over = np.zeros(len(self._sensor_axes), bool)
        self._saturated = np.zeros(len(self._sensor_axes), bool)
        # commanded state (for stall detection)
        self.modes = [AxisMode.POSITION] * n
        self.targets = np.full(n, np.nan)
        self._stall_ref: list[tuple[float, float] | None] = [None] * n
        # slack detection
        self._slack_ref = [None] * len(self._sensor_axes)
        self._slack_reported = np.zeros(len(self._sensor_axes), bool)
        self._history = [collections.deque() for _ in self._sensor_axes]
        self._pending: list[FaultEvent] = []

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

    # -- commands -------------------------------------------------------------------------
    def check_command(self, modes, values, positions, t: float) -> np.ndarray:
        """Check a setpoint command; return the values to apply, (n_axes,) SI.

        modes : sequence of AxisMode, (n_axes,); values : (n_axes,) m or m/s (ignored for KEEP);
        positions : (n_axes,) m, the latest measured positions; t : s.

        Raises
        ------
        SafetyViolation
            Non-finite value, a stroke increase on a tendon above its tension ceiling, or
            (policy refuse) a travel or speed limit exceeded. The event is also queued.
        """
        cfg = self.cfg
        vals = np.array(values, dtype=float)
        n = len(cfg.axes)
        if vals.shape != (n,) or len(modes) != n:
            raise SafetyViolation(f"command needs {n} axis values, got {vals.shape}")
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
                                     f"{ax.name}: tension above its ceiling "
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
        return out

    def hold(self, positions) -> None:
        """Record that the rig now holds ``positions`` (stop, fault): no motion demanded."""
        self.modes = [AxisMode.POSITION] * len(self.cfg.axes)
        self.targets = np.array(positions, dtype=float)
        self._stall_ref = [None] * len(self.cfg.axes)

    # -- frames ---------------------------------------------------------------------------
    def check_frame(self, frame: RigFrame) -> list[FaultEvent]:
        """Check one frame; return its new events (the caller takes them; :meth:`drain`
        returns only events of :meth:`check_command`)."""
        start = len(self._pending)
        t = frame.t
        sf = self.cfg.safety
        tens = frame.tensions
        forces = frame.forces
        for k, i in enumerate(self._sensor_axes):
            name = self.cfg.axes[i].name
            T = tens[k]
            if T > self._ceiling[k] and not self._over[k]:
                self._over[k] = True
                self._event(t, FaultCode.TENSION_LIMIT, Severity.FAULT,
                            f"{name}: tension {T:.2f} N above the ceiling "
                            f"{self._ceiling[k]:.2f} N; holding", name, T, self._ceiling[k])
            elif self._over[k] and T < 0.95 * self._ceiling[k]:
                self._over[k] = False
            rng = self.cfg.tension_sensor.range
            if forces[k] > rng and not self._saturated[k]:
                self._saturated[k] = True
                self._event(t, FaultCode.SENSOR_RANGE, Severity.WARNING,
                            f"{name}: force sensor saturated ({forces[k]:.2f} N > {rng:.1f} N)",
                            name, forces[k], rng)
            elif self._saturated[k] and forces[k] < 0.95 * rng:
                self._saturated[k] = False
            self._check_slack(k, name, t, frame.positions[i], T, sf)
        if frame.state == DeviceState.ACTIVE:
            self._check_stall(frame, sf)
        new = self._pending[start:]
        del self._pending[start:]          # handed to the caller, not again by drain()
        return new

    def _check_stall(self, frame: RigFrame, sf) -> None:
        t = frame.t
        for i, ax in enumerate(self.cfg.axes):
            x = frame.positions[i]
            mode, target = self.modes[i], self.targets[i]
            if mode == AxisMode.POSITION:
                err = target - x
                demand = math.isfinite(target) and abs(err) > sf.stall_error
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
            if ref is None or abs(x - ref[1]) > sf.stall_distance:
                self._stall_ref[i] = (t, x)
            elif t - ref[0] > sf.stall_time:
                self._stall_ref[i] = (t, x)
                self._event(t, FaultCode.STALL, Severity.FAULT,
                            f"{ax.name}: motor stalled (moved {abs(x - ref[1]) * 1e6:.1f} um in "
                            f"{t - ref[0]:.2f} s while commanded to move); holding",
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

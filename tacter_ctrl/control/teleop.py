"""Teleoperation: tip velocity commands from an input device, closed loop, with fixtures.

::

    session = TeleopSession(rig, model, tracker, scenario, ScriptedInput([...]))
    session.start()
    while session.tick():                   # one control tick (rig time), False on quit/fault
        show(session.status)

Per tick: the input source is polled (:class:`InputSource`, ``poll(now) -> TeleopCommand |
None``); a command older than ``input_timeout`` (0.3 s) means the operator let go: the
velocity becomes zero and the tip *holds* closed loop at its desired point. The desired tip
``p_des`` integrates the commanded velocity (base frame; camera-frame commands are rotated by
the estimated tip frame, the endoscope camera looking along the tip tangent) over the rig
time since the previous tick (not the nominal ``1/control_rate``: over a serial rig on a
loaded machine ticks came 2-4x slower, measured; a gap beyond ``max_tick`` counts as
``max_tick``), and so do the controller's step and speed caps; the controller gets
``v + k_p (p_des - p_est)`` with ``p_est`` the estimator's tip (EM + model), and
:meth:`TipController.velocity` applies the axis, speed and tension limits, the singularity
slow-down and the anatomy virtual fixture (slows within ``slow_clearance`` of a structure's
margin, stops at it). ``p_des`` never runs more than ``max_lead`` ahead of the estimated tip,
so nothing winds up against a fixture. A target point (from Slicer, :meth:`set_target`) is
reached through IK (:class:`tacter_ctrl.ik.IKSolver`): the axis targets it gives are
approached at the speed limits while the tip loop servoes onto the point.
A rig fault, a tracker fault (:class:`~hardware.errors.TrackerFault`: the link lost, latched
on the rig as a TRACKER fault by :func:`~tacter_ctrl.control.engine.hold_for`) or an input
source that raises ends the session with the rig holding: :attr:`TeleopSession.stopped` says
why in one line, :attr:`TeleopSession.fault` is what it stopped for.

The tick runs on the run engine's pieces (:mod:`tacter_ctrl.control.engine`): the session's
:class:`TeleopPolicy` is a policy with ``command(t)`` like the plan runs' open- and
closed-loop policies, and each tick is :func:`~tacter_ctrl.control.engine.control_tick`
(command, wait one tick of rig time, fault state); the true tip shown comes from
:func:`~tacter_ctrl.control.engine.true_tip` (rigs that declare
:class:`~hardware.capabilities.KnowsTrueTip`).

Input sources: :class:`KeyboardInput` (curses keys), :class:`ScriptedInput` (programmatic and
``--input script:FILE``). A gamepad or a 3D mouse (SpaceMouse) is one more class with
``poll(now)``: read the device's axes (e.g. ``pygame.joystick`` or ``pyspacenavigator``,
optional imports inside the class), scale them to m/s and return a
:class:`TeleopCommand`; see :class:`GamepadInput` for the place and the contract.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from hardware.errors import RigFault
from tacter_ctrl.control.engine import control_tick, hold_for, true_tip
from tacter_ctrl.errors import InputError, TacterError

__all__ = ["GamepadInput", "InputSource", "KeyboardInput", "ScriptedInput", "TeleopCommand",
           "TeleopError", "TeleopOptions", "TeleopPolicy", "TeleopSession", "TeleopStatus"]

FRAMES = ("base", "camera")


class TeleopError(TacterError):
    """Teleoperation cannot start or continue (no tracker, bad input script, device)."""


@dataclass(frozen=True)
class TeleopCommand:
    """One operator command. velocity : (3,) m/s in ``frame`` ("base" or "camera");
    quit : end the session; t : s, when it was made (rig time)."""

    velocity: tuple = (0.0, 0.0, 0.0)
    frame: str = "base"
    quit: bool = False
    t: float = 0.0


@runtime_checkable
class InputSource(Protocol):
    """What teleop reads: ``poll(now)`` -> the newest command since the last poll, or None
    (nothing new; after ``input_timeout`` without one the tip holds)."""

    def poll(self, now: float) -> TeleopCommand | None: ...


class ScriptedInput:
    """Timed velocity segments: ``(t_start, t_end, (vx, vy, vz) m/s[, frame])``, times in s
    from the first poll. Inside a segment every poll returns its command; at the first poll
    after a segment a zero velocity (the segment ends there: ``v`` for ``t_end - t_start``
    s, not for the input timeout after it), then nothing between segments (the session's
    input timeout then holds the tip); after the last, ``quit`` (``quit_at_end``)."""

    def __init__(self, segments, quit_at_end: bool = True, frame: str = "base"):
        segs = []
        for s in segments:
            if len(s) not in (3, 4):
                raise InputError(f"script segment {s!r}: expected (t0, t1, (vx, vy, vz)[, frame])")
            t0, t1, v = float(s[0]), float(s[1]), np.asarray(s[2], dtype=float)
            fr = s[3] if len(s) == 4 else frame
            if v.shape != (3,) or not np.all(np.isfinite(v)) or not t1 > t0 >= 0:
                raise InputError(f"script segment {s!r}: need 0 <= t0 < t1 and 3 finite "
                                 "velocities (m/s)")
            if fr not in FRAMES:
                raise InputError(f"script segment {s!r}: frame must be 'base' or 'camera'")
            segs.append((t0, t1, tuple(v), fr))
        self.segments = sorted(segs)
        self.quit_at_end = quit_at_end
        self._t0 = None
        self._moving: str | None = None     # frame of the segment the last poll was in

    @classmethod
    def from_file(cls, path) -> ScriptedInput:
        """JSON list of ``{"t0_s", "t1_s", "velocity_mm_s": [x, y, z], "frame"}``."""
        p = Path(path)
        try:
            doc = json.loads(p.read_text())
            segs = [(d["t0_s"], d["t1_s"], np.asarray(d["velocity_mm_s"], float) * 1e-3,
                     d.get("frame", "base")) for d in doc]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{p}: not a teleop script ({exc}); expected a JSON list of "
                             '{"t0_s": 0, "t1_s": 1, "velocity_mm_s": [1, 0, 0]}') from None
        return cls(segs)

    @property
    def end(self) -> float:
        return max((s[1] for s in self.segments), default=0.0)

    def poll(self, now: float) -> TeleopCommand | None:
        if self._t0 is None:
            self._t0 = now
        t = now - self._t0
        for t0, t1, v, fr in self.segments:
            if t0 <= t < t1:
                self._moving = fr
                return TeleopCommand(v, fr, False, now)
        if self.quit_at_end and t >= self.end:
            return TeleopCommand(quit=True, t=now)
        if self._moving is not None:
            fr, self._moving = self._moving, None
            return TeleopCommand((0.0, 0.0, 0.0), fr, False, now)
        return None


#: key -> unit direction (x, y, z) of the command frame; the arrows and PgUp/PgDn by their
#: curses names (``curses.keyname``), the letters for terminals without them
KEYMAP = {"KEY_RIGHT": (1, 0, 0), "KEY_LEFT": (-1, 0, 0), "KEY_UP": (0, 1, 0),
          "KEY_DOWN": (0, -1, 0), "KEY_PPAGE": (0, 0, 1), "KEY_NPAGE": (0, 0, -1),
          "d": (1, 0, 0), "a": (-1, 0, 0), "w": (0, 1, 0), "s": (0, -1, 0),
          "r": (0, 0, 1), "f": (0, 0, -1)}
#: the keys, as the UI shows them and the README lists them (one text: a test compares them)
KEYS_HELP = ("arrows x/y, PgUp/PgDn z (advance/back), or a/d w/s r/f; +/- speed; c base/camera "
             "frame; space hold; q quit")


class KeyboardInput:
    """Keys to tip velocity (:data:`KEYMAP`, :data:`KEYS_HELP`): left/right arrows (or a/d)
    -x/+x, down/up (s/w) -y/+y, PgDn/PgUp (f/r) -z/+z (advance), ``+``/``-`` speed, ``c``
    toggles base/camera frame, space holds at once, ``q`` quits.

    ``read_keys`` : callable() -> list of str, the keys pressed since the last call (the
    curses UI passes its non-blocking ``getch`` reader). A held key auto-repeats (about 30 Hz
    in a terminal); when the repeats stop for ``input_timeout`` the session holds.
    """

    def __init__(self, read_keys, speed: float = 1e-3, frame: str = "base"):
        self.read_keys = read_keys
        self.speed = float(speed)
        self.frame = frame

    def poll(self, now: float) -> TeleopCommand | None:
        keys = self.read_keys()
        if not keys:
            return None
        v = np.zeros(3)
        cmd = None
        for k in keys:
            if k == "q":
                return TeleopCommand(quit=True, t=now)
            if k in ("+", "="):
                self.speed = min(self.speed * 1.5, 5e-3)
            elif k == "-":
                self.speed = max(self.speed / 1.5, 0.1e-3)
            elif k == "c":
                self.frame = "camera" if self.frame == "base" else "base"
            elif k == " ":
                cmd = TeleopCommand((0.0, 0.0, 0.0), self.frame, False, now)
            elif k in KEYMAP:
                v += np.asarray(KEYMAP[k], dtype=float)
        if np.any(v):
            v = v / np.linalg.norm(v) * self.speed
            return TeleopCommand(tuple(v), self.frame, False, now)
        return cmd


class GamepadInput:
    """Place for a gamepad / 3D mouse (SpaceMouse) source: not implemented on this machine.

    Contract: ``poll(now)`` reads the device's axes without blocking, applies a dead band,
    scales full deflection to ``max_speed`` m/s and returns ``TeleopCommand(v, frame, quit,
    now)`` -- or None when the device reports nothing new (the session's input timeout then
    holds the tip, as it must when the device is unplugged). Import the device library inside
    ``__init__`` so the rest of teleop works without it.
    """

    def __init__(self, *args, **kwargs):
        raise TeleopError("gamepad / 3D-mouse input is not implemented yet; use --input "
                          "keyboard or --input script:FILE (see tacter_ctrl.control.teleop)")

    def poll(self, now: float) -> TeleopCommand | None:  # pragma: no cover - contract only
        return None


@dataclass(frozen=True)
class TeleopOptions:
    """Teleop settings (SI). control_rate : Hz (the nominal tick; every tick integrates over
    the measured rig time since the previous one); input_timeout : s without a command ->
    hold; max_speed : m/s cap on the commanded tip speed; position_gain : 1/s on ``p_des -
    p_est``; max_lead : m ``p_des`` may run ahead of the estimated tip; target_tolerance : m,
    a target counts as reached within it; ui_clearance_period : s between the UI's exact
    critical clearance evaluations; max_tick : s, the longest time one tick integrates (a
    longer gap, a stalled host, counts as this much: at ``max_speed`` 0.2 s is 1 mm, the
    ``max_lead``, so a stall never makes a larger step than the lead allows)."""

    control_rate: float = 200.0
    input_timeout: float = 0.3
    max_speed: float = 5e-3
    position_gain: float = 4.0
    max_lead: float = 1.0e-3
    target_tolerance: float = 0.3e-3
    ui_clearance_period: float = 0.2
    max_tick: float = 0.2


@dataclass(frozen=True)
class TeleopStatus:
    """What the UI shows (SI). t : s; tip : (3,) m estimated tip (base frame); tip_true :
    (3,) m or None (simulated rig); desired : (3,) m; error : m |desired - estimated|;
    clearance : m, the body's smallest margin slack over every structure (the fixture's; inf
    without anatomy); critical, critical_structure : m, the margin slack to the nearest
    critical structure and its name (exact field, refreshed at ``ui_clearance_period``; the
    name says "farther than the field's band" where the slack is only a lower bound);
    positions, tensions : (n_axes,), (n_sensors,); holding : input timed out; frame : str;
    reason : controller limit ("ok", "clearance", "speed", "tension", "singular");
    scale : controller step scale; faults : tuple of str; target : (3,) m or None;
    igtl : the OpenIGTLink link to 3D Slicer, ``"connected to HOST:PORT"`` or ``"NOT
    connected to HOST:PORT (retrying)"``, None without one."""

    t: float
    tip: np.ndarray
    tip_true: np.ndarray | None
    desired: np.ndarray
    error: float
    clearance: float
    positions: np.ndarray
    tensions: np.ndarray
    holding: bool
    frame: str
    reason: str
    scale: float
    faults: tuple = field(default_factory=tuple)
    target: np.ndarray | None = None
    critical: float = math.inf
    critical_structure: str = ""
    igtl: str | None = None


class TeleopPolicy:
    """Teleoperation as a run-engine policy (:class:`tacter_ctrl.control.engine.Commands`).

    ``command(t)`` is one closed-loop step: toward the IK target's axis positions (ramped at
    the speed limits, the tip loop on top) when one is set, else the tip velocity
    ``velocity`` (3,) m/s, base frame, plus the pull back to the desired tip.
    """

    closed_loop = True

    def __init__(self, session: TeleopSession):
        self.session = session
        self.velocity = np.zeros(3)

    def command(self, t: float) -> np.ndarray:
        ses = self.session
        loop = ses.loop
        if ses.a_goal is not None:
            ctl = loop.controller
            cap = ctl.o.speed_fraction * ctl.vmax * ses.tick_dt
            ses._ff = ses._ff + np.clip(ses.a_goal - ses._ff, -cap, cap)
            loop.sense()
            cmd = ctl.track(ses._ff, ses.target, loop.estimator.bias, ses.tick_dt).command
            loop._cmd = cmd
            loop.estimator.set_command(cmd)
            return cmd
        v = self.velocity
        if ses.p_des is not None:
            v = v + ses.o.position_gain * (ses.p_des - loop.estimated_tip())
        return loop.velocity_step(v, ses.tick_dt)


class TeleopSession:
    """Closed-loop teleoperation on a connected rig and tracker.

    Parameters
    ----------
    rig, model, tracker : connected rig, nominal TactModel, connected tracker.
    scenario : Scenario or None (virtual fixture from its clearance field).
    source : InputSource. options : TeleopOptions. bridge : IGTLBridge or None (streamed
    every ``bridge_period`` s of rig time; its POINT targets go to :meth:`set_target`).
    clearance : callable(a) -> m to use instead of the scenario's (tests).
    """

    def __init__(self, rig, model, tracker, scenario=None, source: InputSource | None = None,
                 options: TeleopOptions | None = None, bridge=None, clearance=None,
                 bridge_period: float = 0.05, controller_options=None):
        from tacter_ctrl.control.controller import TipController
        from tacter_ctrl.control.loop import ClosedLoop, clearance_function

        if tracker is None:
            raise TeleopError("teleop closes the loop on the EM tracker; connect one")
        self.o = options or TeleopOptions()
        if not (self.o.max_tick > 0 and self.o.control_rate > 0):
            raise TeleopError(f"TeleopOptions: max_tick ({self.o.max_tick:g} s) and "
                              f"control_rate ({self.o.control_rate:g} Hz) must be > 0")
        self.rig, self.model, self.tracker = rig, model, tracker
        self.source = source
        self.bridge = bridge
        self.bridge_period = bridge_period
        from tacter_ctrl.model.rig_space import TipKinematics

        kin = TipKinematics.from_rig_config(model, rig.cfg)
        if clearance is None and scenario is not None:
            clearance = clearance_function(kin, scenario)
        ctl = TipController(kin, rig.cfg, controller_options, clearance=clearance)
        self.loop = ClosedLoop(rig, model, tracker, controller=ctl,
                               control_rate=self.o.control_rate)
        self.kin = self.loop.kin
        #: s, the nominal tick (the rig waits this long after each command)
        self.dt = 1.0 / self.o.control_rate
        #: s, rig time the present tick integrates: since the previous tick, within
        #: [0, ``options.max_tick``]; ``long_ticks`` counts the ticks clamped to it
        self.tick_dt = self.dt
        self.long_ticks = 0
        #: ticks taken since :meth:`start` (the rate over a serial rig: ``ticks`` / rig time)
        self.ticks = 0
        self._t_tick: float | None = None
        self.names = rig.cfg.axis_names
        self.frame = "base"
        self._crit_next = -math.inf
        self._crit: tuple[float, str] = (math.inf, "")
        self.last_input = -math.inf
        self.v_cmd = np.zeros(3)
        self.p_des = None
        self.target = None
        self.a_goal = None
        self.quit = False
        self.faults: list[str] = []
        #: why the session stopped on a fault, one line (None: quit, duration or running);
        #: ``fault`` is what it stopped for: the exception (a TrackerFault: the tracker the
        #: loop closes on failed) or the rig's latched FaultEvent
        self.stopped: str | None = None
        self.fault = None
        self.status: TeleopStatus | None = None
        self._next_bridge = -math.inf
        self._ik = None
        self._ff = None
        self.started_at: float | None = None
        self.policy = TeleopPolicy(self)

    # -- setup -------------------------------------------------------------------------------
    def start(self, settle: float = 1.0) -> None:
        """Reset the estimator at the rig's state and hold ``settle`` s closed loop (the
        estimator converges on the EM tip) before taking input. A rig or tracker fault
        meanwhile ends the session (:attr:`stopped`; :meth:`tick` then returns False)."""
        f = self.rig.read()
        a0 = f.positions.copy()
        self.loop.start(a0)
        t0 = self.rig.now()
        self.p_des = None
        self._t_tick = None
        while self.rig.now() - t0 < settle:
            self._clock(self.rig.now())
            try:
                self._step(np.zeros(3))
            except RigFault as exc:          # e.g. the tracker lost during the settle
                self._fault_stop(exc)
                return
        self.p_des = self.loop.estimated_tip().copy()
        #: rig time, s, at which the session took input (after the settle)
        self.started_at = self.rig.now()

    @property
    def setpoint(self) -> np.ndarray:
        """(3,) m, base frame: where the controller drives the tip now."""
        return (self.target if self.target is not None else self.p_des).copy()

    def set_target(self, point) -> bool:
        """Drive the tip to ``point`` (3,) m, base frame, through IK (free tensions, inner
        translation and base roll). Returns False (and keeps teleop) if IK finds no way."""
        from tacter_ctrl.ik import IKProblem, IKSolver

        p = np.asarray(point, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InputError(f"target must be 3 finite values (m), got {point!r}")
        if self._ik is None:
            self._ik = IKSolver(self.model)
        bias = self.loop.estimator.bias
        cfg = self.rig.cfg
        ir = cfg.axis_index("base_roll") if "base_roll" in cfg.axis_names else None
        bounds = {} if ir is None else {"base_roll": (cfg.axes[ir].min, cfg.axes[ir].max)}
        free = ("tensions", "translations") + (("base_roll",) if ir is not None else ())
        res = self._ik.solve(IKProblem(target=p - bias, free=free, bounds=bounds))
        if not res.success:
            self.faults.append(f"target {np.round(p * 1e3, 2).tolist()} mm unreachable: "
                               f"{res.reason}")
            return False
        act = res.actuation
        T = np.asarray(act.tensions, dtype=float)
        trans = {t.name: float(v) for t, v in zip(self.model.robot.tubes[1:],
                                                  np.asarray(act.translations)[1:],
                                                  strict=False)}
        a = self.kin.axis_positions(T, trans, base_roll=float(getattr(act, "base_roll", 0.0)))
        # keep the insertion where it is (not an IK variable here)
        if "base_insertion" in self.kin.base_axes:
            a[self.kin.base_axes["base_insertion"]] = self.loop.command[
                self.kin.base_axes["base_insertion"]]
        self.a_goal = a
        self.target = p
        self.loop.controller.reset()
        self._ff = self.loop.command
        return True

    # -- loop --------------------------------------------------------------------------------
    def _camera_to_base(self, v: np.ndarray) -> np.ndarray:
        ev = self.kin.evaluate(self.loop.command)
        return ev.R @ v

    def _clock(self, now: float) -> float:
        """Rig time s since the previous tick (the nominal tick at the first), clamped to
        [0, ``max_tick``] (a rig clock that steps back counts 0; a stall ``max_tick``); kept
        as :attr:`tick_dt` for this tick's integration."""
        dt = self.dt if self._t_tick is None else now - self._t_tick
        self._t_tick = now
        if dt > self.o.max_tick:
            self.long_ticks += 1
            dt = self.o.max_tick
        self.tick_dt = max(0.0, dt)
        return self.tick_dt

    def _step(self, v_base: np.ndarray) -> None:
        """One engine tick of the :class:`TeleopPolicy` at tip velocity ``v_base`` (3,) m/s
        (the fault state is read by :meth:`tick`)."""
        self.policy.velocity = v_base
        control_tick(self.rig, self.policy, self.rig.now(), self.dt)

    def tick(self) -> bool:
        """One control tick. Returns False once the session has ended (quit or fault)."""
        if self.quit:
            return False
        now = self.rig.now()
        dt = self._clock(now)
        self.ticks += 1
        try:
            cmd = self.source.poll(now) if self.source is not None else None
        except Exception as exc:   # noqa: BLE001 - a broken input device must stop the robot
            self.fault = exc
            self._fault_end(f"input source failed: {exc}")
            self._safe_stop()
            return False
        if cmd is not None:
            if cmd.quit:
                self.quit = True
                self._hold_step()
                return False
            if cmd.frame not in FRAMES:
                raise TeleopError(f"command frame {cmd.frame!r}: 'base' or 'camera'")
            self.frame = cmd.frame
            self.last_input = now
            v = np.asarray(cmd.velocity, dtype=float)
            n = float(np.linalg.norm(v))
            if n > self.o.max_speed:
                v = v * (self.o.max_speed / n)
            self.v_cmd = self._camera_to_base(v) if cmd.frame == "camera" else v
            if np.any(v) and self.target is not None:     # the operator takes over
                self.target, self.a_goal = None, None
                self.p_des = self.loop.estimated_tip().copy()
        holding = now - self.last_input > self.o.input_timeout
        v = np.zeros(3) if holding else self.v_cmd
        if self.target is None:
            p_est = self.loop.estimated_tip()
            self.p_des = self.p_des + v * dt
            lead = self.p_des - p_est
            n = float(np.linalg.norm(lead))
            if n > self.o.max_lead:
                self.p_des = p_est + lead * (self.o.max_lead / n)
        if self.bridge is not None:
            for p in self.bridge.poll_targets():
                self.set_target(p)
        try:
            self._step(v)
            self._status(holding)  # the true tip too (``--truth``: a tracker link as well)
        except RigFault as exc:    # the tracker failed (TrackerFault), the link, a refusal
            self._fault_stop(exc)
            return False
        if self.bridge is not None and now >= self._next_bridge:
            self._next_bridge = now + self.bridge_period
            self._stream()
        for ev in self.rig.events():
            if ev.severity >= 2:
                self.faults.append(f"{ev.code.name}: {ev.message}")
        if self.rig.fault is not None:
            self.fault = self.rig.fault
            self._fault_end(f"rig fault: {self.rig.fault.code.name}: {self.rig.fault.message}")
            self._safe_stop()
            return False
        return True

    def _fault_end(self, line: str) -> None:
        self.faults.append(line)
        self.stopped = line

    def _fault_stop(self, exc: RigFault) -> None:
        """End the session on ``exc`` raised by a tick: the rig holds for it (a tracker
        fault latched as a TRACKER fault, logged), one line in :attr:`stopped`."""
        self.fault = exc
        self._fault_end(hold_for(self.rig, exc))
        self.quit = True
        try:
            self._status(True)
        except Exception:      # noqa: BLE001 - the rig is gone too: it holds
            pass

    def _hold_step(self) -> None:
        self.v_cmd = np.zeros(3)
        self._step(np.zeros(3))

    def _safe_stop(self) -> None:
        try:
            self.rig.stop()
        except Exception:   # noqa: BLE001 - already faulted; the rig holds
            pass
        self.quit = True

    def _stream(self) -> None:
        a = self.loop.command
        ev = self.kin.evaluate(a)
        pose = np.eye(4)
        pose[:3, :3] = ev.R
        pose[:3, 3] = self.loop.estimated_tip()
        P = self.kin.backbone(a) + self.loop.estimator.bias * np.linspace(
            0, 1, len(self.kin.backbone(a)))[:, None]
        self.bridge.send_state(pose, P)

    def _status(self, holding: bool) -> None:
        loop = self.loop
        st = loop.controller.last
        f = self.rig.read()
        tip = loop.estimated_tip()
        true = true_tip(self.rig)
        des = self.setpoint
        crit, crit_name = self._critical()
        self.status = TeleopStatus(
            t=self.rig.now(), tip=tip, tip_true=true, desired=des,
            error=float(np.linalg.norm(des - tip)),
            clearance=float(st.clearance) if st is not None else math.inf,
            positions=f.positions.copy(), tensions=np.asarray(f.tensions, dtype=float).copy(),
            holding=holding, frame=self.frame, reason=st.reason if st else "ok",
            scale=st.scale if st else 1.0, faults=tuple(self.faults[-5:]),
            target=None if self.target is None else self.target.copy(),
            critical=crit, critical_structure=crit_name, igtl=self._igtl_state())

    def _igtl_state(self) -> str | None:
        b = self.bridge
        if b is None:
            return None
        where = f"{getattr(b, 'host', '?')}:{getattr(b, 'port', '?')}"
        return f"connected to {where}" if b.connected else f"NOT connected to {where} (retrying)"

    def _critical(self) -> tuple[float, str]:
        """(margin slack m, name) to the nearest critical structure, every
        ``ui_clearance_period`` s of rig time (exact field; inf, "" without anatomy)."""
        roles = getattr(self.loop.controller.clearance, "roles", None)
        if roles is None:
            return math.inf, ""
        now = self.rig.now()
        if now >= self._crit_next:
            self._crit_next = now + self.o.ui_clearance_period
            r = roles(self.loop.command, self.loop.estimator.bias).get("critical")
            self._crit = (math.inf, "") if r is None else (
                float(r[0]), f"{r[1]}, farther than the field's band" if r[2] else str(r[1]))
        return self._crit

    def run(self, duration: float | None = None, on_tick=None) -> TeleopStatus | None:
        """Tick until quit, a fault or ``duration`` s of rig time (to the tick: the last tick
        ends within one control period of it); ``on_tick(status)``."""
        t0 = self.rig.now()
        while self.tick():
            if on_tick is not None:
                on_tick(self.status)
            if duration is not None and self.rig.now() - t0 >= duration - 1e-9:
                break
        return self.status

"""The run engine: a plan's trajectory run on a rig as phases, a policy and a recorder.

::

    from tacter_ctrl.control.engine import run_plan      # what execute_plan calls
    res = run_plan(plan, rig, model, tracker=tracker)

A run is

1. :func:`approach` -- the rig moves to the plan's first sample and settles (not scored);
2. ``policy.prepare()`` -- the policy's start phase: nothing open loop (stale tracker samples
   are dropped); closed loop the *start hold* (:class:`StartHold`: the estimator converges,
   the outer loop plans the base roll and may re-time the trajectory, the tip settles; not
   scored);
3. :func:`run_ticks` -- every control tick the policy's ``command(t)`` goes to the rig, the
   :class:`Recorder` takes the tip at every sample's run time (and the true tip at every tick
   when the rig :class:`~hardware.capabilities.KnowsTrueTip`);
4. :func:`score` -- errors against the plan, frames, the typed
   :class:`~tacter_ctrl.control.executor.ExecutionResult`.

Two policies share one interface (:class:`Policy`): :class:`OpenLoopPolicy` (the plan's axis
positions ``lead`` s ahead) and :class:`ClosedLoopPolicy` (the
:class:`~tacter_ctrl.control.loop.ClosedLoop` estimator + controller, with the outer loop's
roll schedule). SI throughout: m, rad, s, N.

The pieces every control loop on a rig uses, plan or not, are here too: :func:`send_axes`
(axis positions to the rig), :func:`control_tick` (one tick: a policy's ``command(t)`` to the
rig, wait a tick of rig time, the rig's fault state) and :func:`true_tip` (the rig's truth
when it :class:`~hardware.capabilities.KnowsTrueTip`). :func:`run_ticks` and teleoperation's
tick (:class:`~tacter_ctrl.control.teleop.TeleopSession`, policy
:class:`~tacter_ctrl.control.teleop.TeleopPolicy`) both go through :func:`control_tick`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from hardware.capabilities import KnowsTrueBody, KnowsTrueTip
from tacter_ctrl.control.executor import (
    ExecutionError,
    ExecutionOptions,
    ExecutionResult,
    plan_axis_targets,
)

__all__ = ["ClosedLoopPolicy", "Commands", "OpenLoopPolicy", "Policy", "PreparedRun", "Recorder",
           "RunSetup", "StartHold", "approach", "control_tick", "hold_for", "make_policy",
           "prepare_run", "run_plan", "run_prepared", "run_ticks", "score", "send_axes",
           "true_tip"]


# ------------------------------------------------------------------- one tick on a rig
class Commands(Protocol):
    """Anything that gives the rig's axis positions for run time ``t`` s."""

    def command(self, t: float) -> np.ndarray:
        """(n_axes,) m / rad, rig axis order."""
        ...


def send_axes(rig, pos) -> None:
    """Command the rig's axes to ``pos`` (n_axes,) m / rad, rig axis order."""
    rig.command(positions=dict(zip(rig.cfg.axis_names, map(float, pos), strict=True)))


def control_tick(rig, policy: Commands, t: float, dt: float) -> bool:
    """One control tick: ``policy.command(t)`` to the rig, then ``dt`` s of rig time.

    Returns
    -------
    bool
        False when the rig has faulted (it holds; the caller stops).
    """
    send_axes(rig, policy.command(t))
    rig.wait(dt)
    return rig.fault is None


def hold_for(rig, exc: BaseException) -> str:
    """Hold the rig for ``exc``, a fault raised while a loop ran on it; returns why, one line.

    A :class:`~hardware.errors.TrackerFault` (the tracker the loop closes on failed: link
    lost, silent, receiver thread failed) is latched on the rig as a host
    :attr:`~hardware.protocol.FaultCode.TRACKER` fault with its message, so the telemetry log
    says why the rig stopped; anything else just stops it (the rig's own faults are latched
    and logged already). Never raises: a rig that cannot be reached any more is held by the
    device's heartbeat watchdog.
    """
    from hardware.errors import TrackerFault
    from hardware.protocol import FaultCode

    tracker = isinstance(exc, TrackerFault)
    line = f"{'tracker' if tracker else 'rig'} fault: {exc}"
    try:
        if tracker:
            rig.latch_fault(FaultCode.TRACKER, str(exc))
        else:
            rig.stop()
    except Exception:      # noqa: BLE001 - already faulted or the link is gone: it holds
        pass
    return line


def true_tip(rig) -> np.ndarray | None:
    """(3,) m, the rig's true tip in its base frame now, or None when the rig does not
    :class:`~hardware.capabilities.KnowsTrueTip`."""
    if not isinstance(rig, KnowsTrueTip):
        return None
    return np.asarray(rig.true_tip_pose()[0], dtype=float)


# ------------------------------------------------------------------------------ the set-up
@dataclass
class RunSetup:
    """What every phase of a run shares (SI).

    targets : (n, n_axes) m / rad, rig axis positions per plan sample; t_plan : (n,) s;
    planned : (n, 3) m, planned tips in the base frame; dtc : s per control tick; lead : s the
    setpoints run ahead of the plan; faults, notes : filled as the run goes.
    """

    rig: Any
    tracker: Any
    opts: ExecutionOptions
    targets: np.ndarray
    t_plan: np.ndarray
    planned: np.ndarray
    dtc: float
    lead: float
    faults: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    #: s, the measured control tick (running mean, rig time) and the last tick's run time
    tick: float | None = None
    _t_last: float | None = None

    def ahead(self, t: float) -> float:
        """How far ahead of run time ``t`` s the setpoint sent now aims, s: ``lead`` plus
        half the measured control tick (running mean over ~5 ticks). A setpoint is held for a
        whole tick, so aiming half a tick further puts the plan in the middle of the hold:
        on a loaded machine (50-230 ms ticks through the serial rig) the robot otherwise fell
        behind by up to speed x tick, 0.4-0.7 mm of insertion. Call once per tick."""
        if self.tick is None:
            self.tick = self.dtc
        if self._t_last is not None and t > self._t_last:
            self.tick += 0.2 * ((t - self._t_last) - self.tick)
        self._t_last = t
        return self.lead + 0.5 * self.tick

    @property
    def names(self) -> tuple[str, ...]:
        return self.rig.cfg.axis_names

    def send(self, pos) -> None:
        """Command the rig's axes to ``pos`` (n_axes,) m / rad."""
        send_axes(self.rig, pos)

    def take_events(self) -> None:
        """Keep the rig's faults and warnings (travel and speed clamps are routine)."""
        for ev in self.rig.events():
            if ev.severity >= 2 or ev.code.name not in ("TRAVEL_LIMIT", "SPEED_LIMIT"):
                self.faults.append(ev)


def interp_rows(t_plan: np.ndarray, rows: np.ndarray, t: float) -> np.ndarray:
    """Rows (n, k) linearly interpolated at time ``t`` s (held beyond the ends), (k,)."""
    if t <= t_plan[0]:
        return rows[0].copy()
    if t >= t_plan[-1]:
        return rows[-1].copy()
    k = int(np.searchsorted(t_plan, t, side="right")) - 1
    dt = t_plan[k + 1] - t_plan[k]
    w = 0.0 if dt <= 0 else (t - t_plan[k]) / dt
    return (1 - w) * rows[k] + w * rows[k + 1]


def smooth_bias(b_f, b, sched, tau: float = 0.5):
    """First-order low-pass (``tau`` s) of the estimator's bias (3,) m for the outer loop: the
    roll plan follows the model error, not the EM noise in it."""
    b = np.asarray(b, dtype=float)
    if b_f is None or tau <= 0:
        return b.copy()
    return b_f + min(1.0, sched.o.replan_period / tau) * (b - b_f)


# ---------------------------------------------------------------------------------- phases
def approach(s: RunSetup) -> None:
    """Move to the plan's first sample and wait until every axis is there (not scored).

    Raises
    ------
    ExecutionError
        The rig faulted or did not get there within ``approach_timeout`` s.
    """
    cfg, target = s.rig.cfg, s.targets[0]
    tol = np.maximum(s.opts.approach_tolerance, 2.0 / cfg.axis_counts_per_unit)
    s.send(target)
    t0 = s.rig.now()
    while True:
        s.rig.wait(s.dtc)
        if np.all(np.abs(s.rig.read().positions - target) <= tol):
            break
        if s.rig.fault is not None or s.rig.now() - t0 > s.opts.approach_timeout:
            raise ExecutionError(f"the rig did not reach the plan's first sample within "
                                 f"{s.opts.approach_timeout:.0f} s")
    s.rig.wait(0.2)


class Policy(Protocol):
    """How the rig is commanded during a run.

    ``t_run`` (n,) s: the run time of each plan sample (the plan's unless re-timed);
    ``closed_loop``: bool.
    """

    t_run: np.ndarray
    closed_loop: bool

    def prepare(self) -> None:
        """The start phase after the approach (not scored)."""

    def command(self, t: float) -> np.ndarray:
        """(n_axes,) m / rad to send at run time ``t`` s."""

    def measured_tip(self) -> np.ndarray:
        """(3,) m, base frame: the newest tracked tip (NaN before any)."""

    def estimated_tip(self) -> np.ndarray | None:
        """(3,) m, base frame: the estimator's tip, or None (no estimator)."""

    def finish(self) -> list[str]:
        """Notes once the run is over."""


class OpenLoopPolicy:
    """The plan's feed-forward: axis positions at ``t + lead`` (the tracker, if any, is only
    read, for scoring on a rig that cannot tell its true tip)."""

    closed_loop = False

    def __init__(self, s: RunSetup):
        self.s = s
        self.t_run = s.t_plan
        self.last_em = np.full(3, np.nan)

    def prepare(self) -> None:
        if self.s.tracker is not None:
            self.s.tracker.read()                 # drop the samples of the approach

    def command(self, t: float) -> np.ndarray:
        ff = interp_rows(self.t_run, self.s.targets, t + self.s.ahead(t))
        if self.s.tracker is not None:
            for fr in self.s.tracker.read():
                if fr.valid:
                    self.last_em = np.asarray(fr.position, dtype=float)
        return ff

    def measured_tip(self) -> np.ndarray:
        return self.last_em

    def estimated_tip(self) -> None:
        return None

    def finish(self) -> list[str]:
        return []


class _TrackerTap:
    """Passes a tracker's samples through and keeps the newest valid position (m)."""

    def __init__(self, tracker):
        self.inner = tracker
        self.last = np.full(3, np.nan)

    def read(self):
        frames = self.inner.read()
        for fr in frames:
            if fr.valid:
                self.last = np.asarray(fr.position, dtype=float)
        return frames

    def __getattr__(self, name):
        return getattr(self.inner, name)


class ClosedLoopPolicy:
    """Estimator + DLS controller on the tracked tip (:class:`~tacter_ctrl.control.loop.
    ClosedLoop`), with the outer loop's base-roll schedule when the rig has a roll axis."""

    closed_loop = True

    def __init__(self, s: RunSetup, model, scenario=None, controller=None, estimator=None):
        from tacter_ctrl.control.loop import ClosedLoop

        self.s = s
        tracker = s.tracker
        self._tap = None
        if not isinstance(s.rig, KnowsTrueTip):    # scored on the tracker: keep its newest
            tracker = self._tap = _TrackerTap(tracker)
        self.loop = ClosedLoop(s.rig, model, tracker, scenario=scenario, controller=controller,
                               estimator=estimator, control_rate=s.opts.control_rate)
        self.t_run = s.t_plan
        self.sched: Any = None
        self.b_f: np.ndarray | None = None
        self.ir: int | None = self.loop.kin.base_axes.get("base_roll")
        if s.opts.reconfigure and self.ir is not None:
            # built here, before the approach: its set-up takes ~1 s, which inside the start
            # hold left the loop without a tick (the tracker unread, no setpoint) that long
            from tacter_ctrl.control.reconfigure import RollScheduler

            self.sched = RollScheduler(self.loop.kin, s.rig.cfg, s.t_plan, s.targets,
                                       s.planned, max_delta=getattr(self.loop.controller,
                                                                    "max_delta", None))

    def prepare(self) -> None:
        """The start hold (:class:`StartHold`), then the run's clock and sample times."""
        s, loop = self.s, self.loop
        loop.start(s.targets[0])
        hold = StartHold(self)
        length = hold.run()
        self.b_f = hold.b_f
        if self.sched is not None:
            self._after_hold()
        s.notes.append(f"start hold (closed loop at the first sample, not scored): "
                       f"{length:.2f} s")

    def _after_hold(self) -> None:
        sched, s = self.sched, self.s
        sched.reset_clock()               # re-plans count from the run's plan time now
        self.t_run = sched.t.copy()
        if sched.slowdown > 1.0 + 1e-6:
            t_plan, t_run = s.t_plan, self.t_run
            s.notes.append(
                f"re-timed for the roll stage: {t_plan[-1] - t_plan[0]:.2f} s -> "
                f"{t_run[-1] - t_run[0]:.2f} s ({sched.slowdown:.2f}x; predicted max "
                f"error {sched.plan_pace_error * 1e3:.2f} -> "
                f"{np.max(sched.errors(self.b_f)) * 1e3:.2f} mm)")

    def command(self, t: float) -> np.ndarray:
        s, sched, loop = self.s, self.sched, self.loop
        ahead = s.ahead(t)
        ff = interp_rows(self.t_run, s.targets, t + ahead)
        if sched is not None:
            if s.opts.replan_running and sched.due(t):
                # running: the bias follows the configuration; no smoothing
                self.b_f = smooth_bias(self.b_f, loop.estimator.bias, sched, tau=0.0)
                sched.plan(t, self.b_f, float(loop.command[self.ir]),
                           z_now=sched.axial_of(interp_rows(self.t_run, s.targets, t)))
            ff[self.ir] = sched.roll_at(t + max(ahead, s.opts.roll_lead))
        return loop.step(ff, interp_rows(self.t_run, s.planned, t + ahead))

    def measured_tip(self) -> np.ndarray:
        return np.full(3, np.nan) if self._tap is None else self._tap.last

    def estimated_tip(self) -> np.ndarray:
        return self.loop.estimated_tip()

    def finish(self) -> list[str]:
        out = list(self.loop.notes())
        sched = self.sched
        if sched is not None:
            out.append(f"roll re-planned {sched.replans} times (outer loop "
                       f"{1.0 / sched.o.replan_period:.0f} Hz); roll "
                       f"{np.degrees(sched.roll.min()):.1f}..."
                       f"{np.degrees(sched.roll.max()):.1f} deg; registered bias "
                       f"gradient {np.round(sched.gradient * 1e3, 1).tolist()} um/mm")
        return out


class StartHold:
    """Closed loop at the first sample before the run (not scored).

    For ``acquire_time`` s the estimator converges; then the outer loop plans the roll for the
    whole trajectory from the (low-passed) bias, the roll stage turns to the start roll, and
    the hold ends ``hold_settle`` s after the stage got there, or sooner once the estimated
    tip is within ``hold_tolerance`` m of the first sample, or at ``max_hold`` s plus the
    stage's turning time (with a note).
    """

    def __init__(self, policy: ClosedLoopPolicy):
        self.p = policy
        self.s = policy.s
        rig = self.s.rig
        self.ir = policy.ir
        self.roll0 = float(rig.read().positions[self.ir]) if self.ir is not None else 0.0
        self.committed: float | None = None
        self.roll_since: float | None = None
        self.err = float("nan")
        self.b_f: np.ndarray | None = None

    def run(self) -> float:
        """Hold until settled; returns its length, s."""
        s, loop, opts = self.s, self.p.loop, self.s.opts
        t_acq = s.rig.now()
        while True:
            th = s.rig.now() - t_acq
            s.send(loop.step(self._feed_forward(th), s.planned[0]))
            s.rig.wait(s.dtc)
            if th >= opts.acquire_time and self._settled(th):
                break
            if self._timed_out(th):
                break
        return s.rig.now() - t_acq

    def _feed_forward(self, th: float) -> np.ndarray:
        """The first sample's axes, with the outer loop's start roll once it is planned."""
        s, sched, opts = self.s, self.p.sched, self.s.opts
        ff0 = s.targets[0].copy()
        if sched is None or th < opts.acquire_time:
            return ff0
        if self.committed is None or (opts.hold_replan and sched.due(th)):
            self.b_f = smooth_bias(self.b_f, self.p.loop.estimator.bias, sched)
            # the first plan picks the start roll freely (nearest the stage's roll on a tie);
            # re-plans (``hold_replan``) keep it within ``hold_roll_window`` of it: the bias
            # changes as the robot rolls, and flipping between equally good schedules would
            # keep the stage turning (the bias is low-passed so it does not jitter either)
            replan = sched.retime if opts.retime else sched.plan
            z_now = sched.axial_of(s.targets[0])
            if self.committed is None:
                replan(-s.dtc, self.b_f, None, stamp=th, z_now=z_now, anchor=self.roll0)
                self.committed = float(sched.roll[0])
            else:
                replan(-opts.hold_roll_window / max(sched.omega, 1e-9), self.b_f,
                       self.committed, stamp=th, z_now=z_now)
        ff0[self.ir] = sched.roll[0]
        return ff0

    def _settled(self, th: float) -> bool:
        """The roll stage at the start roll for ``hold_settle`` s, or the tip within
        ``hold_tolerance`` of the first sample (0.2 s after the stage got there)."""
        s, loop, opts = self.s, self.p.loop, self.s.opts
        self.err = float(np.linalg.norm(loop.estimated_tip() - s.planned[0]))
        at_roll = self.p.sched is None or abs(
            s.rig.read().positions[self.ir] - loop.command[self.ir]) < 0.025
        if not at_roll:
            self.roll_since = None
        elif self.roll_since is None:
            self.roll_since = th
        return self.roll_since is not None and (
            th >= self.roll_since + opts.hold_settle
            or (self.err <= opts.hold_tolerance and th >= self.roll_since + 0.2))

    def _timed_out(self, th: float) -> bool:
        """``max_hold`` s plus the time the roll stage needs to turn to the start roll."""
        s, sched, opts = self.s, self.p.sched, self.s.opts
        t_roll = 0.0 if sched is None else abs(sched.roll[0] - self.roll0) / max(
            float(s.rig.cfg.axis_max_speed[self.ir]), 1e-9)
        if th < opts.max_hold + t_roll:
            return False
        s.notes.append(f"start hold ended at its {opts.max_hold + t_roll:.1f} s limit with "
                       f"the estimated tip {self.err * 1e3:.2f} mm from the first sample")
        return True


# ------------------------------------------------------------------------------ recording
class Recorder:
    """Per-sample and per-tick arrays of a run (m, s, base frame).

    actual : (n, 3) the tip scored at each sample (true tip when the rig
    :class:`~hardware.capabilities.KnowsTrueTip`, else the policy's newest tracked tip);
    estimated : (n, 3) the estimator's tip (NaN without one); tick_t, tick_err : run time and
    true-tip error against the interpolated plan at every tick (truth only); ticks : count;
    bodies : {sample: ("nodes", (k, 3) m, (k,) m) | ("state", dict)} at up to
    :data:`BODY_SAMPLES` samples: the true backbone when the rig
    :class:`~hardware.capabilities.KnowsTrueBody`, else the measured actuator state (sensor
    tensions, encoder translations and base axes) for the model to place the body later.
    """

    def __init__(self, s: RunSetup, policy: Policy):
        n = len(s.t_plan)
        self.s, self.policy = s, policy
        self.truth = s.rig if isinstance(s.rig, KnowsTrueTip) else None
        self.body_truth = s.rig if isinstance(s.rig, KnowsTrueBody) else None
        self.body_k = set(np.linspace(0, n - 1, min(n, BODY_SAMPLES)).round().astype(int)
                          .tolist()) if n else set()
        self.bodies: dict = {}
        self.actual = np.full((n, 3), np.nan)
        self.estimated = np.full((n, 3), np.nan)
        self.tick_t: list[float] = []
        self.tick_err: list[float] = []
        self.ticks = 0

    @property
    def truth_name(self) -> str:
        return "true tip" if self.truth is not None else "tracker"

    def tip_now(self) -> np.ndarray:
        """(3,) m: the tip to score against now."""
        if self.truth is not None:
            return np.asarray(self.truth.true_tip_pose()[0], dtype=float)
        return np.asarray(self.policy.measured_tip(), dtype=float)

    def sample(self, k: int) -> None:
        """Take plan sample ``k``'s tips now (and its body, at the body samples)."""
        self.actual[k] = self.tip_now()
        est = self.policy.estimated_tip()
        if est is not None:
            self.estimated[k] = est
        if k in self.body_k:
            self.body(k)

    def body(self, k: int) -> None:
        """Record sample ``k``'s executed body: the truth, else the measured state."""
        if self.body_truth is not None:
            try:
                nodes, radii = self.body_truth.true_body()
                self.bodies[k] = ("nodes", np.asarray(nodes, float), np.asarray(radii, float))
                return
            except NotImplementedError:
                self.body_truth = None  # e.g. the stiffness plant: fall back to the state
        self.bodies[k] = ("state", measured_state(self.s.rig))

    def tick(self, t: float) -> None:
        """The true tip's error at run time ``t`` s, within the run's sample times."""
        t_run = self.policy.t_run
        if self.truth is not None and t_run[0] <= t <= t_run[-1] + 1e-9:
            self.tick_t.append(t)
            self.tick_err.append(float(np.linalg.norm(
                np.asarray(self.truth.true_tip_pose()[0], float)
                - interp_rows(t_run, self.s.planned, t))))


def run_ticks(s: RunSetup, policy: Policy, rec: Recorder,
              progress: Callable[[float], None] | None = None) -> bool:
    """Run the trajectory (on the policy's sample times) and ``settle_time`` s more; False
    when a rig fault stopped it."""
    rig, t_run, n = s.rig, policy.t_run, len(s.t_plan)
    start = rig.now()
    k_next = 0
    t_end = t_run[-1] + s.opts.settle_time
    next_progress = 0.0
    while True:
        t = rig.now() - start
        rec.tick(t)
        while k_next < n and t_run[k_next] <= t + 1e-9:
            rec.sample(k_next)
            k_next += 1
        if t >= t_end - 1e-9:
            return True
        ok = control_tick(rig, policy, t, s.dtc)
        rec.ticks += 1
        if not ok:
            return False
        if progress is not None and t >= next_progress:
            progress(min(1.0, t / max(t_end, 1e-9)))
            next_progress = t + 0.1 * max(t_end, 1.0) / 10


#: Plan samples at which the executed body is recorded (evenly spaced, first and last).
BODY_SAMPLES = 60


def measured_state(rig) -> dict:
    """The rig's measured actuator state from its newest frame (SI): ``tensions`` {tendon: N}
    from the tension sensors, ``translations`` {tube: m} and ``base`` (insertion m, roll rad)
    from the encoders."""
    f = rig.read()
    axes = {a.name: a for a in rig.cfg.axes}
    tensions = {axes[n].target: float(v) for n, v in zip(f.sensor_axes, f.tensions,
                                                           strict=True) if n in axes}
    trans, ins, roll = {}, 0.0, 0.0
    for name, x in zip(f.axes, f.positions, strict=True):
        a = axes.get(name)
        if a is None:
            continue
        if a.kind == "translation":
            trans[a.target] = float(x)
        elif a.kind == "base_insertion":
            ins = float(x)
        elif a.kind == "base_roll":
            roll = float(x)
    return {"tensions": tensions, "translations": trans, "base": (ins, roll)}


def score(s: RunSetup, rec: Recorder, policy: Policy, tip_anatomy, xf, *, completed: bool,
          wall: float) -> ExecutionResult:
    """Errors against the plan and the result, tips in the anatomy frame when ``xf`` = (R
    (3, 3), p (3,)) maps the base frame there (``tip_anatomy`` (n, 3) m: the plan's tips in
    it), else in the base frame."""
    err = np.linalg.norm(rec.actual - s.planned, axis=1)
    ok = np.isfinite(err)
    if xf is not None:
        R, p = xf
        planned_out = np.asarray(tip_anatomy, dtype=float)
        actual_out = rec.actual @ R.T + p
        est_out = rec.estimated @ R.T + p
    else:
        planned_out, actual_out, est_out = s.planned, rec.actual, rec.estimated
    log = getattr(s.rig, "recorder", None)
    path = getattr(log, "path", None) if log is not None else None
    return ExecutionResult(
        t=np.asarray(policy.t_run, dtype=float), t_plan=s.t_plan, tip_planned=planned_out,
        tip_actual=actual_out, tip_estimated=est_out,
        tick_t=np.asarray(rec.tick_t) if rec.tick_t else None,
        tick_errors=np.asarray(rec.tick_err) if rec.tick_err else None,
        errors=err, final_error=float(err[-1]) if ok[-1] else math.nan,
        mean_error=float(np.mean(err[ok])) if ok.any() else math.nan,
        max_error=float(np.max(err[ok])) if ok.any() else math.nan,
        closed_loop=bool(policy.closed_loop), completed=completed, faults=s.faults,
        telemetry_path=None if path is None else str(path), notes=s.notes,
        rate=rec.ticks / wall if wall > 0 else math.nan, ticks=rec.ticks,
        truth=rec.truth_name, bodies=_bodies(rec, policy))


def _bodies(rec: Recorder, policy: Policy) -> dict | None:
    """The recorded executed bodies with their run times (see ExecutionResult.bodies)."""
    if not rec.bodies:
        return None
    t_run = np.asarray(policy.t_run, dtype=float)
    ks = sorted(rec.bodies)
    return {"t": t_run[ks], "samples": ks, "records": [rec.bodies[k] for k in ks]}


# ---------------------------------------------------------------------------------- driver
def _plan_scenario(plan, scenario):
    """The scenario to run in: the one given, else the plan's (loaded), else None."""
    if scenario is None and getattr(plan, "scenario", None):
        try:
            from tacter_ctrl.anatomy import load_scenario
            scenario = load_scenario(plan.scenario)
        except Exception:          # noqa: BLE001 - a report falls back to the base frame
            scenario = None
    return scenario


def _anatomy_transform(scenario):
    """(R (3,3), p (3,)) base frame at insertion 0 -> anatomy frame, or None."""
    if scenario is None:
        return None
    pose = scenario.entry.base_pose(0.0, 0.0)
    return pose[:3, :3], pose[:3, 3]


def make_setup(trajectory, rig, tracker, opts: ExecutionOptions) -> RunSetup:
    """The shared set-up of a run of ``trajectory`` on ``rig`` (axis targets, lead)."""
    cfg = rig.cfg
    targets, notes = plan_axis_targets(trajectory, cfg, opts.slack_margin)
    lead = opts.lead
    if lead is None:
        lead = 1.0 / cfg.drive_train.position_gain + cfg.drive_train.time_constant
    return RunSetup(rig=rig, tracker=tracker, opts=opts, targets=targets,
                    t_plan=np.asarray(trajectory.t, dtype=float),
                    planned=np.asarray(trajectory.tip_base, dtype=float),
                    dtc=1.0 / opts.control_rate, lead=lead, notes=notes)


def make_policy(s: RunSetup, model, closed_loop: bool, scenario=None, controller=None,
                estimator=None) -> Policy:
    """:class:`ClosedLoopPolicy` or :class:`OpenLoopPolicy`."""
    if closed_loop:
        return ClosedLoopPolicy(s, model, scenario, controller, estimator)
    return OpenLoopPolicy(s)


def _stop_quietly(rig) -> None:
    try:
        rig.stop()
    except Exception:      # noqa: BLE001 - already faulted; the rig holds
        pass


@dataclass
class PreparedRun:
    """A run built and not started (:func:`prepare_run`): set-up, policy, recorder, the plan's
    trajectory and scenario."""

    s: RunSetup
    policy: Any
    rec: Recorder
    trajectory: Any
    scenario: Any


def prepare_run(plan, rig, model, tracker=None, closed_loop: bool | None = None,
                scenario=None, options: ExecutionOptions | None = None, controller=None,
                estimator=None) -> PreparedRun:
    """Build everything a run needs before the rig moves: axis targets, the scenario, the
    policy (closed loop: estimator, controller, anatomy fixture, the outer loop's roll
    scheduler) and the recorder. Uses only ``rig.cfg``: call it *before* a serial rig
    connects, so seconds of Python set-up (20 s for a 400-sample phantom plan's roll
    scheduler on a loaded machine) do not run while the device's 200 ms heartbeat watchdog is
    armed. A tracker that gives the rig its true tip must do so by now (the recorder decides
    what it scores against here). Parameters and errors as :func:`run_plan`."""
    opts = options or ExecutionOptions()
    tr = getattr(plan, "trajectory", None)
    if tr is None or len(tr.t) == 0:
        raise ExecutionError("the plan has no trajectory (planning failed?); nothing to run")
    if closed_loop is None:
        closed_loop = tracker is not None
    if closed_loop and tracker is None:
        raise ExecutionError("closed-loop execution needs a tracker (EM tip sensor); pass "
                             "one or run open loop")
    s = make_setup(tr, rig, tracker, opts)
    scenario = _plan_scenario(plan, scenario)
    if scenario is None and getattr(plan, "scenario", None):
        s.notes.append(f"the plan's scenario {plan.scenario!r} could not be loaded: tips are "
                       "reported in the base frame and the controller has no anatomy fixture")
    policy = make_policy(s, model, closed_loop, scenario, controller, estimator)
    return PreparedRun(s, policy, Recorder(s, policy), tr, scenario)


def run_prepared(prep: PreparedRun, progress: Callable[[float], None] | None = None
                 ) -> ExecutionResult:
    """Run a :func:`prepare_run` result on its rig, now connected (and its tracker)."""
    from hardware.errors import RigFault, SafetyViolation

    s, policy, rec, rig = prep.s, prep.policy, prep.rec, prep.s.rig
    completed = True
    wall0 = time.perf_counter()
    try:
        approach(s)
        policy.prepare()
        s.take_events()
        completed = run_ticks(s, policy, rec, progress)
        rec.sample(len(s.t_plan) - 1)      # final error after the settle time
        s.notes.extend(policy.finish())
    except (RigFault, SafetyViolation) as exc:
        completed = False
        s.notes.append(f"stopped: {hold_for(rig, exc)}")
    except BaseException:
        completed = False                   # Ctrl-C, a bug: the rig holds, then re-raise
        raise
    finally:
        try:
            s.take_events()
        finally:
            if not completed:
                _stop_quietly(rig)
    if progress is not None:
        progress(1.0)
    return score(s, rec, policy, prep.trajectory.tip, _anatomy_transform(prep.scenario),
                 completed=completed, wall=time.perf_counter() - wall0)


def run_plan(plan, rig, model, tracker=None, closed_loop: bool | None = None, scenario=None,
             progress: Callable[[float], None] | None = None,
             options: ExecutionOptions | None = None, controller=None,
             estimator=None) -> ExecutionResult:
    """Run ``plan.trajectory`` on a connected rig: approach, start phase, ticks, scoring
    (:func:`prepare_run` then :func:`run_prepared`). Parameters, result and errors as
    :func:`tacter_ctrl.control.executor.execute_plan` (SI inside; the result's
    :meth:`~ExecutionResult.summary` is in mm)."""
    return run_prepared(prepare_run(plan, rig, model, tracker=tracker, closed_loop=closed_loop,
                                    scenario=scenario, options=options,
                                    controller=controller, estimator=estimator), progress)

"""Run a plan's trajectory on a rig, open loop or closed on the tracked tip.

::

    from tacter_ctrl.control.executor import execute_plan
    with SimulatedRig.from_robot_file() as rig, SimulatedTracker(rig) as tracker:
        res = execute_plan(plan, rig, model, tracker=tracker)       # closed loop (tracker)
        print(res.summary())                                        # mm

Open loop: every control tick (default 200 Hz of rig time) the rig gets the plan's axis
positions at ``t + lead`` (tendon strokes plus the drive-train stretch ``c T``, the inner
translation, the base stage), the lead making up for the rig's position-loop lag. Closed
loop: :class:`~tacter_ctrl.control.controller.TipController` corrects those positions from the
estimator's tip (EKF on encoders, tension sensors and the EM tracker).

The rig first moves to the plan's first sample and waits until it settles (not scored).
Closed loop, a *start hold* follows (not scored, its length is in the notes): the loop holds
the first sample for ``acquire_time`` while the estimator converges, the outer loop
(:class:`~tacter_ctrl.control.reconfigure.RollScheduler`) plans the base roll for the whole
trajectory from the bias, the roll stage turns to the start roll and the tip settles
(``hold_settle``, at most ``max_hold``). Where the roll stage is too slow for the plan's
pace the outer loop re-times the trajectory (slower there, same path; noted, with the
slow-down). The trajectory is then run and the tip error is
taken at every sample's run time (time-aligned: planned tip at t vs the tip at t), against
the true tip when the rig can tell it (simulated rig), else against the tracker. A fault
on the rig stops the run (the rig holds) and is reported.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tacter_ctrl.errors import TacterError

__all__ = ["ExecutionError", "ExecutionOptions", "ExecutionResult", "execute_plan",
           "plan_axis_targets"]


class ExecutionError(TacterError):
    """A plan that cannot be run on this rig (missing axis, empty trajectory)."""


@dataclass(frozen=True)
class ExecutionOptions:
    """How a trajectory is run (SI).

    control_rate : Hz of rig time between commands; lead : s the position setpoints run ahead
    of the plan (None: the drive train's ``1 / position_gain + time_constant``);
    settle_time : s held at the end before the final error is taken; approach_timeout : s
    to reach the first sample; approach_tolerance : m (rad) per axis to call it reached;
    slack_margin : m extra pay-out of tendons the plan leaves at zero tension;
    acquire_time : s the closed loop holds the first sample before the run (estimator
    convergence and the first correction; not scored);
    reconfigure : closed loop re-plans the base roll (outer loop,
    :class:`~tacter_ctrl.control.reconfigure.RollScheduler`) when the rig has a roll axis;
    hold_tolerance, hold_settle : after ``acquire_time`` and the time the roll stage needs to
    reach the outer loop's start roll, the start hold ends once the estimated tip is within
    ``hold_tolerance`` m of the first sample, or ``hold_settle`` s later, or at ``max_hold`` s
    (plus the time the roll stage needs to turn to the start roll);
    roll_lead : s the scheduled roll is commanded ahead (the roll stage's ramp and lag);
    replan_running : re-plan the roll during the run as well (off: the schedule planned
    during the start hold from the converged bias is followed; re-planning on the bias of a
    fast-bending robot, which changes with the configuration, did worse at IF);
    retime : closed loop with the outer loop, slow the trajectory where the roll stage
    cannot turn the bending plane fast enough (:meth:`RollScheduler.retime`; the path is
    the plan's, the run takes longer and the errors are taken at the re-timed sample times).
    """

    control_rate: float = 200.0
    lead: float | None = None
    settle_time: float = 0.5
    approach_timeout: float = 60.0
    approach_tolerance: float = 5e-6
    slack_margin: float = 0.0
    acquire_time: float = 1.0
    reconfigure: bool = True
    hold_tolerance: float = 0.15e-3
    hold_settle: float = 1.0
    max_hold: float = 10.0
    roll_lead: float = 0.0
    replan_running: bool = False
    retime: bool = True
    hold_roll_window: float = math.radians(10.0)
    hold_replan: bool = False


@dataclass(frozen=True)
class ExecutionResult:
    """What a run of a plan did (SI; :meth:`summary` in mm).

    t : (n,) s, run time of each plan sample (the plan's times unless re-timed, see
    ``t_plan`` and :attr:`ExecutionOptions.retime`); tip_planned : (n, 3) m, anatomy frame
    (base frame if the plan has none); tip_actual : (n, 3) m, same frame (true tip on a
    simulated rig, tracker otherwise); tip_estimated : (n, 3) m, the estimator's tip (NaN
    open loop);
    errors : (n,) m; final_error, mean_error, max_error : m; closed_loop : bool;
    completed : bool, False when a fault stopped it; faults : list of FaultEvent (FAULT and
    worse) and warnings; telemetry_path : str or None; notes : list of str;
    rate : Hz of control ticks per second of wall time; ticks : int; truth : what
    tip_actual is; t_plan : (n,) s, the plan's sample times; tick_t, tick_errors : (m,) s,
    m, the error at every control tick from the first to the last sample (true tip vs the
    planned tips interpolated in time; simulated rig only, else None).
    """

    t: np.ndarray
    tip_planned: np.ndarray
    tip_actual: np.ndarray
    tip_estimated: np.ndarray
    errors: np.ndarray
    final_error: float
    mean_error: float
    max_error: float
    closed_loop: bool
    completed: bool
    faults: list = field(default_factory=list)
    telemetry_path: str | None = None
    notes: list = field(default_factory=list)
    rate: float = math.nan
    ticks: int = 0
    truth: str = "true tip"
    t_plan: np.ndarray | None = None
    tick_t: np.ndarray | None = None
    tick_errors: np.ndarray | None = None

    @property
    def max_tick_error(self) -> float:
        """m: the largest error at any control tick of the run (between samples too: the
        true tip against the reference interpolated between the planned tips); NaN when the
        rig cannot tell its true tip."""
        if self.tick_errors is None or not np.isfinite(self.tick_errors).any():
            return math.nan
        return float(np.nanmax(self.tick_errors))

    @property
    def slowdown(self) -> float:
        """Run duration over the plan's (1: run at the plan's pace)."""
        if self.t_plan is None or len(self.t) < 2 or self.t_plan[-1] <= self.t_plan[0]:
            return 1.0
        return float((self.t[-1] - self.t[0]) / (self.t_plan[-1] - self.t_plan[0]))

    def summary(self) -> dict:
        """JSON-ready report in mm."""
        return {"closed_loop": self.closed_loop, "completed": self.completed,
                "final_error_mm": round(self.final_error * 1e3, 4),
                "mean_error_mm": round(self.mean_error * 1e3, 4),
                "max_error_mm": round(self.max_error * 1e3, 4),
                "max_tick_error_mm": (None if math.isnan(self.max_tick_error)
                                      else round(self.max_tick_error * 1e3, 4)),
                "samples": int(len(self.t)), "truth": self.truth,
                "duration_s": round(float(self.t[-1] - self.t[0]), 3) if len(self.t) else 0.0,
                "slowdown": round(self.slowdown, 3),
                "faults": [f"{e.code.name}: {e.message}" for e in self.faults],
                "notes": list(self.notes), "telemetry": self.telemetry_path,
                "control_ticks": self.ticks, "ticks_per_wall_s": round(self.rate, 1)}


# ---------------------------------------------------------------------------------- targets
def plan_axis_targets(trajectory, cfg, slack_margin: float = 0.0):
    """Rig axis positions per plan sample, (n, n_axes) m / rad, and notes.

    Tendon axes: the plan's stroke plus the drive train's stretch ``compliance * T``; a
    tendon at zero tension is paid out by ``slack_margin`` more so it stays slack. The inner
    translation and the base stage come from ``q``. Positions beyond an axis' travel are
    clamped here (once, with a note) rather than by the rig at every command.

    Raises
    ------
    ExecutionError
        The plan moves an axis the rig does not have.
    """
    tr = trajectory
    n = len(tr.t)
    out = np.zeros((n, len(cfg.axes)))
    notes = []
    comp = cfg.drive_train.compliance
    q_names = tuple(tr.q_names)
    used = set()
    for i, ax in enumerate(cfg.axes):
        if ax.kind == "tendon":
            j = list(tr.tendon_names).index(ax.target)
            T = tr.tensions[:, j]
            x = tr.strokes[:, j] + comp * T
            x = np.where(T <= 1e-9, x - slack_margin, x)
        elif ax.kind == "translation":
            key = f"{ax.target}_translation"
            if key not in q_names:
                raise ExecutionError(f"the rig has axis {ax.name!r} but the plan has no "
                                     f"{key!r} column")
            x = tr.q[:, q_names.index(key)].copy()
            used.add(key)
        elif ax.kind in ("base_insertion", "base_roll"):
            x = tr.q[:, q_names.index(ax.kind)].copy()
            used.add(ax.kind)
        else:
            raise ExecutionError(f"axis {ax.name!r} of unknown kind {ax.kind!r}")
        lo, hi = ax.min, ax.max
        if np.any(x < lo - 1e-12) or np.any(x > hi + 1e-12):
            worst = float(np.max(np.maximum(lo - x, x - hi)))
            notes.append(f"{ax.name}: plan leaves the axis travel [{lo * 1e3:.3f}, "
                         f"{hi * 1e3:.3f}] by up to {worst * 1e3:.3f} (mm or mrad); clamped")
        out[:, i] = np.clip(x, lo, hi)
    for key in ("base_insertion", "base_roll", "inner_translation"):
        if key in q_names and key not in used:
            col = tr.q[:, q_names.index(key)]
            if np.ptp(col) > 1e-9 or abs(col[0]) > 1e-9:
                raise ExecutionError(f"the plan moves {key} but the rig has no {key!r} axis; "
                                     f"add it to the robot file's rig.axes")
    return out, notes


def _interp_rows(t_plan: np.ndarray, rows: np.ndarray, t: float) -> np.ndarray:
    if t <= t_plan[0]:
        return rows[0].copy()
    if t >= t_plan[-1]:
        return rows[-1].copy()
    k = int(np.searchsorted(t_plan, t, side="right")) - 1
    dt = t_plan[k + 1] - t_plan[k]
    w = 0.0 if dt <= 0 else (t - t_plan[k]) / dt
    return (1 - w) * rows[k] + w * rows[k + 1]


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


# -------------------------------------------------------------------------------- execution
def execute_plan(plan, rig, model, tracker=None, closed_loop: bool | None = None,
                 scenario=None, progress: Callable[[float], None] | None = None,
                 options: ExecutionOptions | None = None, controller=None,
                 estimator=None) -> ExecutionResult:
    """Run ``plan.trajectory`` on a connected rig.

    Parameters
    ----------
    plan : planners.plan_file.Plan (or anything with ``.trajectory``, ``.scenario``).
    rig : connected :class:`hardware.interfaces.Rig`.
    model : TactModel of the nominal robot.
    tracker : connected Tracker or None.
    closed_loop : True / False, or None: closed when a tracker is given.
    scenario : Scenario or None (default: loaded from ``plan.scenario`` when it exists);
        reports tips in its anatomy frame and gives the controller its clearance field
        (the virtual fixture), so ``tacter execute plan.json`` keeps the anatomy too.
    progress : callable(fraction 0..1) or None, called about ten times a second of rig time.
    options : ExecutionOptions. controller, estimator : ready objects to use instead of the
        defaults (closed loop).

    Raises
    ------
    ExecutionError : no trajectory, or it needs an axis the rig lacks; closed loop without a
        tracker.
    """
    import time

    opts = options or ExecutionOptions()
    tr = getattr(plan, "trajectory", None)
    if tr is None or len(tr.t) == 0:
        raise ExecutionError("the plan has no trajectory (planning failed?); nothing to run")
    if closed_loop is None:
        closed_loop = tracker is not None
    if closed_loop and tracker is None:
        raise ExecutionError("closed-loop execution needs a tracker (EM tip sensor); pass "
                             "one or run open loop")
    cfg = rig.cfg
    targets, notes = plan_axis_targets(tr, cfg, opts.slack_margin)
    t_plan = np.asarray(tr.t, dtype=float)
    dtc = 1.0 / opts.control_rate
    lead = opts.lead
    if lead is None:
        lead = 1.0 / cfg.drive_train.position_gain + cfg.drive_train.time_constant
    names = cfg.axis_names
    scenario = _plan_scenario(plan, scenario)
    xf = _anatomy_transform(scenario)
    if scenario is None and getattr(plan, "scenario", None):
        notes.append(f"the plan's scenario {plan.scenario!r} could not be loaded: tips are "
                     "reported in the base frame and the controller has no anatomy fixture")

    loop = None
    if closed_loop:
        from tacter_ctrl.control.loop import ClosedLoop

        loop = ClosedLoop(rig, model, tracker, scenario=scenario, controller=controller,
                          estimator=estimator, control_rate=opts.control_rate)

    faults: list = []

    def take_events():
        for ev in rig.events():
            if ev.severity >= 2 or ev.code.name not in ("TRAVEL_LIMIT", "SPEED_LIMIT"):
                faults.append(ev)

    def send(pos):
        rig.command(positions=dict(zip(names, map(float, pos), strict=True)))

    completed = True
    n = len(t_plan)
    actual = np.full((n, 3), np.nan)
    estimated = np.full((n, 3), np.nan)
    truth = "true tip" if hasattr(rig, "true_tip_pose") else "tracker"
    last_em = np.full(3, np.nan)
    ticks = 0
    wall0 = time.perf_counter()
    from hardware.errors import RigFault, SafetyViolation

    planned = np.asarray(tr.tip_base, dtype=float)      # (n, 3) m, base frame
    t_run = t_plan
    tick_t: list = []
    tick_err: list = []
    try:
        # -- approach the first sample (not scored)
        send(targets[0])
        t0 = rig.now()
        while True:
            rig.wait(dtc)
            f = rig.read()
            if np.all(np.abs(f.positions - targets[0]) <= np.maximum(
                    opts.approach_tolerance, 2.0 / cfg.axis_counts_per_unit)):
                break
            if rig.fault is not None or rig.now() - t0 > opts.approach_timeout:
                raise ExecutionError(f"the rig did not reach the plan's first sample within "
                                     f"{opts.approach_timeout:.0f} s")
        rig.wait(0.2)
        sched = None
        hold = 0.0
        if loop is not None:
            # start hold: closed loop at the first sample (not scored) -- the estimator
            # converges, the outer loop picks the start roll, the rig rolls there and settles
            loop.start(targets[0])
            tip_ref = planned
            if opts.reconfigure and "base_roll" in loop.kin.base_axes:
                from tacter_ctrl.control.reconfigure import RollScheduler

                sched = RollScheduler(loop.kin, cfg, t_plan, targets, tip_ref,
                                      max_delta=getattr(loop.controller, "max_delta", None))
            t_acq = rig.now()
            ir = loop.kin.base_axes.get("base_roll")
            roll0 = float(rig.read().positions[ir]) if ir is not None else 0.0
            committed = None
            roll_since = None
            err = float("nan")
            b_f = None
            while True:
                th = rig.now() - t_acq
                ff0 = targets[0].copy()
                if sched is not None and th >= opts.acquire_time:
                    if committed is None or (opts.hold_replan and sched.due(th)):
                        b_f = _smooth_bias(b_f, loop.estimator.bias, sched)
                        # the first plan picks the start roll freely (nearest the stage's
                        # roll on a tie); re-plans (``hold_replan``) keep it within
                        # ``hold_roll_window`` of it: the bias changes as the robot rolls,
                        # and flipping between equally good schedules would keep the stage
                        # turning (the bias is low-passed so it does not jitter either)
                        replan = sched.retime if opts.retime else sched.plan
                        if committed is None:
                            replan(-dtc, b_f, None, stamp=th,
                                   z_now=sched.axial_of(targets[0]),
                                   anchor=roll0)
                            committed = float(sched.roll[0])
                        else:
                            replan(-opts.hold_roll_window / max(sched.omega, 1e-9), b_f,
                                   committed, stamp=th, z_now=sched.axial_of(targets[0]))
                    ff0[ir] = sched.roll[0]
                send(loop.step(ff0, tip_ref[0]))
                rig.wait(dtc)
                if th >= opts.acquire_time:
                    err = np.linalg.norm(loop.estimated_tip() - tip_ref[0])
                    # the roll stage at the outer loop's start roll, then hold_settle more
                    at_roll = sched is None or abs(
                        rig.read().positions[ir] - loop.command[ir]) < 0.025
                    roll_since = (th if roll_since is None else roll_since) if at_roll else None
                    if roll_since is not None and (th >= roll_since + opts.hold_settle or (
                            err <= opts.hold_tolerance and th >= roll_since + 0.2)):
                        break
                # the limit grows by the time the stage needs to turn to the start roll
                t_roll = 0.0 if sched is None else abs(sched.roll[0] - roll0) / max(
                    float(cfg.axis_max_speed[ir]), 1e-9)
                if th >= opts.max_hold + t_roll:
                    notes.append(f"start hold ended at its {opts.max_hold + t_roll:.1f} s "
                                 f"limit with "
                                 f"the estimated tip {err * 1e3:.2f} mm from the first sample")
                    break
            hold = rig.now() - t_acq
            if sched is not None:
                sched.reset_clock()        # re-plans count from the run's plan time now
                t_run = sched.t.copy()
                if sched.slowdown > 1.0 + 1e-6:
                    notes.append(
                        f"re-timed for the roll stage: {t_plan[-1] - t_plan[0]:.2f} s -> "
                        f"{t_run[-1] - t_run[0]:.2f} s ({sched.slowdown:.2f}x; predicted max "
                        f"error {sched.plan_pace_error * 1e3:.2f} -> "
                        f"{np.max(sched.errors(b_f)) * 1e3:.2f} mm)")
            notes.append(f"start hold (closed loop at the first sample, not scored): "
                         f"{hold:.2f} s")
        if tracker is not None and loop is None:
            tracker.read()
        take_events()
        # -- run (on the re-timed sample times when the outer loop slowed the trajectory)
        start = rig.now()
        k_next = 0
        t_end = t_run[-1] + opts.settle_time
        next_progress = 0.0
        dense = hasattr(rig, "true_tip_pose")
        while True:
            t = rig.now() - start
            if dense and t_run[0] <= t <= t_run[-1] + 1e-9:
                tick_t.append(t)
                tick_err.append(float(np.linalg.norm(
                    np.asarray(rig.true_tip_pose()[0], float)
                    - _interp_rows(t_run, planned, t))))
            while k_next < n and t_run[k_next] <= t + 1e-9:
                actual[k_next] = _tip_now(rig, tracker, last_em)
                if loop is not None:
                    estimated[k_next] = loop.estimated_tip()
                k_next += 1
            if t >= t_end - 1e-9:
                break
            ff = _interp_rows(t_run, targets, t + lead)
            if loop is not None:
                if sched is not None:
                    if opts.replan_running and sched.due(t):
                        # running: the bias follows the configuration; no smoothing
                        b_f = _smooth_bias(b_f, loop.estimator.bias, sched, tau=0.0)
                        sched.plan(t, b_f, float(loop.command[ir]),
                                   z_now=sched.axial_of(_interp_rows(t_run, targets, t)))
                    ff[ir] = sched.roll_at(t + max(lead, opts.roll_lead))
                cmd = loop.step(ff, _interp_rows(t_run, tip_ref, t + lead))
            else:
                cmd = ff
                if tracker is not None:
                    for fr in tracker.read():
                        if fr.valid:
                            last_em = np.asarray(fr.position, dtype=float)
            send(cmd)
            ticks += 1
            rig.wait(dtc)
            if rig.fault is not None:
                completed = False
                break
            if progress is not None and t >= next_progress:
                progress(min(1.0, t / max(t_end, 1e-9)))
                next_progress = t + 0.1 * max(t_end, 1.0) / 10
        # final error after the settle time: the last sample's tip now
        actual[-1] = _tip_now(rig, tracker, last_em)
        if loop is not None:
            estimated[-1] = loop.estimated_tip()
            notes.extend(loop.notes())
            if sched is not None:
                notes.append(f"roll re-planned {sched.replans} times (outer loop "
                             f"{1.0 / sched.o.replan_period:.0f} Hz); roll "
                             f"{np.degrees(sched.roll.min()):.1f}..."
                             f"{np.degrees(sched.roll.max()):.1f} deg; registered bias "
                             f"gradient {np.round(sched.gradient * 1e3, 1).tolist()} um/mm")
    except (RigFault, SafetyViolation) as exc:
        completed = False
        notes.append(f"stopped: {exc}")
    finally:
        take_events()
        if not completed:
            try:
                rig.stop()
            except Exception:      # noqa: BLE001 - already faulted; the rig holds
                pass
    if progress is not None:
        progress(1.0)
    err = np.linalg.norm(actual - planned, axis=1)
    ok = np.isfinite(err)
    wall = time.perf_counter() - wall0
    if xf is not None:
        R, p = xf
        planned_out = np.asarray(tr.tip, dtype=float)
        actual_out = actual @ R.T + p
        est_out = estimated @ R.T + p
    else:
        planned_out, actual_out, est_out = planned, actual, estimated
    log = getattr(rig, "recorder", None)
    path = getattr(log, "path", None) if log is not None else None
    return ExecutionResult(
        t=np.asarray(t_run, dtype=float), t_plan=t_plan, tip_planned=planned_out,
        tip_actual=actual_out, tip_estimated=est_out,
        tick_t=np.asarray(tick_t) if tick_t else None,
        tick_errors=np.asarray(tick_err) if tick_err else None,
        errors=err, final_error=float(err[-1]) if ok[-1] else math.nan,
        mean_error=float(np.mean(err[ok])) if ok.any() else math.nan,
        max_error=float(np.max(err[ok])) if ok.any() else math.nan,
        closed_loop=bool(closed_loop), completed=completed, faults=faults,
        telemetry_path=None if path is None else str(path), notes=notes,
        rate=ticks / wall if wall > 0 else math.nan, ticks=ticks, truth=truth)


def _smooth_bias(b_f, b, sched, tau: float = 0.5):
    """First-order low-pass (``tau`` s) of the estimator's bias for the outer loop: the roll
    plan follows the model error, not the EM noise in it."""
    b = np.asarray(b, dtype=float)
    if b_f is None or tau <= 0:
        return b.copy()
    return b_f + min(1.0, sched.o.replan_period / tau) * (b - b_f)


def _tip_now(rig, tracker, last_em) -> np.ndarray:
    """The tip to score against: the simulated rig's truth, else the newest EM sample."""
    if hasattr(rig, "true_tip_pose"):
        return np.asarray(rig.true_tip_pose()[0], dtype=float)
    return np.asarray(last_em, dtype=float)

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

The phases, the two policies (open and closed loop) and the recorder are in
:mod:`tacter_ctrl.control.engine`; this module keeps the public types and
:func:`execute_plan`, the entry point every caller uses.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tacter_ctrl.errors import TacterError
from tacter_ctrl.plans.coordinates import axis_coordinate_name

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
    planned tips interpolated in time; simulated rig only, else None); bodies : dict or
    None, the executed body at up to 60 samples: ``t`` (m,) s, ``samples`` (m,) plan sample
    indices, ``records``: ``("nodes", (k, 3) m base frame, (k,) m radii)`` from the true robot
    (simulation) or ``("state", {tensions, translations, base})`` measured, for the model
    (:mod:`tacter_ctrl.control.executed_clearance` turns either into clearances).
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
    bodies: dict | None = None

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
            key = axis_coordinate_name(ax.kind, ax.target)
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
    for key in q_names:
        if not key.endswith("_tension") and key not in used:
            col = tr.q[:, q_names.index(key)]
            if np.ptp(col) > 1e-9 or abs(col[0]) > 1e-9:
                raise ExecutionError(f"the plan moves {key} but the rig has no {key!r} axis; "
                                     f"add it to the robot file's rig.axes")
    return out, notes


# -------------------------------------------------------------------------------- execution
def execute_plan(plan, rig, model, tracker=None, closed_loop: bool | None = None,
                 scenario=None, progress: Callable[[float], None] | None = None,
                 options: ExecutionOptions | None = None, controller=None,
                 estimator=None) -> ExecutionResult:
    """Run ``plan.trajectory`` on a connected rig.

    Parameters
    ----------
    plan : tacter_ctrl.plans.Plan (or anything with ``.trajectory``, ``.scenario``).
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
    from tacter_ctrl.control.engine import run_plan

    return run_plan(plan, rig, model, tracker=tracker, closed_loop=closed_loop,
                    scenario=scenario, progress=progress, options=options,
                    controller=controller, estimator=estimator)

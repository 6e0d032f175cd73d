"""The workflow API: scenario -> plan -> execution -> report, from Python (the front door).

::

    import tacter_ctrl as tc
    sc = tc.load_scenario("typical")                        # a shipped phantom, or a path
    plan = tc.plan_to(sc, "sphenoid_ostium")                # or a (3,) point in m
    ex = tc.execute(plan, rig="sim", closed_loop=True)      # ExecutionResult (SI)
    report = tc.report(plan, ex)                            # RunReport
    fig = report.plot()                                     # planned vs executed tip

``tc.run(scenario, target, folder=...)`` does all of it and writes the report folder. Rigs and
trackers are named as on the command line (``"sim"``, ``"serial:PORT"``; ``"sim"``,
``"none"``, ``"ndi[:PORT]"``, ``"igtl:HOST:PORT"``; :mod:`hardware.factory`) or passed as
connected objects.

SI inside, everywhere in this module: m, rad, s, N (targets in m in the scenario's anatomy
frame, tolerances in m). Only :meth:`RunReport.to_json`, the report folder and plots use mm.
This is the top layer below the CLI: it may import every package; nothing below imports it.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from hardware.factory import (
    RIG_FORMS,
    TRACKER_FORMS,
    check_specs,
    make_rig,
    make_tracker,
    parse_rig_spec,
    parse_tracker_spec,
)
from tacter_ctrl.errors import InputError
from tacter_ctrl.workflow.report import RunReport

__all__ = ["RIG_FORMS", "TRACKER_FORMS", "RunReport", "check_specs", "execute", "load_robot",
           "load_scenario", "make_rig", "make_tracker", "parse_rig_spec", "parse_tracker_spec",
           "plan_to", "report", "run", "scenario_path"]

# plan -> (PlanResult, PlanningProblem) of the plan_to call that made it (reports reuse them)
_MADE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


# ------------------------------------------------------------------------------ loading
def scenario_path(scenario: str | Path | None = None) -> Path:
    """The scenario file for a shipped scenario's name, a file or a folder with
    ``scenario.yaml`` (default: the shipped default phantom).

    Raises
    ------
    InputError
        Neither an existing file/folder nor a shipped scenario (the message lists them).
    """
    from tacter_ctrl.anatomy import DEFAULT_SCENARIO, list_shipped_scenarios, shipped_scenario

    if scenario is None:
        return shipped_scenario(DEFAULT_SCENARIO)
    p = Path(scenario)
    if p.is_dir():
        if not (p / "scenario.yaml").is_file():
            raise InputError(f"scenario {str(scenario)!r}: the folder has no scenario.yaml; "
                             "give the scenario file itself or its folder")
        p = p / "scenario.yaml"
    if p.is_file():
        return p
    if str(scenario) in list_shipped_scenarios():
        return shipped_scenario(str(scenario))
    raise InputError(f"scenario {str(scenario)!r}: no such file, and not a shipped scenario "
                     f"({', '.join(list_shipped_scenarios())})")


def load_scenario(scenario: str | Path | None = None):
    """Load a scenario (anatomy, entry, targets; SI, anatomy frame) by shipped name, file or
    folder (see :func:`scenario_path`).

    Returns
    -------
    tacter_ctrl.anatomy.Scenario
    """
    from tacter_ctrl.anatomy import load_scenario as _load

    return _load(scenario_path(scenario))


def _check_rig_block(robot) -> None:
    from hardware.rig_config import rig_config

    rig_config(robot)


def load_robot(path: str | Path | None = None):
    """Load and validate a robot file (default: the shipped TACTER), its ``rig:`` block
    included (as every CLI command does); SI inside.

    Returns
    -------
    tacter_ctrl.robot.Robot

    Raises
    ------
    RobotFileError, RigConfigError : a bad file or field (the message names it).
    """
    from tacter_ctrl.robot_file import load_robot as _load
    from tacter_ctrl.robot_file import rig_checks

    with rig_checks(_check_rig_block):
        return _load(path)


# ------------------------------------------------------------------------------ planning
def _scenario_file(scenario) -> Path:
    src = getattr(scenario, "source", None)
    if src is not None:
        return Path(src)
    if hasattr(scenario, "structures"):
        raise InputError("this Scenario has no source file; plan_to needs one (load it with "
                         "load_scenario(path))")
    return scenario_path(scenario)


def plan_to(scenario, target, *, planner: str | None = None, seed: int = 1,
            time_limit: float | None = None, tolerance: float = 0.5e-3,
            progress: Callable[[str], None] | None = None):
    """Plan a collision-free actuation sequence from the retracted robot to a target.

    Parameters
    ----------
    scenario : Scenario (from :func:`load_scenario`), scenario file/folder, or shipped name.
    target : str, the scenario's target name, or (3,) float, m, anatomy frame.
    planner : OMPL planner name (default :data:`planners.planner.DEFAULT_PLANNER`).
    seed : OMPL seed.
    time_limit : s (default :data:`planners.planner.DEFAULT_TIME_LIMIT`).
    tolerance : m, tip tolerance of the goal.
    progress : callable(str) or None, told what is happening (distance fields, IK, OMPL).

    Returns
    -------
    tacter_ctrl.plans.Plan
        ``plan.success`` False (with ``plan.reason``) when no plan was found; SI inside.

    Raises
    ------
    InputError : a bad target (a point not of shape (3,), a tolerance <= 0).
    TacterError : a bad scenario or robot file, an unknown planner.
    """
    result, _ = _plan(scenario, target, planner=planner, seed=seed, time_limit=time_limit,
                      tolerance=tolerance, progress=progress)
    return result.plan


def _plan(scenario, target, *, planner, seed, time_limit, tolerance, progress):
    """(PlanResult, PlanningProblem); the plan is remembered for :func:`report`."""
    from planners.pipeline import plan as make_plan
    from planners.planner import DEFAULT_PLANNER, DEFAULT_TIME_LIMIT
    from planners.problem import build_problem

    if not tolerance > 0:
        raise InputError(f"tolerance must be > 0 m, got {tolerance}")
    if not isinstance(target, str):
        t = np.asarray(target, dtype=float)
        if t.shape != (3,):
            raise InputError(f"target must be a name or a point of shape (3,) in m, got shape "
                             f"{t.shape}")
        target = tuple(float(x) for x in t)
    problem = build_problem(_scenario_file(scenario), target, goal_tolerance=tolerance,
                            progress=progress)
    result = make_plan(problem, planner or DEFAULT_PLANNER, seed,
                       DEFAULT_TIME_LIMIT if time_limit is None else time_limit,
                       progress=progress)
    _MADE[result.plan] = (result, problem)
    return result, problem


# ------------------------------------------------------------------------------ execution
def _robot_for(plan, robot):
    if robot is not None:
        return load_robot(robot) if isinstance(robot, str | Path) else robot
    made = _MADE.get(plan)
    if made is not None:
        return made[1].model.robot
    rf = getattr(plan, "robot_file", None)
    return load_robot(rf if rf and Path(rf).is_file() else None)


def _model_for(plan, robot):
    made = _MADE.get(plan)
    if made is not None and made[1].model.robot is robot:
        return made[1].model
    from tacter_ctrl.model import TactModel

    return TactModel(robot)


def _scenario_for(plan, scenario):
    if scenario is not None:
        return scenario
    made = _MADE.get(plan)
    return None if made is None else made[1].scenario


def execute(plan, *, rig: Any = "sim", tracker: Any = None, closed_loop: bool | None = None,
            robot=None, scenario=None, seed: int = 0, log: str | Path | None = None,
            progress: Callable[[float], None] | None = None, options=None,
            rig_options: dict | None = None):
    """Run a plan on a rig, open loop or closed on the tracked tip.

    Parameters
    ----------
    plan : Plan (from :func:`plan_to` or :func:`tacter_ctrl.plans.load_plan`), successful.
    rig : spec string (``"sim"``, ``"serial:PORT"``; built, started at the plan's first
        sample when simulated, connected and closed here) or a connected Rig.
    tracker : spec string (``"sim"``, ``"none"``, ``"ndi[:PORT]"``, ``"igtl:HOST:PORT"``), a
        connected Tracker, or None: with a rig spec, the rig's default tracker when
        ``closed_loop`` is not False (``sim`` for the simulated rig, ``ndi`` for a serial
        rig), else none.
    closed_loop : True / False, or None: closed when there is a tracker.
    robot : Robot or robot file (default: the plan's robot file, else the shipped TACTER).
    scenario : Scenario or None (default: the plan's); gives the anatomy frame and the
        controller's virtual fixture.
    seed : simulated rig's seed (the simulated tracker gets ``seed + 1``).
    log : telemetry log (.mcap) of a rig built here, or None.
    progress : callable(fraction 0..1) or None.
    options : :class:`~tacter_ctrl.control.executor.ExecutionOptions` or None.
    rig_options : extra keyword arguments of a rig built here (simulated: ``dt`` s,
        ``sensor_errors``, ...; serial: ``baudrate``, timeouts in s), see
        :func:`hardware.factory.make_rig`.

    Returns
    -------
    tacter_ctrl.control.executor.ExecutionResult
        SI: tips (n, 3) m in the anatomy frame (base frame without a scenario), errors m.

    Raises
    ------
    InputError : a failed plan; closed loop without a tracker.
    SpecError : a bad rig or tracker spec. ExecutionError : the plan needs an axis the rig lacks.
    """
    from tacter_ctrl.control.executor import execute_plan

    if not getattr(plan, "success", True) or getattr(plan, "trajectory", None) is None:
        raise InputError(f"the plan did not succeed ({getattr(plan, 'reason', None)}); "
                         "nothing to execute")
    if isinstance(rig, str):                 # bad specs fail before anything is loaded
        if tracker is None:
            from hardware.factory import default_tracker_spec

            tracker = "none" if closed_loop is False else default_tracker_spec(rig)
        if not isinstance(tracker, str):
            raise InputError("with a rig spec string give the tracker as a spec string too "
                             "(or pass a connected rig with a connected tracker)")
        _, ts = check_specs(rig, tracker)
        if closed_loop and ts.kind == "none":
            raise InputError("closed_loop=True needs a tracker; pass tracker='sim' (simulated "
                             "rig), 'ndi[:PORT]' or 'igtl:HOST:PORT'")
    robot = _robot_for(plan, robot)
    model = _model_for(plan, robot)
    scenario = _scenario_for(plan, scenario)
    kw = dict(closed_loop=closed_loop, scenario=scenario, progress=progress, options=options)
    if not isinstance(rig, str):
        trk = tracker
        if isinstance(tracker, str):
            trk = make_tracker(tracker, rig, seed=seed + 1)
            if trk is not None:
                with trk:
                    return execute_plan(plan, rig, model, tracker=trk, **kw)
        return execute_plan(plan, rig, model, tracker=trk, **kw)
    return _execute_on_spec(plan, rig, tracker, robot, model, seed, log, kw, rig_options)


def _execute_on_spec(plan, rig_spec, tracker_spec, robot, model, seed, log, kw, rig_options):
    from hardware.rig_config import rig_config
    from tacter_ctrl.control.executor import execute_plan, plan_axis_targets

    rs, ts = check_specs(rig_spec, tracker_spec)
    cfg = rig_config(robot)
    start, _ = plan_axis_targets(plan.trajectory, cfg)
    r = make_rig(rs, robot, cfg, seed=seed, log=log,
                 initial_positions=dict(zip(cfg.axis_names, start[0], strict=True)),
                 sim=rig_options, serial=rig_options)
    with r:
        trk = make_tracker(ts, r, seed=seed + 1)
        if trk is None:
            return execute_plan(plan, r, model, tracker=None, **kw)
        with trk:
            return execute_plan(plan, r, model, tracker=trk, **kw)


# ------------------------------------------------------------------------------ reports
# RunReport and the report folder: tacter_ctrl.workflow.report
def _plan_result_of(plan):
    """A PlanResult for a plan loaded from a file (planning times from its stats)."""
    from planners.pipeline import PlanResult

    st = plan.stats
    return PlanResult(bool(plan.success), plan.reason or "solved", plan, None, float("nan"),
                      st.planning_time, 0.0, st.total_time)


def report(plan, execution=None) -> RunReport:
    """The :class:`RunReport` of a plan and its execution (SI inside).

    A plan from :func:`plan_to` in this process reuses its planning problem; a plan loaded
    from a file rebuilds it from the plan's scenario and target (distance fields from the
    cache, IK goals: seconds).
    """
    made = _MADE.get(plan)
    if made is None:
        from planners.problem import build_problem

        target = plan.target_name if plan.target_name != "point" else tuple(plan.target_point)
        made = (_plan_result_of(plan), build_problem(plan.scenario, target))
    return RunReport(plan=plan, execution=execution, plan_result=made[0], problem=made[1])


def run(scenario, target, *, rig: Any = "sim", tracker: Any = None,
        closed_loop: bool | None = None, folder: str | Path | None = None,
        planner: str | None = None, seed: int = 1, time_limit: float | None = None,
        tolerance: float = 0.5e-3, sim_seed: int = 0, rig_options: dict | None = None,
        progress: Callable[[str], None] | None = None) -> RunReport:
    """Plan to a target, execute the plan (when one was found), and report.

    Parameters
    ----------
    scenario, target, planner, seed, time_limit, tolerance : as :func:`plan_to` (SI: target
        in m, tolerance m, time limit s).
    rig, tracker, closed_loop, rig_options : as :func:`execute`; ``sim_seed`` is its ``seed``.
    folder : write the report folder there (None: do not write).
    progress : callable(str) or None.

    Returns
    -------
    RunReport
        ``execution`` None when planning failed.
    """
    say = progress or (lambda msg: None)
    result, problem = _plan(scenario, target, planner=planner, seed=seed,
                            time_limit=time_limit, tolerance=tolerance, progress=progress)
    ex = None
    if result.success:
        say(f"executing ({result.plan.trajectory.duration:.1f} s of plan)")
        ex = execute(result.plan, rig=rig, tracker=tracker, closed_loop=closed_loop,
                     seed=sim_seed, scenario=problem.scenario, rig_options=rig_options)
    rep = RunReport(plan=result.plan, execution=ex, plan_result=result, problem=problem)
    if folder is not None:
        say("writing the report")
        rep.write(folder)
    return rep

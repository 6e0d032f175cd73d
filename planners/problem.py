"""The planning problem: scenario, robot, space, validity, start and IK goal configurations.

Kept apart from the planner choice (:mod:`planners.planner`). Build once per scenario and
target with :func:`build_problem`; plan it many times (seeds, planners).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planners.errors import PlanTargetError
from planners.space import BatchFK, PlanningSpace, make_space
from planners.timing import base_ranges
from planners.validity import DEFAULT_INFLATE, BodyChecker, ShaftProfile, SlackGrid

#: Tip tolerance of the goal, m.
DEFAULT_GOAL_TOLERANCE = 0.5e-3
#: Inner translations (fraction of the range) tried for IK goal candidates (None: free).
GOAL_TRANSLATIONS = (None, 0.0, 0.25, 0.5, 0.75, 1.0)
#: Base rolls offsets (rad) tried around the IK's roll for goal candidates.
GOAL_ROLL_OFFSETS = (0.0,)


@dataclass(frozen=True, eq=False)
class GoalSet:
    """Collision-free IK solutions for a target (SI).

    q : (k, 5) float — configurations, tip within tolerance of the target, valid.
    tip_error : (k,) float, m;  slack : (k,) float, m;  ik_time : s;  candidates : int
    reason : str — why k is 0 (or ``"ok"``).
    """

    q: np.ndarray
    tip_error: np.ndarray
    slack: np.ndarray
    ik_time: float
    candidates: int
    reason: str

    @property
    def empty(self) -> bool:
        return len(self.q) == 0


@dataclass(frozen=True, eq=False)
class PlanningProblem:
    """Everything a planner needs (SI, anatomy frame).

    Attributes
    ----------
    scenario : Scenario;  scenario_path : str;  robot_file : str
    model : TactModel;  field : ClearanceField (exact, for verification)
    fk : BatchFK;  space : PlanningSpace;  checker : BodyChecker
    target_name : str;  target_point : (3,) m;  target_reachable : bool (scenario flag)
    target_note : str or None (scenario's reason for an unreachable target)
    start : (5,) float — start configuration (everything at 0: retracted, straight).
    goal_tolerance : float, m
    goals : GoalSet
    build_time : float, s
    """

    scenario: object
    scenario_path: str
    robot_file: str
    model: object
    field: object
    fk: BatchFK
    space: PlanningSpace
    checker: BodyChecker
    target_name: str
    target_point: np.ndarray
    target_reachable: bool
    target_note: str | None
    start: np.ndarray
    goal_tolerance: float
    goals: GoalSet
    build_time: float


@dataclass(frozen=True, eq=False)
class _Env:
    scenario: object
    path: str
    robot_file: str
    model: object
    field: object
    fk: BatchFK
    space: PlanningSpace
    checker: BodyChecker


_ENV_CACHE: dict = {}


def _environment(scenario_path, inflate: float):
    """Scenario, model, fields and checker (cached per path and inflate in this process)."""
    from tacter_ctrl.anatomy import ClearanceField, load_scenario
    from tacter_ctrl.model import TactModel
    from tacter_ctrl.robot_file import load_robot

    key = (str(Path(scenario_path).resolve()), float(inflate))
    env = _ENV_CACHE.get(key)
    if env is not None:
        return env
    sc = load_scenario(scenario_path)
    if sc.entry is None:
        raise PlanTargetError(f"{scenario_path}: the scenario has no entry: block; add "
                              "entry: {point_mm, direction, roll_reference, insertion_mm}")
    if sc.robot_file is None:
        raise PlanTargetError(f"{scenario_path}: the scenario names no robot file (robot: ...)")
    robot = load_robot(sc.robot_file)
    model = TactModel(robot)
    field = ClearanceField.build(sc)
    fk = BatchFK(model, sc.entry.base_pose(0.0, 0.0))
    ins = (float(sc.entry.insertion_range[0]), float(sc.entry.insertion_range[1]))
    roll = (-math.pi, math.pi)
    rig_ins, rig_roll = base_ranges(robot)
    if rig_ins is not None:  # the base stage's travel narrows the scenario's range
        ins = (max(ins[0], rig_ins[0]), min(ins[1], rig_ins[1]))
    if rig_roll is not None:
        roll = (max(roll[0], rig_roll[0]), min(roll[1], rig_roll[1]))
    if ins[0] > ins[1]:
        raise PlanTargetError(f"{scenario_path}: the entry's insertion range and the rig's base "
                              f"stage travel do not overlap ({ins[0] * 1e3:g} > "
                              f"{ins[1] * 1e3:g} mm)")
    space = make_space(fk, ins, roll)
    grid = SlackGrid(field)
    # the shaft has the outer robot's section radius (the first backbone node's radius)
    shaft = ShaftProfile(field, sc.entry, float(fk.radius[0]), robot.tubes[0].rigid_length,
                         tuple(sc.entry.insertion_range))
    checker = BodyChecker(fk, grid, shaft, inflate=inflate)
    env = _Env(sc, str(scenario_path), str(sc.robot_file), model, field, fk, space, checker)
    _ENV_CACHE[key] = env
    return env


def resolve_target(scenario, target):
    """(name, point (3,) m, reachable flag, note) of a target name or an (3,) anatomy point.

    Raises
    ------
    PlanTargetError
        Unknown name, or a point outside the scenario's clearance region (the planning
        bounds).
    """
    if isinstance(target, str):
        names = [t.name for t in scenario.targets]
        if target not in names:
            raise PlanTargetError(f"unknown target {target!r} in scenario {scenario.name!r}; "
                                  f"known: {', '.join(names)} (or give X,Y,Z in mm)")
        t = scenario.target(target)
        return t.name, np.asarray(t.point, float), bool(t.reachable), t.reason
    p = np.asarray(target, float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise PlanTargetError(f"target point must be 3 finite numbers (m), got {target!r}")
    region = np.asarray(scenario.clearance_region, float)
    if np.any(p < region[0]) or np.any(p > region[1]):
        lo, hi = (region * 1e3).round(1).tolist()
        raise PlanTargetError(f"target {(p * 1e3).round(2).tolist()} mm is outside the planning "
                              f"bounds of scenario {scenario.name!r} (clearance region {lo} .. "
                              f"{hi} mm)")
    return "point", p, True, None


def build_problem(scenario_path, target, *, goal_tolerance: float = DEFAULT_GOAL_TOLERANCE,
                  inflate: float = DEFAULT_INFLATE, progress=None) -> PlanningProblem:
    """Build the planning problem for a scenario file and a target (name or (3,) point, m).

    Parameters
    ----------
    scenario_path : str or Path
    target : str or (3,) float, m, anatomy frame
    goal_tolerance : float, m — tip tolerance of the goal (default 0.5 mm).
    inflate : float, m — clearance the planner keeps beyond every margin.
    progress : callable(str) or None

    Raises
    ------
    PlanTargetError, ScenarioError, RobotFileError
    """
    t0 = time.perf_counter()
    say = progress or (lambda msg: None)
    say("loading scenario, robot and distance fields")
    env = _environment(scenario_path, inflate)
    name, point, reachable, note = resolve_target(env.scenario, target)
    say(f"IK goals for target {name}")
    goals = compute_goals(env, point, goal_tolerance)
    start = np.zeros(5)
    start = np.clip(start, env.space.lo, env.space.hi)
    return PlanningProblem(env.scenario, env.path, env.robot_file, env.model, env.field, env.fk,
                           env.space, env.checker, name, point, reachable, note, start,
                           goal_tolerance, goals, time.perf_counter() - t0)


def compute_goals(env, point: np.ndarray, tol: float) -> GoalSet:
    """IK solutions (several inner translations, free roll and insertion), kept if valid."""
    from tacter_ctrl.ik import IKOptions, IKProblem, IKSolver

    t0 = time.perf_counter()
    sc, space, checker = env.scenario, env.space, env.checker
    solver = IKSolver(env.model, IKOptions(tol=min(tol, 1e-5)))
    T0 = sc.entry.base_pose(0.0, 0.0)
    lo_tr, hi_tr = space.lo[4], space.hi[4]
    cands, errs, reasons = [], [], []
    for frac in GOAL_TRANSLATIONS:
        bounds = {"base_insertion": (space.lo[0], space.hi[0]),
                  "base_roll": (space.lo[1], space.hi[1])}
        if frac is not None:
            t = lo_tr + frac * (hi_tr - lo_tr)
            bounds[space.names[4]] = (t, t)
        pb = IKProblem.in_anatomy(point, T0, free=("tensions", "translations", "base_insertion",
                                                    "base_roll"), bounds=bounds)
        r = solver.solve(pb)
        if not r.success:
            reasons.append(r.reason)
            continue
        q = env.fk.coords.vector(r.coordinates, space.names)
        for off in GOAL_ROLL_OFFSETS:
            qq = q.copy()
            qq[1] = (qq[1] + off + math.pi) % (2 * math.pi) - math.pi
            cands.append(np.clip(qq, space.lo, space.hi))
            errs.append(r.tip_error)
    if not cands:
        best = min(reasons, key=len) if reasons else "no IK solution"
        if not best.startswith("unreachable"):
            best = f"unreachable: {best}"
        return GoalSet(np.zeros((0, 5)), np.zeros(0), np.zeros(0), time.perf_counter() - t0, 0,
                       best)
    Q = np.array(cands)
    slack, tip, _, _ = checker.evaluate(Q)
    err = np.linalg.norm(tip - point, axis=1)
    ok = (slack >= checker.inflate) & (err <= tol)
    # de-duplicate (within 1e-6 of each coordinate)
    keep, seen = [], []
    for i in np.nonzero(ok)[0]:
        if any(np.allclose(Q[i], Q[j], atol=1e-6) for j in seen):
            continue
        seen.append(i)
        keep.append(i)
    if not keep:
        # every naive goal collides: look for the gap (planners.goals)
        from planners.goals import search_goals

        found = search_goals(env, point, tol)
        n = len(Q) + found.tried
        if len(found.q):
            return GoalSet(found.q, found.tip_error, found.slack, time.perf_counter() - t0,
                           n, "ok")
        worst = float(slack.max()) * 1e3
        where = checker.describe(Q[int(np.argmax(slack))], env.field)
        reason = (f"blocked: every IK solution for the target collides (best clearance slack "
                  f"{worst:.2f} mm < {checker.inflate * 1e3:.2f} mm over {len(Q)} solutions; "
                  f"the best binds at the {where}; then {found.describe()})")
        return GoalSet(np.zeros((0, 5)), np.zeros(0), np.zeros(0), time.perf_counter() - t0,
                       n, reason)
    keep = np.array(keep)
    return GoalSet(Q[keep], err[keep], slack[keep], time.perf_counter() - t0, len(Q), "ok")

"""Plan to a target end to end: OMPL query, shortcutting, dense re-verification, follow-the-
leader metric, time parameterisation, :class:`~tacter_ctrl.plans.Plan`.

``plan(problem, planner="RRTConnect", seed=1, time_limit=5.0) -> PlanResult``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from planners.effort import direct_path, refine_path
from planners.planner import DEFAULT_PLANNER, DEFAULT_TIME_LIMIT, PathResult, plan_path
from planners.postprocess import dense_samples, ftl_deviation, verify
from planners.problem import PlanningProblem
from planners.timing import (
    TRACKING_TIP_SPEED,
    axis_limits,
    axis_positions,
    time_parameterize,
)
from tacter_ctrl.plans.identity import robot_sha256, scenario_sha256
from tacter_ctrl.plans.types import BASE_AXES, Plan, PlanStats, Trajectory


@dataclass(frozen=True, eq=False)
class PlanResult:
    """Typed outcome of :func:`plan`.

    success : bool — a plan was found *and* re-verified clear.
    reason : str — ``"solved"`` or why not (unreachable, blocked, timeout, verification).
    plan : Plan — always present (``plan.success`` equals ``success``; trajectory None on
        failure) so it can be saved and reported.
    path : PathResult or None — the OMPL query.
    goal_time, planning_time, postprocess_time, total_time : float, s
    clearance : dict name -> ClosestCall — exact closest approach of the whole planned body
        (flexible part and shaft) to every wall and critical structure;
    role_clearance : dict role -> ClosestCall — exact minimum per role (free space: the
        smallest margin slack to the union of the lumens). Empty on failure.
    verification : planners.postprocess.Verification or None — the dense samples' geometry
        and clearance series (for reports).
    edits : tuple of str — the scenario's virtual surgery (``edits:``), one line each.
    """

    success: bool
    reason: str
    plan: Plan
    path: PathResult | None
    goal_time: float
    planning_time: float
    postprocess_time: float
    total_time: float
    clearance: dict = field(default_factory=dict)
    role_clearance: dict = field(default_factory=dict)
    verification: object = None
    edits: tuple = ()


@dataclass(frozen=True)
class ClosestCall:
    """Where and how close the planned body comes to a structure (SI).

    name, role : str;  gap : m, exact mesh distance d - r (``lower_bound`` False) or a lower
    bound of it;  slack : m, gap - margin;  sample : int;  t : s, sample time;  arc : m,
    arc length along the body from the base of the flexible section (negative: on the shaft);
    body_point, surface_point : (3,) m, anatomy frame;  lower_bound : bool
    """

    name: str
    role: str
    gap: float
    slack: float
    sample: int
    t: float
    arc: float
    body_point: tuple
    surface_point: tuple
    lower_bound: bool = False


def closest_calls(ver, t: np.ndarray) -> tuple[dict, dict]:
    """(per structure, per role) :class:`ClosestCall` from a verification and sample times."""

    def call(a):
        k = int(ver.owner[a.index])
        return ClosestCall(a.name, a.role, float(a.gap), float(a.slack), k, float(t[k]),
                           float(ver.arc[a.index]), tuple(map(float, a.body_point)),
                           tuple(map(float, a.surface_point)), bool(a.lower_bound))

    return ({n: call(a) for n, a in ver.approaches.items()},
            {r: call(a) for r, a in ver.roles.items()})


def _refined(problem: PlanningProblem, res: PathResult, say) -> PathResult:
    """RRTConnect's path after the effort refinement (:func:`planners.effort.refine_path`);
    its time counts as simplification."""
    ref = refine_path(problem, res.path)
    say(f"effort refinement: actuator effort {ref.effort_before:.3f} -> "
        f"{ref.effort_after:.3f} ({ref.time:.3f} s)")
    return dataclasses.replace(res, path=ref.path, simplify_time=res.simplify_time + ref.time,
                               motion_checks=res.motion_checks + ref.motion_checks)


def plan(problem: PlanningProblem, planner: str = DEFAULT_PLANNER, seed: int = 1,
         time_limit: float = DEFAULT_TIME_LIMIT, progress=None,
         refine: bool = True) -> PlanResult:
    """Plan, post-process and package a plan for ``problem`` (never raises for an unreachable
    target: ``success`` False with a reason).

    RRTConnect first tries the obvious motion (:func:`planners.effort.direct_path`); a searched
    path is then refined for actuator effort (``refine``, :func:`planners.effort.refine_path`).

    Raises
    ------
    PlanningError
        Unknown planner or bad time limit.
    """
    say = progress or (lambda msg: None)
    t0 = time.perf_counter()
    base = dict(scenario=str(problem.scenario_path), target_name=problem.target_name,
                target_point=problem.target_point, robot_file=str(problem.robot_file),
                planner=planner, seed=int(seed), robot_sha256=robot_sha256(problem.robot_file),
                scenario_sha256=scenario_sha256(problem.scenario))
    if problem.goals.empty and not problem.target_reachable and problem.target_note:
        reason = f"{problem.goals.reason} (scenario: {problem.target_note})"
    else:
        reason = problem.goals.reason
    res = None
    if planner == "RRTConnect" and not problem.goals.empty:
        res = direct_path(problem, seed)
        if res is not None:
            say(f"direct motion to the lowest-effort goal is clear "
                f"({res.planning_time:.3f} s); no search needed")
    if res is None:
        say(f"planning with {planner} (seed {seed}, time limit {time_limit:g} s)")
        res = plan_path(problem, planner, seed, time_limit)
        if res.success and planner == "RRTConnect" and refine:
            res = _refined(problem, res, say)
    if not res.success:
        if not problem.goals.empty:
            reason = res.reason
        reason = _with_sealing(problem, reason)
        stats = PlanStats(planning_time=res.planning_time,
                          total_time=problem.build_time + time.perf_counter() - t0,
                          validity_checks=res.state_checks)
        return PlanResult(False, reason, Plan(**base, success=False, stats=stats, reason=reason),
                          res, problem.build_time, res.planning_time, 0.0,
                          stats.total_time, edits=_edit_lines(problem))
    say(f"found a path in {res.planning_time:.3f} s; re-verifying densely")
    t1 = time.perf_counter()
    Q = dense_samples(problem, res.path)
    ver = verify(problem, Q)
    ftl = ftl_deviation(problem, ver)
    robot = problem.model.robot
    lim = axis_limits(robot)
    x = axis_positions(robot, Q, ver.strokes, lim.names)
    t = time_parameterize(x, lim, ver.tip, TRACKING_TIP_SPEED)
    counts = {name: np.rint(x[:, j] * lim.counts_per_unit[j]).astype(np.int64)
              for j, name in enumerate(lim.names)}
    fk = problem.fk
    tensions = np.zeros((len(Q), len(robot.tendons)))
    tensions[:, fk.i_outer] = Q[:, 2]
    tensions[:, fk.i_left] = np.maximum(Q[:, 3], 0.0)
    tensions[:, fk.i_right] = np.maximum(-Q[:, 3], 0.0)
    traj = Trajectory(t=t, q=Q, tensions=tensions, strokes=ver.strokes, counts=counts,
                      tip=ver.tip, tip_base=ver.tip_base, min_clearance=ver.slack,
                      q_names=problem.space.names, tendon_names=tuple(robot.tendon_names),
                      axis_names=tuple(lim.names))
    u = problem.space.to_u(res.path)
    stats = PlanStats(
        planning_time=res.planning_time, total_time=0.0,
        path_length_tip=float(np.linalg.norm(np.diff(ver.tip, axis=0), axis=1).sum()),
        path_length_q=float(np.linalg.norm(np.diff(u, axis=0), axis=1).sum()),
        min_clearance={r: a.gap for r, a in ver.roles.items()},
        min_slack=ver.min_slack, follow_leader_deviation=ftl,
        validity_checks=res.state_checks, waypoints=len(res.path), verified=ver.ok,
        goal_error=float(np.linalg.norm(ver.tip[-1] - problem.target_point)),
        duration=float(t[-1]))
    t_post = time.perf_counter() - t1
    total = problem.build_time + time.perf_counter() - t0
    stats = PlanStats(**{**stats.__dict__, "total_time": total})
    ok = ver.ok and stats.goal_error <= problem.goal_tolerance + 1e-9
    if ok:
        reason = "solved"
    elif not ver.ok:
        reason = (f"dense re-verification failed: margin slack {stats.min_slack * 1e3:.3f} mm "
                  "< 0 somewhere on the path (increase the planner's inflate)")
    else:
        reason = f"goal error {stats.goal_error * 1e3:.3f} mm above the tolerance"
    p = Plan(**base, success=ok, stats=stats, trajectory=traj, reason=None if ok else reason)
    calls, role_calls = closest_calls(ver, t)
    return PlanResult(ok, reason, p, res, problem.build_time, res.planning_time, t_post, total,
                      calls, role_calls, ver, _edit_lines(problem))


def _edit_lines(problem: PlanningProblem) -> tuple:
    return tuple(a.label for a in getattr(problem.scenario, "edits", ()))


def _with_sealing(problem: PlanningProblem, reason: str) -> str:
    """The failure reason, with the closed wall named when the target is sealed off."""
    from planners.surgery import sealed_reason

    if not problem.target_reachable:
        return reason
    sealed = sealed_reason(problem)
    return f"{sealed}; planner: {reason}" if sealed else reason


def _call_dict(c: ClosestCall) -> dict:
    return {"structure": c.name, "role": c.role, "clearance_mm": round(c.gap * 1e3, 4),
            "clearance_lower_bound": c.lower_bound, "slack_mm": round(c.slack * 1e3, 4),
            "s_mm": round(c.arc * 1e3, 2), "t_s": round(c.t, 3), "sample": c.sample,
            "body_point_mm": [round(x * 1e3, 3) for x in c.body_point],
            "surface_point_mm": [round(x * 1e3, 3) for x in c.surface_point]}


def format_clearance(gap: float, lower_bound: bool) -> str:
    """'4.210' (exact) or '> 3.030' (a lower bound), mm."""
    return f"{'> ' if lower_bound else ''}{gap * 1e3:.3f}"


#: Smallest change of a coordinate that a phase description mentions (SI: m, rad, N, N, m).
_PHASE_MIN = np.array([0.5e-3, math.radians(2.0), 0.05, 0.05, 0.5e-3])


def describe_phases(Q: np.ndarray, ftl_limit: float = 1e-3) -> list[str]:
    """What each segment between waypoints Q (k, 5) does, in words (a person's view of the
    plan: insertion, roll, outer bend, inner translation, inner bend)."""
    out = []
    for a, b in zip(Q[:-1], Q[1:], strict=True):
        d = b - a
        parts = []
        if abs(d[0]) >= _PHASE_MIN[0]:
            parts.append(f"{'insert' if d[0] > 0 else 'retract'} the base "
                         f"{abs(d[0]) * 1e3:.1f} mm")
        if abs(d[1]) >= _PHASE_MIN[1]:
            parts.append(f"roll the base {math.degrees(d[1]):+.0f} deg (sets the bending "
                         "plane)")
        if abs(d[2]) >= _PHASE_MIN[2]:
            parts.append(f"{'bend' if d[2] > 0 else 'relax'} the outer robot (outer tendon "
                         f"{a[2]:.2f} -> {b[2]:.2f} N: angle of attack)")
        if abs(d[4]) >= _PHASE_MIN[4]:
            parts.append(f"{'advance' if d[4] > 0 else 'withdraw'} the inner robot "
                         f"{abs(d[4]) * 1e3:.1f} mm out of the outer robot")
        if abs(d[3]) >= _PHASE_MIN[3]:
            side = "left" if b[3] >= 0 else "right"
            parts.append(f"bend the inner robot ({side} tendon {abs(a[3]):.2f} -> "
                         f"{abs(b[3]):.2f} N)")
        if parts:
            out.append(", ".join(parts))
    return out or ["no motion"]


def actuator_travel(q: np.ndarray) -> dict:
    """Total travel of each coordinate along samples q (k, 5), file units."""
    d = np.abs(np.diff(np.asarray(q, float), axis=0)).sum(axis=0)
    return {"base_insertion_mm": round(float(d[0]) * 1e3, 3),
            "base_roll_deg": round(math.degrees(float(d[1])), 2),
            "outer_tension_n": round(float(d[2]), 4),
            "inner_tension_n": round(float(d[3]), 4),
            "inner_translation_mm": round(float(d[4]) * 1e3, 3)}


def summary(result: PlanResult) -> dict:
    """JSON-ready summary (mm, s) of a plan result (the CLI's ``--json``).

    Clearances: ``min_clearance_mm`` per role with ``min_clearance_lower_bound`` per role
    (True only where the value is a bound, not an exact mesh distance); ``clearance`` per
    role and per wall / critical structure with where (``s_mm`` along the body from the base
    of the flexible section, negative on the shaft) and when (``t_s``) it occurs.
    Motion: ``path_length_actuator`` (the planner's configuration-space length, OMPL units of
    about a mm of body motion), ``actuator_travel`` per coordinate, ``phases`` in words.
    """
    s = result.plan.stats

    def mm(v):
        return None if not math.isfinite(v) else round(v * 1e3, 4)

    roles = result.role_clearance
    bound = {k: bool(roles[k].lower_bound) if k in roles else True for k in s.min_clearance}
    return {"success": result.success, "reason": result.reason,
            "planner": result.plan.planner, "seed": result.plan.seed,
            "target": result.plan.target_name,
            "target_mm": (result.plan.target_point * 1e3).round(3).tolist(),
            "planning_time_s": round(result.planning_time, 4),
            "total_time_s": round(result.total_time, 4),
            "path_length_tip_mm": round(s.path_length_tip * 1e3, 3),
            "min_clearance_mm": {k: round(v * 1e3, 4) for k, v in s.min_clearance.items()},
            "min_clearance_lower_bound": bound,
            "clearance": {"roles": {k: _call_dict(c) for k, c in roles.items()},
                          "structures": {k: _call_dict(c)
                                         for k, c in result.clearance.items()}},
            "min_slack_mm": mm(s.min_slack),
            "path_length_actuator": round(s.path_length_q, 3),
            "actuator_travel": (None if result.plan.trajectory is None
                                else actuator_travel(result.plan.trajectory.q)),
            "phases": (None if result.path is None or not result.success
                       else describe_phases(result.path.path)),
            "follow_leader_deviation_mm": mm(s.follow_leader_deviation),
            "goal_error_mm": mm(s.goal_error), "duration_s": round(s.duration, 3),
            "waypoints": s.waypoints, "validity_checks": s.validity_checks,
            "verified": s.verified, "scenario_edits": list(result.edits),
            "samples": None if result.plan.trajectory is None else result.plan.trajectory.n}


__all__ = ["BASE_AXES", "ClosestCall", "PlanResult", "closest_calls", "format_clearance", "plan",
           "summary"]

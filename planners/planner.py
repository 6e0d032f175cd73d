"""OMPL planners over a :class:`~planners.problem.PlanningProblem`.

``plan_path(problem, planner="RRTConnect", seed=1, time_limit=...)`` runs one OMPL query and
returns a :class:`PathResult` (raw and shortcut waypoints, SI). Planners: ``RRTConnect``
(default, feasibility) and the optimizing ``BITstar`` / ``RRTstar`` with
:class:`EffortClearanceObjective` (actuation effort, follow-the-leader and clearance).

OMPL notes (DESIGN.md): the RNG is process-wide and seeded here once per query
(``ompl.util.RNG.setSeed`` may only take effect before the first use, so the seed is also
used for our own goal sampling); every OMPL object lives in this module's functions so
nothing of a Python subclass survives to interpreter exit; logs are silenced; ``solve``
holds the GIL (run in a worker process if something else must keep running).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from planners.errors import PlanningError
from planners.problem import PlanningProblem

PLANNERS = ("RRTConnect", "BITstar", "RRTstar")
DEFAULT_PLANNER = "RRTConnect"
#: Default OMPL time limit per query, s.
DEFAULT_TIME_LIMIT = 5.0
#: RRTConnect / RRT* extension range in OMPL units (about mm of body motion).
DEFAULT_RANGE = 12.0
#: The optimizing planners stop once the cost is within this factor of the lower bound.
COST_FACTOR = 1.3

_SEEDED: list = []


@dataclass(frozen=True, eq=False)
class PathResult:
    """Outcome of one planning query (SI configurations, (k, 5)).

    success : bool;  reason : str;  planner : str;  seed : int
    raw : (k, 5) float — the planner's waypoints;  path : (m, 5) float — after shortcutting
    planning_time : s (OMPL solve);  simplify_time : s;  cost : float or nan (objective)
    state_checks, motion_checks : int — validity checks during the query.
    """

    success: bool
    reason: str
    planner: str
    seed: int
    raw: np.ndarray
    path: np.ndarray
    planning_time: float
    simplify_time: float
    cost: float
    state_checks: int
    motion_checks: int


def seed_ompl(seed: int) -> None:
    """Seed OMPL's process-wide RNG (effective before its first use in the process)."""
    from ompl import util as ou

    ou.RNG.setSeed(int(seed))
    _SEEDED.append(int(seed))


def _state_to_u(s, dim: int) -> np.ndarray:
    return np.array([s[i] for i in range(dim)])


def plan_path(problem: PlanningProblem, planner: str = DEFAULT_PLANNER, seed: int = 1,
              time_limit: float = DEFAULT_TIME_LIMIT, simplify: bool = True,
              range_: float = DEFAULT_RANGE) -> PathResult:
    """Plan from ``problem.start`` to one of its IK goals.

    Parameters
    ----------
    problem : PlanningProblem
    planner : {'RRTConnect', 'BITstar', 'RRTstar'}
    seed : int — seeds OMPL's RNG and the goal sampler.
    time_limit : float, s — OMPL solve time limit.
    simplify : bool — shortcut the path (validity kept: every shortcut is motion-checked).

    Raises
    ------
    PlanningError
        Unknown planner name or a non-positive time limit.
    """
    if planner not in PLANNERS:
        raise PlanningError(f"unknown planner {planner!r}; choose one of {', '.join(PLANNERS)}")
    if not (time_limit > 0 and math.isfinite(time_limit)):
        raise PlanningError(f"time limit must be > 0 s, got {time_limit}")
    empty = np.zeros((0, 5))
    ck = problem.checker
    s0, m0 = ck.state_checks, ck.motion_checks

    def fail(reason, t=0.0):
        return PathResult(False, reason, planner, seed, empty, empty, t, 0.0, math.nan,
                          ck.state_checks - s0, ck.motion_checks - m0)

    if problem.goals.empty:
        return fail(problem.goals.reason)
    start_slack = ck.evaluate(problem.start[None, :])[0][0]
    if start_slack < ck.inflate:
        return fail(f"start configuration collides (slack {start_slack * 1e3:.2f} mm)")
    return _solve(problem, planner, seed, time_limit, simplify, range_, s0, m0)


def _solve(problem, planner_name, seed, time_limit, simplify, range_, s0, m0) -> PathResult:
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_NONE)
    seed_ompl(seed)
    rng = np.random.default_rng(seed)
    sp, ck = problem.space, problem.checker
    dim = sp.dim
    u_lo, u_hi = sp.u_lo, sp.u_hi

    space = ob.RealVectorStateSpace(dim)
    bounds = ob.RealVectorBounds(dim)
    for i in range(dim):
        bounds.setLow(i, float(u_lo[i]))
        bounds.setHigh(i, float(u_hi[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)

    def is_valid(s) -> bool:
        q = sp.to_q(_state_to_u(s, dim))
        return bool(ck.valid(q[None, :])[0])

    class BodyMotionValidator(ob.MotionValidator):
        """Straight motions in OMPL coordinates, checked every <= 0.5 mm of node motion."""

        def __init__(self, si_):
            super().__init__(si_)

        def checkMotion(self, s1, s2, *rest):
            u1, u2 = _state_to_u(s1, dim), _state_to_u(s2, dim)
            return _check_u_motion(sp, ck, u1, u2)

    si.setStateValidityChecker(is_valid)
    mv = BodyMotionValidator(si)
    si.setMotionValidator(mv)
    si.setup()

    goals_u = sp.to_u(problem.goals.q)
    tol_mm = problem.goal_tolerance * 1e3
    target = problem.target_point
    fk = problem.fk

    class IKGoal(ob.GoalSampleableRegion):
        """Tip within tolerance of the target; samples are the IK solutions."""

        def __init__(self, si_):
            super().__init__(si_)
            self.setThreshold(tol_mm)

        def distanceGoal(self, s):
            q = sp.to_q(_state_to_u(s, dim))
            tip_b, _, _ = fk.evaluate(q[None, :])
            return float(np.linalg.norm(fk.to_anatomy(tip_b[0]) - target) * 1e3)

        def sampleGoal(self, s):
            u = goals_u[int(rng.integers(len(goals_u)))]
            for i in range(dim):
                s[i] = float(u[i])

        def maxSampleCount(self):
            return len(goals_u)

    pdef = ob.ProblemDefinition(si)
    start = si.allocState()
    u_start = sp.to_u(problem.start)
    for i in range(dim):
        start[i] = float(u_start[i])
    pdef.addStartState(start)
    goal = IKGoal(si)
    pdef.setGoal(goal)
    objective = None
    if planner_name != "RRTConnect":
        objective = EffortClearanceObjective.create(ob, si, problem)
        lower = min(float(np.linalg.norm(g - u_start)) for g in goals_u)
        objective.setCostThreshold(ob.Cost(COST_FACTOR * lower))
        pdef.setOptimizationObjective(objective)
    if planner_name == "RRTConnect":
        planner = og.RRTConnect(si)
        planner.setRange(range_)
    elif planner_name == "RRTstar":
        planner = og.RRTstar(si)
        planner.setRange(range_)
    else:
        planner = og.BITstar(si)
    planner.setProblemDefinition(pdef)
    planner.setup()
    t0 = time.perf_counter()
    status = planner.solve(float(time_limit))
    t_plan = time.perf_counter() - t0
    exact = pdef.hasExactSolution()
    raw = np.zeros((0, dim))
    path_q = raw
    cost = math.nan
    t_simp = 0.0
    if exact:
        path = pdef.getSolutionPath()
        raw = sp.to_q(np.array([_state_to_u(path.getState(k), dim)
                                for k in range(path.getStateCount())]))
        if objective is not None:
            cost = float(path.cost(objective).value())
        t1 = time.perf_counter()
        U = sp.to_u(raw)
        if simplify:
            U = shortcut(sp, ck, U, rng)
        t_simp = time.perf_counter() - t1
        path_q = sp.to_q(U)
        del path
    reason = "solved" if exact else f"no plan within {time_limit:g} s ({status.asString()})"
    pdef.clearGoal()
    del planner, pdef, goal, objective, mv, si, space, start
    return PathResult(bool(exact), reason, planner_name, seed, raw, path_q, t_plan, t_simp, cost,
                      ck.state_checks - s0, ck.motion_checks - m0)


#: Random shortcut attempts after the greedy pass.
SHORTCUT_TRIES = 30


def shortcut(sp, ck, U: np.ndarray, rng, tries: int = SHORTCUT_TRIES) -> np.ndarray:
    """Shortcut a waypoint path in OMPL coordinates, keeping validity: greedy (connect each
    kept waypoint to the farthest one reachable by a valid straight motion), then random
    pairs. Every accepted shortcut is motion-checked like a planner edge."""
    U = np.asarray(U, float)
    if len(U) <= 2:
        return U
    keep = [0]
    i = 0
    while i < len(U) - 1:
        j = len(U) - 1
        while j > i + 1 and not _check_u_motion(sp, ck, U[i], U[j]):
            j = (i + 1 + j) // 2 if j - i > 8 else j - 1
        keep.append(j)
        i = j
    U = U[keep]
    for _ in range(tries):
        if len(U) <= 2:
            break
        a, b = sorted(rng.choice(len(U), 2, replace=False))
        if b - a < 2:
            continue
        # a random point on each of the two segments next to a and b
        ta, tb = rng.random(2)
        pa = U[a] + ta * (U[a + 1] - U[a])
        pb = U[b - 1] + tb * (U[b] - U[b - 1])
        if _check_u_motion(sp, ck, pa, pb):
            U = np.concatenate([U[:a + 1], pa[None], pb[None], U[b:]])
    # drop points that add nothing (collinear, or zero-length)
    out = [U[0]]
    for p in U[1:]:
        if np.linalg.norm(p - out[-1]) > 1e-9:
            out.append(p)
    return np.array(out)


def _check_u_motion(sp, ck, u1: np.ndarray, u2: np.ndarray) -> bool:
    """Straight motion in OMPL coordinates (the path OMPL interpolates), SI checks."""
    n = max(1, int(math.ceil(float(np.linalg.norm(u2 - u1)) / (ck.resolution * 1e3))))
    # OMPL interpolates linearly in u; the warped tension makes q non-linear along it, so
    # check the motion as a polyline in q through the u-interpolated points.
    s = np.linspace(0.0, 1.0, n + 1)
    Q = sp.to_q(u1 + s[:, None] * (u2 - u1))
    return check_polyline(ck, Q, sp, u1, u2, s)


def check_polyline(ck, Q, sp=None, u1=None, u2=None, s=None, max_refine: int = 8) -> bool:
    """Validity of the samples Q (k, 5) and of the motion between them, refining (in u when
    given, else in q) until consecutive node displacements are <= the resolution."""
    slack, _, nodes, _ = ck.evaluate(Q)
    ck.motion_checks += 1
    if np.any(slack < ck.inflate):
        return False
    if s is None:
        s = np.linspace(0.0, 1.0, len(Q))
    for _ in range(max_refine):
        disp = np.linalg.norm(np.diff(nodes, axis=0), axis=2).max(axis=1)
        bad = np.nonzero(disp > ck.resolution)[0]
        if not len(bad):
            return True
        mids = 0.5 * (s[bad] + s[bad + 1])
        if u1 is not None:
            Qm = sp.to_q(u1 + mids[:, None] * (u2 - u1))
        else:
            Qm = 0.5 * (Q[bad] + Q[bad + 1])
        m_slack, _, m_nodes, _ = ck.evaluate(Qm)
        if np.any(m_slack < ck.inflate):
            return False
        s = np.concatenate([s, mids])
        order = np.argsort(s, kind="stable")
        s = s[order]
        Q = np.concatenate([Q, Qm])[order]
        nodes = np.concatenate([nodes, m_nodes])[order]
    return True


class EffortClearanceObjective:
    """Factory for the optimizing planners' objective (an OMPL subclass made in scope).

    ``cost(a -> b) = |u_b - u_a| * (1 + W_TENSION * mean tension fraction
                                      + W_CLEARANCE * mean clearance penalty)``

    * |u_b - u_a| : distance in OMPL coordinates, about mm of body motion: actuation effort
      (every axis is weighted by how much it moves the body);
    * tension fraction : |T| / T_max of both tendons, averaged over the end states;
    * clearance penalty : max(0, 1 - slack / 2 mm), so states closer than 2 mm to a margin
      cost more (the planner prefers a path through the middle of the corridor).
    The heuristic |u_b - u_a| is admissible.
    """

    W_TENSION = 0.5
    W_CLEARANCE = 1.0
    CLEARANCE_SCALE = 2e-3

    @staticmethod
    def create(ob, si, problem):
        sp, ck = problem.space, problem.checker
        dim = sp.dim
        t_max = np.array([max(abs(sp.lo[2]), sp.hi[2]), max(abs(sp.lo[3]), sp.hi[3])])
        cache: dict = {}
        w_t, w_c, c_s = (EffortClearanceObjective.W_TENSION, EffortClearanceObjective.W_CLEARANCE,
                         EffortClearanceObjective.CLEARANCE_SCALE)

        def weight(u: np.ndarray) -> float:
            key = tuple(np.round(u, 9))
            w = cache.get(key)
            if w is None:
                q = sp.to_q(u)
                slack = float(ck.evaluate(q[None, :])[0][0])
                tens = float(np.mean(np.abs(q[2:4]) / t_max))
                w = w_t * tens + w_c * max(0.0, 1.0 - slack / c_s)
                if len(cache) > 200000:
                    cache.clear()
                cache[key] = w
            return w

        class _Objective(ob.OptimizationObjective):
            def __init__(self, si_):
                super().__init__(si_)

            def stateCost(self, s):
                return ob.Cost(0.0)

            def motionCost(self, a, b):
                ua, ub = _state_to_u(a, dim), _state_to_u(b, dim)
                d = float(np.linalg.norm(ub - ua))
                return ob.Cost(d * (1.0 + 0.5 * (weight(ua) + weight(ub))))

            def motionCostHeuristic(self, a, b):
                return ob.Cost(float(np.linalg.norm(_state_to_u(b, dim) - _state_to_u(a, dim))))

        return _Objective(si)


def naive_path(problem: PlanningProblem, goal_index: int = 0) -> tuple[bool, np.ndarray, float]:
    """The naive baseline: straight interpolation in configuration space (SI q) from the start
    to an IK goal, checked every <= 0.5 mm of node motion.

    Returns (collision_free, Q (k, 5) the checked samples, min slack m).
    """
    if problem.goals.empty:
        raise PlanningError(f"no IK goal for the naive baseline: {problem.goals.reason}")
    ck = problem.checker
    q0, q1 = problem.start, problem.goals.q[goal_index]
    Q = q0 + np.linspace(0, 1, 2)[:, None] * (q1 - q0)
    Q = densify(ck, Q, ck.resolution)
    slack = ck.evaluate(Q)[0]
    return bool(np.all(slack >= 0.0)), Q, float(slack.min())


def densify(ck, Q: np.ndarray, resolution: float, metric: str = "nodes",
            max_rounds: int = 12, space=None) -> np.ndarray:
    """Insert samples until consecutive samples move every node (``metric='nodes'``) or the
    tip (``'tip'``) by at most ``resolution`` (m). Interpolation is linear in q, or in OMPL
    coordinates when ``space`` is given (the path OMPL planned and checked)."""
    Q = np.asarray(Q, float)
    to_i = (lambda x: x) if space is None else space.to_u
    from_i = (lambda x: x) if space is None else space.to_q
    for _ in range(max_rounds):
        _, tip, nodes, _ = ck.evaluate(Q)
        if metric == "tip":
            disp = np.linalg.norm(np.diff(tip, axis=0), axis=1)
        else:
            disp = np.linalg.norm(np.diff(nodes, axis=0), axis=2).max(axis=1)
        if not len(disp) or disp.max() <= resolution:
            return Q
        # split each too-long interval into enough equal parts at once
        parts = np.maximum(1, np.ceil(disp / resolution * 1.05).astype(int))
        U = to_i(Q)
        out = [U[:1]]
        for i, p in enumerate(parts):
            if p > 1:
                a = np.linspace(0, 1, p + 1)[1:]
                out.append(U[i] + a[:, None] * (U[i + 1] - U[i]))
            else:
                out.append(U[i + 1:i + 2])
        Q = from_i(np.concatenate(out))
    return Q

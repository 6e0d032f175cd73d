"""The obvious motion: actuator effort, low-effort goals, the paper's phased maneuver, and the
effort refinement of a searched path.

A surgeon's motion moves no actuator for nothing: a straight robot does not roll, a tendon
is not pulled to be released again, the inner robot is advanced along its own line
(follow-the-leader) and bent once it is out. Effort is measured per coordinate as travel over
the coordinate's range (:func:`actuator_effort`: a half-turn of roll costs as much as half the
insertion stroke, whatever it does to the body).

* :func:`direct_path` -- before any search: the phased maneuver or the straight actuator motion
  to the cheapest goals, when clear.
* :func:`refine_path` -- after a search (RRTConnect's path, already shortcut in OMPL's metric):
  three passes that keep validity (every new motion is checked like a planner edge) and never
  increase the effort: *retarget* (from the earliest waypoint possible, the phased or straight
  motion to a cheap goal), *shortcut* (straight motions that cost less than the waypoints they
  replace) and *relax* (each actuator moves monotonically between neighbouring waypoints, and
  tensions sit as low as that allows).
"""

from __future__ import annotations

import dataclasses
import math
import time
import weakref
from dataclasses import dataclass

import numpy as np

from planners.planner import PathResult, _check_u_motion
from planners.problem import PlanningProblem

#: Cheapest goals tried by :func:`direct_path` and the retarget pass.
GOAL_TRIES = 4
#: Rounds of the relax pass.
RELAX_ROUNDS = 2
#: Relative effort a change must save to be taken (round-off).
_EPS = 1e-9


def _span(problem: PlanningProblem) -> np.ndarray:
    sp = problem.space
    return np.maximum(np.asarray(sp.hi) - np.asarray(sp.lo), 1e-12)


def actuator_effort(problem: PlanningProblem, q: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Actuator effort of moving from ``q0`` (5,) to each of ``q`` (k, 5): the sum over the
    coordinates of the travel as a fraction of its range (a half-turn of roll costs as much
    as half the insertion stroke, whatever it does to the body)."""
    return np.sum(np.abs(np.atleast_2d(q) - q0) / _span(problem), axis=1)


def path_effort(problem: PlanningProblem, path: np.ndarray) -> float:
    """Actuator effort of a waypoint path (k, 5): :func:`actuator_effort` summed over its
    segments. Exact for the motions the planner makes (straight in OMPL coordinates, which
    are monotone in each coordinate)."""
    P = np.asarray(path, float)
    if len(P) < 2:
        return 0.0
    return float(np.sum(np.abs(np.diff(P, axis=0)) / _span(problem)))


def motion_clear(problem: PlanningProblem, path: np.ndarray) -> bool:
    """Every segment of ``path`` (k, 5) clear, checked like a planner edge."""
    sp, ck = problem.space, problem.checker
    U = sp.to_u(np.asarray(path, float))
    return all(_check_u_motion(sp, ck, a, b) for a, b in zip(U[:-1], U[1:], strict=True))


def path_length_u(problem: PlanningProblem, path: np.ndarray) -> float:
    """Length of a waypoint path (k, 5) in OMPL coordinates (about mm of body motion)."""
    U = problem.space.to_u(np.asarray(path, float))
    return float(np.linalg.norm(np.diff(U, axis=0), axis=1).sum()) if len(U) > 1 else 0.0


def _cost(problem, path) -> tuple[float, float]:
    return path_effort(problem, path), path_length_u(problem, path)


def _better(new: tuple[float, float], old: tuple[float, float]) -> bool:
    """Pareto: neither the actuator effort nor the body motion (OMPL length) grows, and one
    of them shrinks."""
    (e1, l1), (e0, l0) = new, old
    no_worse = e1 <= e0 * (1 + _EPS) + 1e-12 and l1 <= l0 * (1 + _EPS) + 1e-12
    return no_worse and (e1 < e0 * (1 - _EPS) or l1 < l0 * (1 - _EPS))


_LOW_EFFORT: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def low_effort_goals(problem: PlanningProblem) -> np.ndarray:
    """Goal candidates (k, 5) with little actuation: the IK re-solved with the base roll held
    at 0 and at the roll that puts the outer robot's bending plane through the target, added
    to the problem's IK goals, each without its outer tension when that moves the tip less
    than the goal tolerance (:func:`outer_is_needless`); only valid ones within the goal
    tolerance are kept (cached per problem: the IK runs once, like the problem's own goals)."""
    from tacter_ctrl.ik import IKOptions, IKProblem, IKSolver

    hit = _LOW_EFFORT.get(problem)
    if hit is not None:
        return hit
    sp, ck = problem.space, problem.checker
    T0 = problem.scenario.entry.base_pose(0.0, 0.0)
    p_b = np.linalg.inv(T0) @ np.append(problem.target_point, 1.0)
    rolls = [0.0, math.atan2(p_b[1], p_b[0])]
    solver = IKSolver(problem.model, IKOptions(tol=min(problem.goal_tolerance, 1e-5)))
    cands = []
    for roll in rolls:
        if not (sp.lo[1] <= roll <= sp.hi[1]):
            continue
        ik = IKProblem.in_anatomy(problem.target_point, T0,
                                  free=("tensions", "translations", "base_insertion",
                                        "base_roll"),
                                  bounds={"base_insertion": (sp.lo[0], sp.hi[0]),
                                          "base_roll": (roll, roll)})
        r = solver.solve(ik)
        if not r.success:
            continue
        q = problem.fk.coords.vector(r.coordinates, sp.names)
        if q[2] > 0 and outer_is_needless(problem, q):
            # the IK's quadratic tension cost never quite zeroes a tendon that barely helps
            # (the stiff shipped outer robot: 0.09 N, 0.06 deg, in the demo): without it
            ik0 = dataclasses.replace(ik, bounds={**ik.bounds, sp.names[2]: (0.0, 0.0)})
            r0 = solver.solve(ik0, warm_start=r)
            if r0.success:
                q = problem.fk.coords.vector(r0.coordinates, sp.names)
        cands.append(q)
    Q = np.clip(np.array(cands), sp.lo, sp.hi) if cands else np.zeros((0, 5))
    if len(Q):
        slack, tip, _, _ = ck.evaluate(Q)
        ok = (slack >= ck.inflate) & (np.linalg.norm(tip - problem.target_point, axis=1)
                                      <= problem.goal_tolerance)
        Q = Q[ok]
    _LOW_EFFORT[problem] = Q
    return Q


def outer_is_needless(problem: PlanningProblem, q: np.ndarray) -> bool:
    """The outer tension of goal ``q`` (5,) moves the tip less than the goal tolerance (the
    other coordinates held): it costs effort and does nothing a surgeon would ask for."""
    q0 = np.array(q, float)
    q0[2] = 0.0
    tip = problem.fk.evaluate(np.stack([q, q0]))[0]
    return float(np.linalg.norm(tip[0] - tip[1])) < problem.goal_tolerance


def candidate_goals(problem: PlanningProblem) -> np.ndarray:
    """The low-effort goals and the problem's IK goals (k, 5), cheapest from the start first."""
    G = np.concatenate([low_effort_goals(problem), problem.goals.q])
    return G[np.argsort(actuator_effort(problem, G, problem.start), kind="stable")]


def phased_path(q0: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The paper's maneuver as waypoints (k, 5) from ``q0`` to ``goal``: (1) insert the base,
    roll it and bend the outer robot (angle of attack), the inner robot retracted and
    straight; (2) advance the inner robot along its straight line (follow-the-leader);
    (3) bend the inner robot. Phases that move nothing are dropped."""
    a = np.array([goal[0], goal[1], goal[2], q0[3], q0[4]])
    b = np.array([goal[0], goal[1], goal[2], q0[3], goal[4]])
    out = [np.asarray(q0, float)]
    for w in (a, b, np.asarray(goal, float)):
        if np.any(np.abs(w - out[-1]) > 1e-12):
            out.append(w)
    return np.array(out)


def direct_path(problem: PlanningProblem, seed: int = 1,
                tries: int = GOAL_TRIES) -> PathResult | None:
    """The obvious motion to one of the lowest-effort goals (:func:`candidate_goals`): the
    phased maneuver (:func:`phased_path`) or else the straight actuator motion, when clear
    (every segment checked like a planner edge). None when no such motion is clear (then
    search)."""
    ck = problem.checker
    s0, m0 = ck.state_checks, ck.motion_checks
    t0 = time.perf_counter()
    for g in candidate_goals(problem)[:tries]:
        for path in (phased_path(problem.start, g), np.stack([problem.start, g])):
            if motion_clear(problem, path):
                dt = time.perf_counter() - t0
                return PathResult(True, "solved", "RRTConnect", seed, path, path, dt, 0.0,
                                  math.nan, ck.state_checks - s0, ck.motion_checks - m0)
    return None


@dataclass(frozen=True, eq=False)
class Refinement:
    """What :func:`refine_path` did (SI).

    path : (m, 5) float — the refined waypoints;  effort_before, effort_after : float
    (:func:`path_effort`);  retargeted : int — waypoint from which the path was replaced by a
    motion to a cheaper goal (-1: not);  shortcuts, relaxed : int — accepted changes;
    motion_checks : int;  time : s
    """

    path: np.ndarray
    effort_before: float
    effort_after: float
    retargeted: int
    shortcuts: int
    relaxed: int
    motion_checks: int
    time: float


def _retarget(problem, P, tries):
    """Replace the path after the earliest waypoint possible by a clear motion to one of the
    cheapest goals, when that is no worse in effort and body motion (:func:`_better`): the
    phased maneuver from a waypoint where the inner robot is still retracted and straight
    (as at the start: otherwise phase 1 would sweep a bent inner robot sideways), the
    straight motion from any waypoint."""
    best, best_c, at = P, _cost(problem, P), -1
    goals = candidate_goals(problem)[:tries]
    q0 = problem.start
    cands = []
    for i in range(len(P) - 1):
        tails = [np.stack([P[i], g]) for g in goals]
        if abs(P[i, 3] - q0[3]) < 1e-9 and abs(P[i, 4] - q0[4]) < 1e-9:
            tails += [phased_path(P[i], g) for g in goals]
        for tail in tails:
            new = np.concatenate([P[:i], tail])
            cands.append((_cost(problem, new), i, new))
    for c, i, new in sorted(cands, key=lambda c: (c[0][0], c[1])):
        if not _better(c, best_c):
            continue
        if motion_clear(problem, new[i:]):          # the new tail, from waypoint i
            best, best_c, at = new, c, i
            break
    return best, at


def _shortcut(problem, P):
    """Greedy: from each kept waypoint the farthest one whose straight motion is clear and
    no worse than the waypoints it replaces (:func:`_better`)."""
    out, n = [P[0]], 0
    i = 0
    while i < len(P) - 1:
        j_ok = i + 1
        for j in range(len(P) - 1, i + 1, -1):
            seg = np.stack([P[i], P[j]])
            if _better(_cost(problem, seg), _cost(problem, P[i:j + 1])) and \
                    motion_clear(problem, seg):
                j_ok = j
                n += 1
                break
        out.append(P[j_ok])
        i = j_ok
    return np.array(out), n


def _relax(problem, P, rounds):
    """Each interior waypoint's coordinates clipped into the range of its neighbours (an
    actuator then moves monotonically through it), tensions to the value of that range
    nearest 0; all coordinates at once, else one at a time; kept where both motions are
    clear and no worse (:func:`_better`)."""
    P = P.copy()
    n = 0
    for _ in range(rounds):
        changed = False
        for k in range(1, len(P) - 1):
            lo = np.minimum(P[k - 1], P[k + 1])
            hi = np.maximum(P[k - 1], P[k + 1])
            want = np.clip(P[k], lo, hi)
            want[2:4] = np.clip(0.0, lo[2:4], hi[2:4])
            if np.allclose(want, P[k], rtol=0, atol=1e-12):
                continue
            trials = [want] + [np.where(np.arange(5) == j, want, P[k]) for j in range(5)
                               if abs(want[j] - P[k, j]) > 1e-12]
            old = _cost(problem, P[k - 1:k + 2])
            for q in trials:
                three = np.stack([P[k - 1], q, P[k + 1]])
                if _better(_cost(problem, three), old) and motion_clear(problem, three):
                    P[k] = q
                    n += 1
                    changed = True
                    break
        if not changed:
            break
    return P, n


def refine_path(problem: PlanningProblem, path: np.ndarray, tries: int = GOAL_TRIES,
                rounds: int = RELAX_ROUNDS) -> Refinement:
    """Lower the actuator effort of a clear path (k, 5) from ``problem.start`` (retarget,
    shortcut, relax; see the module docstring). The result is clear wherever the input was
    (every new motion is checked), ends at one of the problem's goal candidates, and neither
    its :func:`path_effort` nor its :func:`path_length_u` is higher (each change is a Pareto
    step: an effort that costs body motion is not taken)."""
    ck = problem.checker
    m0 = ck.motion_checks
    t0 = time.perf_counter()
    P = np.asarray(path, float)
    e0 = path_effort(problem, P)
    P, at = _retarget(problem, P, tries)
    P, n_short = _shortcut(problem, P)
    P, n_relax = _relax(problem, P, rounds)
    # drop waypoints that add nothing (repeated)
    keep = [0] + [k for k in range(1, len(P)) if np.any(np.abs(P[k] - P[k - 1]) > 1e-12)]
    P = P[keep]
    return Refinement(P, e0, path_effort(problem, P), at, n_short, n_relax,
                      ck.motion_checks - m0, time.perf_counter() - t0)

"""Goals that find the gap: collision-aware IK goal sampling.

The naive goals (:func:`planners.problem.compute_goals`: the IK at a few inner translations,
roll and insertion free) ignore the anatomy; in a tight corridor every one of them may collide
while a marginal bent solution through a gap exists. When that happens :func:`search_goals`

1. bounds the base insertion by the shaft (the straight shaft behind the base has one
   clearance per insertion, :class:`planners.validity.ShaftProfile`);
2. seeds the IK over the two bending planes through the target (roll toward it, and a half
   turn from it with the inner robot bending back), the inner translation and the outer bend
   (outer tension held at levels of its range: the angle of attack), and checks every
   solution with the planner's :class:`~planners.validity.BodyChecker`;
3. re-solves the least-colliding candidates with the clearance in the IK's constraints: the
   planner's combined slack grid as a CasADi field (:mod:`tacter_ctrl.ik.clearance_field`),
   every body node ``G(p) - r >= inflate`` (+ :data:`IK_CLEARANCE_EXTRA`), warm-started from
   the candidate, everything free.

:class:`GoalSearch` counts the candidates tried and tallies each kind of failure with its
best value (no IK solution: the closest tip; collides: the best slack and the body part that
collides -- shaft, outer, inner or tip), for the failure message.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

#: Inner translation windows (fractions of the range) of the seed sweep.
SEED_TRANSLATIONS = ((0.0, 0.25), (0.25, 0.5), (0.5, 0.75), (0.75, 1.0))
#: Outer tension windows (fractions of the range) of the seed sweep: the angle of attack
#: (the outer robot straight, or bent).
SEED_OUTER = ((0.0, 0.0), (0.3, 1.0))
#: Least-colliding candidates re-solved with the clearance constraint.
CLEARANCE_TRIES = 4
#: IK settings of the sweep: many cheap solves (one start, few iterations) rather than a few
#: thorough ones; a seed that does not converge quickly is tallied and the sweep goes on.
SWEEP_IK = {"n_starts": 1, "max_iter": 40, "table_size": 800}
#: Clearance the constrained IK keeps beyond the checker's, m (the same trilinear grid: this
#: only covers IPOPT's constraint tolerance and the nodes' float32 lookup).
IK_CLEARANCE_EXTRA = 0.02e-3
#: Box around the candidates' bodies that the IK's field covers, m.
FIELD_PAD = 8e-3


@dataclass
class GoalSearch:
    """Outcome of :func:`search_goals` (SI).

    q : (k, 5) valid goals;  tip_error, slack : (k,) m;  tried : int — IK solves (seeds and
    clearance re-solves);  candidates : int — solutions checked;  failures : dict kind ->
    [count, best value m, where (3,) m anatomy or None] with kinds ``"no IK solution"``
    (value: closest tip error), ``"collides: shaft|outer|inner|tip"`` (value: best slack);
    insertion_max : m, the shaft's bound (nan: none);  time : s
    """

    q: np.ndarray
    tip_error: np.ndarray
    slack: np.ndarray
    tried: int = 0
    candidates: int = 0
    failures: dict = field(default_factory=dict)
    insertion_max: float = math.nan
    time: float = 0.0

    def tally(self, kind: str, value: float, best=max, where=None) -> None:
        """Count one failure of ``kind``; keep the best value (and where it was, m)."""
        c = self.failures.setdefault(kind, [0, value, where])
        c[0] += 1
        if best(c[1], value) == value and value != c[1]:
            c[1], c[2] = value, where

    def describe(self) -> str:
        """'N goal candidates tried (...): 40 collide at the inner robot (best slack -0.31 mm),
        ...' for a failure message."""
        parts = []
        for kind, (n, v, at) in sorted(self.failures.items(), key=lambda kv: -kv[1][0]):
            if kind == "no IK solution":
                parts.append(f"{n} without an IK solution (closest tip {v * 1e3:.2f} mm)")
            else:
                part = kind.split(": ", 1)[1]
                loc = "" if at is None else \
                    f" at {np.round(np.asarray(at) * 1e3, 1).tolist()} mm"
                parts.append(f"{n} collide at the {part} (best slack {v * 1e3:.2f} mm{loc})")
        return (f"{self.tried} goal candidates tried (IK seeds over roll, inner translation "
                f"and outer bend, then with the clearance in the IK): " + "; ".join(parts))


def body_part_slack(checker, q: np.ndarray, where: bool = False):
    """Slack (k,) m of configurations (k, 5) and the body part where it is smallest:
    ``"shaft"``, ``"outer"`` (nodes of the outer robot's radius), ``"inner"`` or ``"tip"``
    (the last node); ``"stroke"`` for a tendon beyond its stroke. With ``where`` also that
    node's position (k, 3) m, anatomy (NaN for the shaft and strokes)."""
    q = np.atleast_2d(q)
    fk = checker.fk
    tip_b, strokes, nodes_b = fk.evaluate(q)
    nodes = fk.to_anatomy(nodes_b)
    k, n, _ = nodes.shape
    g = checker.grid(nodes.reshape(-1, 3)).reshape(k, n) - fk.radius[None, :]
    sh = checker.shaft.slack(q[:, 0])
    j = np.argmin(g, axis=1)
    gmin = g[np.arange(k), j]
    over = np.any(strokes > fk.max_stroke[None, :] + 1e-9, axis=1)
    outer_r = float(fk.radius[0])
    parts = []
    for i in range(k):
        if over[i]:
            parts.append("stroke")
        elif sh[i] < gmin[i]:
            parts.append("shaft")
        elif j[i] == n - 1:
            parts.append("tip")
        else:
            parts.append("outer" if abs(fk.radius[j[i]] - outer_r) < 1e-9 else "inner")
    slack = np.where(over, -np.inf, np.minimum(gmin, sh))
    if not where:
        return slack, parts
    at = nodes[np.arange(k), j].copy()
    at[[p in ("shaft", "stroke") for p in parts]] = np.nan
    return slack, parts, at


def shaft_insertion_max(checker, lo: float, hi: float, n: int = 801) -> float:
    """Largest base insertion (m) in [lo, hi] at which the shaft is clear (nan: none)."""
    x = np.linspace(lo, hi, n)
    ok = checker.shaft.slack(x) >= checker.inflate
    return float(x[ok].max()) if ok.any() else math.nan


def ik_clearance(checker, nodes: np.ndarray):
    """The IK's clearance constraint: the checker's slack grid, cropped to the box around
    ``nodes`` (..., 3) m, as a :class:`~tacter_ctrl.ik.ClearanceSpec` on every node with the
    body radius."""
    from tacter_ctrl.ik import ClearanceSpec, distance_field

    grid = checker.grid
    vals = np.asarray(grid.values, float)
    h = float(grid.spacing)
    pts = np.asarray(nodes, float).reshape(-1, 3)
    lo = np.floor((pts.min(axis=0) - FIELD_PAD - grid.origin) / h).astype(int)
    hi = np.ceil((pts.max(axis=0) + FIELD_PAD - grid.origin) / h).astype(int)
    lo = np.clip(lo, 0, np.array(vals.shape) - 2)
    hi = np.clip(hi, lo + 1, np.array(vals.shape) - 1)
    sub = vals[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1, lo[2]:hi[2] + 1]
    sub = np.nan_to_num(sub, nan=-1.0, posinf=1.0, neginf=-1.0)
    f = distance_field(sub, grid.origin + lo * h, h)
    return ClearanceSpec(field=f, margin=checker.inflate + IK_CLEARANCE_EXTRA,
                         body_radius=True, stride=1)


def _seeds(space, roll_t: float):
    """(roll bounds, translation, outer tension) of the seed sweep."""
    out = []
    for branch in (0.0, math.pi):
        r = (roll_t + branch + math.pi) % (2 * math.pi) - math.pi
        win = (max(space.lo[1], r - 0.35), min(space.hi[1], r + 0.35))
        if win[0] > win[1]:
            continue
        for ft in SEED_TRANSLATIONS:
            t = tuple(space.lo[4] + f * (space.hi[4] - space.lo[4]) for f in ft)
            for fo in SEED_OUTER:
                out.append((win, t, tuple(space.lo[2] + f * (space.hi[2] - space.lo[2])
                                          for f in fo)))
    return out


def search_goals(env, point: np.ndarray, tol: float) -> GoalSearch:
    """Collision-aware goals for the target ``point`` (3,) m, anatomy (see the module
    docstring). ``env``: the planning environment (``scenario``, ``space``, ``checker``,
    ``fk``, ``model``)."""
    from tacter_ctrl.ik import IKOptions, IKProblem, IKSolver

    t0 = time.perf_counter()
    sp, ck, fk = env.space, env.checker, env.fk
    solver = IKSolver(env.model, IKOptions(tol=min(tol, 1e-5), **SWEEP_IK))
    T0 = env.scenario.entry.base_pose(0.0, 0.0)
    names = sp.names
    out = GoalSearch(np.zeros((0, 5)), np.zeros(0), np.zeros(0))
    ins_hi = shaft_insertion_max(ck, sp.lo[0], sp.hi[0])
    out.insertion_max = ins_hi
    if not math.isfinite(ins_hi):
        s, _ = body_part_slack(ck, np.array([[sp.lo[0], 0, 0, 0, 0]]))
        out.tally("collides: shaft", float(s[0]))
        out.time = time.perf_counter() - t0
        return out
    p_b = np.linalg.inv(T0) @ np.append(point, 1.0)
    roll_t = math.atan2(p_b[1], p_b[0])
    free = ("tensions", "translations", "base_insertion", "base_roll")
    cands, results = [], []
    for win, t, t_out in _seeds(sp, roll_t):
        bounds = {names[0]: (sp.lo[0], ins_hi), names[1]: win, names[4]: t, names[2]: t_out}
        r = solver.solve(IKProblem.in_anatomy(point, T0, free=free, bounds=bounds))
        out.tried += 1
        if not r.success:
            out.tally("no IK solution", float(r.tip_error), best=min)
            continue
        cands.append(np.clip(fk.coords.vector(r.coordinates, names), sp.lo, sp.hi))
        results.append(r)
    Q = np.array(cands) if cands else np.zeros((0, 5))
    good = _check(out, ck, Q, point, tol)
    if not good.any() and len(Q) and CLEARANCE_TRIES > 0:
        # the least-colliding candidates, again with the clearance in the IK
        slack = body_part_slack(ck, Q)[0]
        order = np.argsort(-slack, kind="stable")[:CLEARANCE_TRIES]
        nodes = fk.to_anatomy(fk.evaluate(Q[order])[2])
        spec = ik_clearance(ck, nodes)
        bounds = {names[0]: (sp.lo[0], ins_hi), names[1]: (sp.lo[1], sp.hi[1])}
        extra = []
        for i in order:
            pb = IKProblem.in_anatomy(point, T0, free=free, bounds=bounds, clearance=spec)
            r = solver.solve(pb, warm_start=results[i])
            out.tried += 1
            if not r.success:
                out.tally("no IK solution", float(r.tip_error), best=min)
                continue
            extra.append(np.clip(fk.coords.vector(r.coordinates, names), sp.lo, sp.hi))
        if extra:
            Q2 = np.array(extra)
            good2 = _check(out, ck, Q2, point, tol)
            Q, good = np.concatenate([Q, Q2]), np.concatenate([good, good2])
    if good.any():
        slack, tip, _, _ = ck.evaluate(Q[good])
        out.q = Q[good]
        out.slack = slack
        out.tip_error = np.linalg.norm(tip - point, axis=1)
    out.time = time.perf_counter() - t0
    return out


def _check(out: GoalSearch, ck, Q: np.ndarray, point, tol) -> np.ndarray:
    """(k,) bool: valid and on target; failures tallied by body part."""
    if not len(Q):
        return np.zeros(0, bool)
    out.candidates += len(Q)
    slack, parts, at = body_part_slack(ck, Q, where=True)
    tip = ck.fk.to_anatomy(ck.fk.evaluate(Q)[0])
    err = np.linalg.norm(tip - point, axis=1)
    ok = (slack >= ck.inflate) & (err <= tol)
    for i in np.nonzero(~ok)[0]:
        if err[i] > tol:
            out.tally("no IK solution", float(err[i]), best=min)
        else:
            w = None if np.isnan(at[i, 0]) else at[i]
            out.tally(f"collides: {parts[i]}", float(slack[i]), where=w)
    return ok

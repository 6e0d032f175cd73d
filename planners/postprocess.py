"""Post-processing of a planned path: densify, verify against the exact field, time it.

* :func:`densify` (see :mod:`planners.planner`) inserts samples, linear in OMPL coordinates
  (the motion OMPL checked), until the tip moves <= :data:`VERIFY_STEP` (0.1 mm) and every
  node <= 0.5 mm between samples;
* :func:`verify` evaluates every sample's body (flexible nodes and the checked part of the
  shaft, :mod:`planners.validity`) with the exact per-structure :class:`ClearanceField`
  (not the planner's combined grid): margin slack per sample and surface gap per role;
* :mod:`planners.timing` gives sample times under the actuator limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.follow_leader import follow_leader_deviation
from planners.planner import densify
from planners.validity import MOTION_RESOLUTION, SHAFT_OUTSIDE

#: Largest tip motion between re-verified samples, m.
VERIFY_STEP = 0.1e-3
#: Shaft sampling for the dense verification, m.
SHAFT_VERIFY_STEP = 0.5e-3


@dataclass(frozen=True, eq=False)
class Verification:
    """Dense re-verification of a path (exact field, SI).

    q : (k, 5) samples;  tip, tip_base : (k, 3) m;  nodes : (k, n, 3) m anatomy;
    strokes : (k, n_t) m;  slack : (k,) m, min margin slack per sample (>= 0: clear);
    gap : dict role -> (k,) m, min surface gap d - r per role;  ok : bool
    """

    q: np.ndarray
    tip: np.ndarray
    tip_base: np.ndarray
    nodes: np.ndarray
    strokes: np.ndarray
    slack: np.ndarray
    gap: dict
    ok: bool


def dense_samples(problem, path_q: np.ndarray) -> np.ndarray:
    """Samples of the path every <= 0.1 mm of tip and <= 0.5 mm of node motion."""
    ck, sp = problem.checker, problem.space
    Q = densify(ck, path_q, MOTION_RESOLUTION, "nodes", space=sp)
    return densify(ck, Q, VERIFY_STEP, "tip", space=sp)


def verify(problem, Q: np.ndarray, chunk: int = 400) -> Verification:
    """Exact clearance of every sample: flexible nodes and the shaft inside the patient."""
    fk, field, sc = problem.fk, problem.field, problem.scenario
    tip_b, strokes, nodes_b = fk.evaluate(Q)
    nodes = fk.to_anatomy(nodes_b)
    k, n, _ = nodes.shape
    radius = fk.radius
    r_shaft = float(radius[0])
    L = problem.model.robot.tubes[0].rigid_length
    region = np.asarray(sc.clearance_region, float)
    e_p, e_d = sc.entry.point, sc.entry.direction
    roles: dict = {}
    slack = np.full(k, np.inf)
    for i0 in range(0, k, chunk):
        sl = slice(i0, min(k, i0 + chunk))
        P = nodes[sl].reshape(-1, 3)
        R = np.tile(radius, sl.stop - sl.start)
        owner = np.repeat(np.arange(sl.start, sl.stop), n)
        # shaft: from the base back along the entry line, inside the patient / corridor
        sh_pts, sh_owner = [], []
        for i in range(sl.start, sl.stop):
            ins = Q[i, 0]
            x = np.arange(ins, max(ins - L, -SHAFT_OUTSIDE) - 1e-12, -SHAFT_VERIFY_STEP)
            p = e_p + x[:, None] * e_d
            inside = np.all((p >= region[0]) & (p <= region[1]), axis=1)
            sh_pts.append(p[inside])
            sh_owner.append(np.full(int(inside.sum()), i))
        P = np.concatenate([P, *sh_pts])
        R = np.concatenate([R, np.full(len(P) - len(R), r_shaft)])
        owner = np.concatenate([owner, *sh_owner])
        pcs = field.point_clearance(P, R)
        for role, pc in pcs.items():
            g = roles.setdefault(role, np.full(k, np.inf))
            np.minimum.at(g, owner, pc.gap)
            np.minimum.at(slack, owner, pc.slack)
    over = np.any(strokes > fk.max_stroke[None, :] + 1e-9, axis=1)
    ok = bool(np.all(slack >= 0.0) and not over.any())
    return Verification(Q, fk.to_anatomy(tip_b), tip_b, nodes, strokes, slack, roles, ok)


def ftl_deviation(problem, ver: Verification) -> float:
    """Follow-the-leader deviation of a verified path, m."""
    sc = problem.scenario
    return follow_leader_deviation(ver.tip, ver.nodes, sc.entry.point, sc.entry.direction)[0]

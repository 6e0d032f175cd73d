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

from dataclasses import dataclass, field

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
    """Dense re-verification of a path (SI).

    q : (k, 5) samples;  tip, tip_base : (k, 3) m;  nodes : (k, n, 3) m anatomy;
    strokes : (k, n_t) m;  slack : (k,) m, min margin slack per sample from the field
    (grid, >= 0: clear);  gap : dict role -> (k,) m, min surface gap d - r per role (grid:
    values saturate near the 5 mm band);  structure_gap : dict name -> (k,) m, the same per
    wall / critical structure;  saturated : dict name -> (k,) bool, the sample's grid gap is
    only a lower bound (>= band - largest radius: it may be the grid's saturation);
    approaches : dict name -> Approach, the *exact* closest approach of the whole path to
    each wall / critical structure;  roles : dict role -> Approach, exact per-role minimum
    (free space: smallest slack);  points, radii, owner, arc : flat body points (m, 3), their
    radii (m,), sample index (m,) and arc length along the body from the base of the flexible
    section (m,, m; negative on the shaft);  ok : bool
    (every exact slack >= 0 and strokes within range).
    """

    q: np.ndarray
    tip: np.ndarray
    tip_base: np.ndarray
    nodes: np.ndarray
    strokes: np.ndarray
    slack: np.ndarray
    gap: dict
    ok: bool
    structure_gap: dict = field(default_factory=dict)
    saturated: dict = field(default_factory=dict)
    approaches: dict = field(default_factory=dict)
    roles: dict = field(default_factory=dict)
    points: np.ndarray | None = None
    radii: np.ndarray | None = None
    owner: np.ndarray | None = None
    arc: np.ndarray | None = None

    @property
    def min_slack(self) -> float:
        """Exact smallest margin slack over the path, m."""
        if not self.roles:
            return float(self.slack.min())
        return min(a.slack for a in self.roles.values())


def dense_samples(problem, path_q: np.ndarray) -> np.ndarray:
    """Samples of the path every <= 0.1 mm of tip and <= 0.5 mm of node motion."""
    ck, sp = problem.checker, problem.space
    Q = densify(ck, path_q, MOTION_RESOLUTION, "nodes", space=sp)
    return densify(ck, Q, VERIFY_STEP, "tip", space=sp)


def body_points(problem, Q: np.ndarray, nodes: np.ndarray):
    """Flat body points of samples Q (k, 5): flexible nodes and the shaft inside the clearance
    region (every 0.5 mm, within :data:`SHAFT_OUTSIDE` of the entry).

    Returns
    -------
    points : (m, 3) m, anatomy;  radii : (m,) m;  owner : (m,) int sample index;
    arc : (m,) m, arc length from the base of the flexible section (negative on the shaft)
    """
    fk, sc = problem.fk, problem.scenario
    k, n, _ = nodes.shape
    radius = np.asarray(fk.radius, float)
    seg = np.linalg.norm(np.diff(nodes, axis=1), axis=2)
    arc_nodes = np.concatenate([np.zeros((k, 1)), np.cumsum(seg, axis=1)], axis=1)
    L = problem.model.robot.tubes[0].rigid_length
    region = np.asarray(sc.clearance_region, float)
    e_p, e_d = sc.entry.point, sc.entry.direction
    sh_pts, sh_owner, sh_arc = [], [], []
    for i in range(k):
        ins = Q[i, 0]
        x = np.arange(ins, max(ins - L, -SHAFT_OUTSIDE) - 1e-12, -SHAFT_VERIFY_STEP)[1:]
        p = e_p + x[:, None] * e_d
        inside = np.all((p >= region[0]) & (p <= region[1]), axis=1)
        sh_pts.append(p[inside])
        sh_owner.append(np.full(int(inside.sum()), i))
        sh_arc.append(x[inside] - ins)
    points = np.concatenate([nodes.reshape(-1, 3), *sh_pts])
    radii = np.concatenate([np.tile(radius, k), np.full(len(points) - k * n, float(radius[0]))])
    owner = np.concatenate([np.repeat(np.arange(k), n), *sh_owner]).astype(int)
    arc = np.concatenate([arc_nodes.reshape(-1), *sh_arc])
    return points, radii, owner, arc


def verify(problem, Q: np.ndarray) -> Verification:
    """Clearance of every sample (flexible nodes and the shaft inside the patient): per-sample
    series from the field's grids, and the exact closest approach of the whole path to every
    structure (:func:`tacter_ctrl.anatomy.clearance.structure_approaches`)."""
    from tacter_ctrl.anatomy.clearance import (
        free_space_approach,
        lift_union,
        role_minima,
        structure_approaches,
    )

    fk, fld, sc = problem.fk, problem.field, problem.scenario
    tip_b, strokes, nodes_b = fk.evaluate(Q)
    nodes = fk.to_anatomy(nodes_b)
    k = len(Q)
    P, R, owner, arc = body_points(problem, Q, nodes)
    grid_d = {s.name: fld.distance(s.name, P) for s in sc.structures
              if s.role in ("free_space", "wall", "critical")}
    slack = np.full(k, np.inf)
    roles: dict = {}
    s_gap: dict = {}
    sat: dict = {}
    for role in ("free_space", "wall", "critical"):
        structs = sc.with_role(role)
        if not structs:
            continue
        gaps = np.stack([grid_d[s.name] - R for s in structs])
        slacks = gaps - np.array([s.margin for s in structs])[:, None]
        pick = np.argmax(slacks, 0) if role == "free_space" else np.argmin(slacks, 0)
        cols = np.arange(len(P))
        gap_p, slack_p = gaps[pick, cols], slacks[pick, cols]
        if role == "free_space" and fld.lifts:  # the union of lumens, not the best lumen
            margins = np.array([s.margin for s in structs])
            gap_p, slack_p = lift_union(gap_p, slack_p, fld.union_lift(P) - R, margins[pick])
        g = np.full(k, np.inf)
        np.minimum.at(g, owner, gap_p)
        np.minimum.at(slack, owner, slack_p)
        roles[role] = g
        if role == "free_space":
            continue
        for j, s in enumerate(structs):
            gs = np.full(k, np.inf)
            np.minimum.at(gs, owner, gaps[j])
            s_gap[s.name] = gs
            # a sample's grid gap this large may be the band's saturation, not a distance
            sat[s.name] = gs >= fld.band - float(R.max()) - 1e-9
    approaches = structure_approaches(fld, P, R, grid_d)
    exact_roles = role_minima(approaches, free_space_approach(fld, P, R, grid_d))
    over = np.any(strokes > fk.max_stroke[None, :] + 1e-9, axis=1)
    exact_ok = all(a.slack >= 0.0 for a in exact_roles.values())
    ok = bool(np.all(slack >= 0.0) and exact_ok and not over.any())
    return Verification(Q, fk.to_anatomy(tip_b), tip_b, nodes, strokes, slack, roles, ok,
                        s_gap, sat, approaches, exact_roles, P, R, owner, arc)


def ftl_deviation(problem, ver: Verification) -> float:
    """Follow-the-leader deviation of a verified path, m."""
    sc = problem.scenario
    return follow_leader_deviation(ver.tip, ver.nodes, sc.entry.point, sc.entry.direction)[0]

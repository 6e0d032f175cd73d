"""One feasibility query: the single place that calls the planning stack.

``run_query(q) -> QueryResult`` builds the planning problem of a :class:`QuerySpec` (scenario,
target point, robot variant), solves the IK goals, plans, and measures the planned path:
minimum clearance per critical structure, tip error, follow-the-leader deviation. Expected
failures (unreachable target, blocked goal, no plan in time, target outside the planning
bounds) are *outcomes*, not exceptions; anything else raises and is handled by the executor
(:mod:`planners.feasibility.execution`: retried once, then recorded as failed).

Per process, the planning environments (CasADi model, distance fields, checker) are cached by
:func:`planners.problem.build_problem` per scenario file; a robot variant gets its own
scenario file (a copy whose ``robot:`` points at the variant, in a per-user temp folder), so
the cache is keyed by scenario + robot. CasADi objects never cross a process boundary: every
worker builds its own.

Planning goes through :func:`planners.pipeline.plan` (OMPL query, shortcutting, dense
re-verification against the exact distance fields, follow-the-leader metric). Metrics:

* ``clearance_mm[name]``: min over the re-verified samples (tip steps <= 0.1 mm) of the
  distance from the flexible body (outer and exposed inner robot) to the critical structure
  minus the body radius, mm (surface gap; margins not subtracted): the exact mesh distance
  minimum over every node of every sample, also beyond the distance grids' 5 mm band (the
  grids only prune points that cannot be closest). ``min_clearance_mm`` is the smallest,
  ``closest_structure`` its structure.
* ``wall_clearance_mm``: the pipeline's minimum surface gap to walls and to the free-space
  boundary (body and shaft).
* ``tip_error_mm``: |tip - target| at the end of the plan; ``ik_tip_error_mm``: the IK's
  (best goal, or the closest approach when no IK solution reaches the target).
* ``ftl_deviation_mm``: the pipeline's follow-the-leader deviation
  (:func:`planners.follow_leader.follow_leader_deviation`).
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import socket
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from planners.feasibility.spec import QuerySpec
from tacter_ctrl.fileio import atomic_write

#: Query outcomes. ``planned`` is the only success; the last three come from the executor.
OUTCOMES = ("planned", "no_plan", "unverified", "blocked", "unreachable", "start_collides",
            "invalid_target", "error", "timeout", "crashed")
#: Status of the execution (``ok``: the query ran to an outcome).
STATUSES = ("ok", "error", "timeout", "crashed")


@dataclass(frozen=True, eq=False)
class QueryResult:
    """Outcome and metrics of one query (mm, s, deg; JSON-friendly).

    Attributes
    ----------
    query_id, scenario, target, robot : str;  target_point_mm : (3,) tuple
    status : one of :data:`STATUSES`;  outcome : one of :data:`OUTCOMES`
    reachable : bool — IK reaches the target (collisions ignored)
    goal_found : bool — a collision-free IK goal exists;  planned : bool
    planning_time_s, build_time_s, ik_time_s, wall_time_s : float
    tip_error_mm, ik_tip_error_mm, min_clearance_mm, wall_clearance_mm,
    ftl_deviation_mm : float (nan when not applicable)
    closest_structure : str or None;  clearance_mm : dict[str, float] (critical structures)
    reason : str — failure reason, or ``"solved"``
    seed, attempts : int;  worker : str (host:pid)
    detail : dict — path geometry for the report (``closest``: configuration, backbone nodes
        and closest point at the closest call; ``tip_path_mm``).
    """

    query_id: str
    scenario: str
    target: str
    robot: str
    target_point_mm: tuple
    status: str
    outcome: str
    reachable: bool = False
    goal_found: bool = False
    planned: bool = False
    planning_time_s: float = math.nan
    build_time_s: float = math.nan
    ik_time_s: float = math.nan
    wall_time_s: float = math.nan
    tip_error_mm: float = math.nan
    ik_tip_error_mm: float = math.nan
    min_clearance_mm: float = math.nan
    wall_clearance_mm: float = math.nan
    ftl_deviation_mm: float = math.nan
    closest_structure: str | None = None
    clearance_mm: dict = field(default_factory=dict)
    reason: str = ""
    seed: int = 0
    attempts: int = 1
    worker: str = ""
    detail: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def to_dict(self) -> dict:
        d = asdict(self)
        d["target_point_mm"] = list(self.target_point_mm)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> QueryResult:
        d = dict(d)
        d["target_point_mm"] = tuple(d["target_point_mm"])
        for k in ("planning_time_s", "build_time_s", "ik_time_s", "wall_time_s", "tip_error_mm",
                  "ik_tip_error_mm", "min_clearance_mm", "wall_clearance_mm",
                  "ftl_deviation_mm"):
            d[k] = math.nan if d.get(k) is None else float(d[k])
        return cls(**d)


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def failed_result(q: QuerySpec, status: str, reason: str, attempts: int = 1,
                  wall_time: float = math.nan, worker: str = "") -> QueryResult:
    """The record of a query that raised, hung or crashed its worker."""
    return QueryResult(q.query_id, q.scenario, q.target, q.robot, q.target_point_mm, status,
                       status if status in ("error", "timeout", "crashed") else "error",
                       reason=reason, seed=q.seed, attempts=attempts, wall_time_s=wall_time,
                       worker=worker)


# ------------------------------------------------------------------------ robot variants
_SCENARIO_COPIES: dict = {}


def scenario_for_robot(scenario_path: str | Path, robot_file: str | Path) -> Path:
    """The scenario file to plan with ``robot_file``.

    The scenario itself when it already names that robot; otherwise a copy (every relative
    path made absolute, ``robot:`` set to the variant) in ``$TMPDIR/tacter-feasibility-<uid>``,
    written atomically (concurrent workers are safe) and named by content.
    """
    import yaml

    from tacter_ctrl.anatomy.scenario import DERIVED_FROM_KEY, derived_copy_folder

    key = (str(scenario_path), str(robot_file))
    hit = _SCENARIO_COPIES.get(key)
    if hit is not None:
        return hit
    src = Path(scenario_path).resolve()
    robot = Path(robot_file).resolve()
    text = src.read_text()
    doc = yaml.safe_load(text)
    base = src.parent
    own = doc.get("robot")
    if own is not None and (base / str(own)).resolve() == robot:
        _SCENARIO_COPIES[key] = src
        return src
    doc["robot"] = str(robot)
    doc[DERIVED_FROM_KEY] = str(src)    # its data files stay confined to the original's folder
    for s in doc.get("structures") or []:
        if isinstance(s, dict) and "mesh" in s:
            s["mesh"] = str((base / str(s["mesh"])).resolve())
    maps = doc.get("label_maps") or {}
    for name, d in list(maps.items()):
        if isinstance(d, str):
            maps[name] = str((base / d).resolve())
        elif isinstance(d, dict):
            for k in ("file", "label_table"):
                if d.get(k):
                    d[k] = str((base / str(d[k])).resolve())
    out_text = yaml.safe_dump(doc, sort_keys=False)
    digest = hashlib.sha256((str(src) + "\0" + out_text).encode()).hexdigest()[:16]
    folder = derived_copy_folder() / digest
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "scenario.yaml"
    if not path.is_file() or path.read_text() != out_text:
        atomic_write(path, out_text, durable=False)  # a per-machine copy, remade if lost
    _SCENARIO_COPIES[key] = path
    return path


def prepare_fields(scenario_paths) -> None:
    """Build (or load) the distance-grid cache of every scenario once, in this process, so
    that workers on this machine only load it (``$TACTER_CACHE_DIR``)."""
    from tacter_ctrl.anatomy import ClearanceField, load_scenario

    for p in dict.fromkeys(str(s) for s in scenario_paths):
        ClearanceField.build(load_scenario(p))


# ------------------------------------------------------------------------------- the query
def run_query(q: QuerySpec) -> QueryResult:
    """Run one query (see the module docstring). Raises on unexpected errors only."""
    from planners.errors import PlanTargetError
    from planners.pipeline import plan
    from planners.problem import build_problem

    t0 = time.perf_counter()
    base = dict(query_id=q.query_id, scenario=q.scenario, target=q.target, robot=q.robot,
                target_point_mm=q.target_point_mm, status="ok", seed=q.seed,
                worker=worker_name())
    path = scenario_for_robot(q.scenario_path, q.robot_file)
    target = q.target_name if q.target_name is not None else np.asarray(q.target_point, float)
    try:
        pb = build_problem(path, target, goal_tolerance=q.goal_tolerance)
    except PlanTargetError as exc:
        return QueryResult(**base, outcome="invalid_target", reason=str(exc),
                           wall_time_s=time.perf_counter() - t0)
    goals = pb.goals
    if not goals.empty:
        ik_err = float(np.min(goals.tip_error))
    else:
        ik_err = closest_approach(pb)
        m = re.search(r"closest tip ([0-9.eE+-]+) mm", goals.reason)
        if m:
            ik_err = min(ik_err, float(m.group(1)) * 1e-3)
    res = plan(pb, planner=q.planner, seed=q.seed, time_limit=q.time_limit)
    common = dict(base, reachable=bool(goals.candidates > 0), goal_found=not goals.empty,
                  build_time_s=float(pb.build_time - goals.ik_time),
                  ik_time_s=float(goals.ik_time), ik_tip_error_mm=ik_err * 1e3,
                  planning_time_s=float(res.planning_time))
    if not res.success:
        reason = res.reason
        if goals.empty:
            # sealed: free space does not join the target to the entry (a closed wall)
            outcome = "blocked" if reason.startswith(("blocked", "sealed")) else "unreachable"
        elif reason.startswith("start configuration collides"):
            outcome = "start_collides"
        elif res.path is not None and res.path.success:
            outcome = "unverified"        # found, but the dense re-verification failed
        else:
            outcome = "no_plan"
        return QueryResult(**common, outcome=outcome, reason=reason,
                           wall_time_s=time.perf_counter() - t0)
    st = res.plan.stats
    m = path_metrics(pb, res.plan.trajectory.q)
    walls = [v for k, v in st.min_clearance.items() if k in ("wall", "free_space")]
    return QueryResult(**common, outcome="planned", planned=True, reason=res.reason,
                       wall_time_s=time.perf_counter() - t0,
                       tip_error_mm=float(st.goal_error) * 1e3,
                       ftl_deviation_mm=float(st.follow_leader_deviation) * 1e3,
                       wall_clearance_mm=min(walls) * 1e3 if walls else math.nan, **m)


def closest_approach(pb) -> float:
    """Tip error (m) of the IK's closest approach to the target (collisions ignored; best of
    a free and three fixed inner translations)."""
    from tacter_ctrl.ik import IKProblem, IKSolver

    sp = pb.space
    T0 = pb.scenario.entry.base_pose(0.0, 0.0)
    solver = IKSolver(pb.model)
    best = math.inf
    for frac in (None, 0.0, 0.5, 1.0):
        bounds = {"base_insertion": (sp.lo[0], sp.hi[0]), "base_roll": (sp.lo[1], sp.hi[1])}
        if frac is not None:
            t = sp.lo[4] + frac * (sp.hi[4] - sp.lo[4])
            bounds["inner_translation"] = (t, t)
        ikp = IKProblem.in_anatomy(pb.target_point, T0, free=("tensions", "translations",
                                                              "base_insertion", "base_roll"),
                                   bounds=bounds)
        best = min(best, float(solver.solve(ikp).tip_error))
    return best


def _structure_gap(field_, s, nodes: np.ndarray, radius: np.ndarray) -> tuple[float, int, int]:
    """(min gap m, sample, node) of the body (k, n, 3) to one structure: the exact mesh
    distance minimum over every node of every sample
    (:func:`tacter_ctrl.anatomy.clearance.structure_approaches`; grid values only prune)."""
    from tacter_ctrl.anatomy.clearance import structure_approaches

    k, n, _ = nodes.shape
    a = structure_approaches(field_, nodes.reshape(-1, 3), np.tile(radius, k),
                             roles=(s.role,), names=(s.name,))[s.name]
    return float(a.gap), *divmod(int(a.index), n)


def path_metrics(pb, Q: np.ndarray) -> dict:
    """Clearance per critical structure and the closest call's geometry of a densely sampled
    path Q (k, 5), SI. Returns :class:`QueryResult` fields (mm)."""
    ck, field_, sc = pb.checker, pb.field, pb.scenario
    Q = np.asarray(Q, float)
    _, tip, nodes, _ = ck.evaluate(Q)                     # (k, 3), (k, n, 3) anatomy m
    radius = np.asarray(pb.fk.radius, float)
    clearance, best = {}, (math.inf, None, 0, 0)
    for s in sc.with_role("critical"):
        gap, ks, ni = _structure_gap(field_, s, nodes, radius)
        clearance[s.name] = round(gap * 1e3, 4)
        if gap < best[0]:
            best = (gap, s.name, ks, ni)
    _, name, ks, ni = best
    k = len(Q)
    step = max(1, int(math.ceil(k / 100)))
    tip_path = np.concatenate([tip[::step], tip[-1:]])
    detail = {
        "tip_path_mm": np.round(tip_path * 1e3, 3).tolist(),
        "closest": {
            "sample": int(ks), "samples": int(k), "node": int(ni), "q": q_to_file(Q[ks]),
            "nodes_mm": np.round(nodes[ks] * 1e3, 3).tolist(),
            "radius_mm": np.round(radius * 1e3, 4).tolist(),
            "point_mm": np.round(nodes[ks, ni] * 1e3, 3).tolist(),
            "structure": name,
        },
        "final_nodes_mm": np.round(nodes[-1] * 1e3, 3).tolist(),
    }
    return dict(min_clearance_mm=best[0] * 1e3 if name else math.nan, closest_structure=name,
                clearance_mm=clearance, detail=detail)


def q_to_file(q: np.ndarray) -> dict:
    """Configuration (5,) SI -> file units (mm, deg, N)."""
    return {"base_insertion_mm": round(float(q[0]) * 1e3, 4),
            "base_roll_deg": round(math.degrees(float(q[1])), 4),
            "outer_tension_n": round(float(q[2]), 5),
            "inner_tension_n": round(float(q[3]), 5),
            "inner_translation_mm": round(float(q[4]) * 1e3, 4)}


def with_execution(r: QueryResult, attempts: int, wall_time: float) -> QueryResult:
    """``r`` with the executor's bookkeeping (attempts, wall time) filled in."""
    return replace(r, attempts=int(attempts), wall_time_s=float(wall_time))

"""The plan object and its JSON file (the one place that reads and writes plan files).

In memory everything is SI (m, rad, N, s) in the frames named per field. On disk the plan is
JSON in mm, degrees and N with unit-suffixed keys, and a ``schema_version`` that
:func:`load_plan` checks (a file of another version is refused with a clear message).

Configuration vector ``q`` (one row per trajectory sample), :data:`Q_NAMES` order::

    q[:, 0] base_insertion        m    along the entry direction
    q[:, 1] base_roll             rad  about the entry direction
    q[:, 2] outer_tension         N    outer tendon
    q[:, 3] signed_inner_tension  N    > 0: inner_left pulls, < 0: inner_right pulls
    q[:, 4] inner_translation     m    inner robot exposed beyond the outer tip

File layout (schema 1)::

    {"schema": "tacter.plan", "schema_version": 1,
     "scenario": "...", "robot_file": "...", "target": {"name": ..., "point_mm": [x, y, z]},
     "planner": "RRTConnect", "seed": 1, "success": true, "reason": null,
     "stats": {"planning_time_s": ..., "path_length_tip_mm": ..., ...},
     "trajectory": {"n_samples": n, "q_names": [...], "tendon_names": [...],
                    "axis_names": [...],
                    "t_s": [...], "base_insertion_mm": [...], "base_roll_deg": [...],
                    "outer_tension_n": [...], "signed_inner_tension_n": [...],
                    "inner_translation_mm": [...],
                    "tension_n": {tendon: [...]}, "stroke_mm": {tendon: [...]},
                    "counts": {axis: [...]}, "tip_mm": [[x, y, z], ...],
                    "tip_base_mm": [[x, y, z], ...], "min_clearance_mm": [...]}}
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from planners.errors import PlanFileError
from tacter_ctrl.fileio import atomic_write

PLAN_SCHEMA = "tacter.plan"
PLAN_SCHEMA_VERSION = 1

#: Names of the configuration coordinates (columns of ``Trajectory.q``).
Q_NAMES = ("base_insertion", "base_roll", "outer_tension", "signed_inner_tension",
           "inner_translation")
#: File key and SI -> file factor per configuration coordinate.
_Q_FILE = {"base_insertion": ("base_insertion_mm", 1e3),
           "base_roll": ("base_roll_deg", 180.0 / math.pi),
           "outer_tension": ("outer_tension_n", 1.0),
           "signed_inner_tension": ("signed_inner_tension_n", 1.0),
           "inner_translation": ("inner_translation_mm", 1e3),
           "inner_rotation": ("inner_rotation_deg", 180.0 / math.pi)}
#: Rig axes every plan carries counts for (beyond the robot file's ``rig.axes``).
BASE_AXES = ("base_insertion", "base_roll")


def _ro(a, dtype=float) -> np.ndarray:
    arr = np.array(a, dtype=dtype)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A timed actuation sequence, one row per sample (SI units).

    Attributes
    ----------
    t : (n,) float, s — sample times from 0, increasing.
    q : (n, k) float — configuration per :data:`Q_NAMES` (``q_names``; k = 5 for TACTER).
    tensions : (n, n_t) float, N — per tendon in ``tendon_names`` order.
    strokes : (n, n_t) float, m — tendon actuator strokes from the model.
    counts : dict[str, (n,) int] — motor encoder counts per rig axis (``axis_names``: the
        robot's rig axes then ``base_insertion``, ``base_roll``), from zero stroke /
        translation / insertion / roll.
    tip : (n, 3) float, m, anatomy frame.
    tip_base : (n, 3) float, m, base frame at insertion 0 and roll 0 (the model's frame).
    min_clearance : (n,) float, m — smallest margin slack (d - r - margin) over the body and
        all roles at each sample (>= 0: clear).
    q_names, tendon_names, axis_names : tuple of str
    """

    t: np.ndarray
    q: np.ndarray
    tensions: np.ndarray
    strokes: np.ndarray
    counts: dict
    tip: np.ndarray
    tip_base: np.ndarray
    min_clearance: np.ndarray
    q_names: tuple = Q_NAMES
    tendon_names: tuple = ("outer", "inner_left", "inner_right")
    axis_names: tuple = ("outer", "inner_left", "inner_right", "inner_translation",
                         "base_insertion", "base_roll")

    def __post_init__(self):
        n = len(np.asarray(self.t))
        shapes = {"q": (n, len(self.q_names)), "tensions": (n, len(self.tendon_names)),
                  "strokes": (n, len(self.tendon_names)), "tip": (n, 3), "tip_base": (n, 3),
                  "min_clearance": (n,)}
        for name, shape in shapes.items():
            a = np.asarray(getattr(self, name), float)
            if a.shape != shape:
                raise PlanFileError("<trajectory>", f"{name} must have shape {shape}, got "
                                    f"{a.shape}")
            object.__setattr__(self, name, _ro(a))
        object.__setattr__(self, "t", _ro(np.asarray(self.t, float)))
        if n and np.any(np.diff(self.t) < 0):
            raise PlanFileError("<trajectory>", "t must be non-decreasing")
        counts = {}
        for ax in self.axis_names:
            if ax not in self.counts:
                raise PlanFileError("<trajectory>", f"counts: missing axis {ax!r}")
            c = np.asarray(self.counts[ax])
            if c.shape != (n,):
                raise PlanFileError("<trajectory>", f"counts[{ax!r}] must have shape ({n},)")
            counts[ax] = _ro(np.rint(c).astype(np.int64), np.int64)
        object.__setattr__(self, "counts", counts)
        for k in ("q_names", "tendon_names", "axis_names"):
            object.__setattr__(self, k, tuple(getattr(self, k)))

    @property
    def n(self) -> int:
        """Number of samples."""
        return len(self.t)

    @property
    def duration(self) -> float:
        """Total time, s."""
        return float(self.t[-1]) if self.n else 0.0

    def column(self, name: str) -> np.ndarray:
        """(n,) configuration coordinate ``name`` (one of ``q_names``)."""
        return self.q[:, self.q_names.index(name)]


@dataclass(frozen=True)
class PlanStats:
    """Numbers reported for a plan (SI).

    planning_time : s, OMPL solve wall time;  total_time : s, whole request (IK goals,
    planning, post-processing);  path_length_tip : m, tip path length;  path_length_q :
    configuration-space length (the planner's metric);  min_clearance : dict role -> m,
    smallest surface gap d - r over the path;  min_slack : m, smallest margin slack;
    follow_leader_deviation : m, largest distance of a body point from the tip's swept path;
    validity_checks : int;  waypoints : int, after shortcutting;  verified : bool, dense
    re-verification (every 0.1 mm of tip motion) passed;  goal_error : m, tip to target at
    the end;  duration : s, trajectory time.
    """

    planning_time: float = 0.0
    total_time: float = 0.0
    path_length_tip: float = 0.0
    path_length_q: float = 0.0
    min_clearance: dict = field(default_factory=dict)
    min_slack: float = math.nan
    follow_leader_deviation: float = math.nan
    validity_checks: int = 0
    waypoints: int = 0
    verified: bool = False
    goal_error: float = math.nan
    duration: float = 0.0


@dataclass(frozen=True, eq=False)
class Plan:
    """A planned actuation sequence to a target (SI inside).

    Attributes
    ----------
    scenario : str — scenario file path.
    target_name : str — scenario target name, or ``"point"`` for an X,Y,Z target.
    target_point : (3,) float, m, anatomy frame.
    robot_file : str — robot file path.
    planner : str — OMPL planner name (``RRTConnect``, ``BITstar``, ...).
    seed : int — OMPL RNG seed.
    success : bool
    stats : PlanStats
    trajectory : Trajectory or None — None when ``success`` is False.
    reason : str or None — why planning failed (or a note).
    schema_version : int
    """

    scenario: str
    target_name: str
    target_point: np.ndarray
    robot_file: str
    planner: str
    seed: int
    success: bool
    stats: PlanStats
    trajectory: Trajectory | None = None
    reason: str | None = None
    schema_version: int = PLAN_SCHEMA_VERSION

    def __post_init__(self):
        p = np.asarray(self.target_point, float)
        if p.shape != (3,):
            raise PlanFileError("<plan>", f"target_point must have shape (3,), got {p.shape}")
        object.__setattr__(self, "target_point", _ro(p))


# ------------------------------------------------------------------------------ to / from JSON
def _mm(a) -> list:
    return (np.asarray(a, float) * 1e3).round(6).tolist()


def plan_to_dict(plan: Plan) -> dict[str, Any]:
    """JSON-ready dict of ``plan`` (mm, degrees, N)."""
    s = plan.stats
    stats = {"planning_time_s": round(s.planning_time, 6), "total_time_s": round(s.total_time, 6),
             "path_length_tip_mm": round(s.path_length_tip * 1e3, 6),
             "path_length_q": round(s.path_length_q, 9),
             "min_clearance_mm": {k: round(v * 1e3, 6) for k, v in s.min_clearance.items()},
             "min_slack_mm": _num_out(s.min_slack * 1e3),
             "follow_leader_deviation_mm": _num_out(s.follow_leader_deviation * 1e3),
             "validity_checks": int(s.validity_checks), "waypoints": int(s.waypoints),
             "verified": bool(s.verified), "goal_error_mm": _num_out(s.goal_error * 1e3),
             "duration_s": round(s.duration, 6)}
    out: dict[str, Any] = {
        "schema": PLAN_SCHEMA, "schema_version": PLAN_SCHEMA_VERSION,
        "scenario": plan.scenario, "robot_file": plan.robot_file,
        "target": {"name": plan.target_name, "point_mm": _mm(plan.target_point)},
        "planner": plan.planner, "seed": int(plan.seed), "success": bool(plan.success),
        "reason": plan.reason, "stats": stats, "trajectory": None}
    tr = plan.trajectory
    if tr is not None:
        d: dict[str, Any] = {"n_samples": tr.n, "q_names": list(tr.q_names),
                             "tendon_names": list(tr.tendon_names),
                             "axis_names": list(tr.axis_names),
                             "t_s": np.round(tr.t, 6).tolist()}
        for j, name in enumerate(tr.q_names):
            key, f = _Q_FILE[name]
            d[key] = (tr.q[:, j] * f).round(9).tolist()
        d["tension_n"] = {n: tr.tensions[:, j].round(9).tolist()
                          for j, n in enumerate(tr.tendon_names)}
        d["stroke_mm"] = {n: (tr.strokes[:, j] * 1e3).round(9).tolist()
                          for j, n in enumerate(tr.tendon_names)}
        d["counts"] = {ax: tr.counts[ax].tolist() for ax in tr.axis_names}
        d["tip_mm"] = _mm(tr.tip)
        d["tip_base_mm"] = _mm(tr.tip_base)
        d["min_clearance_mm"] = _mm(tr.min_clearance)
        out["trajectory"] = d
    return out


def _num_out(v: float):
    return None if not math.isfinite(v) else round(float(v), 6)


def _num_in(v) -> float:
    return math.nan if v is None else float(v)


def plan_from_dict(doc: dict[str, Any], source: str = "<dict>") -> Plan:
    """Inverse of :func:`plan_to_dict`; :class:`PlanFileError` on another schema or bad data."""
    if not isinstance(doc, dict) or doc.get("schema") != PLAN_SCHEMA:
        raise PlanFileError(source, f"not a tacter plan file (expected \"schema\": "
                            f"\"{PLAN_SCHEMA}\"); write one with 'tacter plan'")
    ver = doc.get("schema_version")
    if ver != PLAN_SCHEMA_VERSION:
        raise PlanFileError(source, f"plan schema version {ver!r} is not supported (this tacter "
                            f"reads version {PLAN_SCHEMA_VERSION}); re-plan with 'tacter plan' "
                            "or use the tacter release that wrote it")
    try:
        st = doc["stats"]
        stats = PlanStats(
            planning_time=float(st["planning_time_s"]), total_time=float(st["total_time_s"]),
            path_length_tip=float(st["path_length_tip_mm"]) * 1e-3,
            path_length_q=float(st["path_length_q"]),
            min_clearance={k: float(v) * 1e-3 for k, v in st["min_clearance_mm"].items()},
            min_slack=_num_in(st["min_slack_mm"]) * 1e-3,
            follow_leader_deviation=_num_in(st["follow_leader_deviation_mm"]) * 1e-3,
            validity_checks=int(st["validity_checks"]), waypoints=int(st["waypoints"]),
            verified=bool(st["verified"]), goal_error=_num_in(st["goal_error_mm"]) * 1e-3,
            duration=float(st["duration_s"]))
        tr = None
        d = doc["trajectory"]
        if d is not None:
            q_names = tuple(d["q_names"])
            cols = []
            for name in q_names:
                if name not in _Q_FILE:
                    raise PlanFileError(source, f"trajectory.q_names: unknown {name!r}")
                key, f = _Q_FILE[name]
                cols.append(np.asarray(d[key], float) / f)
            tendons = tuple(d["tendon_names"])
            axes = tuple(d["axis_names"])
            tr = Trajectory(
                t=np.asarray(d["t_s"], float), q=np.stack(cols, axis=1),
                tensions=np.stack([np.asarray(d["tension_n"][n], float) for n in tendons], 1),
                strokes=np.stack([np.asarray(d["stroke_mm"][n], float) * 1e-3
                                  for n in tendons], 1),
                counts={ax: np.asarray(d["counts"][ax], np.int64) for ax in axes},
                tip=np.asarray(d["tip_mm"], float).reshape(-1, 3) * 1e-3,
                tip_base=np.asarray(d["tip_base_mm"], float).reshape(-1, 3) * 1e-3,
                min_clearance=np.asarray(d["min_clearance_mm"], float) * 1e-3,
                q_names=q_names, tendon_names=tendons, axis_names=axes)
            if tr.n != int(d["n_samples"]):
                raise PlanFileError(source, f"trajectory.n_samples {d['n_samples']} does not "
                                    f"match the {tr.n} samples stored")
        tgt = doc["target"]
        return Plan(scenario=str(doc["scenario"]), target_name=str(tgt["name"]),
                    target_point=np.asarray(tgt["point_mm"], float) * 1e-3,
                    robot_file=str(doc["robot_file"]), planner=str(doc["planner"]),
                    seed=int(doc["seed"]), success=bool(doc["success"]), stats=stats,
                    trajectory=tr, reason=doc.get("reason"))
    except PlanFileError as exc:
        if exc.source == "<trajectory>" or exc.source == "<plan>":
            raise PlanFileError(source, exc.problem) from None
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise PlanFileError(source, f"malformed plan file ({type(exc).__name__}: {exc}); "
                            "re-plan with 'tacter plan'") from None


def save_plan(plan: Plan, path: str | Path) -> Path:
    """Write ``plan`` as JSON to ``path`` atomically (temp file + rename); returns the path."""
    return atomic_write(path, json.dumps(plan_to_dict(plan), indent=1))


def load_plan(path: str | Path) -> Plan:
    """Read a plan file written by :func:`save_plan`.

    Raises
    ------
    PlanFileError
        Missing file, invalid JSON, not a plan, or another ``schema_version``.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise PlanFileError(str(path), f"cannot read ({exc.strerror}); check the path") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanFileError(str(path), f"not valid JSON ({exc})") from None
    return plan_from_dict(doc, str(path))

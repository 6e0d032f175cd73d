"""The plan file: the one place that reads and writes plans as JSON.

In memory everything is SI (m, rad, N, s) in the frames named per field
(:mod:`tacter_ctrl.plans.types`). On disk the plan is JSON in mm, degrees and N with
unit-suffixed keys, and a ``schema_version`` that :func:`load_plan` checks (a file of another
version is refused with a clear message).

File layout (schema 1)::

    {"schema": "tacter.plan", "schema_version": 1,
     "scenario": "...", "robot_file": "...", "target": {"name": ..., "point_mm": [x, y, z]},
     "robot_file_sha256": "...", "scenario_sha256": "...",   (optional: absent in older files)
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

The ``q_names`` and their file keys are :mod:`tacter_ctrl.plans.coordinates`' names with a
unit suffix (:func:`tacter_ctrl.plans.coordinates.file_key`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from tacter_ctrl.errors import PlanFileError
from tacter_ctrl.fileio import atomic_write
from tacter_ctrl.plans.coordinates import file_key
from tacter_ctrl.plans.types import PLAN_SCHEMA_VERSION, Plan, PlanStats, Trajectory

__all__ = ["PLAN_SCHEMA", "load_plan", "plan_from_dict", "plan_to_dict", "save_plan"]

PLAN_SCHEMA = "tacter.plan"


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
        "reason": plan.reason, "robot_file_sha256": plan.robot_sha256,
        "scenario_sha256": plan.scenario_sha256, "stats": stats, "trajectory": None}
    tr = plan.trajectory
    if tr is not None:
        d: dict[str, Any] = {"n_samples": tr.n, "q_names": list(tr.q_names),
                             "tendon_names": list(tr.tendon_names),
                             "axis_names": list(tr.axis_names),
                             "t_s": np.round(tr.t, 6).tolist()}
        for j, name in enumerate(tr.q_names):
            key, f = file_key(name)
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


def _hash_in(doc: dict, key: str, source: str) -> str | None:
    v = doc.get(key)
    if v is None:
        return None
    if not (isinstance(v, str) and len(v) == 64 and all(c in "0123456789abcdef" for c in v)):
        raise PlanFileError(source, f"{key}: expected a SHA-256 hex digest or null, got {v!r}")
    return v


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
                try:
                    key, f = file_key(name)
                except ValueError:
                    raise PlanFileError(source, f"trajectory.q_names: unknown {name!r}"
                                        ) from None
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
                    trajectory=tr, reason=doc.get("reason"),
                    robot_sha256=_hash_in(doc, "robot_file_sha256", source),
                    scenario_sha256=_hash_in(doc, "scenario_sha256", source))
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

"""Planning with virtual surgery: why a target is sealed, and the smallest opening that works.

* :func:`sealed_reason` -- after a failed plan, whether free space joins the entry to the
  target at all for the robot's tip (:func:`tacter_ctrl.anatomy.edits.sealing`) and, if not,
  which closed wall seals it (named in the plan's reason).
* :func:`suggest_opening` -- the question surgeons ask: the smallest standard sphenoidotomy
  (:data:`STANDARD_OPENINGS_MM`) that makes a target reachable, found by bisection over the
  ladder (reachability grows with the opening), each step planned on a scenario copy with the
  opening declared in its ``edits:``. The answer is within one ladder step (1 mm) of the
  smallest diameter that works.
"""

from __future__ import annotations

import hashlib
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planners.errors import PlanTargetError

#: Standard sphenoidotomy diameters tried, mm (1 mm steps; 4 mm is about the robot itself).
STANDARD_OPENINGS_MM = tuple(float(d) for d in range(4, 21))

_SEALING: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def sealed_reason(problem) -> str | None:
    """A sentence naming the closed wall when the target is sealed off from the entry for the
    robot's tip radius (plus the planner's inflate) with every margin; None when free space
    joins them (then the failure is about the robot, not the anatomy)."""
    from tacter_ctrl.anatomy.edits import sealing

    key = problem.field
    per = _SEALING.setdefault(key, {})
    tkey = tuple(np.round(np.asarray(problem.target_point) * 1e6).astype(int).tolist())
    if tkey not in per:
        radius = float(np.min(problem.fk.radius)) + float(problem.checker.inflate)
        per[tkey] = sealing(problem.field, np.asarray(problem.target_point), radius)
    s = per[tkey]
    return None if s.connected else s.reason


# ------------------------------------------------------------------------ opening search
@dataclass(frozen=True)
class OpeningTrial:
    """One planned opening: diameter (mm), whether it planned, the reason, time (s)."""

    diameter_mm: float
    success: bool
    reason: str
    seconds: float


@dataclass(frozen=True)
class OpeningSuggestion:
    """Answer of :func:`suggest_opening`.

    Attributes
    ----------
    diameter_mm : float or None — smallest standard opening that plans (None: none does).
    center_mm : (3,) list — where the opening is centred (anatomy frame).
    normal : (3,) list or None — its axis (None: from the face at load).
    needed : bool — False when the target plans without any opening.
    trials : tuple of OpeningTrial — every planned opening, in the order tried.
    scenario : str or None — the scenario copy with the suggested opening declared.
    message : str — one line for people.
    """

    diameter_mm: float | None
    center_mm: list
    normal: list | None
    needed: bool
    trials: tuple = field(default_factory=tuple)
    scenario: str | None = None
    message: str = ""

    def to_dict(self) -> dict:
        return {"diameter_mm": self.diameter_mm, "center_mm": self.center_mm,
                "normal": self.normal, "needed": self.needed, "scenario": self.scenario,
                "message": self.message,
                "trials": [t.__dict__ for t in self.trials]}


def scenario_with_edits(scenario_path: str | Path, edits: list[dict], *,
                        replace: bool = False) -> Path:
    """A copy of the scenario with ``edits`` (scenario-file entries, mm) appended to its own
    (``replace``: instead of them), in tacter's private folder (named by content; its data
    files stay those of the original, :data:`~tacter_ctrl.anatomy.scenario.DERIVED_FROM_KEY`).
    """
    import yaml

    from tacter_ctrl.anatomy.scenario import DERIVED_FROM_KEY, derived_copy_folder
    from tacter_ctrl.fileio import atomic_write

    src = Path(scenario_path).resolve()
    doc = yaml.safe_load(src.read_text())
    origin = doc.get(DERIVED_FROM_KEY)
    base = src.parent if origin is None else Path(origin).parent
    if doc.get("robot") is not None:
        doc["robot"] = str((src.parent / str(doc["robot"])).resolve())
    doc[DERIVED_FROM_KEY] = str(origin or src)
    for s in doc.get("structures") or []:
        if isinstance(s, dict) and "mesh" in s:
            s["mesh"] = str((base / str(s["mesh"])).resolve())
    for name, d in list((doc.get("label_maps") or {}).items()):
        if isinstance(d, str):
            doc["label_maps"][name] = str((base / d).resolve())
        elif isinstance(d, dict):
            for k in ("file", "label_table"):
                if d.get(k):
                    d[k] = str((base / str(d[k])).resolve())
    doc["edits"] = list(edits) if replace else list(doc.get("edits") or []) + list(edits)
    text = yaml.safe_dump(doc, sort_keys=False)
    digest = hashlib.sha256((str(src) + "\0" + text).encode()).hexdigest()[:16]
    folder = derived_copy_folder() / f"edit-{digest}"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "scenario.yaml"
    if not path.is_file() or path.read_text() != text:
        atomic_write(path, text, durable=False)
    return path


def opening_site(scenario, target_point: np.ndarray, wall: str | None = None
                 ) -> tuple[np.ndarray, str]:
    """Centre (3,) m of the opening to try and the wall it opens.

    A sphenoidotomy the scenario already declares gives its centre. Otherwise the first wall
    the entry axis crosses (``wall``, or the sealing one) -- the straight line the shaft
    and the outer robot follow -- is opened there; if the axis misses it, at the wall point
    nearest the segment from the entry to the target.
    """
    for a in scenario.edits:
        if a.edit.kind == "sphenoidotomy":
            return np.asarray(a.edit.center, float), a.cut[0] if a.cut else ""
    if wall is None:
        raise PlanTargetError("no wall to open: name one (--open-wall) or declare a "
                              "sphenoidotomy in the scenario's edits:")
    from tacter_ctrl.anatomy.clearance import exact_signed_distance

    s = scenario.structure(wall)
    e = scenario.entry
    reach = float(np.linalg.norm(np.asarray(target_point) - e.point)) + 0.03
    ray = e.point + np.arange(0.0, reach, 0.1e-3)[:, None] * e.direction
    d, *_ = exact_signed_distance(s, ray)
    i = int(np.argmin(d))
    if d[i] <= s_reach_mm(s) * 1e-3:
        # the stretch of the axis within 1 mm of its deepest point: through a plate, its
        # thickness; through a natural ostium, the ostium -- its middle is the centre
        near = d <= d[i] + 1e-3
        a = b = i
        while a > 0 and near[a - 1]:
            a -= 1
        while b + 1 < len(near) and near[b + 1]:
            b += 1
        return 0.5 * (ray[a] + ray[b]), wall
    seg = e.point + np.linspace(0, 1, 2000)[:, None] * (np.asarray(target_point) - e.point)
    d, *_ = exact_signed_distance(s, seg)
    return seg[int(np.argmin(d))], wall


def s_reach_mm(structure) -> float:
    """How near the entry axis must pass a wall to open it there, mm (half its smallest
    bounding-box side, at least 5 mm)."""
    b = np.asarray(structure.bounds, float)
    return max(5.0, 0.5e3 * float(np.min(b[1] - b[0])))


def _plan_ok(scenario_path: Path, target, plan_kwargs: dict) -> tuple[bool, str]:
    from planners.pipeline import plan
    from planners.problem import build_problem

    kw = dict(plan_kwargs)
    tol = kw.pop("goal_tolerance", None)
    pb = build_problem(scenario_path, target, **({"goal_tolerance": tol} if tol else {}))
    r = plan(pb, **kw)
    return bool(r.success), str(r.reason)


def suggest_opening(scenario_path: str | Path, target, *,
                    ladder: tuple = STANDARD_OPENINGS_MM, wall: str | None = None,
                    plan_kwargs: dict | None = None,
                    reachable: Callable[[Path], tuple[bool, str]] | None = None,
                    progress=None) -> OpeningSuggestion:
    """The smallest opening of ``ladder`` (mm, increasing) that makes ``target`` plan.

    Parameters
    ----------
    scenario_path : str or Path
    target : str or (3,) float, m — a target name or an anatomy point.
    ladder : tuple of float, mm — standard diameters, increasing.
    wall : str or None — the wall to open (None: the scenario's declared sphenoidotomy, else
        the wall that seals the target, :func:`sealed_reason`).
    plan_kwargs : dict — ``planner``, ``seed``, ``time_limit``, ``goal_tolerance``.
    reachable : callable(path) -> (bool, reason) or None — the test of one opening (default:
        plan it); monotone in the diameter is assumed (a wider opening only adds free space).
    progress : callable(str) or None

    Raises
    ------
    PlanTargetError
        No wall seals the target and none was given, or the ladder is empty / unsorted.
    """
    from tacter_ctrl.anatomy import load_scenario

    say = progress or (lambda msg: None)
    ladder = tuple(float(x) for x in ladder)
    if not ladder or any(b <= a for a, b in zip(ladder[:-1], ladder[1:], strict=True)):
        raise PlanTargetError("the opening ladder must be increasing diameters in mm")
    plan_kwargs = dict(plan_kwargs or {})
    test = reachable or (lambda p: _plan_ok(p, target, plan_kwargs))
    sc = load_scenario(scenario_path)
    trials: list[OpeningTrial] = []

    def trial(path: Path, dia: float) -> bool:
        t0 = time.perf_counter()
        ok, why = test(path)
        trials.append(OpeningTrial(dia, ok, why, round(time.perf_counter() - t0, 3)))
        say(f"opening {dia:g} mm: {'plans' if ok else 'fails'} ({why})")
        return ok

    declared = [a for a in sc.edits if a.edit.kind == "sphenoidotomy"]
    if not declared:
        if trial(Path(scenario_path), 0.0):
            return OpeningSuggestion(None, [], None, False, tuple(trials), str(scenario_path),
                                     "the target plans without any opening")
        if wall is None:
            wall = _sealing_wall(scenario_path, target)
    point = _target_point(sc, target)
    center, wall = opening_site(sc, point, wall)
    normal = None

    def copy_for(dia: float) -> Path:
        if declared:  # re-size the declared opening (same centre, axis, depth)
            return _resized(scenario_path, declared[0].edit.index, dia)
        entry = {"type": "sphenoidotomy", "center_mm": [round(float(x) * 1e3, 4)
                                                         for x in center],
                 "diameter_mm": dia}  # cuts every wall the disc meets, as a declared one
        return scenario_with_edits(scenario_path, [entry])

    hi = len(ladder) - 1
    if not trial(copy_for(ladder[hi]), ladder[hi]):
        return OpeningSuggestion(None, _mm(center), normal, True, tuple(trials), None,
                                 f"no standard opening up to {ladder[hi]:g} mm makes the target "
                                 f"reachable ({trials[-1].reason})")
    lo = -1  # ladder[lo] fails (-1: not tried, taken as failing), ladder[hi] works
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if trial(copy_for(ladder[mid]), ladder[mid]):
            hi = mid
        else:
            lo = mid
    best = ladder[hi]
    where = f" in {wall!r}" if wall else ""
    msg = (f"smallest standard opening that makes the target reachable: a {best:g} mm "
           f"sphenoidotomy{where} at {_mm(center)} mm"
           + (f" ({ladder[lo]:g} mm fails)" if lo >= 0 else
              f" (the smallest tried, {ladder[0]:g} mm)"))
    return OpeningSuggestion(best, _mm(center), normal, True, tuple(trials),
                             str(copy_for(best)), msg)


def _mm(p) -> list:
    return [round(float(x) * 1e3, 3) for x in np.asarray(p, float)]


def _target_point(scenario, target) -> np.ndarray:
    if isinstance(target, str):
        return np.asarray(scenario.target(target).point, float)
    return np.asarray(target, float)


def _sealing_wall(scenario_path, target) -> str:
    from planners.problem import build_problem

    pb = build_problem(scenario_path, target)
    from tacter_ctrl.anatomy.edits import sealing

    radius = float(np.min(pb.fk.radius)) + float(pb.checker.inflate)
    s = sealing(pb.field, np.asarray(pb.target_point), radius)
    if s.connected or not s.walls:
        why = s.reason or "free space joins it to the entry"
        raise PlanTargetError(f"the target is not sealed off by one wall ({why}): an opening "
                              "will not help; name the wall to open if you disagree")
    return s.walls[0]


def _resized(scenario_path, index: int, diameter_mm: float) -> Path:
    """A copy of the scenario with its declared edit ``index`` re-sized to ``diameter_mm``."""
    import yaml

    edits = list(yaml.safe_load(Path(scenario_path).read_text()).get("edits") or [])
    edits[index] = dict(edits[index], diameter_mm=float(diameter_mm))
    return scenario_with_edits(scenario_path, edits, replace=True)


__all__ = ["STANDARD_OPENINGS_MM", "OpeningSuggestion", "OpeningTrial", "opening_site",
           "scenario_with_edits", "sealed_reason", "suggest_opening"]

"""Text summary of a scenario (``tacter scenario check``)."""

from __future__ import annotations

import numpy as np

from tacter_ctrl.anatomy.phantom import REACH_BEYOND_BASE_MM
from tacter_ctrl.anatomy.scenario import Scenario


def nearest_critical(scenario: Scenario, point: np.ndarray) -> tuple[str | None, float]:
    """Nearest critical structure to a point and the exact surface distance to it, m."""
    import trimesh

    best, best_d = None, np.inf
    for s in scenario.with_role("critical"):
        if s.is_volume:  # a label map: its voxel staircase (no surface needed)
            d = np.abs(s.volume.staircase_distance(np.asarray(point, float)[None])[0])
        else:
            _, d, _ = trimesh.proximity.closest_point(s.mesh, np.asarray(point, float)[None])
        if d[0] < best_d:
            best, best_d = s.name, float(d[0])
    return best, best_d


def in_free_space(scenario: Scenario, point: np.ndarray) -> bool:
    """True when the point lies inside any free-space structure."""
    p = np.asarray(point, float)[None]
    return any(bool(s.contains(p)[0]) for s in scenario.with_role("free_space"))


def summary_data(scenario: Scenario) -> dict:
    """The numbers of :func:`summary`, JSON-ready (lengths in mm, volumes in mm^3)."""
    e = scenario.entry
    out: dict = {"name": scenario.name, "source": str(scenario.source),
                 "coordinates": scenario.coordinates, "units": scenario.units,
                 "robot_file": None if scenario.robot_file is None else str(scenario.robot_file),
                 "bounds_mm": np.round(scenario.bounds * 1e3, 3).tolist(), "structures": [],
                 "entry": None, "targets": []}
    for s in scenario.structures:
        row = {"name": s.name, "role": s.role, "margin_mm": round(s.margin * 1e3, 6),
               "kind": "voxels" if s.is_volume else "mesh",
               "bounds_mm": np.round(s.bounds * 1e3, 3).tolist()}
        if s.is_volume:  # label map: voxels (no surface is made for a summary)
            vm = s.volume
            row.update(faces=None, watertight=None, voxels=vm.voxel_count,
                       volume_mm3=round(float(vm.voxel_count) * float(np.prod(vm.spacing)) * 1e9,
                                        3))
        else:
            m = s.mesh
            row.update(faces=len(s.faces), volume_mm3=round(abs(m.volume) * 1e9, 3),
                       watertight=bool(m.is_watertight))
        out["structures"].append(row)
    if e is not None:
        out["entry"] = {"point_mm": np.round(e.point * 1e3, 3).tolist(),
                        "direction": np.round(e.direction, 6).tolist(),
                        "roll_reference": np.round(e.roll_reference, 6).tolist(),
                        "insertion_mm": [e.insertion_range[0] * 1e3, e.insertion_range[1] * 1e3],
                        "reach_mm": e.insertion_range[1] * 1e3 + REACH_BEYOND_BASE_MM}
    for t in scenario.targets:
        name, d = nearest_critical(scenario, t.point)
        out["targets"].append({
            "name": t.name, "point_mm": np.round(t.point * 1e3, 3).tolist(),
            "from_entry_mm": (None if e is None
                              else round(float(np.linalg.norm(t.point - e.point)) * 1e3, 3)),
            "nearest_critical": name,
            "nearest_critical_mm": None if name is None else round(d * 1e3, 3),
            "in_free_space": in_free_space(scenario, t.point), "reachable": bool(t.reachable),
            "reason": t.reason or None})
    return out


def summary(scenario: Scenario) -> str:
    """Human-readable summary: structures (role, margin, volume, watertight, bounds), entry,
    targets with their distance to the nearest critical structure. Lengths in mm."""
    d = summary_data(scenario)
    lines = [f"scenario {d['name']!r} ({d['source']})",
             f"  convention {d['coordinates']}, file unit {d['units']}, robot "
             f"{d['robot_file'] or '-'}"]
    b = np.asarray(d["bounds_mm"])
    lines.append(f"  bounds mm: min {np.round(b[0], 1).tolist()} max {np.round(b[1], 1).tolist()}")
    lines.append(f"  {len(d['structures'])} structures:")
    lines.append(f"    {'name':22s} {'role':13s} {'margin':>6s} {'faces':>6s} {'volume mm3':>11s} "
                 f"{'closed':>6s}  bounds mm (min .. max)")
    for s in d["structures"]:
        lo, hi = np.round(np.asarray(s["bounds_mm"]), 1)
        faces, closed = ((f"{s['faces']:6d}", "yes" if s["watertight"] else "NO")
                         if s["kind"] == "mesh" else ("voxel", "voxel"))
        lines.append(f"    {s['name']:22s} {s['role']:13s} {s['margin_mm']:6.2f} {faces:>6s} "
                     f"{s['volume_mm3']:11.1f} {closed:>6s}  "
                     f"{lo.tolist()} .. {hi.tolist()}")
    e = d["entry"]
    if e is not None:
        lines.append(f"  entry: point {np.round(e['point_mm'], 2).tolist()} mm, direction "
                     f"{np.round(e['direction'], 4).tolist()}, roll reference "
                     f"{np.round(e['roll_reference'], 4).tolist()}, insertion "
                     f"{e['insertion_mm'][0]:g}..{e['insertion_mm'][1]:g} mm")
        lines.append(f"  targets (reach from entry <= {e['reach_mm']:g} mm assuming 60 mm of "
                     "robot beyond the base):")
    for t in d["targets"]:
        crit = (f"{t['nearest_critical_mm']:6.2f} mm to {t['nearest_critical']}"
                if t["nearest_critical"] else "no critical structure")
        free = "in free space" if t["in_free_space"] else "OUTSIDE free space"
        flag = "" if t["reachable"] else f"  [unreachable: {t['reason']}]"
        dist = "" if t["from_entry_mm"] is None else f"{t['from_entry_mm']:6.1f} mm from entry, "
        lines.append(f"    {t['name']:24s} {np.round(t['point_mm'], 1).tolist()} mm, "
                     f"{dist}{crit}, {free}{flag}")
    return "\n".join(lines)

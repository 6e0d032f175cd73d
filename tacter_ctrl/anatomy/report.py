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


def summary(scenario: Scenario) -> str:
    """Human-readable summary: structures (role, margin, volume, watertight, bounds), entry,
    targets with their distance to the nearest critical structure. Lengths in mm."""
    lines = [f"scenario {scenario.name!r} ({scenario.source})",
             f"  convention {scenario.coordinates}, file unit {scenario.units}, robot "
             f"{scenario.robot_file or '-'}"]
    b = scenario.bounds * 1e3
    lines.append(f"  bounds mm: min {np.round(b[0], 1).tolist()} max {np.round(b[1], 1).tolist()}")
    lines.append(f"  {len(scenario.structures)} structures:")
    lines.append(f"    {'name':22s} {'role':13s} {'margin':>6s} {'faces':>6s} {'volume mm3':>11s} "
                 f"{'closed':>6s}  bounds mm (min .. max)")
    for s in scenario.structures:
        lo, hi = np.round(s.bounds * 1e3, 1)
        if s.is_volume:  # label map: voxels (no surface is made for a summary)
            vm = s.volume
            vol = float(vm.mask.sum()) * float(np.prod(vm.spacing)) * 1e9
            lines.append(f"    {s.name:22s} {s.role:13s} {s.margin * 1e3:6.2f} {'voxel':>6s} "
                         f"{vol:11.1f} {'voxel':>6s}  {lo.tolist()} .. {hi.tolist()}")
            continue
        m = s.mesh
        lines.append(f"    {s.name:22s} {s.role:13s} {s.margin * 1e3:6.2f} {len(s.faces):6d} "
                     f"{abs(m.volume) * 1e9:11.1f} {'yes' if m.is_watertight else 'NO':>6s}  "
                     f"{lo.tolist()} .. {hi.tolist()}")
    e = scenario.entry
    lines.append(f"  entry: point {np.round(e.point * 1e3, 2).tolist()} mm, direction "
                 f"{np.round(e.direction, 4).tolist()}, roll reference "
                 f"{np.round(e.roll_reference, 4).tolist()}, insertion "
                 f"{e.insertion_range[0] * 1e3:g}..{e.insertion_range[1] * 1e3:g} mm")
    reach = e.insertion_range[1] * 1e3 + REACH_BEYOND_BASE_MM
    lines.append(f"  targets (reach from entry <= {reach:g} mm assuming 60 mm of robot beyond "
                 "the base):")
    for t in scenario.targets:
        name, d = nearest_critical(scenario, t.point)
        dist_entry = np.linalg.norm(t.point - e.point) * 1e3
        crit = f"{d * 1e3:6.2f} mm to {name}" if name else "no critical structure"
        free = "in free space" if in_free_space(scenario, t.point) else "OUTSIDE free space"
        flag = "" if t.reachable else f"  [unreachable: {t.reason}]"
        lines.append(f"    {t.name:24s} {np.round(t.point * 1e3, 1).tolist()} mm, "
                     f"{dist_entry:6.1f} mm from entry, {crit}, {free}{flag}")
    return "\n".join(lines)

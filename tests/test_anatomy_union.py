"""Free space is the union of its lumens (issue 18): an overlap is not a narrowing."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np
import yaml
from anatomy_fixtures import box_mesh

from tacter_ctrl.anatomy import ClearanceField, load_scenario
from tacter_ctrl.anatomy.clearance import OUTER_RADIUS
from tacter_ctrl.anatomy.io_mesh import write_mesh

ROBOTS = Path(__file__).resolve().parents[1] / "scenarios" / "robots"


def _two_boxes(folder: Path, overlap_mm: float) -> Path:
    """Two 8 x 8 mm lumens along -y, the second starting ``overlap_mm`` inside the first
    (the first runs on beyond the clearance region, where the shaft enters)."""
    folder.mkdir(parents=True, exist_ok=True)
    a_end = -20.0 - overlap_mm / 2
    b_start = -20.0 + overlap_mm / 2
    for name, (lo, hi) in {"front": ((6, a_end, 6), (14, 10, 14)),
                           "back": ((6, -45, 6), (14, b_start, 14))}.items():
        v, f = box_mesh(lo, hi)
        write_mesh(folder / f"{name}.stl", v, f)
    shutil.copy(ROBOTS / "tacter.yaml", folder / "tacter.yaml")
    doc = {"name": "two_boxes", "units": "mm", "coordinates": "RAS", "robot": "tacter.yaml",
           "structures": [{"name": "front", "role": "free_space", "mesh": "front.stl"},
                          {"name": "back", "role": "free_space", "mesh": "back.stl"}],
           "entry": {"point_mm": [10, -3, 10], "direction": [0, -1, 0],
                     "roll_reference": [0, 0, 1], "insertion_mm": [0, 30]},
           # the shaft outside the nostril is not this test's subject: the region starts
           # inside the first box
           "clearance_region_mm": {"min": [4, -48, 4], "max": [16, -1, 16]},
           "targets": [{"name": "deep", "point_mm": [10, -36, 10]}]}
    path = folder / "scenario.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_union_distance_in_a_shallow_overlap(tmp_path):
    sc = load_scenario(_two_boxes(tmp_path / "s", 1.0))
    field = ClearanceField.build(sc)
    assert field.lifts, "overlapping lumens get the union's own distance"
    p = np.array([[10e-3, -20e-3, 10e-3]])           # on the axis, in the 1 mm overlap
    best_lumen = max(field.distance(s.name, p)[0] for s in sc.with_role("free_space"))
    assert best_lumen < 0.6e-3                      # each box alone: its end face is near
    d, _ = field.role_distance("free_space", p)
    # the union's wall is the boxes' side, 4 mm away; the lift is a lower bound, short by at
    # most the inside threshold plus the offset (three half cell diagonals)
    from tacter_ctrl.anatomy.clearance import UNION_INSIDE_SPACINGS, UNION_LIFT_SPACINGS

    short = (UNION_INSIDE_SPACINGS + UNION_LIFT_SPACINGS) * field.spacing
    assert 0.0 <= 4e-3 - d[0] <= short + 1e-6
    pc = field.point_clearance(p, OUTER_RADIUS)["free_space"]
    assert pc.slack[0] > 0.5e-3
    assert best_lumen - OUTER_RADIUS - 0.5e-3 < 0      # the max of the lumens would block
    # outside both boxes the union's distance is the nearer box's (lifts never apply there)
    q = np.array([[10e-3, -20e-3, 16e-3]])
    d, _ = field.role_distance("free_space", q)
    assert abs(d[0] + 2e-3) <= 0.87 * field.spacing


def test_lift_never_opens_tissue_thinner_than_a_cell(tmp_path):
    """Two lumens 0.1 mm apart (a membrane thinner than the 0.25 mm grid) whose boxes
    overlap: the lift must not see through the membrane."""
    folder = tmp_path / "m"
    folder.mkdir()
    # a: y > -20.05 mm, b: y < -20.15 mm; their grid boxes (the lumens plus 2 mm) overlap
    for name, (lo, hi) in {"a": ((6, -20.05, 6), (14, 10, 14)),
                           "b": ((6, -45, 6), (14, -20.15, 14))}.items():
        v, f = box_mesh(lo, hi)
        write_mesh(folder / f"{name}.stl", v, f)
    doc = yaml.safe_load(_two_boxes(tmp_path / "s", 1.0).read_text())
    doc["structures"] = [{"name": "a", "role": "free_space", "mesh": "a.stl"},
                         {"name": "b", "role": "free_space", "mesh": "b.stl"}]
    doc.pop("robot")
    (folder / "scenario.yaml").write_text(yaml.safe_dump(doc))
    sc = load_scenario(folder / "scenario.yaml")
    field = ClearanceField.build(sc, cache=False)
    assert field.lifts
    ys = np.linspace(-20.3e-3, -19.9e-3, 41)
    p = np.stack([np.full_like(ys, 10e-3), ys, np.full_like(ys, 10e-3)], 1)
    d, _ = field.role_distance("free_space", p)
    # in the membrane (-20.15 .. -20.05 mm) the union's distance is <= 0 (outside both)
    membrane = (ys > -20.15e-3) & (ys < -20.05e-3)
    assert np.all(d[membrane] <= 1e-6), d[membrane]
    # everywhere the lift is a lower bound: no more than the true distance to the membrane
    true = np.maximum(ys + 20.05e-3, -20.15e-3 - ys)
    assert np.all(d <= np.maximum(true, 0) + 0.87 * field.spacing + 1e-6)


def test_union_of_two_boxes_overlapping_by_1mm_plans_through(tmp_path):
    import tacter_ctrl as tc

    path = _two_boxes(tmp_path / "s", 1.0)
    t0 = time.perf_counter()
    plan = tc.plan_to(path, "deep", time_limit=2.0)
    assert plan.success, plan.reason
    assert plan.stats.verified
    # the robot is a tube from the entry (y = -3 mm) to the tip: through the overlap
    assert np.asarray(plan.trajectory.tip)[-1, 1] < -20.5e-3
    assert plan.stats.min_slack >= 0.0
    print(f"planned in {time.perf_counter() - t0:.1f} s")

"""The approach region (issue 18): segmentations stop at the skin, the shaft does not; a
collision names the body part and where."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from anatomy_fixtures import box_mesh

from tacter_ctrl.anatomy import ScenarioError, load_scenario
from tacter_ctrl.anatomy.io_mesh import write_mesh

ROBOTS = Path(__file__).resolve().parents[1] / "scenarios" / "robots"


def _skin_scene(folder: Path, approach=None) -> Path:
    """An 8 x 8 mm airway that ends at the skin (y = 0), the entry 1 mm inside it."""
    folder.mkdir(parents=True, exist_ok=True)
    v, f = box_mesh((6, -45, 6), (14, 0, 14))
    write_mesh(folder / "airway.stl", v, f)
    shutil.copy(ROBOTS / "tacter.yaml", folder / "tacter.yaml")
    doc = {"name": "skin", "units": "mm", "coordinates": "RAS", "robot": "tacter.yaml",
           "structures": [{"name": "airway", "role": "free_space", "mesh": "airway.stl"}],
           "entry": {"point_mm": [10, -1, 10], "direction": [0, -1, 0],
                     "roll_reference": [0, 0, 1], "insertion_mm": [0, 20]},
           "targets": [{"name": "deep", "point_mm": [10, -36, 10]}]}
    if approach is not None:
        doc["approach"] = approach
    path = folder / "scenario.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_approach_block_makes_a_lumen_on_the_entry_line(tmp_path):
    sc = load_scenario(_skin_scene(tmp_path, {"length_mm": 30, "depth_mm": 4,
                                              "radius_mm": 4}))
    ap = sc.structure("approach")
    assert ap.role == "free_space"
    lo, hi = ap.bounds * 1e3
    # -1 - 4 .. -1 + 30 mm, to the voxel cubes of the region (0.2 mm)
    np.testing.assert_allclose([lo[1], hi[1]], [-5, 29], atol=0.2 + 1e-9)
    assert ap.contains(np.array([[10e-3, 20e-3, 10e-3]]))[0]
    assert not ap.contains(np.array([[10e-3, 20e-3, 14.5e-3]]))[0]
    assert sc.clearance_region[1][1] >= 29e-3      # the default region covers it


def test_approach_errors_name_the_field(tmp_path):
    with pytest.raises(ScenarioError, match=r"approach\.radius_mm"):
        load_scenario(_skin_scene(tmp_path, {"radius_mm": 0.3}))
    with pytest.raises(ScenarioError, match=r"approach\.width_mm.*unknown"):
        load_scenario(_skin_scene(tmp_path, {"width_mm": 3}))


def test_shaft_outside_the_skin_blocks_and_the_message_names_it(tmp_path):
    import tacter_ctrl as tc

    plan = tc.plan_to(_skin_scene(tmp_path / "bare"), "deep", time_limit=1.0)
    assert not plan.success
    assert "the best binds at the shaft at [10.0, " in plan.reason
    assert "outside free space 'airway'" in plan.reason


def test_declared_approach_region_plans(tmp_path):
    import tacter_ctrl as tc

    plan = tc.plan_to(_skin_scene(tmp_path / "with", {"radius_mm": 4}), "deep",
                      time_limit=2.0)
    assert plan.success, plan.reason
    assert plan.stats.verified


def test_describe_names_the_body_part_that_leaves_the_airway(tmp_path):
    from planners.problem import _environment

    env = _environment(_skin_scene(tmp_path, {"radius_mm": 4}), 0.1e-3)
    hi = env.space.hi
    # fully inserted, straight: the outer robot itself ends past the airway (y = -45 mm)
    q = np.array([hi[0], 0.0, 0.0, 0.0, hi[4]])
    slack, tip, _, _ = env.checker.evaluate(q[None])
    assert tip[0, 1] < -45e-3 and slack[0] < 0
    words = env.checker.describe(q, env.field)
    assert words.startswith("outer at [10.0, -4") and "outside free space 'airway'" in words
    # not inserted, inner robot out: the outer robot stays inside, the inner one leaves
    q = np.array([0.0, 0.0, 0.0, 0.0, hi[4]])
    words = env.checker.describe(q, env.field)
    assert words.startswith(("inner at", "tip at")), words

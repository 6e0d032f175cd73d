"""Scenario loading, the entry convention and errors for bad input."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from anatomy_fixtures import sphere_mesh, write_scene

from tacter_ctrl.anatomy import (
    ScenarioError,
    list_shipped_scenarios,
    load_scenario,
    shipped_scenario,
)
from tacter_ctrl.anatomy.io_mesh import write_mesh
from tacter_ctrl.errors import TacterError


def _edit(path, fn):
    doc = yaml.safe_load(path.read_text())
    fn(doc)
    path.write_text(yaml.safe_dump(doc))
    return path


def test_minimal_scene_loads_in_metres(tmp_path):
    sc = load_scenario(write_scene(tmp_path))
    assert sc.structure("ball").role == "critical"
    assert sc.structure("ball").margin == pytest.approx(1.5e-3)
    assert sc.structure("cavity").margin == pytest.approx(0.5e-3)
    np.testing.assert_allclose(sc.target("goal").point, [0.010, -0.050, 0.020])
    np.testing.assert_allclose(sc.entry.insertion_range, [0.0, 0.040])


def test_entry_base_pose_convention(tmp_path):
    e = load_scenario(write_scene(tmp_path)).entry
    pose = e.base_pose(0.01, 0.0)
    np.testing.assert_allclose(pose[:3, 3], e.point + 0.01 * e.direction)
    np.testing.assert_allclose(pose[:3, 2], [0, -1, 0])
    np.testing.assert_allclose(pose[:3, 0], [0, 0, 1])      # roll 0: x = roll reference
    rolled = e.base_pose(0.0, np.pi / 2)
    np.testing.assert_allclose(rolled[:3, 0], pose[:3, 1], atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rolled[:3, :3]), 1.0)


def test_shipped_scenarios_listed():
    assert {"typical", "narrow", "deviated"} <= set(list_shipped_scenarios())
    assert shipped_scenario().parent.name == "typical"
    with pytest.raises(ScenarioError, match="no shipped scenario"):
        shipped_scenario("nope")


def test_missing_scenario_file(tmp_path):
    with pytest.raises(ScenarioError, match=r"nothere\.yaml.*not found"):
        load_scenario(tmp_path / "nothere.yaml")


def test_missing_mesh_file(tmp_path):
    p = write_scene(tmp_path)
    (tmp_path / "ball.stl").unlink()
    with pytest.raises(ScenarioError, match=r"ball\.stl.*not found"):
        load_scenario(p)


def test_empty_mesh(tmp_path):
    p = write_scene(tmp_path)
    (tmp_path / "ball.obj").write_text("# nothing here\n")
    _edit(p, lambda d: d["structures"][1].update(mesh="ball.obj"))
    with pytest.raises(ScenarioError, match=r"ball\.obj.*empty"):
        load_scenario(p)


def test_nan_vertices(tmp_path):
    p = write_scene(tmp_path)
    v, f = sphere_mesh((10, -30, 20), 4)
    v[5] = np.nan
    (tmp_path / "ball.obj").write_text(
        "".join(f"v {a} {b} {c}\n" for a, b, c in v)
        + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f))
    _edit(p, lambda d: d["structures"][1].update(mesh="ball.obj"))
    with pytest.raises(ScenarioError, match=r"ball\.obj.*NaN"):
        load_scenario(p)


def test_non_watertight_wall(tmp_path):
    p = write_scene(tmp_path)
    v, f = sphere_mesh((10, -30, 5), 3)
    write_mesh(tmp_path / "open.stl", v, f[:-3])           # remove three triangles
    _edit(p, lambda d: d["structures"].append({"name": "shell", "role": "wall",
                                               "mesh": "open.stl"}))
    with pytest.raises(ScenarioError, match=r"open\.stl.*not watertight"):
        load_scenario(p)


def test_wrong_units_metres_declared_as_mm(tmp_path):
    p = write_scene(tmp_path, scale=1e-3)                  # 0.06 m scene written as numbers
    with pytest.raises(ScenarioError, match=r"units.*look like metres.*units: m"):
        load_scenario(p)


def test_wrong_units_mm_declared_as_m(tmp_path):
    p = write_scene(tmp_path, units="m")
    with pytest.raises(ScenarioError, match=r"units.*look like millimetres"):
        load_scenario(p)


def test_metres_declared_as_metres_is_fine(tmp_path):
    p = write_scene(tmp_path, scale=1e-3, units="m")
    sc = load_scenario(p)
    np.testing.assert_allclose(sc.structure("cavity").bounds[1], [0.020, 0.0, 0.040])


def test_target_inside_critical(tmp_path):
    p = write_scene(tmp_path, targets=[{"name": "bad", "point_mm": [10, -30, 20]}])
    with pytest.raises(ScenarioError, match=r"target 'bad'.*inside critical structure 'ball'"):
        load_scenario(p)


def test_target_outside_scene(tmp_path):
    p = write_scene(tmp_path, targets=[{"name": "far", "point_mm": [10, -500, 20]}])
    with pytest.raises(ScenarioError, match=r"target 'far'.*outside the scene"):
        load_scenario(p)


def test_unknown_role(tmp_path):
    p = write_scene(tmp_path)
    _edit(p, lambda d: d["structures"][1].update(role="bone"))
    with pytest.raises(ScenarioError, match=r"structures\[1\]\.role.*unknown role 'bone'"):
        load_scenario(p)


def test_unknown_key_and_unreachable_without_reason(tmp_path):
    p = write_scene(tmp_path)
    _edit(p, lambda d: d.update(colour="red"))
    with pytest.raises(ScenarioError, match="colour: unknown key"):
        load_scenario(p)
    p = write_scene(tmp_path / "b", targets=[{"name": "x", "point_mm": [10, -50, 20],
                                              "reachable": False}])
    with pytest.raises(ScenarioError, match="must say why"):
        load_scenario(p)


def test_errors_are_tacter_errors():
    assert issubclass(ScenarioError, TacterError)


def test_registration_moves_geometry(tmp_path):
    p = write_scene(tmp_path)
    _edit(p, lambda d: d.update(registration={"matrix": [[1, 0, 0, 5], [0, 1, 0, 0],
                                                         [0, 0, 1, 0], [0, 0, 0, 1]]}))
    sc = load_scenario(p, validate_targets=False)
    np.testing.assert_allclose(sc.structure("cavity").bounds[0], [0.005, -0.060, 0.0],
                               atol=1e-9)

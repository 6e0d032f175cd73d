"""Plan file: round trip, schema version, bad input to the planning problem."""

from __future__ import annotations

import json

import numpy as np
import pytest
from tolerances_plan import ROUNDTRIP

from planners.errors import PlanFileError, PlanTargetError
from tacter_ctrl.anatomy import shipped_scenario
from tacter_ctrl.errors import TacterError
from tacter_ctrl.plans import PLAN_SCHEMA_VERSION, load_plan, save_plan


@pytest.fixture(scope="module")
def result():
    from planners.pipeline import plan
    from planners.problem import build_problem

    pb = build_problem(shipped_scenario("deviated"), "sellar_face")
    r = plan(pb, seed=4)
    assert r.success
    return r


def test_round_trip(result, tmp_path):
    p = save_plan(result.plan, tmp_path / "plan.json")
    back = load_plan(p)
    a, b = result.plan.trajectory, back.trajectory
    for name in ("t", "q", "tensions", "strokes", "tip", "tip_base", "min_clearance"):
        assert np.abs(getattr(a, name) - getattr(b, name)).max() <= ROUNDTRIP * 1e3, name
    assert a.axis_names == b.axis_names and a.q_names == b.q_names
    for ax in a.axis_names:
        assert np.array_equal(a.counts[ax], b.counts[ax])
    assert back.stats.verified == result.plan.stats.verified
    assert back.stats.min_clearance.keys() == result.plan.stats.min_clearance.keys()
    assert back.target_name == "sellar_face" and back.seed == 4
    doc = json.loads(p.read_text())
    assert doc["schema_version"] == PLAN_SCHEMA_VERSION
    assert "base_insertion_mm" in doc["trajectory"] and "base_roll_deg" in doc["trajectory"]


def test_other_schema_version_is_refused(result, tmp_path):
    p = save_plan(result.plan, tmp_path / "plan.json")
    doc = json.loads(p.read_text())
    doc["schema_version"] = PLAN_SCHEMA_VERSION + 1
    p.write_text(json.dumps(doc))
    with pytest.raises(PlanFileError, match="schema version"):
        load_plan(p)
    p.write_text("{not json")
    with pytest.raises(PlanFileError, match="JSON"):
        load_plan(p)
    with pytest.raises(PlanFileError, match="cannot read"):
        load_plan(tmp_path / "missing.json")


def test_failed_plan_round_trips(tmp_path):
    from planners.pipeline import plan
    from planners.problem import build_problem

    r = plan(build_problem(shipped_scenario("typical"), "prepontine_cistern"))
    back = load_plan(save_plan(r.plan, tmp_path / "p.json"))
    assert not back.success and back.trajectory is None and "unreachable" in back.reason


def test_unknown_target_and_outside_bounds():
    from planners.problem import build_problem

    with pytest.raises(PlanTargetError, match="unknown target"):
        build_problem(shipped_scenario("typical"), "nowhere")
    with pytest.raises(PlanTargetError, match="outside the planning bounds"):
        build_problem(shipped_scenario("typical"), (0.5, 0.0, 0.0))


def test_scenario_without_entry(tmp_path):
    import yaml

    from planners.problem import build_problem

    src = shipped_scenario("typical")
    doc = yaml.safe_load(src.read_text())
    doc.pop("entry")
    for s in doc["structures"]:
        s["mesh"] = str(src.parent / s["mesh"])
    doc["robot"] = str((src.parent / doc["robot"]).resolve())
    (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(TacterError, match="entry"):
        build_problem(tmp_path / "scenario.yaml", "sphenoid_ostium")

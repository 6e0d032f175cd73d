"""Study spec, target grids, query identity, store semantics and progress (no planning)."""

import io
import math

import numpy as np
import pytest

from planners.feasibility import QueryResult, ResultStore, StudySpec, StudySpecError, grid_points
from planners.feasibility.execution import Progress
from planners.feasibility.query import failed_result, scenario_for_robot
from tacter_ctrl.anatomy import load_scenario, shipped_scenario

LONG = "scenarios/robots/tacter_long_outer.yaml"


@pytest.fixture(scope="module")
def typical():
    return load_scenario(shipped_scenario("typical"))


def test_box_grid_counts_and_corners(typical):
    p = grid_points(typical, "grid:-2,-70,30:2,-68,32:3,2,1")
    assert p.shape == (6, 3)
    assert np.allclose(p.min(0) * 1e3, [-2, -70, 31]) and np.allclose(p.max(0) * 1e3, [2, -68, 31])
    assert grid_points(typical, "grid:0,0,0:2,2,2:1").tolist() == [[1e-3, 1e-3, 1e-3]]


def test_structure_grid_inside_the_region(typical):
    s = typical.structure("sphenoid_ostium")
    p = grid_points(typical, "grid:sphenoid_ostium:1")
    assert len(p) >= 4
    assert s.mesh.nearest.signed_distance(p).min() > -1e-9     # inside (trimesh: + inside)
    d = np.abs(np.diff(np.unique(np.round(p[:, 0] * 1e3, 6))))
    assert np.allclose(d, 1.0)


@pytest.mark.parametrize("spec, msg", [
    ("grid:nope:1", "no structure 'nope'"), ("grid:sphenoid_ostium:0", "SPACING_MM"),
    ("grid:sphenoid_ostium:-1", "SPACING_MM"), ("grid:1,2:3,4,5:2", "3 comma-separated"),
    ("grid:0,0,0:1,1,1:0", "positive integer"), ("grid:a", "expected grid:")])
def test_bad_grid_specs(typical, spec, msg):
    with pytest.raises(StudySpecError, match=msg):
        grid_points(typical, spec)


def test_expand_ids_and_errors():
    a = StudySpec(scenarios=("typical", "narrow"), targets=("sellar_face",),
                  robots=("scenarios/robots/tacter.yaml", LONG))
    qa = a.expand()
    assert [(q.scenario, q.robot) for q in qa] == [
        ("typical", "tacter"), ("typical", "tacter_long_outer"), ("narrow", "tacter"),
        ("narrow", "tacter_long_outer")]
    assert len({q.query_id for q in qa}) == 4
    b = StudySpec(scenarios=("narrow", "typical"), targets=("sellar_face",),
                  robots=(LONG, "scenarios/robots/tacter.yaml"), timeout=30)
    assert {q.query_id for q in b.expand()} == {q.query_id for q in qa}   # order, timeout
    c = StudySpec(scenarios=("typical",), targets=("sellar_face",), time_limit=2.0)
    assert c.expand()[0].query_id not in {q.query_id for q in qa}
    with pytest.raises(StudySpecError, match="no target 'nope'"):
        StudySpec(scenarios=("typical",), targets=("nope",)).expand()
    with pytest.raises(StudySpecError, match="matches no file"):
        StudySpec(scenarios=("/nonexistent/*.yaml",), targets=("all",)).expand()
    with pytest.raises(StudySpecError, match="must exceed"):
        StudySpec(scenarios=("typical",), targets=("all",), time_limit=5, timeout=5)
    with pytest.raises(StudySpecError, match="listed twice"):
        StudySpec(scenarios=("typical",), targets=("sellar_face", "sellar_face")).expand()


def test_variant_scenario_copy_points_at_the_robot():
    src = shipped_scenario("typical")
    assert scenario_for_robot(src, "scenarios/robots/tacter.yaml") == src.resolve()
    copy = scenario_for_robot(src, LONG)
    assert copy != src.resolve()
    sc = load_scenario(copy)
    assert sc.robot_file.name == "tacter_long_outer.yaml"
    assert [s.content_hash for s in sc.structures] == \
        [s.content_hash for s in load_scenario(src).structures]


def test_store_is_append_only_and_resumable(tmp_path):
    q1, q2 = StudySpec(scenarios=("typical",), targets=("sellar_face,sphenoid_ostium",)).expand()
    with ResultStore(tmp_path) as st:
        run = st.begin_run({"x": 1}, [q1, q2])
        ok = QueryResult(q1.query_id, q1.scenario, q1.target, q1.robot, q1.target_point_mm, "ok",
                         "planned", planned=True, clearance_mm={"pituitary": 2.0},
                         min_clearance_mm=2.0)
        st.append(ok, run)
        st.append(failed_result(q2, "timeout", "too slow", 2), run)
        assert st.finished() == {q1.query_id, q2.query_id}
        assert st.finished(retry_failed=True) == {q1.query_id}
        st.append(failed_result(q2, "error", "again", 2), run)
    with ResultStore(tmp_path, readonly=True) as st:
        res = {r.query_id: r for r in st.results()}
        assert res[q2.query_id].reason == "again"            # the latest record wins
        assert len(st.raw_rows()) == 3
        back = res[q1.query_id]
        assert back.clearance_mm == {"pituitary": 2.0} and back.planned
        assert math.isnan(back.tip_error_mm)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "results.sqlite").write_text("not a database")
    with pytest.raises(Exception, match="results store"):
        ResultStore(tmp_path / "other")


def test_progress_line_has_rate_and_eta():
    buf = io.StringIO()
    p = Progress(10, skipped=2, stream=buf, every=0)
    p.update(6, 1, force=True)
    p.finish()
    line = buf.getvalue().splitlines()[-1]
    assert line.startswith("feasibility: 6/10 (60%, 2 already done), 1 failed")
    assert "queries/min" in line and "ETA" in line

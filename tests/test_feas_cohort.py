"""Cohort study (issue 18): 20 generated people x 3 sinus targets, closed sphenoid face vs a
standard 12 mm sphenoidotomy, on 2 workers. Default run: the study's expansion and its
reachability table (no planning). Slow tier: the whole study, planned."""

from __future__ import annotations

import pytest

from planners.feasibility.cohort import COHORT_TARGETS, reachability, write_cohort_study
from planners.feasibility.query import QueryResult


def test_cohort_study_expands_to_people_targets_and_openings(tmp_path):
    spec = write_cohort_study(tmp_path, count=2, seed=4)
    queries = spec.expand()
    assert len(queries) == 2 * 2 * len(COHORT_TARGETS)
    names = sorted({q.scenario for q in queries})
    assert names == [f"cohort_{i:02d}_{o}" for i in range(2)
                     for o in ("closed", "sphenoidotomy12")]
    assert len({q.query_id for q in queries}) == len(queries)
    # the same person twice: the closed and opened copies differ only by the declared edit
    from tacter_ctrl.anatomy import load_scenario

    closed = load_scenario(tmp_path / "phantoms" / "cohort_01_closed" / "scenario.yaml")
    opened = load_scenario(tmp_path / "phantoms" / "cohort_01_sphenoidotomy12" /
                           "scenario.yaml")
    assert not closed.edits and [a.edit.kind for a in opened.edits] == ["sphenoidotomy"]
    assert opened.edits[0].edit.diameter == pytest.approx(12e-3)
    same = {s.name for s in closed.structures} & {s.name for s in opened.structures}
    untouched = same - set(opened.edits[0].cut)
    for n in untouched:
        assert closed.structure(n).content_hash == opened.structure(n).content_hash, n


def _result(scenario, target, planned):
    return QueryResult(query_id=f"{scenario}/{target}", scenario=scenario, target=target,
                       robot="tacter", target_point_mm=(0.0, 0.0, 0.0), status="ok",
                       outcome="planned" if planned else "blocked", planned=planned)


def test_reachability_table_counts_people_per_opening():
    rs = [_result("cohort_00_closed", "sphenoid_sinus_center", False),
          _result("cohort_01_closed", "sphenoid_sinus_center", False),
          _result("cohort_00_sphenoidotomy12", "sphenoid_sinus_center", True),
          _result("cohort_01_sphenoidotomy12", "sphenoid_sinus_center", False),
          _result("typical", "sphenoid_sinus_center", True)]   # not a cohort scenario
    t = reachability(rs)
    assert t == {"closed": {"sphenoid_sinus_center": (0, 2)},
                 "sphenoidotomy12": {"sphenoid_sinus_center": (1, 2)}}


@pytest.mark.slow
@pytest.mark.timeout(5400)
def test_cohort_of_twenty_on_two_workers(tmp_path):
    """The acceptance study: closed faces seal the sinus targets in every person; the standard
    opening makes them reachable in most."""
    from planners.feasibility.cohort import run_cohort

    s = run_cohort(tmp_path, count=20, seed=0, workers=2, report=False)
    assert set(s.table) == {"closed", "sphenoidotomy12"}
    for o in s.table.values():
        assert {t: n for t, (_, n) in o.items()} == {t: 20 for t in COHORT_TARGETS}
    for t in ("sphenoid_sinus_center", "sellar_face"):
        assert s.table["closed"][t][0] == 0, t           # sealed: nothing gets through
        assert s.table["sphenoidotomy12"][t][0] >= 10, (t, s.lines())
    assert (tmp_path / "reachability.csv").is_file()

"""End to end through the CLI on a local process pool of two workers; a re-run skips
everything. Default run: one phantom x two targets (planned, unreachable) x two
robot variants (integration). Slow tier: the acceptance study, two phantoms x six targets x
two robot variants."""

import csv
import sqlite3

import pytest
from tolerances_feas import PLANNED_TARGETS, SINUS_BOX, TIME_LIMIT

from planners.feasibility import ResultStore
from tacter_ctrl.cli.main import main

ROBOTS = ("scenarios/robots/tacter.yaml", "scenarios/robots/tacter_long_outer.yaml")


FULL = (("typical", "narrow"), ("all", SINUS_BOX))
SMALL = (("typical",), ("sphenoid_ostium,prepontine_cistern",))


def _argv(out, scenarios, targets):
    argv = ["feasibility", "--scenarios", *scenarios]
    for t in targets:
        argv += ["--targets", t]
    argv += ["--workers", "2", "--time-limit", str(TIME_LIMIT), "--timeout", "90", "--quiet",
             "-o", str(out)]
    for r in ROBOTS:
        argv += ["--robot", r]
    return argv


@pytest.fixture(scope="module", params=[
    pytest.param(SMALL, id="small", marks=pytest.mark.integration),
    pytest.param(FULL, id="acceptance", marks=pytest.mark.slow)])
def study(request, tmp_path_factory):
    scenarios, targets = request.param
    out = tmp_path_factory.mktemp("feas_study")
    argv = _argv(out, scenarios, targets)
    assert main(argv) == 0
    n_targets = 6 if "all" in targets else 2   # all: 4 shipped targets + 2 box points
    return out, argv, scenarios, len(scenarios) * n_targets * len(ROBOTS)


def test_every_query_recorded_with_metrics(study):
    out, _, scenarios, n = study
    with ResultStore(out, readonly=True) as st:
        res = st.results()
    assert len(res) == n
    assert {(r.scenario, r.robot) for r in res} == {
        (s, r) for s in scenarios for r in ("tacter", "tacter_long_outer")}
    assert any(r.target == "prepontine_cistern" for r in res)
    assert any(r.planned for r in res)
    assert all(r.status == "ok" for r in res), [r.reason for r in res if not r.ok]
    for r in res:
        if r.target == "prepontine_cistern":
            assert r.outcome == "unreachable" and not r.planned
            assert r.ik_tip_error_mm > 5.0
            assert "unreachable" in r.reason
        if r.target in PLANNED_TARGETS:
            assert r.outcome == "planned", (r.scenario, r.target, r.robot, r.reason)
        if r.planned:
            assert r.reachable and r.goal_found
            # the search's own time, within the query's wall time (a direct motion needs no
            # search, so the planner's TIME_LIMIT does not bound it; wall bounds are not tested)
            assert 0 < r.planning_time_s <= r.wall_time_s
            assert r.tip_error_mm <= 0.5 + 1e-6
            assert 0.0 <= r.ftl_deviation_mm < 10.0
            assert set(r.clearance_mm) >= {"pituitary", "carotid_left", "carotid_right"}
            assert r.min_clearance_mm == pytest.approx(min(r.clearance_mm.values()), abs=1e-3)
            assert r.closest_structure in r.clearance_mm
            # the margins the planner keeps: critical 1.5 mm
            assert r.min_clearance_mm >= 1.5 - 0.05
            assert len(r.detail["closest"]["nodes_mm"]) > 10
    # the two workers both took part
    assert len({r.worker for r in res}) == 2


def test_report_csv_and_store(study):
    out, _, scenarios, n = study
    html = (out / "report.html").read_text()
    for name in scenarios:
        assert (out / "figures" / f"reachability_{name}.png").stat().st_size > 10_000
        assert f"reachability_{name}.png" in html
        assert (out / "figures" / f"closest_{name}_1.png").is_file()
    assert "tacter_long_outer" in html and "Summary per robot variant" in html
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert len(rows) == n
    con = sqlite3.connect(out / "results.sqlite")
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_rerun_skips_finished(study, capsys):
    out, argv, _, n = study
    with ResultStore(out, readonly=True) as st:
        before = st.raw_rows()
    assert main(argv + ["--no-report"]) == 0
    assert f"{n} already done, 0 run now" in capsys.readouterr().out
    with ResultStore(out, readonly=True) as st:
        assert st.raw_rows() == before
        assert len(st.runs()) == 2

"""A query that raises, hangs or kills its worker is retried once, then recorded with its
reason; the study completes. The faults wrap the real query function (module-level, so the
spawned workers can import them)."""

import os
import time

import pytest
from tolerances_feas import HANG_TIMEOUT, TIME_LIMIT

from planners.feasibility import (
    InlineBackend,
    LocalBackend,
    ResultStore,
    StudySpec,
    run_queries,
    run_query,
    run_study,
)


def faulty_query(q):
    """sellar_face raises, sphenoid_sinus_center sleeps (native wait), prepontine_cistern
    kills its worker process; the rest is the real query."""
    if q.target == "sellar_face":
        raise RuntimeError("injected failure")
    if q.target == "sphenoid_sinus_center":
        time.sleep(600)
    if q.target == "prepontine_cistern":
        os._exit(3)
    return run_query(q)


def busy_query(q):
    """sellar_face spins in Python forever (soft deadline); the rest is the real query."""
    if q.target == "sellar_face":
        while True:
            sum(range(1000))
    return run_query(q)


def _spec(targets, timeout=HANG_TIMEOUT):
    return StudySpec(scenarios=("typical",), targets=targets, time_limit=TIME_LIMIT,
                     timeout=timeout)


def test_raise_hang_and_crash_on_the_process_pool(tmp_path):
    spec = _spec(("all",))
    backend = LocalBackend(2)
    t0 = time.perf_counter()
    try:
        s = run_study(spec, tmp_path, backend=backend, query_fn=faulty_query, progress=False,
                      report=False)
    finally:
        backend.close()
    assert time.perf_counter() - t0 < 120
    with ResultStore(tmp_path, readonly=True) as st:
        res = {r.target: r for r in st.results()}
        attempts = st.attempts()
    assert s.ran == 4 and s.failed == 3
    ok = res["sphenoid_ostium"]
    assert ok.status == "ok" and ok.outcome == "planned" and ok.attempts <= 2
    err = res["sellar_face"]
    assert (err.status, err.outcome, err.attempts) == ("error", "error", 2)
    assert "RuntimeError: injected failure" in err.reason and "test_feas_faults" in err.reason
    hang = res["sphenoid_sinus_center"]
    assert (hang.status, hang.attempts) == ("timeout", 2)
    assert f"{HANG_TIMEOUT:g} s" in hang.reason
    crash = res["prepontine_cistern"]
    assert (crash.status, crash.attempts) == ("crashed", 2)
    assert "worker process died" in crash.reason
    # one retried attempt per faulty query (a query in flight when a worker dies is retried
    # alone; a bystander that then succeeds keeps its record "ok")
    faulty = {res[t].query_id for t in ("sellar_face", "sphenoid_sinus_center",
                                       "prepontine_cistern")}
    retried = [qid for qid, _, _, _, _ in attempts]
    assert faulty <= set(retried) and len(set(retried)) == len(retried)
    assert {k for qid, _, _, k, _ in attempts if qid == err.query_id} == {"error"}


def test_python_hang_hits_the_soft_deadline_inline(tmp_path):
    from planners.feasibility.query import prepare_fields


    spec = _spec(("sellar_face,sphenoid_ostium",), timeout=HANG_TIMEOUT)
    prepare_fields([q.scenario_path for q in spec.expand()])
    with ResultStore(tmp_path) as st:
        s = run_queries(spec.expand(), st, InlineBackend(), query_fn=busy_query, retries=0,
                        progress=False)
        res = {r.target: r for r in st.results()}
    assert s.ran == 2
    assert res["sellar_face"].status == "timeout" and res["sellar_face"].attempts == 1
    assert res["sellar_face"].wall_time_s == pytest.approx(HANG_TIMEOUT, abs=1.0)
    assert res["sphenoid_ostium"].outcome == "planned"

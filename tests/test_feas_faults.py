"""A query that raises, hangs or kills its worker is retried once, then recorded with its
reason; the study completes. These tests are about the execution machinery (retries,
deadlines, dead workers), so the healthy queries run a stand-in that answers at once; the real
query under faults runs in the slow tier, and the real query on a pool in
``test_feas_study.py``. The query functions are module-level, so spawned workers import them."""

import functools
import os
import time

import pytest
from tolerances_feas import FAULT_TIMEOUT, HANG_TIMEOUT, POOL_FAULT_TIMEOUT, TIME_LIMIT

from planners.feasibility import (
    InlineBackend,
    LocalBackend,
    ResultStore,
    StudySpec,
    run_queries,
    run_query,
    run_study,
)
from planners.feasibility.query import QueryResult, worker_name


def standin_query(q):
    """A healthy query that answers at once (what the machinery sees of a real one)."""
    return QueryResult(q.query_id, q.scenario, q.target, q.robot, q.target_point_mm, "ok",
                       "planned", reachable=True, goal_found=True, planned=True,
                       reason="solved", seed=q.seed, worker=worker_name())


def _faults(q):
    """sellar_face raises, sphenoid_sinus_center sleeps (native wait), prepontine_cistern
    kills its worker process."""
    if q.target == "sellar_face":
        raise RuntimeError("injected failure")
    if q.target == "sphenoid_sinus_center":
        time.sleep(600)
    if q.target == "prepontine_cistern":
        os._exit(3)


def with_faults(faults, healthy, q):
    """``faults(q)`` (raises, hangs or dies for the faulty targets), then ``healthy(q)``."""
    faults(q)
    return healthy(q)


#: the faults above; the rest answers at once, or is the real query (picklable partials of
#: module-level functions, for the process pool)
faulty_query = functools.partial(with_faults, _faults, standin_query)
faulty_real_query = functools.partial(with_faults, _faults, run_query)


def busy_query(q):
    """sellar_face spins in Python forever (soft deadline); the rest answers at once."""
    if q.target == "sellar_face":
        while True:
            sum(range(1000))
    return standin_query(q)


def busy_real_query(q):
    """sellar_face spins in Python forever (soft deadline); the rest is the real query."""
    if q.target == "sellar_face":
        while True:
            sum(range(1000))
    return run_query(q)


def _spec(targets, timeout=HANG_TIMEOUT):
    return StudySpec(scenarios=("typical",), targets=targets, time_limit=TIME_LIMIT,
                     timeout=timeout)


def _pool_study(tmp_path, query_fn, timeout):
    spec = _spec(("all",), timeout=timeout)
    backend = LocalBackend(2)
    t0 = time.perf_counter()
    try:
        s = run_study(spec, tmp_path, backend=backend, query_fn=query_fn, progress=False,
                      report=False)
    finally:
        backend.close()
    assert time.perf_counter() - t0 < 12 * timeout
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
    assert f"{timeout:g} s" in hang.reason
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


def test_raise_hang_and_crash_on_the_process_pool(tmp_path):
    _pool_study(tmp_path, faulty_query, POOL_FAULT_TIMEOUT)


@pytest.mark.slow
def test_raise_hang_and_crash_beside_real_queries_on_the_process_pool(tmp_path):
    _pool_study(tmp_path, faulty_real_query, HANG_TIMEOUT)


def _soft_deadline(tmp_path, query_fn, timeout):
    spec = _spec(("sellar_face,sphenoid_ostium",), timeout=timeout)
    if query_fn is busy_real_query:
        from planners.feasibility.query import prepare_fields

        prepare_fields([q.scenario_path for q in spec.expand()])
    with ResultStore(tmp_path) as st:
        s = run_queries(spec.expand(), st, InlineBackend(), query_fn=query_fn, retries=0,
                        progress=False)
        res = {r.target: r for r in st.results()}
    assert s.ran == 2
    assert res["sellar_face"].status == "timeout" and res["sellar_face"].attempts == 1
    assert res["sellar_face"].wall_time_s == pytest.approx(timeout, abs=1.0)
    assert res["sphenoid_ostium"].outcome == "planned"


def test_python_hang_hits_the_soft_deadline_inline(tmp_path):
    _soft_deadline(tmp_path, busy_query, FAULT_TIMEOUT)


@pytest.mark.slow
def test_python_hang_hits_the_soft_deadline_beside_a_real_query(tmp_path):
    _soft_deadline(tmp_path, busy_real_query, HANG_TIMEOUT)

"""The Dask path: join an in-process LocalCluster (loopback) by address; a raising query is
recorded and a Python hang in a Dask worker thread hits its deadline (healthy queries: an
instant stand-in in the default run, the real planner under -m slow), and one real query runs
through the ``--scheduler`` path."""

import functools
import time

import pytest
from test_feas_faults import standin_query, with_faults
from tolerances_feas import FAULT_TIMEOUT, TIME_LIMIT

from planners.feasibility import ResultStore, StudySpec, run_query, run_study
from planners.feasibility.execution import DaskBackend, make_backend


def _dask_faults(q):
    if q.target == "sellar_face":
        raise ValueError("injected dask failure")
    if q.target == "prepontine_cistern":
        while True:           # pure-Python hang inside a worker thread; it sleeps so that
            time.sleep(0.005)  # the real queries in the other thread keep the GIL's time


dask_faults = functools.partial(with_faults, _dask_faults, standin_query)
dask_faults_real = functools.partial(with_faults, _dask_faults, run_query)


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                      host="127.0.0.1",
                      dashboard_address=None) as c:
        yield c


def _dask_study(cluster, tmp_path, monkeypatch, query_fn, timeout):
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster.scheduler_address)
    backend = make_backend(workers=2)            # the environment variable wins
    assert isinstance(backend, DaskBackend) and backend.slots == 2
    spec = StudySpec(scenarios=("typical",), targets=("all",), time_limit=TIME_LIMIT,
                     timeout=timeout)
    t0 = time.perf_counter()
    try:
        s = run_study(spec, tmp_path, backend=backend, query_fn=query_fn, progress=False,
                      report=False)
    finally:
        backend.close()
    assert time.perf_counter() - t0 < 8 * timeout
    assert (s.ran, s.failed) == (4, 2)
    with ResultStore(tmp_path, readonly=True) as st:
        res = {r.target: r for r in st.results()}
    for t in ("sphenoid_ostium", "sphenoid_sinus_center"):
        assert res[t].outcome == "planned" and res[t].status == "ok"
    assert res["sellar_face"].status == "error" and res["sellar_face"].attempts == 2
    assert "ValueError: injected dask failure" in res["sellar_face"].reason
    assert res["prepontine_cistern"].status == "timeout"
    assert res["prepontine_cistern"].attempts == 2
    assert s.executor.startswith(f"dask {cluster.scheduler_address}")


def test_study_on_a_dask_cluster(cluster, tmp_path, monkeypatch):
    _dask_study(cluster, tmp_path, monkeypatch, dask_faults, FAULT_TIMEOUT)


@pytest.mark.slow
def test_study_with_real_queries_on_a_dask_cluster(cluster, tmp_path, monkeypatch):
    # 12 s per query: generous for a real query on a loaded 2-core machine, short enough that
    # the hang's two attempts fit the budget.
    _dask_study(cluster, tmp_path, monkeypatch, dask_faults_real, 12.0)


def test_scheduler_flag_reaches_the_cluster(cluster, tmp_path):
    spec = StudySpec(scenarios=("typical",), targets=("sphenoid_ostium",),
                     time_limit=TIME_LIMIT, timeout=60)
    s = run_study(spec, tmp_path, scheduler=cluster.scheduler_address, progress=False,
                  report=False)
    assert (s.ran, s.planned) == (1, 1)

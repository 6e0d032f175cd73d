"""Feasibility-study throughput: queries per minute with 1 and 2 local workers, and the
per-query overhead of the executor against calling the planner directly.

Queries: the typical phantom, a 4 x 2 x 2 grid of targets in the sphenoid sinus plus its
three named targets (19 real planning queries: IK goals, RRTConnect, shortcutting, dense
re-verification, metrics). Every worker is warmed first (its planning environment built), so
the rates are steady-state; the one-off cost of a worker (spawn + environment) is printed
apart. Usage: ``python benchmarks/bench_feasibility.py [--time-limit S]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

os.environ.setdefault("TACTER_CODEGEN", "0")
os.environ.setdefault("MPLBACKEND", "Agg")

POLL_NOTE = "driver poll 0.2 s"
TARGETS = ("sphenoid_ostium,sphenoid_sinus_center,sellar_face",
           "grid:-4,-74,28:4,-66,34:4,2,2")


def warm(q):
    """Build the planning environment in a worker (then hold it a moment so that every
    worker of the pool gets one warm-up task)."""
    from planners.feasibility.query import run_query

    t0 = time.perf_counter()
    run_query(q)
    time.sleep(1.5)
    return time.perf_counter() - t0 - 1.5


def noop_query(q):
    """A query that does no planning: measures dispatch, pickling, IPC and the store."""
    from planners.feasibility.query import QueryResult

    return QueryResult(q.query_id, q.scenario, q.target, q.robot, q.target_point_mm, "ok",
                       "planned", planned=True)


def timed_run(queries, backend, tmp, query_fn=None) -> float:
    from planners.feasibility import ResultStore, run_queries

    with ResultStore(tmp) as st:
        t0 = time.perf_counter()
        kw = {} if query_fn is None else {"query_fn": query_fn}
        s = run_queries(queries, st, backend, progress=False, **kw)
        dt = time.perf_counter() - t0
        bad = [r.reason for r in st.results() if not r.ok]
    if s.ran != len(queries) or bad:
        raise SystemExit(f"benchmark run incomplete: {s}, {bad[:3]}")
    return dt


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--time-limit", type=float, default=2.0)
    args = ap.parse_args(argv)
    from planners.feasibility import LocalBackend, StudySpec
    from planners.feasibility.query import prepare_fields, run_query

    spec = StudySpec(scenarios=("typical",), targets=TARGETS, time_limit=args.time_limit,
                     timeout=120)
    queries = spec.expand()
    n = len(queries)
    prepare_fields({q.scenario_path for q in queries})
    print(f"{n} queries (typical phantom, RRTConnect, time limit {args.time_limit:g} s), "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} (other work on the "
          "machine lowers the 2-worker rate)", flush=True)

    # direct: the query function in this process, environment warm
    run_query(queries[0])
    t_direct = []
    t0 = time.perf_counter()
    for q in queries:
        t1 = time.perf_counter()
        run_query(q)
        t_direct.append(time.perf_counter() - t1)
    direct = time.perf_counter() - t0
    print(f"direct (run_query in this process): {direct:.2f} s, "
          f"{60 * n / direct:.1f} queries/min, median {statistics.median(t_direct):.3f} s/query",
          flush=True)

    rates = {}
    walls = {}
    for w in (1, 2):
        backend = LocalBackend(w)
        try:
            t0 = time.perf_counter()
            futs = [backend.submit(warm, queries[0]) for _ in range(w)]
            builds = [f.result() for f in futs]
            start = time.perf_counter() - t0
            with tempfile.TemporaryDirectory() as tmp:
                dt = timed_run(queries, backend, tmp)
            if w == 1:
                with tempfile.TemporaryDirectory() as tmp:
                    t_noop = timed_run(queries, backend, tmp, query_fn=noop_query) / n
        finally:
            backend.close()
        rates[w], walls[w] = 60 * n / dt, dt
        print(f"{w} worker{'s' if w > 1 else ''}: {dt:.2f} s, {rates[w]:.1f} queries/min "
              f"(worker start-up + first query {start:.1f} s, first query "
              f"{max(builds):.2f} s, not timed)", flush=True)
    overhead = (walls[1] - direct) / n
    print(f"scaling 2 vs 1 worker: {rates[2] / rates[1]:.2f}x (target >= 1.7x)")
    print(f"executor overhead per query (1 worker vs direct): {overhead * 1e3:+.1f} ms "
          f"({100 * overhead / (direct / n):+.1f} % of a {direct / n:.3f} s query; planning "
          "times vary from run to run)")
    print(f"dispatch overhead per query (no-op query through the 1-worker pool, store write "
          f"included, {POLL_NOTE}): {t_noop * 1e3:.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())

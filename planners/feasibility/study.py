"""A whole study: expand, prepare the distance-grid cache, run, export, report."""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

from planners.feasibility.execution import StudySummary, make_backend, run_queries
from planners.feasibility.query import prepare_fields, run_query
from planners.feasibility.spec import StudySpec
from planners.feasibility.store import ResultStore

#: Columns of ``results.csv`` (mm, s).
CSV_COLUMNS = ("scenario", "target", "robot", "target_x_mm", "target_y_mm", "target_z_mm",
               "status", "outcome", "reachable", "goal_found", "planned", "planning_time_s",
               "min_clearance_mm", "closest_structure", "wall_clearance_mm", "tip_error_mm",
               "ik_tip_error_mm", "ftl_deviation_mm", "attempts", "wall_time_s", "reason",
               "query_id")


def run_study(spec: StudySpec, out_dir: str | Path, *, workers: int | None = None,
              scheduler: str | None = None, backend=None, query_fn=run_query, retries: int = 1,
              retry_failed: bool = False, progress: bool = True, report: bool = True,
              closest: int = 3, stop_after: int | None = None) -> StudySummary:
    """Run (or resume) a study into ``out_dir``: ``results.sqlite``, ``results.csv`` and,
    with ``report``, ``report.html`` + ``figures/``.

    Parameters
    ----------
    spec : StudySpec
    out_dir : folder (created)
    workers : local worker processes (None: one per CPU; 0: in this process)
    scheduler : Dask scheduler address (default ``$DASK_SCHEDULER_ADDRESS``; wins over
        ``workers``)
    backend : an :class:`~planners.feasibility.execution.Backend` to use instead.
    query_fn : picklable callable(QuerySpec) -> QueryResult.
    retries, retry_failed, progress, stop_after : see
        :func:`~planners.feasibility.execution.run_queries`.
    closest : closest calls rendered in the report.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    queries = spec.expand()
    with ResultStore(out) as store:
        finished = store.finished(retry_failed=retry_failed)
        todo = [q for q in queries if q.query_id not in finished]
        if todo:
            prepare_fields(sorted({q.scenario_path for q in todo}))
        own = backend is None
        if own and todo:
            backend = make_backend(workers, scheduler)
        elif own:
            from planners.feasibility.execution import InlineBackend

            backend = InlineBackend()
        try:
            summary = run_queries(queries, store, backend, query_fn=query_fn, retries=retries,
                                  retry_failed=retry_failed, progress=progress,
                                  spec=spec.to_dict(), stop_after=stop_after)
        finally:
            if own:
                backend.close()
        results = store.results({q.query_id for q in queries})
    write_csv(results, out / "results.csv")
    if report:
        from planners.feasibility.report import write_report

        write_report(out, queries=queries, closest=closest)
    return summary


def _fmt(v):
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.6g}"
    if isinstance(v, bool):
        return int(v)
    return "" if v is None else v


def write_csv(results, path: str | Path) -> Path:
    """Latest results as CSV (atomic write)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for r in results:
            d = r.to_dict()
            x, y, z = r.target_point_mm
            d.update(target_x_mm=x, target_y_mm=y, target_z_mm=z)
            w.writerow([_fmt(d.get(c)) for c in CSV_COLUMNS])
    os.replace(tmp, path)
    return path

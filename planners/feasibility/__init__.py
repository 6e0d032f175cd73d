"""Offline feasibility studies: scenarios x targets x robot variants, planned at scale.

Public API

- :class:`StudySpec` (what to study) -> :meth:`StudySpec.expand` -> :class:`QuerySpec` s
- :func:`run_query` (one query: the only place that calls the planning stack) ->
  :class:`QueryResult`
- :func:`run_study` (expand, run or resume into a folder, CSV, report) -> :class:`StudySummary`
- :class:`ResultStore` (append-only SQLite store), :func:`make_backend` (local process pool,
  Dask cluster, inline), :func:`run_queries` (the driver: retries, time limits, progress)
- :func:`write_report` (HTML + PNGs)

CLI: ``tacter feasibility`` (:mod:`tacter_ctrl.cli.cmd_feasibility`).
"""

from __future__ import annotations

from planners.feasibility.errors import FeasibilityError, StoreError, StudySpecError
from planners.feasibility.execution import (
    Backend,
    DaskBackend,
    InlineBackend,
    LocalBackend,
    StudySummary,
    make_backend,
    run_queries,
)
from planners.feasibility.query import OUTCOMES, QueryResult, run_query
from planners.feasibility.spec import QuerySpec, StudySpec, grid_points
from planners.feasibility.store import ResultStore
from planners.feasibility.study import run_study, write_csv

__all__ = [
    "OUTCOMES", "Backend", "DaskBackend", "FeasibilityError", "InlineBackend", "LocalBackend",
    "QueryResult", "QuerySpec", "ResultStore", "StoreError", "StudySpec", "StudySpecError",
    "StudySummary", "grid_points", "make_backend", "run_queries", "run_query", "run_study",
    "write_csv", "write_report",
]


def __getattr__(name: str):
    if name == "write_report":
        from planners.feasibility.report import write_report

        return write_report
    raise AttributeError(name)

"""Crash-safe, append-only results store (SQLite, write-ahead log).

One file ``DIR/results.sqlite``. Rows are only ever inserted, one transaction per row, with
``journal_mode=WAL`` and ``synchronous=FULL``: a study killed at any instant leaves every
committed row intact and no partial row. Only the study driver writes (one process).

Schema (version :data:`SCHEMA_VERSION`)
---------------------------------------
``meta(key TEXT PRIMARY KEY, value TEXT)``
    ``schema_version``, ``created_utc``.
``runs(run_id INTEGER PRIMARY KEY, started_utc, host, spec_json, n_queries, executor)``
    One row per invocation of the study.
``queries(query_id TEXT PRIMARY KEY, spec_json)``
    Every query a run asked for (:class:`~planners.feasibility.spec.QuerySpec` as JSON).
``results(row_id INTEGER PRIMARY KEY, query_id, run_id, finished_utc, status, outcome,
scenario, target, robot, reachable, goal_found, planned, planning_time_s, min_clearance_mm,
closest_structure, tip_error_mm, ftl_deviation_mm, reason, attempts, result_json)``
    The final record of a query (:class:`~planners.feasibility.query.QueryResult` in
    ``result_json``; the other columns are copies for SQL queries). A query is *finished* when
    it has a row; the latest row of a query wins (``--retry-failed`` appends a new one).
``attempts(attempt_id INTEGER PRIMARY KEY, query_id, run_id, attempt, kind, reason, worker,
utc)``
    Failed attempts that were retried (error, timeout, crashed worker).
"""

from __future__ import annotations

import json
import math
import socket
import sqlite3
import time
from pathlib import Path

from planners.feasibility.errors import StoreError
from planners.feasibility.query import QueryResult

SCHEMA_VERSION = 1
STORE_NAME = "results.sqlite"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT);
CREATE TABLE IF NOT EXISTS runs (run_id INTEGER PRIMARY KEY AUTOINCREMENT, started_utc TEXT,
    host TEXT, spec_json TEXT, n_queries INTEGER, executor TEXT);
CREATE TABLE IF NOT EXISTS queries (query_id TEXT PRIMARY KEY, spec_json TEXT);
CREATE TABLE IF NOT EXISTS results (row_id INTEGER PRIMARY KEY AUTOINCREMENT,
    query_id TEXT NOT NULL, run_id INTEGER, finished_utc TEXT, status TEXT, outcome TEXT,
    scenario TEXT, target TEXT, robot TEXT, reachable INTEGER, goal_found INTEGER,
    planned INTEGER, planning_time_s REAL, min_clearance_mm REAL, closest_structure TEXT,
    tip_error_mm REAL, ftl_deviation_mm REAL, reason TEXT, attempts INTEGER,
    result_json TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS results_query ON results (query_id);
CREATE TABLE IF NOT EXISTS attempts (attempt_id INTEGER PRIMARY KEY AUTOINCREMENT,
    query_id TEXT, run_id INTEGER, attempt INTEGER, kind TEXT, reason TEXT, worker TEXT,
    utc TEXT);
"""


def _utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _num(x):
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else x


def _json_default(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _dumps(d: dict) -> str:
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return json.dumps(clean(d), default=_json_default, sort_keys=True)


class ResultStore:
    """The results store of one study folder.

    Parameters
    ----------
    path : str or Path — the SQLite file, or a folder (``results.sqlite`` inside it).
    readonly : bool — open an existing store for reading (reports).
    """

    def __init__(self, path: str | Path, readonly: bool = False):
        p = Path(path)
        if p.is_dir() or (not p.suffix and not p.exists()):
            p = p / STORE_NAME
        self.path = p
        if readonly:
            if not p.is_file():
                raise StoreError(f"{p}: no results store here (run the study first)")
            self.conn = sqlite3.connect(f"file:{p}?mode=ro", uri=True, timeout=30)
        else:
            p.parent.mkdir(parents=True, exist_ok=True)
            self.conn = sqlite3.connect(str(p), timeout=30)
            try:
                self.conn.execute("PRAGMA journal_mode=WAL")
                self.conn.execute("PRAGMA synchronous=FULL")
                with self.conn:
                    self.conn.executescript(_SCHEMA)
                    self.conn.execute("INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)",
                                      (str(SCHEMA_VERSION),))
                    self.conn.execute("INSERT OR IGNORE INTO meta VALUES ('created_utc', ?)",
                                      (_utc(),))
            except sqlite3.DatabaseError as exc:
                raise StoreError(f"{p}: not a usable results store ({exc}); move it away or "
                                 "choose another -o folder") from exc
        try:
            row = self.conn.execute("SELECT value FROM meta WHERE key='schema_version'")\
                .fetchone()
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{p}: not a results store ({exc})") from exc
        if row is None or int(row[0]) != SCHEMA_VERSION:
            raise StoreError(f"{p}: results store schema {row and row[0]} is not "
                             f"{SCHEMA_VERSION}; use a new -o folder")

    # --------------------------------------------------------------------------- writing
    def begin_run(self, spec: dict, queries, executor: str = "") -> int:
        """Record a run and the queries it asks for; returns the run id."""
        with self.conn:
            cur = self.conn.execute(
                "INSERT INTO runs (started_utc, host, spec_json, n_queries, executor) "
                "VALUES (?, ?, ?, ?, ?)",
                (_utc(), socket.gethostname(), _dumps(spec), len(queries), executor))
            self.conn.executemany("INSERT OR IGNORE INTO queries VALUES (?, ?)",
                                  [(q.query_id, _dumps(q.to_dict())) for q in queries])
        return int(cur.lastrowid)

    def append(self, r: QueryResult, run_id: int | None = None) -> None:
        """Append the final record of a query (one committed transaction)."""
        with self.conn:
            self.conn.execute(
                "INSERT INTO results (query_id, run_id, finished_utc, status, outcome, scenario,"
                " target, robot, reachable, goal_found, planned, planning_time_s,"
                " min_clearance_mm, closest_structure, tip_error_mm, ftl_deviation_mm, reason,"
                " attempts, result_json) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (r.query_id, run_id, _utc(), r.status, r.outcome, r.scenario, r.target, r.robot,
                 int(r.reachable), int(r.goal_found), int(r.planned), _num(r.planning_time_s),
                 _num(r.min_clearance_mm), r.closest_structure, _num(r.tip_error_mm),
                 _num(r.ftl_deviation_mm), r.reason, r.attempts, _dumps(r.to_dict())))

    def log_attempt(self, query_id: str, run_id: int | None, attempt: int, kind: str,
                    reason: str, worker: str = "") -> None:
        """Record a failed attempt that will be retried."""
        with self.conn:
            self.conn.execute("INSERT INTO attempts (query_id, run_id, attempt, kind, reason, "
                              "worker, utc) VALUES (?,?,?,?,?,?,?)",
                              (query_id, run_id, attempt, kind, reason, worker, _utc()))

    # --------------------------------------------------------------------------- reading
    def finished(self, retry_failed: bool = False) -> set[str]:
        """Query ids with a final record (with ``retry_failed``: only those whose latest
        record has status ``ok``)."""
        if not retry_failed:
            return {r[0] for r in self.conn.execute("SELECT DISTINCT query_id FROM results")}
        rows = self.conn.execute(
            "SELECT query_id, status FROM results WHERE row_id IN "
            "(SELECT MAX(row_id) FROM results GROUP BY query_id)")
        return {q for q, s in rows if s == "ok"}

    def results(self, query_ids=None) -> list[QueryResult]:
        """Latest record of every finished query (optionally only of ``query_ids``), in
        insertion order."""
        rows = self.conn.execute(
            "SELECT query_id, result_json FROM results WHERE row_id IN "
            "(SELECT MAX(row_id) FROM results GROUP BY query_id) ORDER BY row_id").fetchall()
        keep = None if query_ids is None else set(query_ids)
        return [QueryResult.from_dict(json.loads(js)) for q, js in rows
                if keep is None or q in keep]

    def raw_rows(self) -> list[tuple]:
        """Every results row (row_id, query_id, run_id, result_json) in order."""
        return self.conn.execute("SELECT row_id, query_id, run_id, result_json FROM results "
                                 "ORDER BY row_id").fetchall()

    def attempts(self) -> list[tuple]:
        """(query_id, run_id, attempt, kind, reason) of every retried attempt."""
        return self.conn.execute("SELECT query_id, run_id, attempt, kind, reason FROM attempts "
                                 "ORDER BY attempt_id").fetchall()

    def runs(self) -> list[tuple]:
        return self.conn.execute("SELECT run_id, started_utc, n_queries, executor FROM runs "
                                 "ORDER BY run_id").fetchall()

    def query_specs(self) -> dict[str, dict]:
        return {q: json.loads(js) for q, js in
                self.conn.execute("SELECT query_id, spec_json FROM queries")}

    def count(self) -> int:
        return int(self.conn.execute("SELECT COUNT(DISTINCT query_id) FROM results")
                   .fetchone()[0])

    def close(self) -> None:
        self.conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

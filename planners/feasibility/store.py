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

Damage is refused, never reset: an existing file that is empty (0 bytes), not SQLite, fails
``PRAGMA quick_check`` or any later read raises :class:`StoreError` with the fix -- move the
file away (the study starts over), or :func:`rebuild_from_csv` (``tacter feasibility
--rebuild``), which keeps the damaged file as ``results.sqlite.damaged-<UTC>`` and makes a new
store from ``results.csv`` (the rows the last finished run exported; their path geometry for
the report's 3D views is not in the CSV).
"""

from __future__ import annotations

import csv
import functools
import json
import math
import os
import socket
import sqlite3
import time
from pathlib import Path

from planners.feasibility.errors import StoreError
from planners.feasibility.query import QueryResult

SCHEMA_VERSION = 1
STORE_NAME = "results.sqlite"
CSV_NAME = "results.csv"
_SQLITE_MAGIC = b"SQLite format 3\x00"


def _fix(p: Path) -> str:
    return (f"move it away (mv {p} {p}.bad) to start the study over, or rebuild it from "
            f"{p.with_name(CSV_NAME)} with --rebuild")


def _guard(method):
    """Turn an SQLite or JSON failure inside a store method into a one-line StoreError."""

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except sqlite3.DatabaseError as exc:   # also OperationalError (undecodable text)
            raise StoreError(f"{self.path}: the results store is damaged "
                             f"({' '.join(str(exc).split())[:120]}): {_fix(self.path)}") from None
        except (ValueError, KeyError, TypeError) as exc:     # a row whose JSON is garbled
            raise StoreError(f"{self.path}: the results store holds a damaged row "
                             f"({type(exc).__name__}: {str(exc)[:100]}): {_fix(self.path)}"
                             ) from None

    return wrapper


def check_store_file(p: Path) -> None:
    """Refuse an existing store file that is empty, not SQLite or fails ``quick_check``."""
    size = p.stat().st_size
    if size == 0:
        raise StoreError(f"{p}: the results store is empty (0 bytes), so it was truncated or "
                         f"overwritten; it is not reset silently: {_fix(p)}")
    with open(p, "rb") as fh:
        magic = fh.read(len(_SQLITE_MAGIC))
    if magic != _SQLITE_MAGIC:
        raise StoreError(f"{p}: not an SQLite results store (first bytes {magic[:8]!r}): "
                         f"{_fix(p)}")
    try:
        conn = sqlite3.connect(f"file:{p}?mode=ro", uri=True, timeout=30)
        try:
            rows = conn.execute("PRAGMA quick_check").fetchall()
        finally:
            conn.close()
    except sqlite3.DatabaseError as exc:
        raise StoreError(f"{p}: the results store is damaged ({exc}): {_fix(p)}") from None
    if [r[0] for r in rows] != ["ok"]:
        raise StoreError(f"{p}: the results store is damaged (quick_check: "
                         f"{' '.join(str(rows[0][0]).split())[:120]}): {_fix(p)}")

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
        if p.exists():
            check_store_file(p)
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
                raise StoreError(f"{p}: not a usable results store ({exc}): {_fix(p)}"
                                 ) from None
        try:
            row = self.conn.execute("SELECT value FROM meta WHERE key='schema_version'")\
                .fetchone()
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{p}: not a results store ({exc}): {_fix(p)}") from None
        if row is None or int(row[0]) != SCHEMA_VERSION:
            raise StoreError(f"{p}: results store schema {row and row[0]} is not "
                             f"{SCHEMA_VERSION}; use a new -o folder")

    # --------------------------------------------------------------------------- writing
    @_guard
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

    @_guard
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

    @_guard
    def log_attempt(self, query_id: str, run_id: int | None, attempt: int, kind: str,
                    reason: str, worker: str = "") -> None:
        """Record a failed attempt that will be retried."""
        with self.conn:
            self.conn.execute("INSERT INTO attempts (query_id, run_id, attempt, kind, reason, "
                              "worker, utc) VALUES (?,?,?,?,?,?,?)",
                              (query_id, run_id, attempt, kind, reason, worker, _utc()))

    # --------------------------------------------------------------------------- reading
    @_guard
    def finished(self, retry_failed: bool = False) -> set[str]:
        """Query ids with a final record (with ``retry_failed``: only those whose latest
        record has status ``ok``)."""
        if not retry_failed:
            return {r[0] for r in self.conn.execute("SELECT DISTINCT query_id FROM results")}
        rows = self.conn.execute(
            "SELECT query_id, status FROM results WHERE row_id IN "
            "(SELECT MAX(row_id) FROM results GROUP BY query_id)")
        return {q for q, s in rows if s == "ok"}

    @_guard
    def results(self, query_ids=None) -> list[QueryResult]:
        """Latest record of every finished query (optionally only of ``query_ids``), in
        insertion order."""
        rows = self.conn.execute(
            "SELECT query_id, result_json FROM results WHERE row_id IN "
            "(SELECT MAX(row_id) FROM results GROUP BY query_id) ORDER BY row_id").fetchall()
        keep = None if query_ids is None else set(query_ids)
        return [QueryResult.from_dict(json.loads(js)) for q, js in rows
                if keep is None or q in keep]

    @_guard
    def raw_rows(self) -> list[tuple]:
        """Every results row (row_id, query_id, run_id, result_json) in order."""
        return self.conn.execute("SELECT row_id, query_id, run_id, result_json FROM results "
                                 "ORDER BY row_id").fetchall()

    @_guard
    def attempts(self) -> list[tuple]:
        """(query_id, run_id, attempt, kind, reason) of every retried attempt."""
        return self.conn.execute("SELECT query_id, run_id, attempt, kind, reason FROM attempts "
                                 "ORDER BY attempt_id").fetchall()

    @_guard
    def runs(self) -> list[tuple]:
        return self.conn.execute("SELECT run_id, started_utc, n_queries, executor FROM runs "
                                 "ORDER BY run_id").fetchall()

    @_guard
    def query_specs(self) -> dict[str, dict]:
        return {q: json.loads(js) for q, js in
                self.conn.execute("SELECT query_id, spec_json FROM queries")}

    @_guard
    def count(self) -> int:
        return int(self.conn.execute("SELECT COUNT(DISTINCT query_id) FROM results")
                   .fetchone()[0])

    def close(self) -> None:
        self.conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def rebuild_from_csv(out_dir: str | Path) -> tuple[Path | None, int]:
    """Replace a damaged ``DIR/results.sqlite`` by a new store made from ``DIR/results.csv``.

    The damaged file (and its ``-wal`` / ``-shm``) is kept as ``results.sqlite.damaged-<UTC>``.
    Each CSV row becomes a results row (mm, s as in the CSV; fields the CSV does not hold --
    build and IK times, per-structure clearances, seed, worker, path geometry -- are left
    empty), so a resumed study does not rerun those queries.

    Returns
    -------
    (path of the kept damaged file, None when there was no store; rows restored)

    Raises
    ------
    StoreError
        No CSV, a CSV without the ``query_id`` column, or a store that is not damaged.
    """
    from planners.feasibility.query import QueryResult

    out = Path(out_dir)
    store = out / STORE_NAME
    src = out / CSV_NAME
    if not src.is_file():
        raise StoreError(f"{src}: no results.csv to rebuild the store from; move {store} away "
                         "to start the study over")
    if store.exists():
        try:
            check_store_file(store)
            with ResultStore(store, readonly=True) as s:
                s.results()
        except StoreError:
            pass
        else:
            raise StoreError(f"{store}: the results store is not damaged; --rebuild only "
                             "replaces a damaged store (it would lose the path geometry)")
    with open(src, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if rows and "query_id" not in rows[0]:
        raise StoreError(f"{src}: no query_id column: not a tacter results.csv")

    def num(v):
        return math.nan if v in ("", None) else float(v)

    results = []
    for i, row in enumerate(rows, 2):
        try:
            results.append(QueryResult(
                query_id=row["query_id"], scenario=row["scenario"], target=row["target"],
                robot=row["robot"],
                target_point_mm=(num(row["target_x_mm"]), num(row["target_y_mm"]),
                                 num(row["target_z_mm"])),
                status=row["status"], outcome=row["outcome"],
                reachable=row["reachable"] == "1", goal_found=row["goal_found"] == "1",
                planned=row["planned"] == "1", planning_time_s=num(row["planning_time_s"]),
                wall_time_s=num(row["wall_time_s"]), tip_error_mm=num(row["tip_error_mm"]),
                ik_tip_error_mm=num(row["ik_tip_error_mm"]),
                min_clearance_mm=num(row["min_clearance_mm"]),
                wall_clearance_mm=num(row["wall_clearance_mm"]),
                ftl_deviation_mm=num(row["ftl_deviation_mm"]),
                closest_structure=row["closest_structure"] or None, reason=row["reason"],
                attempts=int(row["attempts"] or 1), detail={"rebuilt_from_csv": True}))
        except (KeyError, ValueError) as exc:
            raise StoreError(f"{src}: line {i}: cannot read ({type(exc).__name__}: {exc}); "
                             "fix or remove the line") from None
    kept = None
    if store.exists():
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        kept = store.with_name(f"{STORE_NAME}.damaged-{stamp}")
        for suffix in ("", "-wal", "-shm"):
            side = Path(f"{store}{suffix}")
            if side.exists():
                os.replace(side, f"{kept}{suffix}")
    tmp = out / f".{STORE_NAME}.{os.getpid()}.rebuild"
    for suffix in ("", "-wal", "-shm"):
        Path(f"{tmp}{suffix}").unlink(missing_ok=True)
    with ResultStore(tmp) as new:
        run_id = new.begin_run({"rebuilt_from": str(src), "damaged_store": str(kept or "")}, [],
                               "rebuild")
        for r in results:
            new.append(r, run_id)
        new.conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    Path(f"{tmp}-wal").unlink(missing_ok=True)
    Path(f"{tmp}-shm").unlink(missing_ok=True)
    os.replace(tmp, store)
    return kept, len(results)

"""Results-store corruption (issue 19, finding 7): a 0-byte or damaged results.sqlite is
refused with the fix -- never silently reset, never an sqlite3 traceback -- and --rebuild makes
a new store from results.csv."""

from __future__ import annotations

import math
import random
import sqlite3

import pytest
import yaml
from anatomy_fixtures import write_scene

from planners.feasibility.errors import StoreError
from planners.feasibility.query import QueryResult
from planners.feasibility.store import STORE_NAME, ResultStore, rebuild_from_csv
from planners.feasibility.study import write_csv
from tacter_ctrl.cli.main import main
from tacter_ctrl.robot_file import default_robot_path

N_ROWS = 40


def _result(i: int) -> QueryResult:
    ok = i % 5 != 0
    return QueryResult(
        query_id=f"q{i:04d}", scenario="s", target=f"t{i}", robot="tacter",
        target_point_mm=(float(i), -2.0 * i, 0.5), status="ok" if ok else "error",
        outcome="planned" if ok else "error", reachable=ok, goal_found=ok, planned=ok,
        planning_time_s=0.1 * i, min_clearance_mm=1.0 + i / 7 if ok else math.nan,
        closest_structure="ball" if ok else None, reason="solved" if ok else "boom",
        detail={"tip_path_mm": [[i, j, 0.0] for j in range(30)]})


@pytest.fixture
def study_dir(tmp_path):
    """A study folder with a healthy store of N_ROWS results and its results.csv."""
    d = tmp_path / "study"
    with ResultStore(d) as s:
        run = s.begin_run({"test": True}, [])
        for i in range(N_ROWS):
            s.append(_result(i), run)
        s.conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        results = s.results()
    write_csv(results, d / "results.csv")
    return d


def _one_line(rc, err, *needles):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], (n, lines[0])


def test_empty_store_is_refused_not_reset(study_dir, tmp_path, capsys):
    store = study_dir / STORE_NAME
    store.write_bytes(b"")
    for readonly in (False, True):
        with pytest.raises(StoreError, match=r"empty \(0 bytes\).*--rebuild"):
            ResultStore(study_dir, readonly=readonly)
    assert store.stat().st_size == 0                  # left as it was
    _one_line(main(["feasibility", "--report-only", "-o", str(study_dir)]),
              capsys.readouterr().err, "0 bytes", "move it away", "--rebuild")
    # the run path refuses it too (before: every query was silently run again, rc 0)
    scene = write_scene(tmp_path / "scene")
    doc = yaml.safe_load(scene.read_text())
    doc["robot"] = str(default_robot_path())
    scene.write_text(yaml.safe_dump(doc))
    rc = main(["feasibility", "--scenarios", str(scene), "--targets", "goal", "--workers", "0",
               "--quiet", "--no-report", "-o", str(study_dir)])
    _one_line(rc, capsys.readouterr().err, "0 bytes")
    assert store.stat().st_size == 0


def test_every_damaged_page_is_refused_or_harmless(study_dir, capsys):
    """4 KiB of garbage over each page in turn: the store either refuses it (StoreError, one
    line from the CLI) or every result reads back exactly; never an sqlite3 exception."""
    store = study_dir / STORE_NAME
    pristine = store.read_bytes()
    with ResultStore(study_dir, readonly=True) as s:
        expected = [r.to_dict() for r in s.results()]
    page = 4096
    n_pages = len(pristine) // page
    assert n_pages >= 8
    refused = 0
    for k in range(n_pages):
        rng = random.Random(k)
        data = bytearray(pristine)
        data[k * page:(k + 1) * page] = bytes(rng.randrange(256) for _ in range(page))
        store.write_bytes(bytes(data))
        for name in ("-wal", "-shm"):
            (study_dir / f"{STORE_NAME}{name}").unlink(missing_ok=True)
        try:
            with ResultStore(study_dir, readonly=True) as s:
                got = [r.to_dict() for r in s.results()]
                s.attempts(), s.runs(), s.query_specs()
        except StoreError as exc:
            assert "move it away" in str(exc) and "--rebuild" in str(exc)
            refused += 1
            continue
        except sqlite3.Error as exc:        # pragma: no cover - the bug this guards
            pytest.fail(f"page {k}: raw sqlite3 error {exc!r}")
        assert got == expected, f"page {k} damaged silently"
    assert refused >= n_pages // 2
    # and through the CLI, for the last refused case of both paths
    data = bytearray(pristine)
    data[3 * page:4 * page] = bytes(page)
    store.write_bytes(bytes(data))
    _one_line(main(["feasibility", "--report-only", "-o", str(study_dir)]),
              capsys.readouterr().err, "damaged")
    with pytest.raises(StoreError, match="damaged"):
        ResultStore(study_dir)


def test_rebuild_from_csv(study_dir, capsys):
    store = study_dir / STORE_NAME
    # a healthy store is not replaced
    with pytest.raises(StoreError, match="not damaged"):
        rebuild_from_csv(study_dir)
    store.write_bytes(store.read_bytes()[:4096] + bytes(4096) * 3)   # damaged
    damaged = store.read_bytes()
    assert main(["feasibility", "--rebuild", "--report-only", "-o", str(study_dir)]) == 0
    out = capsys.readouterr().out
    assert f"{N_ROWS} results" in out and "damaged store kept as" in out
    kept = [p for p in study_dir.iterdir() if p.name.startswith(f"{STORE_NAME}.damaged-")
            and not p.name.endswith(("-wal", "-shm"))]
    assert len(kept) == 1 and kept[0].read_bytes() == damaged
    with ResultStore(study_dir, readonly=True) as s:
        got = {r.query_id: r for r in s.results()}
        assert s.finished() == {f"q{i:04d}" for i in range(N_ROWS)}   # a resume skips them
    assert len(got) == N_ROWS
    for i in range(N_ROWS):
        want, r = _result(i), got[f"q{i:04d}"]
        assert (r.status, r.outcome, r.planned, r.reason, r.target) == \
            (want.status, want.outcome, want.planned, want.reason, want.target)
        assert r.target_point_mm == pytest.approx(want.target_point_mm)
        if math.isnan(want.min_clearance_mm):
            assert math.isnan(r.min_clearance_mm)
        else:
            assert r.min_clearance_mm == pytest.approx(want.min_clearance_mm, rel=1e-5)
    # no CSV: nothing to rebuild from, said so
    (study_dir / "results.csv").unlink()
    store.write_bytes(b"")
    with pytest.raises(StoreError, match="no results.csv"):
        rebuild_from_csv(study_dir)

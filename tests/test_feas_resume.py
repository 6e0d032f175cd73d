"""Kill a study midway (SIGKILL of the CLI and its workers), re-run it: only the remaining
queries run, the finished records are untouched, the store is consistent."""

import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest
from tolerances_feas import SINUS_BOX, TIME_LIMIT

from planners.feasibility import ResultStore, StudySpec, run_study


def _count(path) -> int:
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=5)
        try:
            return con.execute("SELECT COUNT(DISTINCT query_id) FROM results").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def _kill_and_resume(tmp_path, targets, kill_after):
    cmd = [sys.executable, "-m", "tacter_ctrl.cli.main", "feasibility", "--scenarios",
           "typical", *[a for t in targets for a in ("--targets", t)], "--workers", "1",
           "--time-limit", str(TIME_LIMIT), "--timeout", "90", "--no-report", "--quiet",
           "-o", str(tmp_path)]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    db = tmp_path / "results.sqlite"
    t0 = time.time()
    try:
        while time.time() - t0 < 180 and proc.poll() is None:
            if db.is_file() and _count(db) >= kill_after:
                break
            time.sleep(0.1)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(30)
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    spec = StudySpec(scenarios=("typical",), targets=targets, time_limit=TIME_LIMIT,
                     timeout=90)
    n = len(spec.expand())
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    con.close()
    with ResultStore(tmp_path, readonly=True) as st:
        before = st.raw_rows()
    done = len({r[1] for r in before})
    assert kill_after <= done < n, f"kill came too late ({done} of {n} finished)"
    s = run_study(spec, tmp_path, workers=1, progress=False, report=False)
    assert (s.skipped, s.ran) == (done, n - done)
    with ResultStore(tmp_path, readonly=True) as st:
        after = st.raw_rows()
        res = st.results()
    assert after[:len(before)] == before          # finished records untouched
    assert len(after) == n and len(res) == n      # each remaining query exactly once
    assert {r.status for r in res} == {"ok"}
    assert len({r[2] for r in after[len(before):]}) == 1   # all by the second run


@pytest.mark.slow
def test_kill_midway_then_resume(tmp_path):
    """Three queries (the unreachable one is quick), killed after the first. (Default run:
    skipping finished queries on a re-run is ``test_feas_study.test_rerun_skips_finished``;
    a SIGKILL leaving no workers is ``test_fault_pool.py``.)"""
    _kill_and_resume(tmp_path, ("prepontine_cistern,sphenoid_ostium,sellar_face",), 1)


@pytest.mark.slow
def test_kill_midway_then_resume_six_queries(tmp_path):
    _kill_and_resume(tmp_path, ("all", SINUS_BOX), 2)

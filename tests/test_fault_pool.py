"""SIGKILL of a study driver leaves no orphaned pool workers (issue 19, finding 7)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="PR_SET_PDEATHSIG is Linux only")

DRIVER = textwrap.dedent("""
    import os, sys, time
    from planners.feasibility.execution import LocalBackend
    backend = LocalBackend(2)
    futures = [backend.submit(time.sleep, 0.2) for _ in range(2)]
    for f in futures:
        f.result()                      # both workers are up (initializer done)
    print("ready", flush=True)
    time.sleep(120)                     # killed by the test
""")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return "\nState:\tZ" not in state                 # a zombie has ended


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def test_sigkill_of_the_driver_ends_its_workers():
    drv = subprocess.Popen([sys.executable, "-c", DRIVER], stdout=subprocess.PIPE, text=True,
                           cwd=Path(__file__).resolve().parents[1])
    try:
        assert drv.stdout.readline().strip() == "ready"
        kids = _children(drv.pid)
        assert len(kids) >= 2, kids                     # two workers (+ resource tracker)
        os.kill(drv.pid, signal.SIGKILL)
        drv.wait(10)
        t0 = time.monotonic()
        while any(_alive(k) for k in kids) and time.monotonic() - t0 < 5:
            time.sleep(0.05)
        left = [k for k in kids if _alive(k)]
        assert not left, f"orphaned after SIGKILL of the driver: {left}"
    finally:
        if drv.poll() is None:
            drv.kill()
        for k in _children(drv.pid):
            os.kill(k, signal.SIGKILL)


def test_die_with_parent_exits_when_the_parent_is_already_gone():
    """The race: the parent died before prctl; the worker must exit, not run on."""
    code = ("from planners.feasibility.execution import die_with_parent\n"
            "die_with_parent(1)\nprint('still running')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 1 and "still running" not in r.stdout

"""Ctrl-C (SIGINT) on the simulated rig (issue 13): ``tacter teleop`` (scripted, headless) and
``tacter run`` interrupted mid-run exit 130 with one line and no traceback, the rig was stopped
(the telemetry log's last commands hold a ``stop``), the log closed cleanly and ``tacter log
show`` reads it (slow: 6-11 s each, a process start and the model build before the rig moves;
the serial-rig case is ``test_bench_e2e.py``). In the default run: a Ctrl-C that Python drops
in a finaliser is raised again at the control loop's next check."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time

import pytest

from hardware.telemetry import read_log
from tacter_ctrl.cli.interrupt import Interrupts
from tacter_ctrl.cli.main import main

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="needs POSIX signals")


def _interrupt_when(args, ready: str, timeout: float = 60.0):
    """Start ``tacter ARGS``; once a line of its stdout or stderr starts with ``ready``, send
    SIGINT. Returns (returncode, stdout, stderr)."""
    proc = subprocess.Popen([sys.executable, "-m", "tacter_ctrl.cli.main", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = threading.Event()
    out: dict[str, list[str]] = {"stdout": [], "stderr": []}

    def pump(name, stream):
        for line in stream:
            out[name].append(line)
            if line.startswith(ready):
                seen.set()
    threads = [threading.Thread(target=pump, args=(n, getattr(proc, n)), daemon=True)
               for n in out]
    for th in threads:
        th.start()
    try:
        deadline = time.monotonic() + timeout
        while not seen.wait(0.05):
            assert proc.poll() is None, "".join(out["stderr"])[-2000:]
            assert time.monotonic() < deadline, "".join(out["stderr"])[-2000:]
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            pytest.fail("still running 30 s after SIGINT: " + "".join(out["stderr"])[-2000:])
    finally:
        proc.kill()
        proc.wait()
    for th in threads:
        th.join(5)
    return proc.returncode, "".join(out["stdout"]), "".join(out["stderr"])


def _check_interrupted(command, rc, stderr, log, capsys):
    assert rc == 130, stderr[-2000:]
    assert "Traceback" not in stderr, stderr[-2000:]
    assert stderr.strip().splitlines()[-1] == f"tacter {command}: interrupted", stderr[-2000:]
    back = read_log(log)
    assert back.complete, back.torn                 # the recorder closed cleanly
    assert back.frames, "no frames logged"
    kinds = [c.get("kind") for c in back.commands]
    assert "stop" in kinds[-3:], kinds[-5:]
    capsys.readouterr()
    assert main(["log", "show", str(log), "--no-png"]) == 0
    assert "frames" in capsys.readouterr().out


def test_a_ctrl_c_lost_in_a_finaliser_is_raised_at_the_next_check(monkeypatch):
    dropped = []
    monkeypatch.setattr(sys, "unraisablehook", dropped.append)
    intr = Interrupts()

    class Finalised:
        def __del__(self):
            intr._handler(signal.SIGINT, None)      # SIGINT arriving inside a finaliser

    main_thread = threading.current_thread() is threading.main_thread()
    before = signal.getsignal(signal.SIGINT)
    with intr:
        if main_thread and before is signal.default_int_handler:
            assert signal.getsignal(signal.SIGINT) == intr._handler
        intr.check()                                # nothing yet
        Finalised()                                 # the KeyboardInterrupt is dropped...
        assert dropped and isinstance(dropped[0].exc_value, KeyboardInterrupt)
        with pytest.raises(KeyboardInterrupt):      # ...and raised again here
            intr.check()
    assert signal.getsignal(signal.SIGINT) == before


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_sigint_during_scripted_teleop_holds_and_leaves_a_readable_log(tmp_path, capsys):
    script = tmp_path / "script.json"
    script.write_text(json.dumps([{"t0_s": 0.0, "t1_s": 600.0, "velocity_mm_s": [0, 0, 0.5],
                                   "frame": "base"}]))
    log = tmp_path / "teleop.mcap"
    rc, _, err = _interrupt_when(["teleop", "--rig", "sim", "--input", f"script:{script}",
                                  "--duration", "600", "--log", str(log)], "t ")
    _check_interrupted("teleop", rc, err, log, capsys)


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_sigint_during_run_on_the_sim_rig_holds_and_leaves_a_readable_log(tmp_path, capsys):
    log = tmp_path / "run.mcap"
    rc, _, err = _interrupt_when(["run", "--scenario", "typical", "--target",
                                  "sphenoid_ostium", "--time-limit", "1", "--open-loop",
                                  "-o", str(tmp_path / "out"), "--log", str(log)],
                                 "[run] executing  10 %")
    _check_interrupted("run", rc, err, log, capsys)

"""Telemetry: round trip, CLI, and crash safety under SIGKILL."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from tolerances_hw import CRASH_RECOVERY_FRACTION, PTY_TIMEOUT_S

from hardware.errors import TelemetryError
from hardware.sim_rig import SimulatedRig
from hardware.telemetry import read_log
from tacter_ctrl.cli.main import main


@pytest.fixture(scope="module")
def session_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("log") / "session.mcap"
    rig = SimulatedRig.from_robot_file(truth="stiffness", log=path)
    with rig:
        rig.command(positions={"outer": 8e-3, "inner_left": 0.5e-3})   # outer beyond travel
        rig.wait(0.5)
        rig.stop()
        rig.wait(0.1)
    return path


def test_round_trip(session_log):
    log = read_log(session_log)
    assert log.complete and not log.torn
    # connect frame + 600 steps + one frame after each state change (setpoint, stop)
    assert len(log.frames) == 603
    assert [f["seq"] for f in log.frames] == list(range(1, 604))
    kinds = [c["kind"] for c in log.commands]
    assert kinds[:2] == ["setpoint", "stop"]
    # the clamp shows: requested 8 mm, applied 7 mm, and a TRAVEL_LIMIT event
    assert log.commands[0]["requested"][0] == pytest.approx(8e-3)
    assert log.commands[0]["values"][0] == pytest.approx(7e-3)
    assert [e["code"] for e in log.events] == ["TRAVEL_LIMIT"]
    assert log.metadata["axes"] == ("outer,inner_left,inner_right,inner_translation,"
                                    "base_insertion,base_roll")


def test_cli_show_and_export(session_log, tmp_path, capsys):
    assert main(["log", "show", str(session_log), "--png-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "frames   603" in out and "TRAVEL_LIMIT/WARNING x1" in out
    png = tmp_path / "session_traces.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["log", "export", str(session_log), "--csv", str(tmp_path / "csv")]) == 0
    with open(tmp_path / "csv" / "frames.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 603
    assert float(rows[-1]["position_outer_m"]) > 0
    with open(tmp_path / "csv" / "events.csv") as fh:
        assert [r["code"] for r in csv.DictReader(fh)] == ["TRAVEL_LIMIT"]


def test_cli_missing_file_is_a_user_error(tmp_path, capsys):
    assert main(["log", "show", str(tmp_path / "nope.mcap")]) == 2
    assert "no such log file" in capsys.readouterr().err
    (tmp_path / "junk.mcap").write_bytes(b"hello world, not mcap")
    with pytest.raises(TelemetryError):
        read_log(tmp_path / "junk.mcap")


RECORDER = textwrap.dedent("""
    import sys, time
    from hardware.sim_rig import SimulatedRig
    rig = SimulatedRig.from_robot_file(truth="stiffness", log=sys.argv[1], realtime=True)
    rig.connect()
    rig.command(velocities={"inner_translation": 0.5e-3})
    last = 0.0
    while True:                       # killed by the test; bounded anyway
        rig.step(5)
        now = time.time()
        if now - last > 0.05:
            print(rig.read().seq, now, flush=True)
            last = now
        if rig.now() > 60:
            break
""")


def test_sigkill_leaves_a_readable_log(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", RECORDER, str(path)],
                            stdout=subprocess.PIPE, text=True)
    reports = []
    try:
        deadline = time.monotonic() + PTY_TIMEOUT_S
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            seq, wall = line.split()
            reports.append((int(seq), float(wall)))
            if len(reports) > 5 and wall_span(reports) > 2.5:
                break
        kill_wall = time.time()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(timeout=10)
    assert wall_span(reports) > 2.5, "recorder too slow to start"
    # frames 1..n were all produced at least one second before the kill
    n = max(seq for seq, wall in reports if wall <= kill_wall - 1.0)
    log = read_log(path)
    assert not log.complete                       # it really died without closing
    got = {f["seq"] for f in log.frames if f["seq"] <= n}
    assert len(got) >= CRASH_RECOVERY_FRACTION * n, (len(got), n)


def wall_span(reports):
    return reports[-1][1] - reports[0][1] if reports else 0.0

"""Teleop and plan runs on the bench (issue 13): over the serial rig and the registered
OpenIGTLink tracker, a scripted teleop session moves the commanded distance and holds on input
timeout; a tracker server killed mid-run makes the controller hold within 0.3 s with a typed
fault (``TrackerFault`` on the host, a ``TRACKER`` fault event on the rig and in its telemetry
log) and one line saying why, exit 1; SIGINT during teleop ends in a hold (exit 130) with the
log readable.

In the default run: the emulator in process (``SimDevice`` + ``DeviceEmulator`` on a pty + its
``TrackerServer``), the server killed at a known rig time during a ``TeleopSession``. Slow: the
CLI (``tacter teleop`` / ``execute``) against ``tacter rig-emulator`` in its own process, the
tracker server killed by SIGUSR1 to the emulator, timed on the telemetry log's host clock."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from bench_fixtures import emulator_process, served
from tolerances_ctrl import TELEOP_DISPLACEMENT_M
from tolerances_hw import POSITION_SETTLE_M, TRACKER_LOSS_HOLD_S

from hardware.errors import TrackerFault
from hardware.protocol import FaultCode
from hardware.registration import Registration, robot_identity, save_registration
from hardware.sim_device import SimDevice
from hardware.telemetry import read_log, summarize

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="needs Linux ptys")


# ----------------------------------------------------------------------------- the checks
def _check_held_for_the_tracker(log_path, t_kill: float, clock: str = "rig") -> dict:
    """The log holds one TRACKER fault event (host, FAULT, the lost link in its message) and
    the host's STOP, both within :data:`TRACKER_LOSS_HOLD_S` of the kill, no setpoint after the
    stop, and it closed cleanly. ``t_kill`` on the rig clock (``clock="rig"``: the log then
    runs on 0.5 s after the stop, and the axes must have come to rest and stayed there) or the
    host's wall clock (``"wall"``: the log's log times; the CLI closes the rig at once).
    Returns the event."""
    back = read_log(log_path)
    assert back.complete, back.torn                  # the recorder closed cleanly
    k_ev = [i for i, e in enumerate(back.events) if e["code"] == "TRACKER"]
    assert len(k_ev) == 1, back.events[-3:]
    ev = back.events[k_ev[0]]
    assert "link lost" in ev["message"] and ev["severity"] == "FAULT" and \
        ev["source"] == "host", ev
    wall = clock == "wall"
    t_ev = back.log_times["event"][k_ev[0]] if wall else ev["t"]
    assert 0.0 <= t_ev - t_kill <= TRACKER_LOSS_HOLD_S, (t_ev, t_kill)
    k_stop = [i for i, c in enumerate(back.commands) if c.get("kind") == "stop"
              and (back.log_times["command"][i] if wall else c["t"]) >= t_kill]
    assert k_stop, back.commands[-3:]
    c_stop = back.commands[k_stop[0]]
    t_stop = back.log_times["command"][k_stop[0]] if wall else c_stop["t"]
    assert t_stop - t_kill <= TRACKER_LOSS_HOLD_S, (t_stop, t_kill)
    print(f"log: TRACKER fault {(t_ev - t_kill) * 1e3:.0f} ms, stop {(t_stop - t_kill) * 1e3:.0f}"
          f" ms after the kill ({clock} clock)")
    assert not [c for c in back.commands[k_stop[0]:] if c.get("kind") == "setpoint"], \
        "setpoints after the hold"
    if wall:
        return ev
    # held: the axes come to rest (decelerating, the drive's lag: 0.1-0.15 s measured) and
    # stay there, within the position loop's settling (a couple of encoder counts)
    later = np.array([f["positions"] for f in back.frames if f["t"] >= c_stop["t"] + 0.2])
    assert len(later) > 50, len(later)
    assert np.max(np.ptp(later, axis=0)) <= POSITION_SETTLE_M, np.ptp(later, axis=0)
    return ev


def _registration(robot, tracker_T_base, path):
    """The exact registration (tracker <- base inverted), as ``tacter register`` recovers it."""
    M = np.linalg.inv(np.asarray(tracker_T_base, dtype=float))
    name, sha = robot_identity(robot)
    return save_registration(Registration(M, name, sha, 0.0, 0.0, 0, 0), path)


# ------------------------------------------------------------ the emulator in this process
class _SharedGilDevice(SimDevice):
    """The emulated device with its host watchdog kept quiet: here the host and the emulator
    share one interpreter, so a 200 ms starvation of both by a loaded test machine would trip
    it (seen 2 in 10 runs before the tracker was killed); the watchdogs have their own tests
    and run in the CLI cases below (the emulator in its own process)."""

    def step(self) -> None:
        if self._last_host is not None:
            self._last_host = self.t
        super().step()


@pytest.fixture
def emulated(robot, rig_cfg, tmp_path):
    """(pty path, tracker server, registration file): the emulator served from a thread of
    this process, its tracker registered exactly."""
    from hardware.plants import StiffnessPlant

    dev = _SharedGilDevice(rig_cfg, StiffnessPlant(robot), heartbeat_timeout=None)
    with served(dev, tracker=True) as srv:
        yield srv.path, srv.server, _registration(robot, srv.server.T, tmp_path / "reg.json")


def test_killing_the_tracker_server_mid_teleop_holds_within_0_3_s(emulated, robot, model,
                                                                   tmp_path):
    """Scripted +z teleop over the serial rig; the tracker server is killed 0.8 s in: the
    session ends within 0.3 s of rig time, the rig latched a TRACKER fault and stopped, the
    session's one-line reason names the lost link, and the telemetry log says so."""
    from hardware.factory import make_tracker
    from hardware.serial_rig import SerialRig
    from tacter_ctrl.control.teleop import ScriptedInput, TeleopSession

    path, server, reg = emulated
    log = tmp_path / "teleop.mcap"
    # the host's frame watchdog relaxed for the same reason as the device's (one interpreter)
    rig = SerialRig(path, robot, log=log, frame_timeout=1.0)
    tracker = make_tracker(f"igtl:127.0.0.1:{server.port}", rig, registration=reg,
                           robot=robot)
    # built before the rig connects, as the CLI does
    session = TeleopSession(rig, model, tracker,
                            source=ScriptedInput([(0.0, 30.0, (0.0, 0.0, 0.5e-3))]))
    t_kill = None
    with rig, tracker:
        session.start(settle=0.3)
        while session.tick():
            if t_kill is None and rig.now() - session.started_at >= 0.8:
                t_kill = rig.now()
                server.kill()
            assert rig.now() - session.started_at < 10.0, "never stopped"
        t_end = rig.now()
        fault = rig.fault
        time.sleep(0.5)                                  # frames of the hold, logged
    assert t_kill is not None and t_end - t_kill <= TRACKER_LOSS_HOLD_S, (t_end, t_kill)
    print(f"teleop held {(fault.t - t_kill) * 1e3:.0f} ms after the kill: {session.stopped}")
    assert isinstance(session.fault, TrackerFault)
    assert fault is not None and fault.code == FaultCode.TRACKER
    line = session.stopped
    assert line.startswith("tracker fault: ") and "link lost" in line and "\n" not in line
    assert session.status.holding and line in session.status.faults
    ev = _check_held_for_the_tracker(log, t_kill)
    assert ev["t"] == pytest.approx(fault.t)
    assert " TRACKER FAULT: " in summarize(read_log(log))      # what `tacter log show` prints


def test_log_show_names_the_fault_after_many_warnings(tmp_path):
    """``tacter log show`` lists the first ten events, and every fault after them: a TRACKER
    fault after a run's clamp warnings is still named."""
    from hardware.frames import FaultEvent
    from hardware.protocol import Severity
    from hardware.telemetry import TelemetryRecorder

    with TelemetryRecorder(tmp_path / "l.mcap") as rec:
        for k in range(15):
            rec.event(FaultEvent(0.01 * k, FaultCode.SPEED_LIMIT, Severity.WARNING, "clamped"))
        rec.event(FaultEvent(1.0, FaultCode.TRACKER, Severity.FAULT, "link lost (closed)"))
    text = summarize(read_log(tmp_path / "l.mcap"))
    assert "t=1.000 s TRACKER FAULT: link lost (closed)" in text, text
    assert text.count("SPEED_LIMIT WARNING: clamped") == 10


# ------------------------------------------------------- the CLI against the emulator process
@pytest.fixture
def bench(tmp_path):
    """``tacter rig-emulator --pty --tracker-port 0`` in its own process: (process, pty path,
    tracker port, registration file of the hidden transform into the base as mounted)."""
    truth = tmp_path / "truth.json"
    with emulator_process(truth, duration=300, idle_exit=5, stderr=subprocess.PIPE) as (
            proc, pty, port):
        M = np.array(json.loads(truth.read_text())["tracker_from_robot_base_mm"], dtype=float)
        M[:3, 3] *= 1e-3
        from tacter_ctrl.robot_file import load_robot
        yield proc, pty, port, _registration(load_robot(), M, tmp_path / "reg.json")


class _Cli:
    """``tacter ARGS`` in its own process, its output read line by line as it comes."""

    def __init__(self, *args):
        self.proc = subprocess.Popen([sys.executable, "-m", "tacter_ctrl.cli.main", *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.out: dict[str, list[str]] = {"stdout": [], "stderr": []}
        self.threads = [threading.Thread(target=self._pump, args=(n,), daemon=True)
                        for n in self.out]
        for th in self.threads:
            th.start()

    def _pump(self, name):
        for line in getattr(self.proc, name):
            self.out[name].append(line)

    def wait_for(self, prefix: str, timeout: float = 120.0) -> None:
        """Until a stdout line starts with ``prefix`` (fails if the process ends first)."""
        deadline = time.monotonic() + timeout
        while not any(ln.startswith(prefix) for ln in self.out["stdout"]):
            assert self.proc.poll() is None, self.text("stderr")
            assert time.monotonic() < deadline, self.text("stderr")
            time.sleep(0.02)

    def finish(self, timeout: float = 60.0) -> int:
        try:
            self.proc.wait(timeout=timeout)
        finally:
            self.proc.kill()
            self.proc.wait()
        for th in self.threads:
            th.join(5)
        return self.proc.returncode

    def text(self, name: str) -> str:
        return "".join(self.out[name])


def _kill_tracker_server(emulator, log) -> float:
    """SIGUSR1 to the emulator once its frames flow into ``log`` for 1 s; host wall time."""
    deadline = time.monotonic() + 120
    while not (log.exists() and log.stat().st_size > 20000):
        assert time.monotonic() < deadline, "no frames logged"
        time.sleep(0.05)
    time.sleep(1.0)
    t = time.time()
    os.kill(emulator.pid, signal.SIGUSR1)
    return t


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.timeout(300)
def test_lost_tracker_during_bench_teleop_holds_says_why_and_exits_1(bench, tmp_path):
    """``tacter teleop`` over the serial rig and the registered tracker (and the truth tap,
    ``--truth``: a second link to the same server, which may notice first); the emulator's
    tracker server is killed (SIGUSR1) mid-session: one line on stdout says the rig holds for
    the lost tracker, exit 1 (a fault, as a stopped ``execute``), no traceback; the log has the
    TRACKER fault and the STOP within 0.3 s of the kill and closed cleanly."""
    emulator, pty, port, reg = bench
    script = tmp_path / "s.json"
    script.write_text(json.dumps([{"t0_s": 0, "t1_s": 600, "velocity_mm_s": [0, 0, 0.5]}]))
    log = tmp_path / "teleop.mcap"
    cli = _Cli("teleop", "--rig", f"serial:{pty}", "--tracker", f"igtl:127.0.0.1:{port}",
               "--registration", str(reg), "--truth", f"igtl:127.0.0.1:{port}", "--input",
               f"script:{script}", "--log", str(log))
    cli.wait_for("t ")
    t_kill = _kill_tracker_server(emulator, log)
    rc = cli.finish()
    out, err = cli.text("stdout"), cli.text("stderr")
    assert rc == 1, out[-1500:] + err[-1500:]
    assert "Traceback" not in err, err[-2000:]
    said = [ln for ln in out.splitlines() if ln.startswith("teleop stopped")]
    assert len(said) == 1, out[-1500:]
    assert said[0].startswith("teleop stopped, the rig holds: tracker fault: ") and \
        "link lost" in said[0], said
    _check_held_for_the_tracker(log, t_kill, clock="wall")
    r = subprocess.run([sys.executable, "-m", "tacter_ctrl.cli.main", "log", "show", str(log),
                        "--no-png"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and " TRACKER FAULT: " in r.stdout, r.stdout[-1500:]


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.timeout(300)
def test_lost_tracker_during_bench_execute_holds_says_why_and_exits_1(bench, tmp_path, model):
    """``tacter execute`` of an 8 s plan over the bench; the tracker server is killed mid-run:
    STOPPED, the note names the lost tracker, exit 1; the log has the TRACKER fault and the
    STOP within 0.3 s of the kill and closed cleanly."""
    from test_bench_e2e import _short_plan_file

    emulator, pty, port, reg = bench
    _short_plan_file(model, tmp_path / "plan.json", duration=8.0)
    log = tmp_path / "run.mcap"
    cli = _Cli("execute", str(tmp_path / "plan.json"), "--rig", f"serial:{pty}", "--tracker",
               f"igtl:127.0.0.1:{port}", "--registration", str(reg), "--log", str(log))
    t_kill = _kill_tracker_server(emulator, log)
    rc = cli.finish()
    out, err = cli.text("stdout"), cli.text("stderr")
    assert rc == 1, out[-1500:] + err[-1500:]
    assert "Traceback" not in err and "STOPPED" in out, out[-1500:] + err[-1500:]
    said = [ln for ln in out.splitlines() if "note: stopped: " in ln]
    assert len(said) == 1 and "tracker fault: " in said[0] and "link lost" in said[0], out
    _check_held_for_the_tracker(log, t_kill, clock="wall")


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.timeout(300)
def test_sigint_during_bench_teleop_holds_and_leaves_a_readable_log(bench, tmp_path):
    """Ctrl-C (SIGINT) to ``tacter teleop`` over the serial rig mid-session: exit 130 with one
    line, the host's STOP last in the telemetry log, which closed cleanly, and ``tacter log
    show`` reads it."""
    _, pty, port, reg = bench
    script = tmp_path / "s.json"
    script.write_text(json.dumps([{"t0_s": 0, "t1_s": 600, "velocity_mm_s": [0, 0, 0.5]}]))
    log = tmp_path / "teleop.mcap"
    cli = _Cli("teleop", "--rig", f"serial:{pty}", "--tracker", f"igtl:127.0.0.1:{port}",
               "--registration", str(reg), "--input", f"script:{script}", "--log", str(log))
    cli.wait_for("t ")
    time.sleep(1.0)
    cli.proc.send_signal(signal.SIGINT)
    rc = cli.finish(timeout=30)
    err = cli.text("stderr")
    assert rc == 130, err[-2000:]
    assert "Traceback" not in err, err[-2000:]
    assert err.strip().splitlines()[-1] == "tacter teleop: interrupted", err[-2000:]
    back = read_log(log)
    assert back.complete, back.torn
    assert back.frames, "no frames logged"
    kinds = [c.get("kind") for c in back.commands]
    assert "stop" in kinds[-3:] and "setpoint" in kinds, kinds[-5:]
    r = subprocess.run([sys.executable, "-m", "tacter_ctrl.cli.main", "log", "show", str(log),
                        "--no-png"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "frames" in r.stdout, r.stderr


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.timeout(300)
def test_scripted_teleop_over_the_bench_moves_the_commanded_distance(bench, tmp_path):
    """``tacter teleop --rig serial:PTY --tracker igtl:... --registration --truth`` with a
    scripted +z (advance) at 1 mm/s for 1.5 s: the setpoint moves 1.5 mm however slowly the
    loaded machine ticks (to a tick of the command) and the emulator's true tip with it
    (within the in-process tolerance: the registration is exact, the estimator's error is
    what is left), then holds on input timeout (HOLD, the setpoint still); the session ends
    without a fault. (The true tip's wander while holding is the estimator's: up to 0.23 mm
    on the bench, where the estimate is noisier than in process.)"""
    _, pty, port, reg = bench
    script = tmp_path / "script.json"
    # a zero command at 3.9-4.0 s keeps the session (the script quits after its last segment)
    script.write_text(json.dumps([
        {"t0_s": 0.5, "t1_s": 2.0, "velocity_mm_s": [0, 0, 1.0], "frame": "base"},
        {"t0_s": 3.9, "t1_s": 4.0, "velocity_mm_s": [0, 0, 0], "frame": "base"}]))
    r = subprocess.run(
        [sys.executable, "-m", "tacter_ctrl.cli.main", "teleop", "--rig", f"serial:{pty}",
         "--tracker", f"igtl:127.0.0.1:{port}", "--registration", str(reg), "--truth",
         f"igtl:127.0.0.1:{port}", "--input", f"script:{script}", "--duration", "4.2"],
        capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout[-1500:] + r.stderr[-1500:]
    print(r.stdout[-1500:])
    def vec(line, key):
        return np.array(json.loads(line.split(f" {key} ", 1)[1].split(" mm", 1)[0])) * 1e-3
    rows = [(float(ln.split()[1]), vec(ln, "true"), vec(ln, "setpoint"), " HOLD " in ln)
            for ln in r.stdout.splitlines() if ln.startswith("t ") and " true " in ln]
    assert len(rows) >= 6, r.stdout
    t = np.array([x[0] for x in rows]) - rows[0][0]
    P, S = np.array([x[1] for x in rows]), np.array([x[2] for x in rows])
    want = np.array([0.0, 0.0, 1.5e-3])
    k0, held = t < 0.5, (t > 2.4) & (t < 3.9)
    assert k0.any() and held.sum() >= 2, t
    # the setpoint moved the commanded 1.5 mm (to a tick of the command; printed to 1 um) and
    # holds on input timeout: HOLD, the setpoint still
    assert all(x[3] for x, h in zip(rows, held, strict=True) if h), r.stdout[-1500:]
    assert np.ptp(S[held], axis=0).max() <= 1e-9, S[held]
    tick = 1.0 / 10                                     # >= 10 ticks/s on a loaded machine
    np.testing.assert_allclose(S[held][-1] - S[k0][0], want, atol=1e-3 * tick + 2e-6)
    # the true tip followed, within the estimator's error (the registration is exact)
    moved = P[held].mean(axis=0) - P[k0].mean(axis=0)
    assert np.linalg.norm(moved - want) <= TELEOP_DISPLACEMENT_M, (moved, r.stdout[-1500:])
    assert "faults 0" in r.stdout, r.stdout[-800:]


def test_a_ctrl_c_wrapped_by_a_c_extension_is_still_an_interrupt(monkeypatch, capsys):
    """SIGINT inside a CasADi call during a control tick usually comes back as ``SystemError:
    <function DM.__array__> returned a result with an exception set`` with the
    KeyboardInterrupt as its cause (2949 of 3000 timed interrupts of ``np.asarray(DM)``); the
    CLI treats it as Ctrl-C: one line, exit 130 (it was a traceback and exit 1)."""
    from tacter_ctrl.cli import cmd_fk
    from tacter_ctrl.cli.main import main

    def interrupted_in_c(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("<function DM.__array__> returned a result with an exception "
                              "set") from ki
    monkeypatch.setattr(cmd_fk, "run", interrupted_in_c)
    assert main(["fk"]) == 130
    assert capsys.readouterr().err.strip() == "tacter fk: interrupted"

    def plain_bug(args):
        raise SystemError("a real bug")
    monkeypatch.setattr(cmd_fk, "run", plain_bug)
    with pytest.raises(SystemError, match="a real bug"):
        main(["fk"])


class _TrackerThatDies:
    """A tracker whose link is lost after ``after`` reads: it raises the ``TrackerFault`` an
    ``IGTLTracker`` latches when its server goes away, at every read from then on."""

    def __init__(self, inner, after: int):
        self.inner, self.after, self.reads = inner, after, 0

    def read(self):
        self.reads += 1
        if self.reads > self.after:
            raise TrackerFault("OpenIGTLink 127.0.0.1:1, tracker 'TipToTracker': link lost "
                               "(connection closed by the server); the run holds")
        return self.inner.read()

    def __getattr__(self, name):
        return getattr(self.inner, name)


def test_a_plan_run_holds_for_a_lost_tracker_with_the_reason_in_the_log(robot, model, rig_cfg,
                                                                       tmp_path):
    """The run engine (``tacter execute`` / ``run``) on the simulated rig, the tracker lost
    mid-run: not completed, the note names the tracker fault, the rig latched a TRACKER fault
    at that tick and stopped, and the log has the event before its stop."""
    from hardware.sim_rig import SimulatedRig
    from hardware.sim_tracker import SimulatedTracker
    from tacter_ctrl.control.engine import prepare_run, run_prepared
    from tacter_ctrl.control.executor import ExecutionOptions
    from tacter_ctrl.experiments.trajectories import paper_configurations

    plan = paper_configurations(model, n_poses=4, duration=1.0, only=("OS-IN-L",))["OS-IN-L"]
    log = tmp_path / "run.mcap"
    with SimulatedRig(robot, rig_cfg, seed=3, log=log) as rig, \
            SimulatedTracker(rig, seed=4) as st:
        tracker = _TrackerThatDies(st, after=10 ** 9)
        prep = prepare_run(plan, rig, model, tracker=tracker, options=ExecutionOptions(
            acquire_time=0.2, hold_settle=0.1, max_hold=0.5, reconfigure=False))
        seen = {}

        def progress(f):
            if f >= 0.3 and not seen:
                seen["t"], tracker.after = rig.now(), tracker.reads   # lost from now on
        res = run_prepared(prep, progress)
        fault = rig.fault
    assert seen and not res.completed, res.summary()
    stopped = [n for n in res.notes if n.startswith("stopped: ")]
    assert stopped == ["stopped: tracker fault: OpenIGTLink 127.0.0.1:1, tracker 'TipToTracker'"
                       ": link lost (connection closed by the server); the run holds"], res.notes
    assert fault is not None and fault.code == FaultCode.TRACKER
    assert 0.0 <= fault.t - seen["t"] <= 2 * prep.s.dtc + 1e-9     # the next tick
    back = read_log(log)
    assert back.complete, back.torn
    k = [i for i, e in enumerate(back.events) if e["code"] == "TRACKER"]
    assert len(k) == 1 and back.events[k[0]]["t"] == pytest.approx(fault.t)
    stops = [c["t"] for c in back.commands if c.get("kind") == "stop"]
    assert stops and min(s for s in stops if s >= fault.t - 1e-9) == pytest.approx(fault.t)

"""The bench without hardware: ``tacter rig-emulator --pty --tracker-port 0`` in its own
process (serial protocol on a pty + the EM tracker over OpenIGTLink on loopback), then
``tacter register`` through SerialRig + IGTLTracker recovers the emulator's hidden
tracker <- robot-base transform; and the bench's bad inputs are one line and exit 2."""

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from tolerances_hw import BENCH_START_S, REG_ROTATION_RAD, REG_TRANSLATION_M

from hardware.registration import Registration, robot_identity, save_registration
from tacter_ctrl.cli.main import main

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="needs Linux ptys")


def _tacter(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "tacter_ctrl.cli.main", *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def bench(tmp_path):
    """Emulator process: (pty path, tracker port, truth dict path)."""
    truth = tmp_path / "truth.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tacter_ctrl.cli.main", "rig-emulator", "--pty",
         "--tracker-port", "0", "--seed", "3", "--duration", "120", "--idle-exit", "5",
         "--truth-file", str(truth)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    lines = []

    def read():
        for _ in range(2):
            lines.append(proc.stdout.readline().strip())
    th = threading.Thread(target=read, daemon=True)
    th.start()
    th.join(BENCH_START_S)
    try:
        assert len(lines) == 2 and lines[0].startswith("PTY ") and \
            lines[1].startswith("IGTL 127.0.0.1:"), lines
        yield lines[0].split(" ", 1)[1], int(lines[1].rsplit(":", 1)[1]), truth
    finally:
        proc.send_signal(signal.SIGCONT)
        proc.kill()
        proc.wait(timeout=10)


@pytest.mark.integration
def test_register_recovers_the_hidden_tracker_transform(bench, tmp_path):
    pty, port, truth = bench
    out = tmp_path / "reg.json"
    r = _tacter("register", "--rig", f"serial:{pty}", "--tracker", f"igtl:127.0.0.1:{port}",
                "-o", str(out), "--rolls", "3", "--roll-span-deg", "40",
                "--insertions-mm", "0,8", timeout=60)
    assert r.returncode == 0, r.stderr
    assert "FRE" in r.stdout and "TRE" in r.stdout
    reg = json.loads(out.read_text())
    hidden = np.array(json.loads(truth.read_text())["tracker_from_robot_base_mm"])
    E = np.array(reg["tracker_to_base_mm"]) @ hidden          # identity if recovered
    assert np.linalg.norm(E[:3, 3]) * 1e-3 < REG_TRANSLATION_M, E
    angle = math.acos(min(1.0, (np.trace(E[:3, :3]) - 1) / 2))
    assert angle < REG_ROTATION_RAD, math.degrees(angle)
    assert reg["fre_mm"] < 0.5 and reg["tre_mm"] < 0.5


def _one_line_exit_2(argv, capsys):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err and "\n" not in err and "Traceback" not in err, err
    return err


def test_bad_bench_inputs_are_one_line_exit_2(capsys, tmp_path, robot):
    # a serial port that does not exist
    err = _one_line_exit_2(["register", "--rig", "serial:/dev/tacter-no-such-port",
                            "--tracker", "igtl:127.0.0.1:1", "-o", str(tmp_path / "r.json")],
                           capsys)
    assert "no such serial port" in err
    # a tracker server that accepts and sends nothing (on a simulated rig)
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    try:
        from hardware.errors import TrackerError
        from hardware.igtl_tracker import IGTLTracker
        with pytest.raises(TrackerError, match="sent no TRANSFORM") as ei:
            IGTLTracker("127.0.0.1", port, connect_timeout=0.5).connect()
        assert "\n" not in str(ei.value)
    finally:
        srv.close()
    # registration files: another robot's, and a non-rigid matrix
    name, sha = robot_identity(robot)
    good = save_registration(Registration(np.eye(4), name, sha, 1e-4, 2e-4, 4, 2),
                             tmp_path / "good.json")
    data = json.loads(good.read_text())
    (tmp_path / "other.json").write_text(json.dumps(dict(data, robot="tacter-3tube",
                                                         robot_sha256="ab" * 32)))
    M = np.eye(4)
    M[0, 0] = 1.05
    (tmp_path / "shear.json").write_text(json.dumps(dict(data, tracker_to_base_mm=M.tolist())))
    mk = tmp_path / "f.mrk.json"
    mk.write_text(json.dumps({"markups": [{"coordinateSystem": "RAS", "controlPoints": [
        {"position": [1, 2, 3]}, {"position": [40, 2, 3]}, {"position": [1, 50, 3]}]}]}))
    ptr = tmp_path / "p.json"
    ptr.write_text(json.dumps({"points_mm": [[-1, -2, 3], [-40, -2, 3], [-1, -50, 3]]}))
    base = ["register", "--fiducials", str(mk), "--pointer", str(ptr), "-o",
            str(tmp_path / "out.json"), "--registration"]
    err = _one_line_exit_2([*base, str(tmp_path / "other.json")], capsys)
    assert "robot: made for 'tacter-3tube'" in err
    err = _one_line_exit_2([*base, str(tmp_path / "shear.json")], capsys)
    assert "not a rigid transform" in err
    # and the good file takes the image part (RAS points == LPS pointer: identity)
    assert main([*base, str(good)]) == 0
    img = json.loads((tmp_path / "out.json").read_text())["image"]
    np.testing.assert_allclose(img["tracker_from_image_mm"], np.eye(4), atol=1e-9)


def test_busy_port_is_one_line_exit_2(bench, capsys, robot, tmp_path):
    from hardware.serial_rig import SerialRig

    pty, port, _ = bench
    with SerialRig(pty, robot):
        t0 = time.monotonic()
        err = _one_line_exit_2(["register", "--rig", f"serial:{pty}", "--tracker",
                                f"igtl:127.0.0.1:{port}", "-o", str(tmp_path / "r.json")],
                               capsys)
        assert "port busy" in err, err
        assert time.monotonic() - t0 < 5.0


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_closed_loop_through_the_bench_and_in_process(bench, robot, model, rig_cfg):
    """SerialRig + IGTLTracker + registration (the emulator's hidden transform, into the
    mounted robot base) + execute_plan on a paper configuration, scored against the
    emulator's true tip; then the same plan on the in-process SimulatedRig. The in-process
    run goes first: it also builds the closed loop's CasADi functions, whose first build holds
    the GIL longer than the serial rig's 200 ms heartbeat watchdog (the rig then holds)."""
    from tolerances_hw import BENCH_CLOSED_LOOP_MAX_M, BENCH_CLOSED_LOOP_MEAN_M

    from hardware.emulator import TRUTH_DEVICE, EmulatorTruth
    from hardware.igtl_tracker import IGTLTracker
    from hardware.registration import RegisteredTracker
    from hardware.serial_rig import SerialRig
    from hardware.sim_rig import SimulatedRig
    from hardware.sim_tracker import SimulatedTracker
    from tacter_ctrl.control.executor import execute_plan
    from tacter_ctrl.experiments.trajectories import paper_configurations

    pty, port, truth_file = bench
    plan = paper_configurations(model, n_poses=10, duration=3.0)["OS-IN-L"]
    with SimulatedRig(robot, rig_cfg, seed=3) as srig, SimulatedTracker(srig, seed=4) as st:
        sim = execute_plan(plan, srig, model, tracker=st)
    truth = json.loads(truth_file.read_text())

    def si(key):
        M = np.array(truth[key], dtype=float)
        M[:3, 3] *= 1e-3
        return M
    reg = np.linalg.inv(si("tracker_from_robot_base_mm"))
    with SerialRig(pty, robot) as rig, IGTLTracker("127.0.0.1", port) as em, \
            IGTLTracker("127.0.0.1", port, device=TRUTH_DEVICE) as tt:
        EmulatorTruth(tt, np.linalg.inv(si("base_from_robot_base_mm"))).attach(rig)
        time.sleep(0.1)
        res = execute_plan(plan, rig, model,
                           tracker=RegisteredTracker(em, reg, rig=rig).connect())
    for r in (res, sim):
        assert r.completed and r.closed_loop, r.summary()
        assert r.mean_error <= BENCH_CLOSED_LOOP_MEAN_M, r.summary()
        assert r.max_error <= BENCH_CLOSED_LOOP_MAX_M, r.summary()
    print(f"bench mean {res.mean_error * 1e3:.3f} max {res.max_error * 1e3:.3f} mm; "
          f"in-process mean {sim.mean_error * 1e3:.3f} max {sim.max_error * 1e3:.3f} mm")


def test_emulator_that_falls_behind_keeps_its_clock_and_tracker(robot, rig_cfg):
    """A device loop slower than real time (3 ms a 1 ms step) drops the lost time: the device
    clock stays behind the wall clock (it ran away exponentially before: the skip-ahead moved
    the target the wrong way) and the tracker's header times stay on the wall clock."""
    from hardware.emulator import DeviceEmulator, TrackerServer, open_pty
    from hardware.igtl_tracker import IGTLTracker
    from hardware.plants import StiffnessPlant
    from hardware.sim_device import SimDevice

    dev = SimDevice(rig_cfg, StiffnessPlant(robot), heartbeat_timeout=None)
    step = dev.step

    def slow_step():
        time.sleep(0.003)
        step()
    dev.step = slow_step
    master, slave, _ = open_pty()
    server = TrackerServer(dev, 0)
    emu = DeviceEmulator(dev, master, tracker=server, max_catch_up=5)
    stop = threading.Event()
    th = threading.Thread(target=emu.serve, kwargs={"stop": stop}, daemon=True)
    wall0 = time.monotonic()
    th.start()
    try:
        with IGTLTracker("127.0.0.1", server.port, connect_timeout=5.0) as tr:
            time.sleep(1.0)
            frames = [f for f in tr.read() if f.valid]
            assert tr.clock == "header" and frames
            time.sleep(0.5)
            frames += [f for f in tr.read() if f.valid]
            for f in frames:
                assert 0 <= f.received - f.t < 0.5, (f.received, f.t)
            assert frames[-1].received > time.monotonic() - 0.3     # still streaming
        assert th.is_alive()
        assert dev.t <= time.monotonic() - wall0
    finally:
        stop.set()
        th.join(5)
        server.close()
        os.close(master)
        os.close(slave)

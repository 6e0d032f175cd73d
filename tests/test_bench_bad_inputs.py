"""Bad bench inputs, across every command that moves the robot (``execute``, ``run``,
``teleop``, ``experiment``, ``register``; ``demo`` takes no ``--rig``): a serial port that does
not exist, a busy port, a tracker server that accepts and never sends, a registration file of
another robot and one with a non-rigid matrix. Each is one line on stderr, exit 2, no
traceback, and the rig is left holding: the emulated device (served in this process on a pty,
``hardware.emulator.DeviceEmulator``) is asserted not ACTIVE, at rest and where it was, and a
refused registration never reached it at all.

The fakes are the real things' peers, not mocks: the device emulator the bench uses, a plain
TCP server that accepts and sends nothing, ``SerialRig`` holding the port for "busy"."""

import json
import os
import socket
import sys
import threading
import time

import numpy as np
import pytest
from bench_fixtures import served

from hardware.protocol import DeviceState, FaultCode
from hardware.registration import Registration, robot_identity, save_registration
from tacter_ctrl.cli.main import main

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="needs Linux ptys")

COMMANDS = ("execute", "run", "teleop", "experiment", "register")
#: ``run`` plans before it connects: the cases found only at connect wait for a plan
PLANS_FIRST = {"run"}


@pytest.fixture(scope="module")
def device(robot, rig_cfg):
    """(pty path, SimDevice, DeviceEmulator) served in a thread for the module."""
    from hardware.sim_device import SimDevice
    from hardware.sim_rig import make_plant

    dev = SimDevice(rig_cfg, make_plant(robot, "stiffness"), seed=4)
    with served(dev) as srv:
        yield srv.path, dev, srv.emulator


@pytest.fixture(scope="module")
def silent_tracker():
    """Port of a TCP server on 127.0.0.1 that accepts every connection and sends nothing."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    srv.settimeout(0.2)
    conns, stop = [], threading.Event()

    def accept():
        while not stop.is_set():
            try:
                conns.append(srv.accept()[0])
            except OSError:
                continue
    th = threading.Thread(target=accept, daemon=True)
    th.start()
    yield srv.getsockname()[1]
    stop.set()
    th.join(timeout=2)
    for c in conns:
        c.close()
    srv.close()


@pytest.fixture(scope="module")
def other_tool():
    """Port of a PlusServer stand-in on 127.0.0.1 that streams, at 40 Hz to every client,
    TRANSFORMs of a tool named ``StylusTipToTracker`` (PLUS's naming), not ``TipToTracker``."""
    import pyigtl

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    srv.settimeout(0.2)
    stop = threading.Event()

    def stream(conn):
        M = np.eye(4)
        M[:3, 3] = [10.0, -20.0, 30.0]
        with conn:
            while not stop.is_set():
                try:
                    conn.sendall(pyigtl.TransformMessage(
                        M, timestamp=time.time(), device_name="StylusTipToTracker").pack())
                except OSError:
                    return
                time.sleep(0.025)

    def accept():
        while not stop.is_set():
            try:
                conn = srv.accept()[0]
            except OSError:
                continue
            threading.Thread(target=stream, args=(conn,), daemon=True).start()
    th = threading.Thread(target=accept, daemon=True)
    th.start()
    yield srv.getsockname()[1]
    stop.set()
    th.join(timeout=2)
    srv.close()


@pytest.fixture(scope="module")
def files(tmp_path_factory, model, robot):
    """A tiny plan (no scenario), a teleop script, registration files (good, another robot's,
    a non-rigid one)."""
    from tacter_ctrl.plans import Plan, PlanStats, save_plan
    from tacter_ctrl.plans.build import trajectory_from_strokes
    from tacter_ctrl.plans.identity import robot_sha256

    tmp = tmp_path_factory.mktemp("bad_inputs")
    strokes = np.zeros((3, model.n_t))
    strokes[:, 0] = [0.0, 5e-6, 1e-5]
    tr = trajectory_from_strokes(model, [0.0, 0.2, 0.4], strokes, np.zeros(3))
    plan = Plan(scenario="", target_name="point", target_point=tr.tip[-1],
                robot_file=str(robot.source), planner="test", seed=0, success=True,
                stats=PlanStats(), trajectory=tr, robot_sha256=robot_sha256(robot.source))
    save_plan(plan, tmp / "plan.json")
    (tmp / "script.json").write_text(json.dumps([{"t0_s": 0.0, "t1_s": 0.5,
                                                  "velocity_mm_s": [0.2, 0.0, 0.0]}]))
    name, sha = robot_identity(robot)
    good = save_registration(Registration(np.eye(4), name, sha, 1e-4, 2e-4, 4, 2),
                             tmp / "good.json")
    data = json.loads(good.read_text())
    (tmp / "other.json").write_text(json.dumps(dict(data, robot="tacter-3tube",
                                                    robot_sha256="ab" * 32)))
    M = np.eye(4)
    M[0, 1] = 0.05                                   # a shear: not a rotation
    (tmp / "shear.json").write_text(json.dumps(dict(data, tracker_to_base_mm=M.tolist())))
    return tmp


def _argv(cmd, files, tmp_path, rig, tracker, registration=None):
    reg = [] if registration is None else ["--registration", str(files / registration)]
    spec = ["--rig", rig, "--tracker", tracker, *reg]
    if cmd == "execute":
        return ["execute", str(files / "plan.json"), *spec]
    if cmd == "run":
        return ["run", "--scenario", "typical", "--target", "sphenoid_ostium", "-o",
                str(tmp_path / "run"), *spec]
    if cmd == "teleop":
        return ["teleop", "--input", f"script:{files / 'script.json'}", "--duration", "1",
                *spec]
    if cmd == "experiment":
        return ["experiment", "--configs", "OS-IN-L", "--steps", "1", "-o",
                str(tmp_path / "exp"), *spec]
    return ["register", "-o", str(tmp_path / "reg.json"), "--rolls", "3", *spec]


def _one_line_exit_2(argv, capsys, *, planned=None):
    """The error line of a command that must exit 2 with one line and no traceback; with
    ``planned`` False, also that ``run`` refused before planning (no progress line)."""
    code = main(argv)
    lines = capsys.readouterr().err.strip().splitlines()
    # progress: run's own lines, and the tacter.progress logger's (a first grid build)
    progress = [e for e in lines if e.startswith("[run]")
                or (e.startswith(f"tacter {argv[0]}: ") and ": error: " not in e)]
    err = [e for e in lines if e not in progress]
    assert code == 2, lines
    assert len(err) == 1 and "Traceback" not in err[0], lines
    if planned is False:
        assert not progress, progress
    return err[0]


def _snapshot(dev, emu, quiet: bool = False):
    """Device position and the time it last heard a host; with ``quiet``, once the link is
    quiet (the last bytes of an earlier session, its STOP, may still be in the pty)."""
    t_end = time.monotonic() + 2.0
    while (quiet and emu.last_host_wall is not None
           and time.monotonic() - emu.last_host_wall < 0.3 and time.monotonic() < t_end):
        time.sleep(0.05)
    return dev.x.copy(), emu.last_host_wall


def _assert_holding(dev, emu, before, contacted: bool):
    """The device holds where it was: not following setpoints, at rest, not moved; with
    ``contacted`` False it never heard from this command (no host byte since ``before``)."""
    x0, heard0 = before
    t_end = time.monotonic() + 1.0
    while dev.state == DeviceState.ACTIVE and time.monotonic() < t_end:
        time.sleep(0.02)           # a STOP in flight
    assert dev.state in (DeviceState.IDLE, DeviceState.HOLD, DeviceState.FAULT), dev.state
    np.testing.assert_array_equal(dev.v, 0.0)
    np.testing.assert_allclose(dev.x, x0, atol=1e-12)
    if contacted:                  # the command did connect (so "holding" is not vacuous)
        assert emu.last_host_wall != heard0
    else:
        assert emu.last_host_wall == heard0


def _slow_if_plans_first(cmds):
    return [pytest.param(c, marks=pytest.mark.slow) if c in PLANS_FIRST else c for c in cmds]


@pytest.mark.parametrize("cmd", COMMANDS)
def test_a_port_that_does_not_exist(cmd, files, tmp_path, capsys, silent_tracker):
    err = _one_line_exit_2(_argv(cmd, files, tmp_path, "serial:/dev/tacter-no-such-port",
                                 f"igtl:127.0.0.1:{silent_tracker}"), capsys, planned=False)
    assert "/dev/tacter-no-such-port: no such serial port" in err, err


@pytest.mark.parametrize("cmd", _slow_if_plans_first(COMMANDS))
def test_a_busy_port(cmd, device, files, tmp_path, capsys, silent_tracker, robot):
    from hardware.serial_rig import SerialRig

    path, dev, emu = device
    with SerialRig(path, robot) as holder:          # another program has the port
        f0 = holder.read()
        before = _snapshot(dev, emu)
        err = _one_line_exit_2(_argv(cmd, files, tmp_path, f"serial:{path}",
                                     f"igtl:127.0.0.1:{silent_tracker}"), capsys)
        assert f"{path}: port busy" in err, err
        time.sleep(0.05)
        f1 = holder.read()                          # the holder's session is undisturbed:
        assert f1.t > f0.t                          # its frames flow, nothing garbled them
        assert holder.fault is None or holder.fault.code != FaultCode.PROTOCOL, holder.fault
        holder.stop()
        _assert_holding(dev, emu, before, contacted=True)


@pytest.mark.parametrize("cmd", _slow_if_plans_first(COMMANDS))
def test_a_tracker_that_sends_nothing(cmd, device, files, tmp_path, capsys, silent_tracker):
    path, dev, emu = device
    before = _snapshot(dev, emu)
    err = _one_line_exit_2(_argv(cmd, files, tmp_path, f"serial:{path}",
                                 f"igtl:127.0.0.1:{silent_tracker}"), capsys)
    assert "sent no TRANSFORM" in err and f"127.0.0.1:{silent_tracker}" in err, err
    _assert_holding(dev, emu, before, contacted=True)
    assert dev.state in (DeviceState.HOLD, DeviceState.FAULT), dev.state   # after a session


@pytest.mark.parametrize("cmd", _slow_if_plans_first(COMMANDS))
def test_a_tracker_that_streams_another_tool(cmd, device, files, tmp_path, capsys,
                                             other_tool):
    """A PlusServer naming the tool otherwise: one line naming what it does send and the
    option that fixes it (``--tracker-device``)."""
    path, dev, emu = device
    before = _snapshot(dev, emu)
    argv = _argv(cmd, files, tmp_path, f"serial:{path}", f"igtl:127.0.0.1:{other_tool}")
    err = _one_line_exit_2(argv, capsys)
    assert "sent no TRANSFORM 'TipToTracker'" in err and "StylusTipToTracker" in err, err
    assert "--tracker-device" in err, err
    _assert_holding(dev, emu, before, contacted=True)


@pytest.mark.parametrize("cmd", COMMANDS)
def test_the_option_the_message_names_exists(cmd):
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), pytest.raises(SystemExit):
        main([cmd, "--help"])
    assert "--tracker-device" in buf.getvalue(), f"{cmd} has no --tracker-device"


def test_tracker_device_names_the_tool(files, tmp_path, capsys, other_tool):
    """``--tracker-device StylusTipToTracker`` reads that tool: the tiny plan runs (open loop
    on the simulated rig, the tracker's samples logged)."""
    code = main(["execute", str(files / "plan.json"), "--rig", "sim", "--tracker",
                 f"igtl:127.0.0.1:{other_tool}", "--tracker-device", "StylusTipToTracker",
                 "--open-loop", "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert json.loads(out.out)["completed"]


@pytest.mark.parametrize("which, words", [("other.json", "robot: made for 'tacter-3tube'"),
                                          ("shear.json", "not a rigid transform")])
@pytest.mark.parametrize("cmd", COMMANDS)
def test_a_bad_registration_file(cmd, which, words, device, files, tmp_path, capsys,
                                 silent_tracker):
    path, dev, emu = device
    before = _snapshot(dev, emu, quiet=True)
    err = _one_line_exit_2(_argv(cmd, files, tmp_path, f"serial:{path}",
                                 f"igtl:127.0.0.1:{silent_tracker}", registration=which),
                           capsys, planned=False)
    assert words in err and which in err, err
    _assert_holding(dev, emu, before, contacted=False)


def test_check_port_refuses_a_missing_device_path_without_opening_anything(tmp_path):
    from hardware.errors import SerialPortError
    from hardware.factory import RigSpec, check_port

    assert check_port("sim") == RigSpec("sim")
    assert check_port("serial:loop://").port == "loop://"          # URLs are not paths
    fifo = tmp_path / "port"
    os.mkfifo(fifo)                  # opening a FIFO for reading would block: never opened
    assert check_port(f"serial:{fifo}").port == str(fifo)
    with pytest.raises(SerialPortError, match="no such serial port"):
        check_port(f"serial:{tmp_path / 'ttyACM9'}")


def test_a_pointer_tracker_that_sends_nothing(files, tmp_path, capsys, silent_tracker):
    """``tacter register --fiducials`` recording the pointer from a tracker that sends
    nothing: one line naming the pointer's TRANSFORM, before any fiducial is asked for."""
    mk = tmp_path / "f.mrk.json"
    mk.write_text(json.dumps({"markups": [{"coordinateSystem": "LPS", "controlPoints": [
        {"position": [1, 2, 3]}, {"position": [40, 2, 3]}, {"position": [1, 50, 3]}]}]}))
    err = _one_line_exit_2(["register", "--fiducials", str(mk), "--registration",
                            str(files / "good.json"), "-o", str(tmp_path / "r.json"),
                            "--tracker", f"igtl:127.0.0.1:{silent_tracker}"], capsys)
    assert "sent no TRANSFORM 'PointerToTracker'" in err, err
    assert not (tmp_path / "r.json").exists()

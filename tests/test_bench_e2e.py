"""The bench without hardware: ``tacter rig-emulator --pty --tracker-port 0`` in its own
process (serial protocol on a pty + the EM tracker over OpenIGTLink on loopback), then
``tacter register`` through SerialRig + IGTLTracker recovers the emulator's hidden
tracker <- robot-base transform; and the bench's bad inputs are one line and exit 2."""

import json
import math
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from bench_fixtures import emulator_process, served, slowed
from tolerances_hw import REG_ROTATION_RAD, REG_TRANSLATION_M

from hardware.registration import Registration, robot_identity, save_registration
from tacter_ctrl.cli.main import main

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="needs Linux ptys")


def _tacter(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "tacter_ctrl.cli.main", *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def bench(tmp_path):
    """Emulator process: (pty path, tracker port, truth dict path)."""
    yield from _bench(tmp_path, duration=120, idle_exit=5)


@pytest.fixture
def long_bench(tmp_path):
    """As ``bench``, for a test that plans between its CLI calls (15 min, 2 min idle)."""
    yield from _bench(tmp_path, duration=900, idle_exit=120)


def _bench(tmp_path, duration, idle_exit):
    truth = tmp_path / "truth.json"
    with emulator_process(truth, duration=duration, idle_exit=idle_exit) as (_, pty, port):
        yield pty, port, truth


@pytest.mark.integration
def test_register_recovers_the_hidden_tracker_transform(bench, tmp_path):
    pty, port, truth = bench
    out = tmp_path / "reg.json"
    # six straight poses over a 20 deg roll span and 5 mm of insertion: shorter moves than
    # 40 deg / 8 mm (about 3 s less of stage travel) with the same recovered transform
    # (measured 0.07-0.08 mm / 0.14-0.15 deg against 0.14-0.25 mm / 0.23-0.30 deg)
    r = _tacter("register", "--rig", f"serial:{pty}", "--tracker", f"igtl:127.0.0.1:{port}",
                "-o", str(out), "--rolls", "3", "--roll-span-deg", "20",
                "--insertions-mm", "0,5", timeout=60)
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
    emulator's true tip; then the same plan on the in-process SimulatedRig (either order
    works: the holds once blamed on the first closed-loop build were the emulator's
    200-step catch-ups, see benchmarks/bench_bench.py)."""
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
    from hardware.igtl_tracker import IGTLTracker
    from hardware.plants import StiffnessPlant
    from hardware.sim_device import SimDevice

    dev = slowed(SimDevice(rig_cfg, StiffnessPlant(robot), heartbeat_timeout=None), 0.003)
    wall0 = time.monotonic()
    with served(dev, tracker=True, max_catch_up=5) as srv:
        th = srv.thread
        with IGTLTracker("127.0.0.1", srv.server.port, connect_timeout=5.0) as tr:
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


def test_tracker_stays_on_the_rig_clock_while_the_device_falls_behind(robot, rig_cfg):
    """The emulator on a loaded machine drops the time it cannot catch up (its device clock
    falls behind the wall clock; here a 1 ms step takes 1.2 ms or more of sleep, so ~0.45 s
    a second): the serial rig's clock offset follows it, so the tracker's samples, put on the
    rig's clock, stay near or before the rig's newest frame. The maximum over the last 200
    tracker reads it replaced lagged the fall and put samples ever further after the newest
    frame (the closed loop dropped them)."""
    from hardware.igtl_tracker import IGTLTracker
    from hardware.plants import StiffnessPlant
    from hardware.registration import RegisteredTracker
    from hardware.serial_rig import SerialRig
    from hardware.sim_device import SimDevice

    dev = slowed(SimDevice(rig_cfg, StiffnessPlant(robot), heartbeat_timeout=None), 0.0012)
    th_start = time.monotonic()
    with served(dev, tracker=True, max_catch_up=5) as srv:
        with SerialRig(srv.path, robot) as rig, RegisteredTracker(
                IGTLTracker("127.0.0.1", srv.server.port, connect_timeout=5.0), np.eye(4),
                rig=rig) as tr:
            ahead, err, n, t_end = [], [], 0, time.monotonic() + 2.0
            while time.monotonic() < t_end:
                time.sleep(0.02)
                frames = [f for f in tr.read() if f.valid]
                t_rig = rig.read().t
                ahead += [f.t - t_rig for f in frames]
                n += len(frames)
                # the rig's estimate against the device clock now (same process)
                err.append(rig.clock_offset() - (dev.t - time.monotonic()))
            behind = time.monotonic() - th_start - dev.t
            assert n > 10 and behind > 0.5, (n, behind)        # it did fall behind
            # the estimate lags the fall by its rate (~0.45 s/s here) times the 0.1 s window
            assert np.median(np.abs(err)) < 0.1, np.percentile(np.abs(err), [50, 100])
            # sampled 25 ms before they are sent, the samples land before the newest frame
            # but for the frames' transport and that lag (the old maximum: ~behind, 1 s)
            assert max(ahead) < 0.15, max(ahead)


def _mounted_registration(truth_file, robot, path):
    """The registration ``tacter register`` recovers (tracker -> the base as mounted), taken
    from the emulator's truth file: for runs that test the run, not the fit."""
    from hardware.registration import Registration

    M = np.array(json.loads(truth_file.read_text())["tracker_from_robot_base_mm"], dtype=float)
    M[:3, 3] *= 1e-3
    name, sha = robot_identity(robot)
    return save_registration(Registration(np.linalg.inv(M), name, sha, 0.0, 0.0, 0, 0), path)


def _in_process_registered(plan, robot, model, rig_cfg, seed=3):
    """The same plan on the in-process SimulatedRig with what a registration gives on the
    bench: the true tip, and so the tracker, in the base *as mounted* (the rig's base
    perturbation removed). Without it the simulated tracker reads in the nominal base, and its
    0.4 mm axial mount offset stays in every error of a plan at the insertion and translation
    lower limits (nothing can retract): that was the 0.35 mm bench vs in-process gap."""
    from hardware.sim_rig import SimulatedRig, report_true_tip_in_mounted_base
    from hardware.sim_tracker import SimulatedTracker
    from tacter_ctrl.control.executor import execute_plan

    with SimulatedRig(robot, rig_cfg, seed=seed) as srig:
        report_true_tip_in_mounted_base(srig)
        with SimulatedTracker(srig, seed=seed + 1) as st:
            return execute_plan(plan, srig, model, tracker=st)


def _short_plan_file(model, path, duration=1.5):
    """A paper configuration (OS-IN-L, ``duration`` s) as a plan file of the shipped robot."""
    from tacter_ctrl.experiments.trajectories import paper_configurations
    from tacter_ctrl.plans.files import save_plan
    from tacter_ctrl.plans.types import Plan, PlanStats

    traj = paper_configurations(model, n_poses=6, duration=duration, only=("OS-IN-L",))[
        "OS-IN-L"].trajectory
    src = str(getattr(model.robot, "source", "") or "")
    plan = Plan("", "point", np.asarray(traj.tip[-1], dtype=float), src, "paper", 0, True,
                PlanStats(duration=float(traj.duration)), traj)
    save_plan(plan, path)
    from tacter_ctrl.plans.files import load_plan
    return load_plan(path)


def _bench_execute(pty, port, plan_file, reg, timeout=120):
    r = _tacter("execute", str(plan_file), "--rig", f"serial:{pty}", "--tracker",
                f"igtl:127.0.0.1:{port}", "--registration", str(reg), "--truth",
                f"igtl:127.0.0.1:{port}", "--json", timeout=timeout)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return json.loads(r.stdout[r.stdout.index("{"):])


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.timeout(300)
def test_execute_over_the_bench_matches_in_process(bench, tmp_path, robot, model, rig_cfg):
    """``tacter execute --rig serial:PTY --tracker igtl:... --registration --truth`` closes
    the loop through the wire protocol and the network, scored against the emulator's
    noise-free true tip through the same registration; the same plan in process (registered
    alike) is within 0.2 mm of it."""
    from tolerances_hw import (
        BENCH_CLOSED_LOOP_MAX_M,
        BENCH_CLOSED_LOOP_MEAN_M,
        BENCH_VS_IN_PROCESS_M,
    )

    pty, port, truth = bench
    plan = _short_plan_file(model, tmp_path / "plan.json")
    t0 = time.monotonic()
    rep = _bench_execute(pty, port, tmp_path / "plan.json",
                         _mounted_registration(truth, robot, tmp_path / "reg.json"))
    assert rep["completed"] and rep["closed_loop"] and rep["truth"] == "true tip", rep
    assert rep["mean_error_mm"] * 1e-3 <= BENCH_CLOSED_LOOP_MEAN_M, rep
    assert rep["max_error_mm"] * 1e-3 <= BENCH_CLOSED_LOOP_MAX_M, rep
    t1 = time.monotonic()
    sim = _in_process_registered(plan, robot, model, rig_cfg)
    print(f"bench execute {t1 - t0:.1f} s, in process {time.monotonic() - t1:.1f} s")
    assert sim.completed, sim.summary()
    print(f"bench mean {rep['mean_error_mm']:.3f} max {rep['max_error_mm']:.3f} mm "
          f"({rep['ticks_per_wall_s']} ticks/s); in process mean {sim.mean_error * 1e3:.3f} "
          f"max {sim.max_error * 1e3:.3f} mm")
    assert abs(rep["mean_error_mm"] * 1e-3 - sim.mean_error) <= BENCH_VS_IN_PROCESS_M, \
        (rep["mean_error_mm"], sim.mean_error * 1e3)


def test_truth_tap_gives_the_rig_the_registered_true_tip(robot, rig_cfg, tmp_path):
    """``make_tracker(..., registration=..., truth='igtl:...')`` (what ``--truth`` builds):
    while connected the serial rig tells its true tip, the emulator's noise-free
    TrueTipToTracker mapped by the registration; at rest it is the device's true tip in the
    registered base to float32 precision, the noisy tracker agrees within its noise."""
    from hardware.capabilities import KnowsTrueTip
    from hardware.factory import make_tracker
    from hardware.plants import StiffnessPlant
    from hardware.registration import Registration
    from hardware.serial_rig import SerialRig
    from hardware.sim_device import SimDevice

    dev = SimDevice(rig_cfg, StiffnessPlant(robot), heartbeat_timeout=None)
    with served(dev, tracker=True) as srv:
        path, server = srv.path, srv.server
        name, sha = robot_identity(robot)
        reg = save_registration(Registration(np.linalg.inv(server.T), name, sha, 0.0, 0.0, 0,
                                             0), tmp_path / "reg.json")
        with SerialRig(path, robot) as rig:
            tr = make_tracker(f"igtl:127.0.0.1:{server.port}", rig, registration=reg,
                              robot=robot, truth=f"igtl:127.0.0.1:{server.port}")
            assert isinstance(rig, KnowsTrueTip)       # a run built now scores against it
            with tr:
                time.sleep(0.3)
                p, R = rig.true_tip_pose()
                p_dev, R_dev = server.truth.true_tip_pose(dev.t)     # device base frame
                np.testing.assert_allclose(p, p_dev, atol=2e-6)
                np.testing.assert_allclose(R, R_dev, atol=1e-5)
                seen = [f.position for f in tr.read() if f.valid]
                assert seen and np.linalg.norm(np.mean(seen, axis=0) - p) < 1.5e-3
            assert not isinstance(rig, KnowsTrueTip)


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.timeout(900)
def test_register_plan_execute_on_a_phantom_through_the_bench(long_bench, tmp_path, robot,
                                                              model, rig_cfg):
    """The whole bench chain by the CLI, as a lab runs it: ``tacter register`` against the
    emulator, ``tacter plan`` in the shipped typical phantom, ``tacter execute`` over the
    serial rig and the OpenIGTLink tracker with that registration (scored against the
    emulator's true tip through it): mean <= 0.5 mm, max <= 1.5 mm, and within 0.2 mm of the
    same plan in process."""
    from tolerances_hw import (
        BENCH_CLOSED_LOOP_MAX_M,
        BENCH_CLOSED_LOOP_MEAN_M,
        BENCH_VS_IN_PROCESS_M,
    )

    from tacter_ctrl.plans.files import load_plan

    pty, port, _ = long_bench
    reg = tmp_path / "reg.json"
    r = _tacter("register", "--rig", f"serial:{pty}", "--tracker", f"igtl:127.0.0.1:{port}",
                "-o", str(reg), timeout=300)
    assert r.returncode == 0, r.stderr
    r = _tacter("plan", "--scenario", "typical", "--target", "sphenoid_ostium", "-o",
                str(tmp_path / "plan.json"), timeout=300)
    assert r.returncode == 0, r.stderr
    rep = _bench_execute(pty, port, tmp_path / "plan.json", reg, timeout=300)
    assert rep["completed"] and rep["closed_loop"] and rep["truth"] == "true tip", rep
    assert rep["mean_error_mm"] * 1e-3 <= BENCH_CLOSED_LOOP_MEAN_M, rep
    assert rep["max_error_mm"] * 1e-3 <= BENCH_CLOSED_LOOP_MAX_M, rep
    sim = _in_process_registered(load_plan(tmp_path / "plan.json"), robot, model, rig_cfg)
    print(f"bench mean {rep['mean_error_mm']:.3f} max {rep['max_error_mm']:.3f} mm; in "
          f"process mean {sim.mean_error * 1e3:.3f} max {sim.max_error * 1e3:.3f} mm")
    assert sim.completed, sim.summary()
    assert abs(rep["mean_error_mm"] * 1e-3 - sim.mean_error) <= BENCH_VS_IN_PROCESS_M


#: A target 5 mm beyond the straight robot's start tip along the typical phantom's entry
#: (anatomy frame, mm): a 1.9 s plan (57 samples, straight insertion with a small outer bend),
#: planned in ~3 s, so the whole CLI run fits the default run.
NEAR_TARGET_MM = "4.47,-30.6,18.0"


@pytest.mark.integration
def test_run_on_a_phantom_over_the_bench_matches_in_process(bench, tmp_path, robot, model,
                                                            rig_cfg):
    """``tacter run --rig serial:PTY --tracker igtl:... --registration --truth igtl:...`` in
    the shipped typical phantom: plans, closes the loop through the wire protocol and the
    network, and writes its report, whose errors (against the emulator's noise-free true tip,
    through the registration) are within the acceptance bounds; the same plan in process
    (registered alike) is within 0.2 mm. The registration is the emulator's hidden transform
    (its truth file): ``tacter register`` recovering it is the test above."""
    from tolerances_hw import (
        BENCH_CLOSED_LOOP_MAX_M,
        BENCH_CLOSED_LOOP_MEAN_M,
        BENCH_VS_IN_PROCESS_M,
    )

    from tacter_ctrl.plans.files import load_plan

    pty, port, truth = bench
    out = tmp_path / "report"
    t0 = time.monotonic()
    r = _tacter("run", "--scenario", "typical", "--target", NEAR_TARGET_MM, "--rig",
                f"serial:{pty}", "--tracker", f"igtl:127.0.0.1:{port}", "--registration",
                str(_mounted_registration(truth, robot, tmp_path / "reg.json")), "--truth",
                f"igtl:127.0.0.1:{port}", "-o", str(out), timeout=120)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    t1 = time.monotonic()
    rep = json.loads((out / "report.json").read_text())
    ex = rep["execution"]
    assert ex["completed"] and ex["closed_loop"] and ex["truth"] == "true tip", ex
    assert any(n.startswith("truth: the rig emulator's noise-free TrueTipToTracker from "
                            f"igtl:127.0.0.1:{port}, through the registration ")
               for n in ex["notes"]), ex["notes"]
    assert not ex["faults"], ex
    assert ex["mean_error_mm"] * 1e-3 <= BENCH_CLOSED_LOOP_MEAN_M, ex
    assert ex["max_error_mm"] * 1e-3 <= BENCH_CLOSED_LOOP_MAX_M, ex
    assert rep["plan"]["success"] and (out / "report.html").is_file()
    # after the bench run, not beside it: on 2 cores a second CPU-bound process starves the
    # emulators of this and the neighbouring bench tests (no FRAME for 200 ms: they stop)
    sim = _in_process_registered(load_plan(out / "plan.json"), robot, model, rig_cfg)
    print(f"tacter run over the bench {t1 - t0:.1f} s: mean {ex['mean_error_mm']:.3f} max "
          f"{ex['max_error_mm']:.3f} mm ({ex['ticks_per_wall_s']} ticks/s); in process "
          f"{time.monotonic() - t1:.1f} s: mean {sim.mean_error * 1e3:.3f} max "
          f"{sim.max_error * 1e3:.3f} mm")
    assert sim.completed and sim.closed_loop, sim.summary()
    assert abs(ex["mean_error_mm"] * 1e-3 - sim.mean_error) <= BENCH_VS_IN_PROCESS_M, \
        (ex["mean_error_mm"], sim.mean_error * 1e3)


def test_experiment_reads_the_registration_file_of_tacter_register(capsys, tmp_path, robot):
    """``tacter experiment --registration`` reads the same file as execute/run/teleop: a file
    of another robot, a non-rigid matrix and the old raw ``tracker_to_base`` JSON are refused
    in one line, exit 2, before any rig is built."""
    name, sha = robot_identity(robot)
    M = np.eye(4)
    M[:3, 3] = (1e-3, 0, 0)
    good = save_registration(Registration(M, name, sha, 1e-4, 2e-4, 4, 2), tmp_path / "g.json")
    data = json.loads(good.read_text())
    (tmp_path / "other.json").write_text(json.dumps(dict(data, robot="tacter-3tube")))
    S = np.eye(4)
    S[1, 1] = 1.1
    (tmp_path / "shear.json").write_text(json.dumps(dict(data, tracker_to_base_mm=S.tolist())))
    (tmp_path / "raw.json").write_text(json.dumps({"tracker_to_base": np.eye(4).tolist()}))
    base = ["experiment", "--rig", "serial:/dev/tacter-no-such-port", "--tracker",
            "igtl:127.0.0.1:1", "--out", str(tmp_path / "out"), "--registration"]
    assert "robot: made for 'tacter-3tube'" in _one_line_exit_2(
        [*base, str(tmp_path / "other.json")], capsys)
    assert "not a rigid transform" in _one_line_exit_2([*base, str(tmp_path / "shear.json")],
                                                       capsys)
    assert "schema" in _one_line_exit_2([*base, str(tmp_path / "raw.json")], capsys)
    # the good file gets past the registration to the rig (whose port does not exist)
    assert "no such serial port" in _one_line_exit_2([*base, str(good)], capsys)


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.timeout(300)
def test_sigint_during_a_bench_run_holds_and_leaves_a_readable_log(bench, tmp_path, model,
                                                                    robot):
    """Ctrl-C (SIGINT) to ``tacter execute`` over the serial rig mid-run: exit 130 with one
    line, the host's STOP in the telemetry log, and ``tacter log show`` reads the log."""
    pty, port, truth = bench
    # 8 s of plan: the SIGINT, 1 s after frames flow, must land mid-run (a 1.5 s plan could
    # end first on a loaded machine, and the run then exited 0)
    _short_plan_file(model, tmp_path / "plan.json", duration=8.0)
    log = tmp_path / "run.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tacter_ctrl.cli.main", "execute", str(tmp_path / "plan.json"),
         "--rig", f"serial:{pty}", "--tracker", f"igtl:127.0.0.1:{port}", "--registration",
         str(_mounted_registration(truth, robot, tmp_path / "reg.json")), "--log", str(log)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (log.exists() and log.stat().st_size > 20000):   # frames are flowing
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.1)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "tacter execute: interrupted", err
    r = _tacter("log", "show", str(log), "--no-png", timeout=120)
    assert r.returncode == 0, r.stderr
    from hardware.telemetry import read_log
    back = read_log(log)
    assert back.complete, back.torn               # the recorder closed cleanly
    kinds = [c.get("kind") for c in back.commands]
    assert "stop" in kinds[-3:], kinds[-5:]

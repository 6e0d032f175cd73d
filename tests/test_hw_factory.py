"""The rig/tracker factory: spec strings -> rigs and trackers, one-line errors for bad specs."""

import subprocess
import sys

import pytest

from hardware.factory import (
    RIG_FORMS,
    TRACKER_FORMS,
    RigSpec,
    SpecError,
    TrackerSpec,
    check_specs,
    default_tracker_spec,
    make_rig,
    make_tracker,
    parse_rig_spec,
    parse_tracker_spec,
)


@pytest.mark.parametrize("spec, want", [
    ("sim", RigSpec("sim")), (" sim ", RigSpec("sim")),
    ("serial:/dev/ttyACM0", RigSpec("serial", "/dev/ttyACM0")),
    ("serial:COM3", RigSpec("serial", "COM3")),
])
def test_rig_specs_parse_and_print_back(spec, want):
    got = parse_rig_spec(spec)
    assert got == want
    assert parse_rig_spec(str(got)) == got


@pytest.mark.parametrize("spec, want", [
    ("sim", TrackerSpec("sim")), ("none", TrackerSpec("none")), (None, TrackerSpec("none")),
    ("ndi", TrackerSpec("ndi")), ("ndi:/dev/ttyUSB0", TrackerSpec("ndi", "/dev/ttyUSB0")),
    ("igtl:127.0.0.1:18944", TrackerSpec("igtl", 18944, "127.0.0.1")),
    ("igtl:localhost:1", TrackerSpec("igtl", 1, "localhost")),
])
def test_tracker_specs_parse_and_print_back(spec, want):
    got = parse_tracker_spec(spec)
    assert got == want
    assert parse_tracker_spec(str(got)) == got


@pytest.mark.parametrize("spec", ["", "simulated", "serial", "serial:", "usb:/dev/x", "SIM"])
def test_bad_rig_spec_is_one_line_naming_it_and_the_forms(spec):
    with pytest.raises(SpecError) as e:
        parse_rig_spec(spec)
    msg = str(e.value)
    assert "\n" not in msg and repr(spec) in msg and RIG_FORMS in msg


@pytest.mark.parametrize("spec", ["", "aurora", "ndi:", "igtl:18944", "igtl:host:port",
                                  "igtl:host:0", "igtl:host:70000", "igtl::18944"])
def test_bad_tracker_spec_is_one_line_naming_it_and_the_forms(spec):
    with pytest.raises(SpecError) as e:
        parse_tracker_spec(spec)
    msg = str(e.value)
    assert "\n" not in msg and repr(spec) in msg and TRACKER_FORMS in msg


def test_pairs_that_cannot_work_are_refused_before_anything_is_built():
    assert check_specs("sim", "sim") == (RigSpec("sim"), TrackerSpec("sim"))
    assert check_specs("serial:/dev/x", "ndi")[1] == TrackerSpec("ndi")
    assert check_specs("serial:/dev/x", "igtl:127.0.0.1:5")[1].port == 5
    with pytest.raises(SpecError, match="true tip"):
        check_specs("serial:/dev/x", "sim")
    with pytest.raises(SpecError, match="NDI"):
        check_specs("sim", "ndi:/dev/x")
    assert default_tracker_spec("sim") == "sim"
    assert default_tracker_spec("serial:/dev/x") == "ndi"


def test_sim_rig_gets_the_robot_files_settings_and_start(robot, rig_cfg):
    from hardware.sim_rig import SimulatedRig

    start = dict.fromkeys(rig_cfg.axis_names, 0.0)
    start["inner_translation"] = 12e-3
    rig = make_rig("sim", robot, seed=3, initial_positions=start, sim={"dt": 2e-3})
    assert isinstance(rig, SimulatedRig) and rig.cfg == rig_cfg
    assert rig.seed == 3 and rig.dt == 2e-3
    with rig:
        assert rig.read().position("inner_translation") == pytest.approx(12e-3, abs=1e-6)
        tr = make_tracker("sim", rig, seed=1)
        with tr:
            assert tr.read() is not None
        assert make_tracker("none", rig) is None
        with pytest.raises(SpecError, match="NDI"):
            make_tracker("ndi", rig)


def test_serial_rig_is_built_not_connected(robot, rig_cfg):
    from hardware.capabilities import KnowsTrueTip
    from hardware.serial_rig import SerialRig

    rig = make_rig("serial:/dev/does-not-exist", robot, serial={"baudrate": 2_000_000})
    assert isinstance(rig, SerialRig) and rig.port == "/dev/does-not-exist"
    assert rig.baudrate == 2_000_000 and rig.cfg == rig_cfg
    assert not isinstance(rig, KnowsTrueTip)
    with pytest.raises(SpecError, match="true tip"):
        make_tracker("sim", rig)


def test_igtl_spec_builds_the_openigtlink_tracker(robot):
    """igtl:HOST:PORT gives the OpenIGTLink tracker (nothing connects until connect())."""
    rig = make_rig("serial:/dev/does-not-exist", robot)
    tr = make_tracker("igtl:127.0.0.1:18944", rig, igtl={"device": "StylusTip"})
    assert type(tr).__name__ == "IGTLTracker"
    assert tr.device == "StylusTip"


@pytest.mark.parametrize("cmd", [
    ["execute", "plan.json", "--rig", "usb0"],
    ["execute", "plan.json", "--tracker", "aurora"],
    ["teleop", "--rig", "serial:"],
    ["teleop", "--rig", "serial:/dev/x", "--tracker", "sim"],
    ["experiment", "--rig", "sim", "--tracker", "ndi", "-o", "out"],
])
def test_cli_bad_spec_exit_2_one_line(cmd, tmp_path):
    r = subprocess.run([sys.executable, "-m", "tacter_ctrl.cli.main", *cmd], cwd=tmp_path,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "rig" in lines[0] or "tracker" in lines[0]

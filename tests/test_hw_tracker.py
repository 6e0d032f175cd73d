"""SimulatedTracker statistics and the NDI Aurora adapter against a faked library."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest
from tolerances_hw import TRACKER_RMS_REL

from hardware.errors import TrackerError
from hardware.ndi import AuroraTracker, quaternion_to_matrix
from hardware.sim_rig import SimulatedRig
from hardware.sim_tracker import SimulatedTracker, TrackerOptions
from tacter_ctrl.robot_file import load_robot


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def test_rate_noise_latency_and_gaps(robot):
    opts = TrackerOptions(dropout=0.05, distortion_rate=0.0, latency=0.025)
    # 5 ms steps: the tracker samples at 40 Hz, the rig only has to hold still
    with SimulatedRig(robot, truth="stiffness", dt=5e-3) as rig, \
            SimulatedTracker(rig, opts, seed=1) as trk:
        rig.command(positions={"outer": 2e-3})
        rig.wait(5.0)                                 # settle, then hold still
        trk.read()
        rig.wait(50.0)
        frames = trk.read()
        # 40 Hz on the simulated clock, consecutive frame numbers, gaps explicit
        assert len(frames) == pytest.approx(50 * 40, abs=1)
        nums = [f.frame_number for f in frames]
        assert nums == list(range(nums[0], nums[0] + len(nums)))
        valid = [f for f in frames if f.valid]
        gaps = len(frames) - len(valid)
        assert 0.02 < gaps / len(frames) < 0.12
        assert all(np.all(np.isnan(f.position)) for f in frames if not f.valid)
        # latency: the newest sample is at least `latency` old when delivered
        assert rig.now() - frames[-1].t >= opts.latency - 1e-9
        p_true, _ = rig.true_tip_pose()
        err = np.array([f.position - p_true for f in valid])
        rms = np.sqrt(np.mean(np.sum(err ** 2, axis=1)))
        assert rms == pytest.approx(opts.noise_rms, rel=TRACKER_RMS_REL)


def test_distortion_bursts_degrade_quality(robot):
    opts = TrackerOptions(dropout=0.0, distortion_rate=1.0, distortion_duration=0.5,
                          distortion_magnitude=4e-3)
    with SimulatedRig(robot, truth="stiffness", dt=5e-3) as rig, \
            SimulatedTracker(rig, opts, seed=2) as trk:
        rig.wait(30.0)
        frames = trk.read()
        dist = np.array([f.extra["distortion"] for f in frames])
        q = np.array([f.quality for f in frames])
        assert dist.max() > 2e-3
        assert q[dist > 1e-3].min() > q[dist == 0].max()


def test_tracker_deterministic(robot):
    def run():
        with SimulatedRig(robot, truth="stiffness") as rig, SimulatedTracker(rig, seed=5) as t:
            rig.wait(2.0)
            return [f.position for f in t.read() if f.valid]
    a, b = run(), run()
    assert np.array_equal(np.array(a), np.array(b))


# ---- NDI Aurora against a faked scikit-surgerynditracker --------------------------------------

class FakeNDITracker:
    """Stands in for sksurgerynditracker.nditracker.NDITracker (same constructor and
    get_frame() return shape: ports, time stamps, frame numbers, 1x7 rows (qw qx qy qz x y z
    in mm), quality)."""

    instances: list = []
    script: list = []
    error: Exception | None = None

    def __init__(self, configuration):
        if FakeNDITracker.error is not None:
            raise FakeNDITracker.error
        self.configuration = configuration
        self.calls = []
        FakeNDITracker.instances.append(self)

    def start_tracking(self):
        self.calls.append("start_tracking")

    def stop_tracking(self):
        self.calls.append("stop_tracking")

    def close(self):
        self.calls.append("close")

    def get_frame(self):
        self.calls.append("get_frame")
        fn, row, q = FakeNDITracker.script.pop(0)
        return [10], [123.0], [fn], [np.array([row])], [q]


@pytest.fixture
def fake_ndi(monkeypatch):
    pkg = types.ModuleType("sksurgerynditracker")
    mod = types.ModuleType("sksurgerynditracker.nditracker")
    mod.NDITracker = FakeNDITracker
    pkg.nditracker = mod
    monkeypatch.setitem(sys.modules, "sksurgerynditracker", pkg)
    monkeypatch.setitem(sys.modules, "sksurgerynditracker.nditracker", mod)
    FakeNDITracker.instances = []
    FakeNDITracker.error = None
    FakeNDITracker.script = []
    return FakeNDITracker


def test_aurora_frames_gaps_and_units(fake_ndi):
    nan = float("nan")
    fake_ndi.script = [
        (100, [1, 0, 0, 0, 10.0, 20.0, 30.0], 0.2),
        (100, [1, 0, 0, 0, 10.0, 20.0, 30.0], 0.2),        # same frame number: nothing new
        (103, [0.7071068, 0, 0, 0.7071068, 11.0, 20.0, 30.0], 0.3),   # 2 samples missed
        (104, [nan] * 7, nan),                              # tool MISSING
    ]
    trk = AuroraTracker("/dev/ttyUSB0", tool_names=["tip"])
    assert fake_ndi.instances == []                          # constructor talks to nothing
    with trk:
        dev = fake_ndi.instances[0]
        assert dev.configuration == {"tracker type": "aurora", "ports to probe": 20,
                                     "use quaternions": True, "serial port": "/dev/ttyUSB0"}
        a = trk.read()
        assert len(a) == 1 and a[0].valid and a[0].frame_number == 100
        assert a[0].position == pytest.approx([0.010, 0.020, 0.030])    # mm -> m
        assert a[0].tool == "tip" and a[0].quality == 0.2
        assert trk.read() == []
        b = trk.read()
        assert [(f.frame_number, f.valid) for f in b] == [(101, False), (102, False),
                                                           (103, True)]
        # quaternion (cos 45, 0, 0, sin 45): 90 degrees about z
        assert b[2].rotation == pytest.approx(np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]),
                                              abs=1e-6)
        assert quaternion_to_matrix([1, 0, 0, 0]) == pytest.approx(np.eye(3))
        c = trk.read()
        assert [(f.frame_number, f.valid) for f in c] == [(104, False)]
    assert dev.calls == ["start_tracking"] + ["get_frame"] * 4 + ["stop_tracking", "close"]


def test_aurora_permission_error_is_actionable(fake_ndi):
    fake_ndi.error = OSError("Could not connect to an NDI device on the chosen port. Do you "
                             "have sufficient privilege to connect to the device? (e.g. on "
                             "Linux are you part of the \"dialout\" group?)")
    with pytest.raises(TrackerError, match="usermod -aG dialout"):
        AuroraTracker("/dev/ttyUSB0").connect()


def test_aurora_missing_rom_is_actionable(fake_ndi, tmp_path):
    with pytest.raises(TrackerError, match="ROM"):
        AuroraTracker(romfiles=[tmp_path / "missing.rom"]).connect()
    assert fake_ndi.instances == []
    fake_ndi.error = FileNotFoundError("ROM file 'x.rom' not found.")
    with pytest.raises(TrackerError, match="tool definition"):
        AuroraTracker().connect()


def test_aurora_without_library_is_actionable(monkeypatch):
    monkeypatch.setitem(sys.modules, "sksurgerynditracker", None)
    monkeypatch.setitem(sys.modules, "sksurgerynditracker.nditracker", None)
    with pytest.raises(TrackerError, match="pip install"):
        AuroraTracker().connect()

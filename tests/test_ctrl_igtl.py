"""OpenIGTLink loopback: a pyigtl server (standing in for 3D Slicer) receives the tip
TRANSFORM and the shape POINT list, and a POINT target sent from it becomes the setpoint."""

import socket
import time

import numpy as np
import pytest

pyigtl = pytest.importorskip("pyigtl")

from tolerances_ctrl import IGTL_POINT_M  # noqa: E402

from hardware.sim_rig import SimulatedRig  # noqa: E402
from hardware.sim_tracker import SimulatedTracker  # noqa: E402
from tacter_ctrl.control.igtl_bridge import IGTLBridge, IGTLError  # noqa: E402
from tacter_ctrl.control.teleop import ScriptedInput, TeleopSession  # noqa: E402


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _until(cond, session, timeout=8.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        session.tick()
        if cond():
            return True
        time.sleep(0.002)
    return False


def test_loopback_tip_stream_and_target_point(robot, model, rig_cfg):
    cfg = rig_cfg
    start = dict.fromkeys(cfg.axis_names, 0.0)
    start["inner_translation"] = 20e-3
    start["inner_left"] = 1.5e-3
    port = _free_port()
    server = pyigtl.OpenIGTLinkServer(port=port, local_server=True)
    try:
        with SimulatedRig(robot, cfg, seed=0, initial_positions=start) as rig, \
                SimulatedTracker(rig, seed=1) as tr, \
                IGTLBridge("127.0.0.1", port, node_stride=5) as br:
            src = ScriptedInput([(0.0, 1000.0, (0.0, 0.0, 0.0))], quit_at_end=False)
            s = TeleopSession(rig, model, tr, source=src, bridge=br)
            s.start(settle=0.5)
            got = {}

            def received():
                for m in server.get_latest_messages():
                    got[m.device_name] = m
                return "TACTER_Tip" in got and "TACTER_Shape" in got

            assert _until(received, s), f"server got {list(got)}"
            M = np.asarray(got["TACTER_Tip"].matrix, dtype=float)
            assert M.shape == (4, 4)
            # translation in mm, close to the estimated tip (the stream runs at 20 Hz)
            assert np.linalg.norm(M[:3, 3] - s.loop.estimated_tip() * 1e3) < 0.5
            P = np.atleast_2d(np.asarray(got["TACTER_Shape"].positions, dtype=float))
            assert P.shape[1] == 3 and len(P) >= 5
            assert np.linalg.norm(P[-1] - s.loop.estimated_tip() * 1e3) < 0.5
            # a target point from "Slicer": 1 mm further in +x (reachable by bending)
            before = s.setpoint
            target = s.loop.estimated_tip() + np.array([1.0e-3, 0.0, 0.0])
            server.send_message(pyigtl.PointMessage(positions=target * 1e3,
                                                    device_name="TACTER_Target"), wait=False)
            assert _until(lambda: s.target is not None, s), s.faults
            assert np.linalg.norm(s.setpoint - target) <= IGTL_POINT_M
            assert np.linalg.norm(before - target) > 0.9e-3
            # the controller drives the tip there (closed loop through IK)
            t0 = rig.now()
            while rig.now() - t0 < 3.0:
                s.tick()
            assert np.linalg.norm(rig.true_tip_pose()[0] - target) < 0.5e-3
    finally:
        server.stop()


def test_bridge_messages_and_errors():
    br = IGTLBridge(anatomy_T_base=np.eye(4), node_stride=2)
    pose = np.eye(4)
    pose[:3, 3] = [1e-3, 2e-3, 30e-3]
    P = np.column_stack([np.zeros(7), np.zeros(7), np.linspace(0, 30e-3, 7)])
    msgs = br.messages(pose, P)
    assert [m.device_name for m in msgs] == ["TACTER_Tip", "TACTER_Shape"]
    assert np.allclose(np.asarray(msgs[0].matrix)[:3, 3], [1, 2, 30])
    assert len(msgs[1].positions) == 4                           # nodes 0, 2, 4, 6
    with pytest.raises(IGTLError, match="4, 4"):
        br.messages(np.eye(3))
    with pytest.raises(IGTLError, match="connect"):
        br.send_state(pose)
    with pytest.raises(IGTLError, match="port"):
        IGTLBridge(port=0)

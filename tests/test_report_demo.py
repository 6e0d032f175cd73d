"""The demo's main job needs the robot (issue 14): onto the sellar face of the default phantom
a straight insertion collides, and the plan bends the robot around the anatomy in phases."""

from __future__ import annotations

import numpy as np

from tacter_ctrl.cli.cmd_demo import DEMO_TARGET

#: The plan must bend the inner robot by more than this tension, N (issue 14 acceptance).
MIN_INNER_TENSION = 0.5


def _problem():
    from test_report_clearance import _problem

    return _problem("typical", DEMO_TARGET)


def test_straight_insertion_to_the_demo_target_collides():
    pb = _problem()
    e = pb.scenario.entry
    # a straight robot (any roll, no tension) from the entry to the target: the segment,
    # with the inner robot's radius, in the exact field
    s = np.linspace(0.0, 1.0, 400)[:, None]
    line = e.point + s * (pb.target_point - e.point)
    pcs = pb.field.point_clearance(line, float(np.min(pb.fk.radius)))
    worst = min(float(pc.slack.min()) for r, pc in pcs.items() if r != "free_space")
    assert worst < 0.0, f"straight line clears every wall and critical structure ({worst})"
    # and the straight robot along its own axis never reaches the target (off the entry line)
    off = np.linalg.norm(np.cross(pb.target_point - e.point, e.direction))
    assert off > pb.goal_tolerance


def test_demo_plan_bends_the_robot_in_phases():
    from planners.pipeline import plan, summary

    pb = _problem()
    r = plan(pb, seed=1)
    assert r.success, r.reason
    q = r.plan.trajectory.q
    assert np.abs(q[:, 3]).max() > MIN_INNER_TENSION
    s = summary(r)
    text = " ".join(s["phases"])
    assert "bend the inner robot" in text and "advance the inner robot" in text
    assert s["actuator_travel"]["inner_tension_n"] > MIN_INNER_TENSION
    # no needless tension: an outer tension at the goal moves the tip by the goal tolerance
    # at least (the IK's 0.09 N on the stiff shipped outer robot moved it 0.04 mm)
    from planners.effort import outer_is_needless

    g = q[-1]
    assert g[2] == 0.0 or not outer_is_needless(pb, g), g

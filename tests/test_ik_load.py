"""IK with an external load: the shooting residual as NLP constraints (issue 3)."""

import numpy as np
import pytest
from tolerances_ik import LIMIT_REL, ROUND_TRIP_M

from tacter_ctrl.ik import IKProblem, IKSolver

FORCE = np.array([0.0, 0.05, -0.02])  # N, base frame


@pytest.fixture(scope="module")
def setup(robot, model):
    return robot, model, IKSolver(model)


@pytest.mark.parametrize("outer, inner, trans, roll", [(3.0, 1.0, 0.015, 0.3),
                                                       (1.0, -3.0, 0.005, 2.0)])
def test_tip_load_round_trip(setup, outer, inner, trans, roll):
    robot, model, solver = setup
    side = "inner_left" if inner >= 0 else "inner_right"
    act = model.actuation(tensions={"outer": outer, side: abs(inner)},
                          translations={"inner": trans}, base_roll=roll, tip_force=FORCE)
    target = model.solve(act, nodes=False).tip_position
    res = solver.solve(IKProblem(target=target, tip_force=FORCE))
    assert res.success, res.reason
    assert np.array_equal(res.actuation.tip_force, FORCE)
    # FK with the load (shooting) of the returned inputs reaches the target
    loaded = model.solve(res.actuation, nodes=False, method="shooting")
    assert np.linalg.norm(loaded.tip_position - target) <= ROUND_TRIP_M
    for j, td in enumerate(robot.tendons):
        assert res.strokes[j] <= td.max_stroke * (1 + LIMIT_REL)
    assert min(res.actuation.tensions[1:]) == 0.0
    # the load matters: the same inputs without it put the tip elsewhere
    free = model.solve(res.actuation.replace(tip_force=np.zeros(3)), nodes=False)
    assert np.linalg.norm(free.tip_position - target) > 1e-4

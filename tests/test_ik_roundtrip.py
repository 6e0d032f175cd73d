"""Issue 3 acceptance: FK(q) -> IK -> FK on 200 seeded random reachable targets."""

import math

import numpy as np
import pytest
from tolerances_ik import LIMIT_REL, ROUND_TRIP_M, ROUND_TRIP_SUCCESS

from tacter_ctrl.ik import IKProblem, IKSolver

N_TARGETS = 200


def sample_configurations(model, rng, n):
    """Random actuations within every limit: tensions 0..max with one inner tendon loaded,
    translation over its range, base roll in [-pi, pi], strokes within max_stroke."""
    robot = model.robot
    max_stroke = np.array([td.max_stroke for td in robot.tendons])
    out = []
    while len(out) < n:
        side = "inner_left" if rng.random() < 0.5 else "inner_right"
        act = model.actuation(
            tensions={"outer": rng.uniform(0, robot.tendons[0].max_tension),
                      side: rng.uniform(0, robot.tendons[1].max_tension)},
            translations={"inner": rng.uniform(*robot.tubes[1].translation)},
            base_roll=rng.uniform(-math.pi, math.pi))
        fk = model.solve(act, nodes=False)
        if np.all(fk.tendon_strokes <= max_stroke):
            out.append((act, fk))
    return out


def check_limits(robot, res):
    """Every limit of the robot file holds at an IK result (success or not)."""
    act = res.actuation
    for j, td in enumerate(robot.tendons):
        assert 0.0 <= act.tensions[j] <= td.max_tension * (1 + LIMIT_REL), td.name
        assert res.strokes[j] <= td.max_stroke * (1 + LIMIT_REL), td.name
    assert min(act.tensions[1], act.tensions[2]) == 0.0, "both inner tendons loaded"
    for k, tube in enumerate(robot.tubes):
        lo, hi = tube.translation
        assert lo - 1e-12 <= act.translations[k] <= hi + 1e-12, tube.name
        lo, hi = tube.rotation
        assert lo - 1e-12 <= act.rotations[k] <= hi + 1e-12, tube.name
    assert -math.pi - 1e-12 <= act.base_roll <= math.pi + 1e-12
    assert act.base_insertion == 0.0


@pytest.fixture(scope="module")
def setup(robot, model):
    return robot, model, IKSolver(model)


def test_round_trip_200_targets(setup):
    robot, model, solver = setup
    rng = np.random.default_rng(20240603)
    samples = sample_configurations(model, rng, N_TARGETS)
    successes = 0
    worst = 0.0
    for _act, fk in samples:
        res = solver.solve(IKProblem(target=fk.tip_position))
        check_limits(robot, res)
        if res.success:
            successes += 1
            # independent FK of the returned inputs (not the solver's own value)
            tip = model.solve(res.actuation, nodes=False).tip_position
            err = float(np.linalg.norm(tip - fk.tip_position))
            assert err <= ROUND_TRIP_M
            assert res.tip_error == pytest.approx(err, abs=1e-12)
            worst = max(worst, err)
        else:
            assert res.reason != "converged"
    assert successes >= math.ceil(ROUND_TRIP_SUCCESS * N_TARGETS), (successes, worst)


def test_round_trip_with_fixed_roll_in_plane(setup):
    """Without base roll the target must be in the bending plane; IK still finds it."""
    robot, model, solver = setup
    rng = np.random.default_rng(7)
    for act, _fk in sample_configurations(model, rng, 20):
        act0 = act.replace(base_roll=0.0)
        tip = model.solve(act0, nodes=False).tip_position
        res = solver.solve(IKProblem(target=tip, free=("tensions", "translations")))
        assert res.success, res.reason
        assert res.actuation.base_roll == 0.0
        assert res.tip_error <= ROUND_TRIP_M
        check_limits(robot, res)

"""Unreachable targets: success False, and the closest reachable tip is no farther from the
target than any sampled workspace point (issue 3 acceptance)."""

import math

import numpy as np
import pytest
from tolerances_ik import CLOSEST_VS_SAMPLES_M, LIMIT_REL

from tacter_ctrl.ik import IKProblem, IKSolver
from tacter_ctrl.ik.workspace import sample_workspace

TARGETS_MM = {
    "behind the base": (0.0, 0.0, -20.0),
    "far ahead": (0.0, 0.0, 200.0),
    "far to the side": (100.0, 50.0, 30.0),
    "beside the outer tip": (30.0, 0.0, 30.0),
    "on the axis inside the hollow": (0.0, 0.0, 10.0),
    "just outside the boundary": (-20.0, 10.0, 50.0),
}


@pytest.fixture(scope="module")
def setup(robot, model):
    samples = sample_workspace(model, n=60000, seed=11)
    return robot, model, IKSolver(model), samples


@pytest.mark.parametrize("name", list(TARGETS_MM))
def test_closest_point_beats_every_sample(setup, name):
    robot, model, solver, samples = setup
    target = np.array(TARGETS_MM[name]) * 1e-3
    res = solver.solve(IKProblem(target=target))
    assert not res.success and not res.reachable
    assert res.reason.startswith("unreachable")
    # base roll is free over the full circle, so a sample at any roll is as good as its
    # distance in (radius, height): the best sample over every roll
    p = samples.points
    d_samples = np.hypot(np.hypot(p[:, 0], p[:, 1]) - math.hypot(target[0], target[1]),
                         p[:, 2] - target[2])
    assert res.tip_error <= d_samples.min() + CLOSEST_VS_SAMPLES_M
    # the reported closest tip is real: FK of the returned inputs
    tip = model.solve(res.actuation, nodes=False).tip_position
    assert np.linalg.norm(tip - res.tip_position) < 1e-12
    assert res.tip_error == pytest.approx(np.linalg.norm(tip - target), abs=1e-12)
    for j, td in enumerate(robot.tendons):
        assert 0 <= res.actuation.tensions[j] <= td.max_tension
        assert res.strokes[j] <= td.max_stroke * (1 + LIMIT_REL)
    assert min(res.actuation.tensions[1:]) == 0.0


def test_behind_base_closest_is_lowest_reachable(setup):
    """A target straight behind the base: the closest tip curls back as far as it can, so it
    lies below (smaller z than) the straight robot's tip."""
    _, _, solver, _ = setup
    res = solver.solve(IKProblem(target=np.array([0.0, 0.0, -0.02])))
    assert not res.success
    assert res.tip_position[2] < 0.03 - 1e-3

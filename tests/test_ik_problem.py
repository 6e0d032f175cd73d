"""Bad IK input gets a clear error naming the field; coordinates and signed pair tensions."""

import math

import numpy as np
import pytest

from tacter_ctrl.errors import InputError
from tacter_ctrl.ik import IKProblem, IKSolver, coordinates, tendon_pairs
from tacter_ctrl.ik.problem import resolve

TARGET = np.array([0.005, 0.0, 0.045])


@pytest.fixture(scope="module")
def solver(model):
    return IKSolver(model)


@pytest.mark.parametrize("target, match", [
    ((math.nan, 0.0, 0.04), "target: values must be finite"),
    ((0.0, math.inf, 0.04), "target: values must be finite"),
    ((0.0, 0.04), r"target: expected 3 values"),
])
def test_bad_target(target, match):
    with pytest.raises(InputError, match=match):
        IKProblem(target=target)


def test_zero_direction():
    with pytest.raises(InputError, match="direction: must be a non-zero"):
        IKProblem(target=TARGET, direction=(0, 0, 0))


def test_negative_weight():
    with pytest.raises(InputError, match="direction_weight"):
        IKProblem(target=TARGET, direction_weight=-1.0)


def test_unknown_free_name_lists_known(robot, solver):
    with pytest.raises(InputError, match=r"free: unknown input 'tension:middle'.*"
                                         r"signed_inner_tension"):
        solver.solve(IKProblem(target=TARGET, free=("tensions", "tension:middle")))


def test_contradictory_bounds():
    with pytest.raises(InputError, match=r"bounds\['base_insertion'\]: contradictory"):
        IKProblem(target=TARGET, bounds={"base_insertion": (0.01, 0.0)})


def test_bounds_outside_robot_range(robot, solver):
    with pytest.raises(InputError, match=r"does not overlap the robot file's range"):
        solver.solve(IKProblem(target=TARGET, bounds={"translation:inner": (0.04, 0.05)}))


def test_unknown_bound_name(solver):
    with pytest.raises(InputError, match=r"bounds: unknown input 'translation:middle'"):
        solver.solve(IKProblem(target=TARGET, bounds={"translation:middle": (0, 0.01)}))


def test_fixed_with_both_pair_tendons(robot, solver):
    model = solver.model
    fixed = model.actuation(tensions={"inner_left": 1.0, "inner_right": 1.0})
    with pytest.raises(InputError, match="antagonistic pair"):
        solver.solve(IKProblem(target=TARGET, free=("tension:outer",), fixed=fixed))


def test_bad_base_pose():
    with pytest.raises(InputError, match="base_pose"):
        IKProblem(target=TARGET, base_pose=np.ones((4, 4)))


def test_pairs_and_coordinates(robot):
    assert tendon_pairs(robot) == [(1, 2)]
    names = [c.name for c in coordinates(robot)]
    assert names == ["outer_tension", "signed_inner_tension", "inner_translation",
                     "outer_rotation", "inner_rotation", "base_insertion", "base_roll"]
    pair = coordinates(robot)[1]
    assert (pair.lo, pair.hi) == (-7.7, 7.7)


def test_free_by_tendon_name_selects_pair(robot):
    # the earlier IK names stay aliases of the one name
    for alias in ("tension:inner_right", "tension:inner_left/inner_right",
                  "signed_inner_tension"):
        lay = resolve(robot, IKProblem(target=TARGET, free=(alias,)))
        assert [c.name for c in lay.free_coordinates] == ["signed_inner_tension"]
    lay = resolve(robot, IKProblem(target=TARGET, free="tensions, base_roll"))
    assert [c.name for c in lay.free_coordinates] == [
        "outer_tension", "signed_inner_tension", "base_roll"]


def test_signed_pair_convention(robot):
    lay = resolve(robot, IKProblem(target=TARGET, free=("tensions",)))
    q = lay.q_from_free(np.array([1.0, 2.5]))
    assert q[:3].tolist() == [1.0, 2.5, 0.0]  # positive -> inner_left
    q = lay.q_from_free(np.array([1.0, -2.5]))
    assert q[:3].tolist() == [1.0, 0.0, 2.5]  # negative -> inner_right
    assert lay.coordinate_values(q)[1] == -2.5


def test_bounds_narrow_the_solution(robot, solver):
    """Insertion freed with bounds: the solver uses it and stays inside."""
    model = solver.model
    act = model.actuation(tensions={"outer": 2.0}, translations={"inner": 0.01},
                          base_insertion=0.004)
    tip = model.solve(act, nodes=False).tip_position
    res = solver.solve(IKProblem(target=tip, free=("tension:outer", "base_insertion"),
                                 fixed=act.replace(base_insertion=0.0),
                                 bounds={"base_insertion": (0.0, 0.01)}))
    assert res.success, res.reason
    assert 0.0 <= res.actuation.base_insertion <= 0.01
    assert res.actuation.base_insertion == pytest.approx(0.004, abs=1e-9)
    res = solver.solve(IKProblem(target=tip, free=("tension:outer", "base_insertion"),
                                 fixed=act.replace(base_insertion=0.0),
                                 bounds={"base_insertion": (0.0, 0.002)}))
    assert not res.success
    assert res.actuation.base_insertion <= 0.002

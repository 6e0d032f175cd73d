"""Redundancy resolution, direction, multi-start, warm start and anatomy-frame targets."""

import math

import numpy as np
import pytest
from tolerances_ik import REDUNDANCY_COST_ABS, ROUND_TRIP_M

from tacter_ctrl.ik import IKProblem, IKSolver
from tacter_ctrl.ik.workspace import random_configurations


@pytest.fixture(scope="module")
def setup(robot, model):
    return robot, model, IKSolver(model)


def configs(model, seed, n):
    return random_configurations(model, n, seed)


def test_cost_not_above_generating_configuration(setup):
    """The configuration that produced the target is one exact solution; the IK's must cost
    no more (C = sum (lambda / lambda_max)^2 + 0.1 sum ((t - t_mid) / t_half)^2)."""
    _, model, solver = setup
    for act, fk in configs(model, 3, 25):
        prob = IKProblem(target=fk.tip_position)
        res = solver.solve(prob)
        assert res.success, res.reason
        assert res.cost <= solver.cost(prob, act) + REDUNDANCY_COST_ABS
        assert res.cost == pytest.approx(solver.cost(prob, res.actuation), abs=1e-12)


def test_local_minimum_along_the_solution_set(setup):
    """Exact solutions next to the IK's (translation moved by +-0.3 mm, the rest re-solved)
    cost more: the IK sits at a minimum of C over the exact solutions."""
    _, model, solver = setup
    for _act, fk in configs(model, 5, 6):
        prob = IKProblem(target=fk.tip_position)
        res = solver.solve(prob)
        assert res.success
        t = res.actuation.translations[1]
        for dt in (-3e-4, 3e-4):
            if not 0.0 <= t + dt <= 0.03:
                continue
            fixed = res.actuation.replace(translations=[0.0, t + dt])
            near = solver.solve(IKProblem(target=fk.tip_position, free=("tensions", "base_roll"),
                                          fixed=fixed), warm_start=res)
            if near.success:
                assert solver.cost(prob, near.actuation) >= res.cost - REDUNDANCY_COST_ABS


def test_centred_translation_when_tension_is_free_of_cost(setup):
    """With no tension weight a target reachable at mid translation is reached there."""
    _, model, solver = setup
    act = model.actuation(tensions={"outer": 3.0, "inner_right": 2.0},
                          translations={"inner": 0.015}, base_roll=0.4)
    tip = model.solve(act, nodes=False).tip_position
    res = solver.solve(IKProblem(target=tip, tension_weight=0.0, centre_weight=1.0))
    assert res.success
    assert res.actuation.translations[1] == pytest.approx(0.015, abs=1e-6)
    low = solver.solve(IKProblem(target=tip, tension_weight=1.0, centre_weight=0.0))
    assert low.success
    assert np.sum(low.actuation.tensions ** 2) < np.sum(res.actuation.tensions ** 2)


def test_multi_start_keeps_the_cheaper_branch(setup):
    _, model, solver = setup
    for _act, fk in configs(model, 8, 5):
        prob = IKProblem(target=fk.tip_position)
        res = solver.solve(prob)
        assert res.starts >= 2
        costs = []
        for b in ((0.0, 7.7), (-7.7, 0.0)):
            r = solver.solve(IKProblem(target=fk.tip_position,
                                       bounds={"tension:inner_left/inner_right": b}))
            if r.success:
                costs.append(r.cost)
        assert res.cost <= min(costs) + REDUNDANCY_COST_ABS
        again = solver.solve(prob)  # seeded: deterministic
        assert again.coordinates == res.coordinates


def test_direction_weight_aligns_the_tip(setup):
    """The direction is soft: the angle to it falls as its weight rises, the position stays
    exact. ``1 - cos`` is quadratic in the angle, so the angle ~ sqrt(2 dC / w)."""
    _, model, solver = setup
    act = model.actuation(tensions={"outer": 5.0, "inner_left": 3.0},
                          translations={"inner": 0.02}, base_roll=-0.7)
    fk = model.solve(act, nodes=False)
    d = fk.tip_rotation[:, 2]
    free = solver.solve(IKProblem(target=fk.tip_position))
    assert free.success
    angles = [math.acos(np.clip(free.tip_rotation[:, 2] @ d, -1, 1))]
    assert angles[0] > 0.05
    for w in (1.0, 100.0, 1e4):
        aimed = solver.solve(IKProblem(target=fk.tip_position, direction=d,
                                       direction_weight=w))
        assert aimed.success
        assert aimed.tip_error <= ROUND_TRIP_M
        angles.append(aimed.direction_error)
    assert all(b < a for a, b in zip(angles, angles[1:], strict=False)), angles
    assert angles[-1] < 0.01


def test_warm_start_tracks_a_moving_target(setup):
    _, model, solver = setup
    act = model.actuation(tensions={"outer": 2.0, "inner_right": 1.5},
                          translations={"inner": 0.012}, base_roll=1.0)
    tip = model.solve(act, nodes=False).tip_position
    res = solver.solve(IKProblem(target=tip))
    for k in range(1, 6):
        target = tip + np.array([0.0002, -0.0001, 0.0001]) * k
        nxt = solver.solve(IKProblem(target=target), warm_start=res)
        assert nxt.success, nxt.reason
        assert nxt.starts == 1
        assert np.linalg.norm(nxt.tip_position - target) <= ROUND_TRIP_M
        res = nxt
    # a warm start from an Actuation works too
    again = solver.solve(IKProblem(target=res.target), warm_start=res.actuation)
    assert again.success and again.starts == 1


def test_anatomy_frame_target(setup):
    _, model, solver = setup
    c, s = math.cos(0.5), math.sin(0.5)
    pose = np.array([[1, 0, 0, 0.01], [0, c, -s, -0.02], [0, s, c, 0.05], [0, 0, 0, 1.0]])
    act = model.actuation(tensions={"outer": 4.0, "inner_left": 1.0},
                          translations={"inner": 0.018}, base_roll=0.3)
    tip_base = model.solve(act, nodes=False).tip_position
    target = pose[:3, :3] @ tip_base + pose[:3, 3]
    res = solver.solve(IKProblem.in_anatomy(target, pose))
    assert res.success
    tip_anat = pose[:3, :3] @ res.tip_position + pose[:3, 3]
    assert np.linalg.norm(tip_anat - target) <= ROUND_TRIP_M

"""Plan execution on the simulated rig (perturbed true robot, noisy tracker), base-stage axes."""

import numpy as np
import pytest

from hardware.rig_config import rig_config
from hardware.sim_rig import SimulatedRig
from hardware.sim_tracker import SimulatedTracker
from tacter_ctrl.control.executor import ExecutionError, execute_plan, plan_axis_targets
from tacter_ctrl.control.trajectories import paper_configurations
from tests.tolerances_ctrl import (
    BASE_FOLLOW_M,
    CLOSED_LOOP_MAX_M,
    CLOSED_LOOP_MEAN_M,
    OPEN_LOOP_MEAN_RANGE_M,
)


@pytest.fixture(scope="module")
def env():
    from tacter_ctrl.model import TactModel
    from tacter_ctrl.robot_file import load_robot

    robot = load_robot(None)
    model = TactModel(robot)
    plans = paper_configurations(model, duration=3.0)
    return robot, model, rig_config(robot), plans


def _rig(robot, cfg, plan, seed=0):
    start, _ = plan_axis_targets(plan.trajectory, cfg)
    return SimulatedRig(robot, cfg, seed=seed,
                        initial_positions=dict(zip(cfg.axis_names, start[0], strict=True)))


def test_open_loop_error_like_the_paper(env):
    robot, model, cfg, plans = env
    with _rig(robot, cfg, plans["OB-IF-L"]) as rig:
        res = execute_plan(plans["OB-IF-L"], rig, model)
    assert res.completed and not res.closed_loop
    lo, hi = OPEN_LOOP_MEAN_RANGE_M
    assert lo <= res.mean_error <= hi
    assert res.errors.shape == (30,) and res.tip_actual.shape == (30, 3)


def test_closed_loop_meets_the_targets_on_a_bent_configuration(env):
    robot, model, cfg, plans = env
    with _rig(robot, cfg, plans["OB-IF-L"]) as rig:
        open_loop = execute_plan(plans["OB-IF-L"], rig, model)
    with _rig(robot, cfg, plans["OB-IF-L"]) as rig, SimulatedTracker(rig, seed=1) as tr:
        res = execute_plan(plans["OB-IF-L"], rig, model, tracker=tr)
    assert res.closed_loop and res.completed
    assert res.mean_error <= CLOSED_LOOP_MEAN_M, res.summary()
    assert res.max_error <= CLOSED_LOOP_MAX_M, res.summary()
    assert res.mean_error < 0.5 * open_loop.mean_error


def test_closed_loop_needs_a_tracker(env):
    robot, model, cfg, plans = env
    with _rig(robot, cfg, plans["OS-IN-L"]) as rig, pytest.raises(ExecutionError,
                                                                  match="tracker"):
        execute_plan(plans["OS-IN-L"], rig, model, closed_loop=True)


def test_true_base_follows_the_base_stage(env):
    robot, _, cfg, _ = env
    with SimulatedRig(robot, cfg, seed=0) as rig:
        p0, _ = rig.true_tip_pose()
        rig.command(positions={"base_insertion": 5e-3})
        rig.wait(2.5)
        p1, _ = rig.true_tip_pose()
        moved = rig.read().position("base_insertion")
        assert abs(moved - 5e-3) < 2e-6
        # true base is tilted (perturbation): the tip moves 5 mm along the true z
        assert abs(np.linalg.norm(p1 - p0) - moved) < BASE_FOLLOW_M
        rig.command(positions={"base_roll": np.radians(10.0)})
        rig.wait(1.0)
        assert rig.read().position("base_roll") == pytest.approx(np.radians(10.0), abs=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["OS-IN-L", "OS-IH-R", "OS-IF-L", "OB-IN-R", "OB-IH-L",
                                  "OB-IF-R"])
def test_paper_configurations_closed_loop(env, name):
    robot, model, cfg, plans = env
    with _rig(robot, cfg, plans[name]) as rig, SimulatedTracker(rig, seed=1) as tr:
        res = execute_plan(plans[name], rig, model, tracker=tr)
    assert res.completed
    assert res.mean_error <= CLOSED_LOOP_MEAN_M, res.summary()
    assert res.max_error <= CLOSED_LOOP_MAX_M, res.summary()

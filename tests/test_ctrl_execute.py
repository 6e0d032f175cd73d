"""Plan execution on the simulated rig (perturbed true robot, noisy tracker), base-stage axes."""

import numpy as np
import pytest
from tolerances_ctrl import (
    BASE_FOLLOW_M,
    CLOSED_LOOP_MAX_M,
    CLOSED_LOOP_MEAN_M,
    DROPOUT_DEVIATION_M,
    OPEN_LOOP_MEAN_RANGE_M,
)

from hardware.sim_rig import SimulatedRig
from hardware.sim_tracker import SimulatedTracker
from tacter_ctrl.control.executor import ExecutionError, execute_plan, plan_axis_targets


@pytest.fixture(scope="module")
def env(robot, model, rig_cfg, paper_plans):
    return robot, model, rig_cfg, paper_plans


#: Simulation step of the rig in the default-run cases, s: 2.5 ms (the rig's default is 1 ms)
#: halves the simulation's cost; the control loop runs at 200 Hz either way and the tip errors
#: of these cases differ by < 0.04 mm between the two (measured). The slow tier's twelve paper
#: configurations and phantom plans run on the 1 ms rig.
FAST_RIG_DT = 2.5e-3


def _rig(robot, cfg, plan, seed=0, dt=1e-3):
    start, _ = plan_axis_targets(plan.trajectory, cfg)
    return SimulatedRig(robot, cfg, seed=seed, dt=dt,
                        initial_positions=dict(zip(cfg.axis_names, start[0], strict=True)))


@pytest.fixture(scope="module")
def open_loop_bent(env):
    """OB-IF-L open loop (the paper's outer-bent, inner-far case), run once for the module."""
    robot, model, cfg, plans = env
    with _rig(robot, cfg, plans["OB-IF-L"], dt=FAST_RIG_DT) as rig:
        return execute_plan(plans["OB-IF-L"], rig, model)


def test_open_loop_error_like_the_paper(open_loop_bent):
    res = open_loop_bent
    assert res.completed and not res.closed_loop
    lo, hi = OPEN_LOOP_MEAN_RANGE_M
    assert lo <= res.mean_error <= hi
    assert res.errors.shape == (30,) and res.tip_actual.shape == (30, 3)


def test_closed_loop_meets_the_targets_on_a_bent_configuration(env, open_loop_bent):
    robot, model, cfg, plans = env
    open_loop = open_loop_bent
    with _rig(robot, cfg, plans["OB-IF-L"], dt=FAST_RIG_DT) as rig, \
            SimulatedTracker(rig, seed=1) as tr:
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
@pytest.mark.parametrize("name", [f"{o}-{i}-{s}" for o in ("OS", "OB") for i in ("IN", "IH", "IF")
                                  for s in ("L", "R")])
def test_paper_configurations_closed_loop(env, name):
    robot, model, cfg, plans = env
    with _rig(robot, cfg, plans[name]) as rig, SimulatedTracker(rig, seed=1) as tr:
        res = execute_plan(plans[name], rig, model, tracker=tr)
    assert res.completed
    assert res.mean_error <= CLOSED_LOOP_MEAN_M, res.summary()
    assert res.max_error <= CLOSED_LOOP_MAX_M, res.summary()
    # between the samples too (a slowed run is not scored only where it is on the path)
    assert res.max_tick_error <= CLOSED_LOOP_MAX_M, res.summary()
    assert res.slowdown <= 3.0 + 1e-9


class _DropoutTracker:
    """A tracker whose samples are all gaps for ``duration`` s of rig time once ``arm`` is
    called (a 2 s EM dropout: sensor cable, field generator off)."""

    def __init__(self, inner, rig, duration=2.0):
        self.inner, self.rig, self.duration = inner, rig, duration
        self.window = None

    def arm(self):
        if self.window is None:
            t = self.rig.now()
            self.window = (t, t + self.duration)

    def read(self):
        import dataclasses

        out = []
        for fr in self.inner.read():
            if self.window is not None and self.window[0] <= fr.t < self.window[1]:
                fr = dataclasses.replace(fr, valid=False, position=np.full(3, np.nan))
            out.append(fr)
        return out


def test_closed_loop_tracker_dropout_bounded(env):
    """2 s EM dropout in the middle of a bent trajectory: the loop runs on encoders, tension
    sensors and the model (bias held, covariance inflated); the true tip stays within
    ``DROPOUT_DEVIATION_M`` of the plan during the gap and re-converges afterwards."""
    robot, model, cfg, plans = env
    plan = plans["OB-IH-L"]
    with _rig(robot, cfg, plan, dt=FAST_RIG_DT) as rig, SimulatedTracker(rig, seed=1) as tr:
        drop = _DropoutTracker(tr, rig)
        res = execute_plan(plan, rig, model, tracker=drop,
                           progress=lambda f: drop.arm() if f >= 0.2 else None)
    assert res.completed and drop.window is not None
    t = res.t
    n_gap = "gaps" in " ".join(res.notes)
    assert n_gap
    # plan time of the window: the progress callback armed it at 20 % of the run
    during = res.errors[(t >= 0.2 * t[-1]) & (t <= 0.2 * t[-1] + 2.0)]
    assert during.size > 5
    assert np.max(during) <= DROPOUT_DEVIATION_M, np.max(during)
    assert res.max_error <= DROPOUT_DEVIATION_M
    assert res.final_error <= CLOSED_LOOP_MAX_M                # re-acquired after the gap


@pytest.fixture(scope="module")
def phantom_plans():
    """One plan per shipped phantom (planners: RRTConnect to the sphenoid ostium)."""
    try:
        from planners.pipeline import plan as make_plan
        from planners.problem import build_problem
    except ImportError as exc:        # pragma: no cover - planners not installed
        pytest.skip(f"planners unavailable: {exc}")
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "scenarios" / "phantoms"
    out = {}
    for ph in ("typical", "narrow", "deviated"):
        pb = build_problem(root / ph / "scenario.yaml", "sphenoid_ostium")
        r = make_plan(pb, seed=1, time_limit=10.0)
        assert r.success, f"{ph}: {r.reason}"
        out[ph] = r.plan
    return out


@pytest.mark.slow
@pytest.mark.parametrize("phantom", ["typical", "narrow", "deviated"])
def test_phantom_plan_closed_loop(env, phantom_plans, phantom):
    robot, model, cfg, _ = env
    from tacter_ctrl.anatomy import load_scenario

    plan = phantom_plans[phantom]
    scenario = load_scenario(plan.scenario)
    with _rig(robot, cfg, plan) as rig, SimulatedTracker(rig, seed=1) as tr:
        res = execute_plan(plan, rig, model, tracker=tr, scenario=scenario)
    assert res.completed, res.summary()
    assert res.mean_error <= CLOSED_LOOP_MEAN_M, res.summary()
    assert res.max_error <= CLOSED_LOOP_MAX_M, res.summary()
    assert res.max_tick_error <= CLOSED_LOOP_MAX_M, res.summary()

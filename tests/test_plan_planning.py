"""Planning acceptance: shipped phantoms x reachable targets, seeds, dense re-verification,
the unreachable target, the naive baseline, motion resolution, timing under actuator limits.

Default run: five (phantom, target) pairs with one seed. Slow tier: every pair, 20 seeds a
pair and the 95 % success rate. Planning time is a benchmark
(``benchmarks/bench_planning.py``), not a test: a wall-clock bound fails on a busy machine."""

from __future__ import annotations

import numpy as np
import pytest
from tolerances_plan import (
    FAST_SEEDS,
    FULL_SEEDS,
    GOAL_TOL,
    MOTION_RES,
    SPEED_SLACK,
    SUCCESS_RATE,
    VERIFY_STEP,
)

from planners.pipeline import plan
from planners.planner import naive_path, plan_path
from planners.problem import build_problem
from planners.timing import (
    TRACKING_TIP_SPEED,
    AxisLimits,
    axis_limits,
    axis_positions,
    time_parameterize,
)
from tacter_ctrl.anatomy import list_shipped_scenarios, shipped_scenario

SCENARIOS = list_shipped_scenarios()
REACHABLE = ("sphenoid_ostium", "sphenoid_sinus_center", "sellar_face")
_PROBLEMS: dict = {}


def problem(scn, target):
    key = (scn, target)
    if key not in _PROBLEMS:
        _PROBLEMS[key] = build_problem(shipped_scenario(scn), target)
    return _PROBLEMS[key]


def _sweep(scn, target, seeds):
    pb = problem(scn, target)
    results = [plan(pb, seed=s) for s in range(1, seeds + 1)]
    ok = [r for r in results if r.success]
    assert len(ok) / len(results) >= SUCCESS_RATE, [r.reason for r in results]
    for r in ok:  # every returned path re-verified clear with the exact field
        st = r.plan.stats
        assert st.verified and st.min_slack >= 0.0
        assert np.all(r.plan.trajectory.min_clearance >= 0.0)
        assert st.goal_error <= GOAL_TOL
        assert np.isfinite(st.follow_leader_deviation)
    return results


#: The default run's pairs: every target in the typical phantom, and one in each of the others
#: (the problems other tests build too); the slow tier runs every pair with 20 seeds.
FAST_PAIRS = (("typical", "sphenoid_ostium"), ("typical", "sphenoid_sinus_center"),
              ("typical", "sellar_face"), ("narrow", "sellar_face"),
              ("deviated", "sphenoid_ostium"))


@pytest.mark.parametrize("scn, target", FAST_PAIRS)
def test_reachable_targets_plan_and_reverify(scn, target):
    _sweep(scn, target, FAST_SEEDS)


@pytest.mark.slow
@pytest.mark.parametrize("scn", SCENARIOS)
@pytest.mark.parametrize("target", REACHABLE)
def test_reachable_targets_twenty_seeds(scn, target):
    _sweep(scn, target, FULL_SEEDS)


@pytest.mark.parametrize("scn", SCENARIOS)
def test_unreachable_target_fails_with_reason(scn):
    pb = problem(scn, "prepontine_cistern")
    r = plan(pb, seed=1, time_limit=1.0)
    assert not r.success
    assert "unreachable" in r.reason
    assert r.plan.trajectory is None and not r.plan.success


def test_naive_straight_interpolation_collides_somewhere():
    """IK goal + straight interpolation in configuration space collides in a shipped scenario
    where the planner finds a clear path: the planner is needed."""
    needed = []
    for scn in SCENARIOS:
        pb = problem(scn, "sphenoid_sinus_center")
        free = [naive_path(pb, i)[0] for i in range(len(pb.goals.q))]
        if not any(free):
            r = plan(pb, seed=1)
            assert r.success
            needed.append(scn)
    assert needed, "the naive motion was collision-free everywhere"


def test_optimizing_planner_finds_plan():
    pb = problem("typical", "sellar_face")
    r = plan(pb, planner="BITstar", seed=3, time_limit=3.0)
    assert r.success, r.reason
    assert r.plan.planner == "BITstar"


def test_motion_and_verification_resolution():
    pb = problem("typical", "sphenoid_sinus_center")
    r = plan(pb, seed=2)
    tr = r.plan.trajectory
    ck, fk = pb.checker, pb.fk
    _, tip, nodes, _ = ck.evaluate(tr.q)
    assert np.abs(tip - tr.tip).max() < 1e-9
    assert np.linalg.norm(np.diff(tr.tip, axis=0), axis=1).max() <= VERIFY_STEP
    assert np.linalg.norm(np.diff(nodes, axis=0), axis=2).max() <= MOTION_RES * 1.01
    # the planner's straight edges: between checks no node moves more than the resolution
    from planners.planner import densify

    Q = densify(ck, r.path.path, MOTION_RES, space=pb.space)
    n = fk.to_anatomy(fk.evaluate(Q)[2])
    assert np.linalg.norm(np.diff(n, axis=0), axis=2).max() <= MOTION_RES * 1.01


def test_validity_rejects_a_colliding_configuration():
    pb = problem("typical", "sphenoid_sinus_center")
    # inner fully out and bent sideways (toward the septum) inside the narrow nasal cavity
    bent = np.array([0.0, 1.5, 0.0, 3.0, 0.03])
    slack = pb.checker.evaluate(bent[None])[0][0]
    assert slack < 0
    bc = pb.field.body_clearance(pb.fk.to_anatomy(pb.fk.evaluate(bent[None])[2][0]),
                                 pb.fk.radius)
    assert not bc.ok  # the exact field agrees


def test_timing_respects_actuator_limits():
    pb = problem("narrow", "sellar_face")
    r = plan(pb, seed=1)
    tr = r.plan.trajectory
    robot = pb.model.robot
    lim = axis_limits(robot)
    x = axis_positions(robot, tr.q, tr.strokes, lim.names)
    dt = np.diff(tr.t)
    assert np.all(dt >= 0) and tr.t[0] == 0
    moving = dt > 0
    v = np.abs(np.diff(x, axis=0))[moving] / dt[moving, None]
    assert np.all(v <= lim.v_max * SPEED_SLACK)
    assert tr.duration > 0
    # and the tip within the speed the closed loop tracks
    v_tip = np.linalg.norm(np.diff(tr.tip, axis=0), axis=1)[moving] / dt[moving]
    assert v_tip.max() <= TRACKING_TIP_SPEED * SPEED_SLACK
    # counts follow the axis positions
    for j, name in enumerate(lim.names):
        assert np.abs(tr.counts[name] - x[:, j] * lim.counts_per_unit[j]).max() <= 0.5 + 1e-6


def test_tip_speed_limit_gives_the_trapezoid_of_a_straight_insertion():
    """Oracle: a 30 mm insertion on one axis (5 mm/s, 20 mm/s^2) with the tip limited to
    3 mm/s takes the trapezoid's L / v + v / a; without the tip limit, the axis's."""
    lim = AxisLimits(("base_insertion",), np.array([5e-3]), np.array([20e-3]), np.array([1e6]))
    x = np.linspace(0.0, 30e-3, 601)[:, None]
    tip = np.column_stack([np.zeros(601), np.zeros(601), 30e-3 + x[:, 0]])
    t = time_parameterize(x, lim, tip, 3e-3)
    assert t[-1] == pytest.approx(30e-3 / 3e-3 + 3e-3 / 20e-3, rel=1e-2)
    assert (np.diff(tip[:, 2]) / np.diff(t)).max() <= 3e-3 * (1 + 1e-9)
    assert time_parameterize(x, lim)[-1] == pytest.approx(30e-3 / 5e-3 + 5e-3 / 20e-3,
                                                          rel=1e-2)
    with pytest.raises(ValueError, match="tip"):
        time_parameterize(x, lim, tip[:-1], 3e-3)


def test_model_frames_match_entry_base_pose():
    """The model applies insertion and roll along / about base z as Entry.base_pose does."""
    pb = problem("typical", "sphenoid_ostium")
    model, sc = pb.model, pb.scenario
    for ins, roll in ((0.01, 0.4), (0.03, -1.2)):
        act = model.actuation(tensions={"outer": 3.0, "inner_left": 1.0},
                              translations={"inner": 0.02}, base_insertion=ins, base_roll=roll)
        fk = model.solve(act)
        a = fk.backbone @ sc.entry.base_pose(0, 0)[:3, :3].T + sc.entry.base_pose(0, 0)[:3, 3]
        act0 = act.replace(base_insertion=0.0, base_roll=0.0)
        fk0 = model.solve(act0)
        T = sc.entry.base_pose(ins, roll)
        b = fk0.backbone @ T[:3, :3].T + T[:3, 3]
        assert np.abs(a - b).max() < 1e-9


def test_plan_path_seeded_and_bad_planner():
    from planners.errors import PlanningError

    pb = problem("typical", "sellar_face")
    a, b = plan_path(pb, seed=7), plan_path(pb, seed=7)
    assert a.success and b.success
    with pytest.raises(PlanningError, match="unknown planner"):
        plan_path(pb, planner="PRMfoo")
    with pytest.raises(PlanningError, match="time limit"):
        plan_path(pb, time_limit=0)


def test_effort_refinement_drops_the_searched_roll_and_keeps_the_path_clear():
    """RRTConnect's path to the ostium (straight ahead) rolls a straight robot; the effort
    refinement is a Pareto step (effort and body motion no higher), clear, ends at a goal,
    and does not roll for nothing."""
    from planners.effort import motion_clear, path_effort, path_length_u, refine_path

    pb = problem("typical", "sphenoid_ostium")
    r = plan_path(pb, "RRTConnect", seed=1, time_limit=5.0)
    assert r.success
    ref = refine_path(pb, r.path)
    assert ref.effort_after <= ref.effort_before + 1e-12
    assert ref.effort_before == pytest.approx(path_effort(pb, r.path))
    assert path_length_u(pb, ref.path) <= path_length_u(pb, r.path) + 1e-9
    assert np.allclose(ref.path[0], pb.start) and motion_clear(pb, ref.path)
    tip = pb.fk.to_anatomy(pb.fk.evaluate(ref.path[-1:])[0])[0]
    assert np.linalg.norm(tip - pb.target_point) <= GOAL_TOL
    roll = np.abs(np.diff(ref.path[:, 1])).sum()
    assert roll <= min(np.radians(5.0), np.abs(np.diff(r.path[:, 1])).sum() + 1e-12)

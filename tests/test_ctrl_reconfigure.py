"""Outer loop (roll schedule, re-timing) and the DLS step with slack tendons.

Synthetic, deterministic: the bias is the one the estimator converges to on the simulated rig
(true base tilted 1.3 deg, rolled 1.5 deg, inner E 30 % low), no rig in the loop."""

import math

import numpy as np
import pytest
from tolerances_ctrl import RETIME_PREDICTED_M, SLACK_TRACK_M

from tacter_ctrl.control.controller import TipController
from tacter_ctrl.control.executor import plan_axis_targets
from tacter_ctrl.control.reconfigure import RollScheduler
from tacter_ctrl.model.rig_space import TipKinematics

#: off-plane model error of the simulated true robot at the start of an R trajectory (m)
BIAS = np.array([-1.0e-3, -1.49e-3, 0.45e-3])


@pytest.fixture(scope="module")
def env(model, rig_cfg, paper_plans):
    kin = TipKinematics.from_rig_config(model, rig_cfg)
    return model, rig_cfg, kin, paper_plans


def _sched(env, name, local=True):
    model, cfg, kin, plans = env
    tr = plans[name].trajectory
    targets, _ = plan_axis_targets(tr, cfg)
    md = TipController(kin, cfg).max_delta if local else None
    return RollScheduler(kin, cfg, tr.t, targets, np.asarray(tr.tip_base), max_delta=md)


def test_retime_slows_where_the_roll_stage_cannot_follow(env):
    """OB-IF-R: the corrected path passes the base axis; at the plan's pace the 20 deg/s stage
    leaves > 1 mm of predicted error, re-timed it stays under the target. Only the timing
    changes, never faster than the plan, within the slow-down cap, at the stage's speed."""
    s = _sched(env, "OB-IF-R")
    t_plan = s.t_plan.copy()
    t = s.retime(-0.005, BIAS)
    assert s.plan_pace_error > 1.0e-3
    assert np.max(s.errors(BIAS)) <= RETIME_PREDICTED_M
    assert np.all(np.diff(t) >= np.diff(t_plan) - 1e-12)
    assert 1.0 < s.slowdown <= s.o.max_slowdown + 1e-9
    rate = np.abs(np.diff(s.roll)) / np.diff(t)
    assert np.all(rate <= s.omega + s.o.grid_step / np.diff(t) + 1e-9)
    assert s.roll.min() >= s.lo - 1e-12 and s.roll.max() <= s.hi + 1e-12


def test_retime_leaves_an_easy_plan_alone(env):
    s = _sched(env, "OB-IH-L")
    t = s.retime(-0.005, np.zeros(3))
    assert s.slowdown == pytest.approx(1.0)
    np.testing.assert_allclose(t, s.t_plan)


def test_local_reach_keeps_the_plan_side(env):
    """The fast loop corrects around the plan's feed-forward: at the end of an R trajectory
    (inner bent hard right, tip at -x) the mirrored deflection (+x) is not offered."""
    glob = _sched(env, "OS-IF-R", local=False)
    loc = _sched(env, "OS-IF-R")
    m_end = loc.tip_ref[-1, 0]
    assert m_end < -10e-3
    assert glob.reach[-1, 1] > -m_end * 0.8           # tension sweep: the other side too
    assert loc.reach[-1, 1] < 0.0                      # local: stays on the plan's side
    assert loc.reach[-1, 0] <= m_end <= loc.reach[-1, 1]
    assert np.all(loc.reach[:, 0] >= glob.reach[:, 0] - 1e-12)
    assert np.all(loc.reach[:, 1] <= glob.reach[:, 1] + 1e-12)


def test_anchor_breaks_ties_toward_the_stage(env):
    """Robot held straight, bias along y only: rolls of +90 and -90 deg (bent the other way)
    are equally good; the free start goes to the one nearer the stage's roll."""
    model, cfg, kin, plans = env
    tr = plans["OS-IN-L"].trajectory
    targets, _ = plan_axis_targets(tr, cfg)
    n = len(tr.t)
    s = RollScheduler(kin, cfg, tr.t, np.repeat(targets[:1], n, axis=0),
                      np.repeat(np.asarray(tr.tip_base)[:1], n, axis=0),
                      max_delta=TipController(kin, cfg).max_delta)
    b = np.array([0.0, 0.1e-3, 0.0])      # within the sheathed robot's reach both ways
    s.plan(-0.005, b, None, anchor=math.radians(60))
    up = s.roll[0]
    s.plan(-0.005, b, None, anchor=math.radians(-60))
    down = s.roll[0]
    assert up > 0 > down
    assert abs(abs(up) - abs(down)) <= math.radians(3.0)


def test_dls_pulls_a_slack_tendon(env):
    """Every tendon paid out past taut: the plain Jacobian is zero, yet the controller must
    take up the slack and bend to the reference (it used to stay straight; the singular
    damping of the straight robot makes the start slow)."""
    model, cfg, kin, _ = env
    T = np.zeros(kin.n_t)
    T[list(kin.robot.tendon_names).index("inner_left")] = 1.0
    a_bent = kin.axis_positions(T, {"inner": 20e-3})
    p_ref = kin.tip(a_bent)
    straight = kin.axis_positions(np.zeros(kin.n_t), {"inner": 20e-3})
    a_ff = straight.copy()
    for i, _ in kin.tendon_axes:
        a_ff[i] = straight[i] - 0.2e-3                  # 0.2 mm slack on every tendon
    ev = kin.evaluate(a_ff)
    assert not ev.taut.any() and np.allclose(ev.J[:, [i for i, _ in kin.tendon_axes]], 0.0)
    ctl = TipController(kin, cfg)
    for _ in range(600):
        step = ctl.track(a_ff, p_ref, np.zeros(3), 1.0 / 200)
    err = np.linalg.norm(kin.tip(step.command) - p_ref)
    assert err <= SLACK_TRACK_M, err


def _dense(env, name, n_s):
    """The paper trajectory resampled to ``n_s`` samples (a planner's plan is this dense)."""
    model, cfg, kin, plans = env
    tr = plans[name].trajectory
    tg, _ = plan_axis_targets(tr, cfg)
    idx = np.linspace(0, len(tr.t) - 1, n_s)
    rows = np.array([np.interp(idx, np.arange(len(tr.t)), tg[:, c])
                     for c in range(tg.shape[1])]).T
    tips = np.array([np.interp(idx, np.arange(len(tr.t)), np.asarray(tr.tip_base)[:, c])
                     for c in range(3)]).T
    return RollScheduler(kin, cfg, np.linspace(0.0, tr.t[-1], n_s), rows, tips,
                         max_delta=TipController(kin, cfg).max_delta)


def test_dense_plans_turn_the_roll_like_sparse_ones(env):
    """400 samples in 6 s: the stage turns < 1 grid step per sample, yet the schedule must
    predict what the 30-sample plan predicts, and re-timed it must turn the plane (DP knots;
    a per-sample DP could not move the roll at all and stayed at 1.3 mm)."""
    dense, sparse = _dense(env, "OB-IF-R", 400), _sched(env, "OB-IF-R")
    dense.plan(-0.005, BIAS, None)
    sparse.plan(-0.005, BIAS, None)
    e_d, e_s = np.max(dense.errors(BIAS)), np.max(sparse.errors(BIAS))
    assert abs(e_d - e_s) <= 0.25e-3, (e_d, e_s)
    dense.retime(-0.005, BIAS)
    assert np.max(dense.errors(BIAS)) <= RETIME_PREDICTED_M
    assert np.ptp(dense.roll) > math.radians(90)
    rate = np.abs(np.diff(dense.roll)) / np.diff(dense.t)
    assert np.all(rate <= dense.omega * (1 + 1e-9))


def test_pulling_column_of_a_slack_tendon_is_its_taut_column(env):
    """One-sided Jacobian: the column of a slack tendon (``pull``) equals its column once the
    slack is taken up (same tensions, so the same model point); the other columns are those
    of the actual taut set."""
    model, cfg, kin, _ = env
    T = np.zeros(kin.n_t)
    T[list(kin.robot.tendon_names).index("inner_left")] = 1.0
    a_taut = kin.axis_positions(T, {"inner": 20e-3})       # inner_right exactly at taut
    i_r = cfg.axis_index("inner_right")
    a_slack = a_taut.copy()
    a_slack[i_r] -= 0.2e-3
    ev_s = kin.evaluate(a_slack, pull=True)
    ev_0 = kin.evaluate(a_slack)
    ev_t = kin.evaluate(a_taut)
    k_r = list(kin.robot.tendon_names).index("inner_right")
    assert not ev_s.taut[k_r] and ev_t.taut[k_r]
    np.testing.assert_allclose(ev_0.J[:, i_r], 0.0, atol=1e-15)
    np.testing.assert_allclose(ev_s.J[:, i_r], ev_t.J[:, i_r], rtol=1e-9, atol=1e-12)
    others = [i for i in range(kin.n_axes) if i != i_r]
    np.testing.assert_allclose(ev_s.J[:, others], ev_0.J[:, others], rtol=1e-12, atol=1e-15)

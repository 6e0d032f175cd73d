"""EKF tip estimator: consistency (NEES) on synthetic data, outlier gating, latency, dropout."""

import math

import numpy as np
import pytest
from scipy.stats import chi2
from tolerances_ctrl import BIAS_WITH_OUTLIERS_M

from estimators.kalman import EKFTipEstimator, EstimatorOptions, UKFTipEstimator
from hardware.rig_config import rig_config


@pytest.fixture(scope="module")
def setup(robot_and_model):
    robot, model = robot_and_model
    cfg = rig_config(robot)
    a = np.zeros(len(cfg.axes))
    a[cfg.axis_index("outer")] = 0.4e-3
    a[cfg.axis_index("inner_left")] = 1.5e-3
    a[cfg.axis_index("inner_translation")] = 20e-3
    return robot, model, cfg, a


@pytest.fixture(scope="module")
def robot_and_model(robot, model):
    return robot, model


def _run_synthetic(est, a, rng, n_em=120, bias0=None, outliers=()):
    """Truth: static axes, bias walking with the filter's own random walk; EM 40 Hz."""
    o = est.o
    b = np.array(bias0 if bias0 is not None else rng.normal(0, o.bias_prior, 3))
    est.reset(0.0, a)
    p0 = est.kin.tip(a)
    nees = []
    t = 0.0
    for k in range(n_em):
        for _ in range(5):
            t += 0.005
            b = b + rng.normal(0, o.bias_walk * math.sqrt(0.005), 3)
            est.update_encoders(t, a + rng.normal(0, o.encoder_sigma, len(a)))
        z = p0 + b + rng.normal(0, o.em_sigma, 3)
        if k in outliers:
            d = rng.normal(size=3)
            z = z + 10e-3 * d / np.linalg.norm(d)
        est.update_tip(t, z)
        P = est.P[est.ib, est.ib]
        e = est.bias - b
        nees.append(float(e @ np.linalg.solve(P, e)))
    return np.array(nees), b


def test_nees_within_chi2_bounds(setup):
    _, model, cfg, a = setup
    opts = EstimatorOptions(tension_sigma=1.0)
    runs = 24
    all_nees = []
    for seed in range(runs):
        est = EKFTipEstimator.for_rig(model, cfg, opts)
        nees, _ = _run_synthetic(est, a, np.random.default_rng(seed))
        all_nees.append(nees)
    mean_nees = np.mean(np.array(all_nees)[:, 20:], axis=0)     # after the transient
    lo, hi = chi2.ppf([0.005, 0.995], 3 * runs) / runs
    frac = np.mean((mean_nees >= lo) & (mean_nees <= hi))
    assert frac >= 0.9, (frac, mean_nees.mean(), lo, hi)
    assert lo <= mean_nees.mean() <= hi


def test_ten_mm_outliers_are_gated(setup):
    _, model, cfg, a = setup
    est = EKFTipEstimator.for_rig(model, cfg)
    outliers = set(range(30, 120, 9))
    _, b = _run_synthetic(est, a, np.random.default_rng(5), bias0=[0.5e-3, -0.8e-3, 0.3e-3],
                          outliers=outliers)
    assert est.rejected == len(outliers)
    assert np.linalg.norm(est.bias - b) < BIAS_WITH_OUTLIERS_M
    # without the gate the same outliers pull the bias away
    est2 = EKFTipEstimator.for_rig(model, cfg, EstimatorOptions(gate=math.inf))
    _, b2 = _run_synthetic(est2, a, np.random.default_rng(5), bias0=[0.5e-3, -0.8e-3, 0.3e-3],
                           outliers={119})
    assert np.linalg.norm(est2.bias - b2) > 1e-3


def test_latency_uses_the_axis_state_at_the_sample_time(setup):
    _, model, cfg, a = setup
    est = EKFTipEstimator.for_rig(model, cfg)
    est.reset(0.0, a)
    i = cfg.axis_index("inner_left")
    traj = []
    for k in range(1, 201):                 # inner tendon ramps 1 mm/s for 1 s
        ak = a.copy()
        ak[i] += 1e-3 * k * 0.005
        est.update_encoders(k * 0.005, ak)
        traj.append((k * 0.005, ak))
    t_s, a_s = traj[150]                    # a sample 0.25 s old
    z = est.kin.tip(a_s)                    # exact: bias 0
    est.update_tip(t_s, z)
    assert np.linalg.norm(est.bias) < 0.2e-3
    assert np.linalg.norm(est.positions_at(t_s) - a_s) < 1e-6


def test_dropout_inflates_and_recovers(setup):
    _, model, cfg, a = setup
    est = EKFTipEstimator.for_rig(model, cfg)
    _run_synthetic(est, a, np.random.default_rng(1), bias0=[0, 0, 0])
    p_before = np.trace(est.P[est.ib, est.ib])
    t0 = est.t
    for k in range(1, 401):                 # 2 s of encoders only
        est.update_encoders(t0 + k * 0.005, a)
    s = est.snapshot()
    assert s.dropout and s.em_age == pytest.approx(2.0, abs=0.01)
    assert np.trace(est.P[est.ib, est.ib]) > 4 * p_before
    assert np.all(np.isfinite(s.tip))


def test_ukf_agrees_with_ekf(setup):
    _, model, cfg, a = setup
    e1 = EKFTipEstimator.for_rig(model, cfg)
    e2 = UKFTipEstimator.for_rig(model, cfg)
    _, b1 = _run_synthetic(e1, a, np.random.default_rng(3), n_em=30, bias0=[1e-3, 0, 0])
    _, b2 = _run_synthetic(e2, a, np.random.default_rng(3), n_em=30, bias0=[1e-3, 0, 0])
    assert np.linalg.norm(e1.bias - e2.bias) < 0.1e-3

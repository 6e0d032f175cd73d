"""Experiments and calibration: fast unit tests (protocol data, parameterised model oracle,
tables, bad input)."""

import dataclasses
import json

import numpy as np
import pytest
import tolerances_exp as tol

from hardware.plants import TruthPerturbation
from hardware.sim_rig import SimulatedRig
from tacter_ctrl.experiments.calibration import CalibrationOptions, calibrate, resolve_params
from tacter_ctrl.experiments.errors import CalibrationError, ExperimentError
from tacter_ctrl.experiments.paramodel import ParamModel
from tacter_ctrl.experiments.protocol import Configuration, get_protocol, paper13
from tacter_ctrl.experiments.records import load_recording, robot_fingerprint, steps_path
from tacter_ctrl.experiments.runner import run_protocol
from tacter_ctrl.experiments.table import errors_table, format_table
from tacter_ctrl.model import TactModel
from tacter_ctrl.robot_file import load_robot


@pytest.fixture(scope="module")
def robot():
    return load_robot(None)


def test_paper13_matches_the_paper():
    p = paper13()
    assert len(p.configurations) == 13
    names = [c.name for c in p.configurations]
    assert len(set(names)) == 13 and "OB-IF-R" in names and "IO-L" in names
    t = {c.name: c.translation * 1e3 for c in p.configurations}
    assert t["OS-IH-L"] == pytest.approx(15.90) and t["OS-IF-R"] == pytest.approx(30.22)
    assert t["OB-IH-R"] == pytest.approx(15.28) and t["OB-IF-L"] == pytest.approx(30.36)
    assert t["OS-IN-L"] == 0.0 and t["OB-IN-R"] == 0.0
    assert p.steps == 15 and p.inner_max_stroke == 4e-3 and p.outer_max_stroke == 7e-3
    assert p.inner_max_stroke / p.steps * 1e3 == pytest.approx(0.267, abs=1e-3)
    assert p.outer_max_stroke / p.steps * 1e3 == pytest.approx(0.467, abs=1e-3)
    groups = {c.group for c in p.configurations}
    assert {("OS", "IN"), ("OB", "IF"), ("IO", "IO")} <= groups


def test_protocol_bad_names():
    with pytest.raises(ExperimentError, match="unknown protocol 'paper12'.*paper13"):
        get_protocol("paper12")
    with pytest.raises(ExperimentError, match="OS-XX-L"):
        paper13().only(["OS-XX-L"])
    with pytest.raises(ExperimentError, match="steps"):
        paper13().with_options(steps=0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_param_model_is_the_model_at_nominal_and_at_the_truth(robot, seed):
    """Oracle: nominal theta gives TactModel.solve; theta = a perturbation gives the sim's
    true robot (perturbed model + base transform) at the same robot tensions."""
    rng = np.random.default_rng(seed)
    pm = ParamModel(robot)
    lay = pm.layout
    pert = TruthPerturbation.random(robot, rng)
    theta = lay.nominal.copy()
    for name, f in pert.youngs_modulus_scale:
        theta[lay.index(f"youngs_modulus.{name}")] = f
    for name, f in pert.tendon_offset_scale:
        theta[lay.index(f"tendon_offset.{name}")] = f
    for k, ax in enumerate("xyz"):
        theta[lay.index(f"base_offset.{ax}")] = pert.base_offset[k]
    theta[lay.index("base_roll")] = pert.base_roll
    theta[lay.index("base_tilt.x")], theta[lay.index("base_tilt.y")] = pert.base_tilt
    n = 8
    T = rng.uniform(0, 6, (n, 3))
    tr = np.zeros((n, 2))
    tr[:, 1] = rng.uniform(0, 0.03, n)
    tr[0, 1] = 0.0
    T[1] = 0.0
    fn = pm.batch(pm.data_rows(T, np.zeros_like(T), tr))
    nominal, truth = TactModel(robot), TactModel(pert.apply(robot))
    Rb, pb = pert.base_transform()
    for th, model, base in ((lay.nominal, nominal, False), (theta, truth, True)):
        P, S = fn(th)
        for i in range(n):
            act = model.actuation(tensions=dict(zip(robot.tendon_names, T[i], strict=True)),
                                  translations={"inner": tr[i, 1]})
            fk = model.solve(act, nodes=False)
            p = Rb @ fk.tip_position + pb if base else fk.tip_position
            assert np.abs(np.array(P[:, i]).ravel() - p).max() < tol.PARAM_MODEL_EXACT
            assert np.abs(np.array(S[:, i]).ravel() - fk.tendon_strokes).max() \
                < tol.PARAM_MODEL_EXACT


def test_table_groups_pool_left_and_right():
    a = Configuration("OS-IH-L", False, "IH", "L", 0.0159)
    b = Configuration("OS-IH-R", False, "IH", "R", 0.0159)
    c = Configuration("IO-L", False, "IO", "L", 0.03)
    t = errors_table([a, b, b, c], [1e-3, 3e-3, np.nan, 5e-3])
    g = t.get("OS", "IH")
    assert g.n == 2 and g.mean == pytest.approx(2e-3) and g.max == pytest.approx(3e-3)
    assert t.get("OB", "IF").n == 0
    text = format_table(t, paper=True)
    assert "2.00" in text and "3.00" in text and "4.05" in text and "Inner robot alone" in text


def test_unknown_parameter_is_named(robot):
    pm = ParamModel(robot)
    with pytest.raises(CalibrationError, match="'youngs_modulus.middle'.*youngs_modulus.inner"):
        resolve_params(pm, ["youngs_modulus", "youngs_modulus.middle"])
    assert len(resolve_params(pm, ["base_offset", "base_roll"])) == 4


@pytest.fixture(scope="module")
def short_logs(robot, tmp_path_factory):
    """Two tiny runs (one configuration, 3 steps): without and with a tracker."""
    from hardware.sim_tracker import SimulatedTracker

    out = tmp_path_factory.mktemp("short")
    proto = paper13().only(["OS-IH-L"]).with_options(steps=3, unload=False)
    logs = {}
    for kind in ("none", "sim"):
        log = out / kind / "experiment.mcap"
        rig = SimulatedRig(robot, dt=0.01, log=log, seed=3)
        with rig:
            tr = SimulatedTracker(rig, seed=4).connect() if kind == "sim" else None
            run = run_protocol(rig, tr, robot, proto, log)
        logs[kind] = (log, run)
    return logs


def test_short_run_records_poses_and_stops(short_logs):
    log, run = short_logs["sim"]
    phases = [s.phase for s in run.steps]
    assert phases[0] == "start" and set(phases[1:]) == {"inner_load"} and len(phases) >= 2
    stop = run.stops[0]
    load = [s for s in run.steps if s.phase == "inner_load"]
    assert stop.steps == len(load) and stop.reached == pytest.approx(len(load) * 4e-3 / 3)
    ceiling = 0.9 * 7.7
    if stop.reason == "max stroke":
        assert len(load) == 3
    else:
        assert stop.reason == "tension ceiling"
        t = [s.tensions[1] for s in run.steps]
        assert t[-1] + max(t[-1] - t[-2], 0.0) > ceiling or t[-1] > ceiling
    assert all(s.tip_samples >= 5 for s in run.steps)
    assert all(s.tensions[1] < 7.7 for s in run.steps)
    assert steps_path(log).is_file()


def test_log_without_tracker_data_is_refused(short_logs, robot):
    log, run = short_logs["none"]
    assert all(not np.isfinite(s.error) for s in run.steps)
    with pytest.raises(CalibrationError, match="no tracker data"):
        load_recording(log, robot)


def test_log_of_another_robot_is_refused(short_logs, robot):
    log, _ = short_logs["sim"]
    other = dataclasses.replace(robot, name="tacter3", source="other.yaml")
    assert robot_fingerprint(other) != robot_fingerprint(robot)
    with pytest.raises(CalibrationError, match="recorded with robot 'tacter'.*tacter3.*--robot"):
        load_recording(log, other)
    longer = dataclasses.replace(robot, tubes=(dataclasses.replace(robot.tubes[0], length=0.04),
                                               robot.tubes[1]))
    with pytest.raises(CalibrationError, match="fingerprint"):
        load_recording(log, longer)


def test_log_without_steps_file_is_refused(short_logs, robot, tmp_path):
    log, _ = short_logs["sim"]
    lone = tmp_path / "lone.mcap"
    lone.write_bytes(log.read_bytes())
    with pytest.raises(CalibrationError, match="steps file lone_steps.json is missing"):
        load_recording(lone, robot)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(log.read_bytes())
    steps_path(bad).write_text(json.dumps({"format": "something else"}))
    with pytest.raises(CalibrationError, match="format"):
        load_recording(bad, robot)


def test_recorded_poses_are_recomputed_from_the_log(short_logs, robot):
    log, run = short_logs["sim"]
    rec = load_recording(log, robot)
    assert len(rec.steps) == len(run.steps)
    for a, b in zip(rec.steps, run.steps, strict=True):
        assert np.allclose(a.tip, b.tip, atol=1e-9)
        assert np.allclose(a.tensions, b.tensions, atol=0.02)   # all frames vs 10 samples
        assert np.allclose(a.strokes, b.strokes, atol=1e-6)


def test_all_held_out_is_refused(short_logs, robot):
    log, _ = short_logs["sim"]
    rec = load_recording(log, robot)
    with pytest.raises(CalibrationError, match="every pose is held out"):
        calibrate([rec], robot, ["base_offset"], CalibrationOptions(holdout=("OS-IH-L",)))

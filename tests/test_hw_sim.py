"""SimulatedRig: motor dynamics, limits, safety detectors, determinism, model truth."""

from __future__ import annotations

import numpy as np
import pytest
from tolerances_hw import POSITION_SETTLE_M

from hardware.errors import NotConnectedError, RigFault, SafetyViolation
from hardware.plants import ModelPlant, TruthPerturbation, solve_affine_lcp
from hardware.protocol import DeviceState, FaultCode, Severity
from hardware.sim_rig import SimulatedRig
from tacter_ctrl.robot_file import load_robot


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def model_plant(robot):
    return ModelPlant(robot)


def stiff(robot, **kw):
    return SimulatedRig(robot, truth="stiffness", **kw)


def test_constructor_is_lazy(robot):
    rig = SimulatedRig(robot)
    assert rig.device is None and rig.plant is None
    with pytest.raises(NotConnectedError):
        rig.read()


def test_position_control_speed_limit_and_quantisation(robot):
    with stiff(robot) as rig:
        rig.command(positions={"inner_translation": 5e-3})
        rig.wait(0.5)
        # from rest: at most v_max * t (1 mm/s * 0.5 s), and it does move
        x = rig.read().position("inner_translation")
        assert 0.2e-3 < x <= rig.cfg.max_speed * 0.5 + 1e-9
        rig.wait(6.0)
        f = rig.read()
        assert abs(f.position("inner_translation") - 5e-3) <= POSITION_SETTLE_M
        # encoder quantisation: positions are whole counts
        assert f.positions[3] * rig.cfg.counts_per_meter == pytest.approx(f.counts[3])
        assert abs(rig.true_positions[3] - 5e-3) <= POSITION_SETTLE_M


def test_seeded_and_deterministic(robot):
    def run(seed):
        with stiff(robot, seed=seed) as rig:
            rig.command(positions={"outer": 1e-3, "inner_left": 0.5e-3})
            rig.wait(1.0)
            return rig.read()
    a, b, c = run(3), run(3), run(4)
    assert np.array_equal(a.signals, b.signals) and np.array_equal(a.counts, b.counts)
    assert not np.array_equal(a.signals, c.signals)


def test_limit_clamped_and_logged(robot):
    with stiff(robot) as rig:
        cmd = rig.command(positions={"outer": 9e-3}, velocities={"inner_translation": 5e-3})
        assert cmd.values[0] == pytest.approx(7e-3) and cmd.requested[0] == pytest.approx(9e-3)
        assert cmd.values[3] == pytest.approx(rig.cfg.max_speed)
        codes = [(e.code, e.severity) for e in rig.events()]
        assert (FaultCode.TRAVEL_LIMIT, Severity.WARNING) in codes
        assert (FaultCode.SPEED_LIMIT, Severity.WARNING) in codes


def test_limit_refused_and_logged(robot):
    with stiff(robot, policy="refuse") as rig:
        with pytest.raises(SafetyViolation) as exc:
            rig.command(positions={"inner_translation": 31e-3})
        assert exc.value.event.code == FaultCode.TRAVEL_LIMIT
        assert [e.code for e in rig.events()] == [FaultCode.TRAVEL_LIMIT]
        with pytest.raises(SafetyViolation):
            rig.command(positions={"outer": float("nan")})
        rig.wait(0.1)
        assert rig.read().state == DeviceState.HOLD       # nothing was applied


def test_velocity_mode_stops_at_travel_limit(robot):
    with stiff(robot, initial_positions={"inner_translation": 29.8e-3}) as rig:
        rig.command(velocities={"inner_translation": 1e-3})
        rig.wait(1.0)
        f = rig.read()
        assert f.at_upper_limit(3)
        assert f.position("inner_translation") <= 30e-3 + 2.5e-4


def test_stall_detected(robot):
    with stiff(robot) as rig:
        rig.inject_fault("jam", "inner_translation")
        rig.command(positions={"inner_translation": 3e-3})
        rig.wait(1.0)
        evs = [e for e in rig.events() if e.code == FaultCode.STALL]
        assert evs and evs[0].axis == "inner_translation" and evs[0].severity == Severity.FAULT
        assert rig.fault is evs[0]
        with pytest.raises(RigFault):
            rig.command(positions={"outer": 1e-4})
        rig.inject_fault("repair", "inner_translation")
        rig.clear_faults()
        rig.command(positions={"inner_translation": 1e-3})
        rig.wait(2.0)
        assert rig.read().position("inner_translation") == pytest.approx(1e-3, abs=1e-6)
        assert not [e for e in rig.events() if e.code == FaultCode.STALL]


def test_no_false_stall_or_slack_in_normal_motion(robot):
    with stiff(robot) as rig:
        rig.command(positions={"outer": 3e-3, "inner_left": 2e-3, "inner_translation": 2e-3})
        rig.wait(4.0)
        rig.command(positions={"outer": 0.0, "inner_left": 0.0})
        rig.wait(4.0)
        assert rig.events() == []


def test_slack_when_stroke_rises_without_tension(robot):
    with stiff(robot) as rig:
        rig.inject_fault("snap", "inner_left")         # tendon already broken
        rig.command(positions={"inner_left": 3e-3})
        rig.wait(3.0)
        evs = [e for e in rig.events() if e.code == FaultCode.SLACK]
        assert evs and evs[0].axis == "inner_left" and "stroke rose" in evs[0].message
        # it held: the carriage stopped near 1 mm of stroke, short of the 3 mm target
        assert rig.read().position("inner_left") < 1.5e-3


def test_slack_when_tension_collapses(robot):
    with stiff(robot) as rig:
        rig.command(positions={"outer": 4e-3})
        rig.wait(5.0)
        assert rig.read().tension("outer") > 2.0
        assert rig.events() == []
        rig.inject_fault("snap", "outer")
        rig.wait(0.2)
        evs = [e for e in rig.events() if e.code == FaultCode.SLACK]
        assert evs and "collapsed" in evs[0].message


def test_tension_ceiling_holds_and_allows_release(robot, model_plant):
    with SimulatedRig(robot, plant=model_plant) as rig:
        rig.command(positions={"outer": 3e-3})            # the model needs ~7.7 N near 1.2 mm
        rig.wait(4.0)
        evs = [e for e in rig.events() if e.code == FaultCode.TENSION_LIMIT]
        assert evs and evs[0].severity == Severity.FAULT
        f = rig.read()
        assert f.state == DeviceState.HOLD and f.position("outer") < 2e-3
        rig.clear_faults()
        with pytest.raises(SafetyViolation):
            rig.command(positions={"outer": f.position("outer") + 1e-4})
        rig.command(positions={"outer": 0.5e-3})          # releasing is allowed
        rig.wait(3.0)
        assert rig.read().tension("outer") < 7.0


def test_estop_latches(robot):
    with stiff(robot) as rig:
        rig.command(velocities={"inner_translation": 1e-3})
        rig.wait(0.3)
        rig.estop()
        rig.wait(0.3)
        f = rig.read()
        assert f.state == DeviceState.ESTOP and FaultCode.ESTOP in f.faults
        with pytest.raises(RigFault):
            rig.command(positions={"outer": 0.0})
        rig.clear_faults()
        assert rig.read().state == DeviceState.HOLD


def test_friction_hysteresis(robot):
    with stiff(robot, seed=1) as rig:
        rig.command(positions={"outer": 3e-3})
        rig.wait(5.0)
        loading = rig.read().tension("outer")
        rig.command(positions={"outer": 4e-3})
        rig.wait(3.0)
        rig.command(positions={"outer": 3e-3})
        rig.wait(3.0)
        unloading = rig.read().tension("outer")
        # sensor reads T (1 + friction) when pulled in, T (1 - friction) when let out
        f = rig.cfg.drive_train.friction
        assert loading - unloading == pytest.approx(2 * f * 0.5 * (loading + unloading),
                                                    rel=0.25)


def test_sensor_noise_and_lowpass(robot):
    with stiff(robot, seed=2) as rig:
        rig.wait(0.5)
        sig = []
        for _ in range(2000):
            rig.step()
            sig.append(rig.read().signals[0])
        sd = np.std(sig)
        raw = rig.cfg.tension_sensor.noise
        a = rig.device.alpha
        # first-order low-pass of white noise: sd = raw sqrt(a / (2 - a))
        assert sd == pytest.approx(raw * np.sqrt(a / (2 - a)), rel=0.2)
        assert sd < raw / 2


def test_affine_lcp_matches_model_solve_strokes(robot, model_plant):
    act = model_plant.model.actuation(translations={"inner": 0.0125})
    for s in ([1e-3, 0.0, 0.0], [0.5e-3, 1e-3, 0.0], [0.2e-3, 0.0, 2e-3], [-1e-3, -1e-3, 0]):
        s = np.array(s)
        T_ref, _ = model_plant.model.solve_strokes(s, act)
        s0, C = model_plant.affine({"inner": 0.0125})
        assert solve_affine_lcp(C, s0, s) == pytest.approx(T_ref, abs=2e-3)


def test_open_loop_error_resembles_the_paper(robot, model_plant):
    """Nominal model vs the perturbed truth, strokes as in the paper's experiments (15 steps
    to the max inner stroke at IN/IH/IF): mean tip errors of 1-4 mm, growing with translation."""
    from tacter_ctrl.model import TactModel

    nominal = TactModel(robot)
    means = {}
    for tr in (0.0, 0.015, 0.030):
        errs = []
        for side in (1, 2):
            for k in range(1, 16, 2):
                s = np.zeros(3)
                s[side] = k * 4e-3 / 15
                _, res = nominal.solve_strokes(s, nominal.actuation(translations={"inner": tr}))
                T = model_plant.tensions(s, {"inner": tr}, 0.0)
                p, _ = model_plant.tip_pose(T, {"inner": tr})
                errs.append(np.linalg.norm(p - res.tip_position))
        means[tr] = np.mean(errs)
    overall = np.mean(list(means.values()))
    assert 1e-3 <= overall <= 4e-3, means
    assert means[0.0] < means[0.015] < means[0.030]
    # no perturbation: no error
    exact = ModelPlant(robot, TruthPerturbation.none(), model=nominal)
    s = np.array([0.0, 2e-3, 0.0])
    _, res = nominal.solve_strokes(s, nominal.actuation(translations={"inner": 0.01}))
    p, _ = exact.tip_pose(exact.tensions(s, {"inner": 0.01}, 0.0), {"inner": 0.01})
    assert np.linalg.norm(p - res.tip_position) < 1e-6

"""Fault injection on the simulated rig (issue 19): implausible sensors, limits that are limits,
the predictive tension ceiling and its back-off on the model plant, velocity commands at the
soft limits, and the stall check in counts on the base roll."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from tolerances_hw import CEILING_OVERSHOOT_REL, SOFT_LIMIT_COUNTS

from hardware import protocol
from hardware.errors import RigConfigError, RigFault, SafetyViolation
from hardware.plants import ModelPlant
from hardware.protocol import DeviceState, FaultCode, Severity
from hardware.rig_config import rig_config_from_dict
from hardware.sim_rig import SimulatedRig


@pytest.fixture(scope="module")
def model_plant(robot):
    return ModelPlant(robot)


def stiff(robot, **kw):
    return SimulatedRig(robot, truth="stiffness", **kw)


# -- sensors are checked ---------------------------------------------------------------------
def _corrupt(frame, kind):
    f = frame
    counts, signals, t, state = f.counts, f.signals, f.device_time_us, f.state
    if kind == "nan":
        signals = (math.nan,) + signals[1:]
    elif kind == "inf":
        signals = (math.inf,) + signals[1:]
    elif kind == "negative":
        signals = (0.0,) + signals[1:]              # 0 V: -0.8 N of tension
    elif kind == "above_rail":
        signals = signals[:2] + (4.0,)              # beyond the 3.3 V an amplifier gives
    elif kind == "encoder_max":
        counts = (2**31 - 1,) + counts[1:]
    elif kind == "encoder_min":
        counts = counts[:3] + (-2**31,) + counts[4:]
    elif kind == "time_backwards":
        t = max(0, t - 400_000)
    elif kind == "state":
        state = 7
    return protocol.Frame(t, f.frame_seq, f.command_id, state, f.limit_flags, f.fault_flags,
                          counts, signals)


@pytest.mark.parametrize("kind", ["nan", "inf", "negative", "above_rail", "encoder_max",
                                  "encoder_min",
                                  "time_backwards", "state"])
def test_implausible_frame_latches_a_sensor_fault_and_refuses_motion(robot, kind):
    with stiff(robot) as rig:
        rig.command(positions={"outer": 1e-3})
        rig.wait(0.5)
        assert rig.events() == []
        orig = rig.device.frame
        rig.device.frame = lambda: _corrupt(orig(), kind)
        rig.wait(0.02)
        evs = rig.events()
        sensor = [e for e in evs if e.code == FaultCode.SENSOR]
        assert sensor and sensor[0].severity == Severity.FAULT, evs
        assert rig.fault.code == FaultCode.SENSOR
        assert rig.device.state == DeviceState.HOLD             # the host stopped it
        with pytest.raises(RigFault):
            rig.command(positions={"outer": 1.5e-3})
        if kind != "time_backwards":                            # still implausible: refused
            rig.clear_faults()
            with pytest.raises(SafetyViolation) as exc:
                rig.command(positions={"outer": 1.5e-3})
            assert exc.value.event.code == FaultCode.SENSOR
        # the sensor recovers: motion is allowed again after a clear
        rig.device.frame = orig
        rig.wait(0.05)
        rig.clear_faults()
        rig.command(positions={"outer": 1.2e-3})


@pytest.mark.parametrize("kind", ["sensor_nan", "sensor_dead", "sensor_stuck"])
def test_sensor_failures_hold_host_and_device(robot, kind):
    with stiff(robot) as rig:
        rig.command(positions={"outer": 2e-3})
        rig.wait(2.5)
        assert rig.read().tension("outer") > 1.0 and rig.events() == []
        rig.inject_fault(kind, "outer")
        if kind == "sensor_stuck":
            rig.command(positions={"outer": 1.0e-3})            # moves; the reading does not
        rig.wait(1.0)
        evs = [e for e in rig.events() if e.code == FaultCode.SENSOR]
        assert {e.source for e in evs} >= {"sim"}                # the device saw it
        assert rig.fault is not None and rig.fault.code == FaultCode.SENSOR
        assert rig.read().state == DeviceState.FAULT
        with pytest.raises(RigFault):
            rig.command(positions={"outer": 3e-3})


def test_no_false_sensor_faults_in_normal_motion(robot):
    with stiff(robot, seed=5) as rig:
        rig.command(positions={"outer": 2e-3, "inner_left": 1.5e-3, "inner_translation": 2e-3,
                               "base_roll": 0.5, "base_insertion": 5e-3})
        rig.wait(2.6)
        rig.command(positions={"outer": -0.5e-3, "inner_left": 0.0, "inner_right": 1e-3})
        rig.wait(2.6)
        assert rig.events() == []


# -- limits are limits -----------------------------------------------------------------------
BAD_FILES = [
    ("safety", "tension_ceiling_n", 1e9, "safety.tension_ceiling_n"),
    ("safety", "tension_ceiling_n", -1.0, "safety.tension_ceiling_n"),
    ("safety", "tension_ceiling_n", 7.8, "safety.tension_ceiling_n"),
    ("safety", "heartbeat_timeout_ms", 1e9, "safety.heartbeat_timeout_ms"),
    ("safety", "heartbeat_timeout_ms", 49, "safety.heartbeat_timeout_ms"),
    ("safety", "frame_timeout_ms", 1001, "safety.frame_timeout_ms"),
    ("safety", "stall_time_ms", 1e6, "safety.stall_time_ms"),
    ("safety", "stall_error_um", 0.1, "safety.stall_error_um"),
    ("safety", "stall_error_counts", 1, "safety.stall_error_counts"),
    ("safety", "slack_tension_n", 5.0, "safety.slack_tension_n"),
    ("safety", "collapse_fraction", 3.0, "safety.collapse_fraction"),
    (None, "frame_rate_hz", 1e7, "frame_rate_hz"),
    (None, "frame_rate_hz", 10, "frame_rate_hz"),
    (None, "tendon_min_stroke_mm", -1e12, "tendon_min_stroke_mm"),
    (None, "motor_max_speed_rpm", 1e4, "motor_max_speed_rpm"),
    (None, "max_acceleration_rpm_per_s", 1e9, "max_acceleration_rpm_per_s"),
    (None, "translation_travel_mm", 1e12, "translation_travel_mm"),
    ("tension_sensor", "range_n", 1e4, "tension_sensor.range_n"),
    ("base_stage", "roll_range_deg", [-720, 720], "base_stage.roll_range_deg"),
    ("base_stage", "insertion_max_speed_mm_per_s", 1e3, "base_stage.insertion_max_speed_mm_per_s"),
]


@pytest.mark.parametrize("block, key, value, field", BAD_FILES)
def test_safety_numbers_beyond_their_rating_are_refused_naming_the_key(robot, block, key,
                                                                       value, field):
    raw = copy.deepcopy(robot.rig)
    (raw.setdefault(block, {}) if block else raw)[key] = value
    with pytest.raises(RigConfigError) as exc:
        rig_config_from_dict(raw, robot, source="tacter.yaml")
    msg = str(exc.value)
    assert msg.startswith(f"tacter.yaml: rig.{field}:") and "\n" not in msg


def test_sensor_gain_that_hides_the_ceiling_is_refused(robot):
    raw = copy.deepcopy(robot.rig)
    raw["tension_sensor"]["sensors"][0]["gain_n_per_v"] = 3.5     # 15 N would read 4.5 V
    with pytest.raises(RigConfigError, match=r"sensors\[0\].gain_n_per_v.*ADC rail"):
        rig_config_from_dict(raw, robot)


def test_shipped_files_are_inside_every_bound(robot):
    cfg = rig_config_from_dict(robot.rig, robot)
    assert cfg.safety.stall_error_counts == round(20e-6 * cfg.counts_per_meter)


# -- the tension ceiling on the model plant --------------------------------------------------
def test_full_stroke_stays_under_the_ceiling(robot, model_plant):
    with SimulatedRig(robot, plant=model_plant) as rig:
        ceil = rig.cfg.tension_ceiling("outer")
        rig.command(positions={"outer": 7e-3})                   # full stroke: far beyond
        peak = 0.0
        for _ in range(300):
            rig.wait(0.01)
            peak = max(peak, rig.true_tensions[0])
        assert peak <= ceil * (1 + CEILING_OVERSHOOT_REL), peak
        assert rig.true_tensions[0] < ceil
        evs = [e for e in rig.events() if e.code == FaultCode.TENSION_LIMIT]
        assert evs and evs[0].severity == Severity.FAULT


def test_above_the_ceiling_the_rig_backs_the_tendon_off(robot, model_plant):
    # powered up with the outer tendon pulled far beyond the ceiling (~11 N of tension)
    with SimulatedRig(robot, plant=model_plant, initial_positions={"outer": 1.9e-3}) as rig:
        ceil = rig.cfg.tension_ceiling("outer")
        rig.wait(0.05)
        assert rig.true_tensions[0] > 1.2 * ceil
        x0 = rig.read().position("outer")
        rig.wait(2.0)
        assert rig.true_tensions[0] < ceil
        assert rig.read().tension("outer") < ceil
        assert rig.read().position("outer") < x0
        msgs = [e.message for e in rig.events() if e.code == FaultCode.TENSION_LIMIT]
        assert any("backing the tendon off" in m for m in msgs)
        with pytest.raises(RigFault):                            # latched until cleared
            rig.command(positions={"outer": 2e-3})


def test_release_right_after_a_predictive_stop_is_not_refaulted(robot, model_plant):
    # Issue 13: the protocol runner clears the fault the moment the predictive ceiling stops a
    # tendon and sends it back; the tendon is still decelerating upward (v > 0, so the
    # prediction is above the ceiling's margin). A raising command must still be refused, a
    # releasing one accepted, and the release must not trip a new FAULT (whose hold would stop
    # the release where it is).
    with SimulatedRig(robot, plant=model_plant) as rig:
        ceil = rig.cfg.tension_ceiling("outer")
        rig.command(positions={"outer": 3e-3})
        for _ in range(400):
            rig.wait(0.01)
            if rig.fault is not None:
                break
        trip = rig.fault
        assert trip is not None and trip.code == FaultCode.TENSION_LIMIT
        assert trip.severity == Severity.FAULT and "would reach" in trip.message
        rig.events()
        rig.clear_faults()
        x = rig.read().position("outer")
        with pytest.raises(SafetyViolation) as exc:
            rig.command(positions={"outer": x + 1e-4})
        assert exc.value.event.code == FaultCode.TENSION_LIMIT
        assert "only releasing" in exc.value.event.message
        rig.command(positions={"outer": 0.0})                    # releasing: accepted
        assert rig.events()[-1].code == FaultCode.TENSION_LIMIT  # (the refusal, logged)
        peak = 0.0
        for _ in range(150):
            rig.wait(0.01)
            peak = max(peak, rig.true_tensions[0])
        assert rig.fault is None, rig.fault
        assert not [e for e in rig.events() if e.severity >= Severity.FAULT]
        assert peak < ceil
        f = rig.read()
        assert f.position("outer") < x - 0.3e-3 and f.tension("outer") < 0.9 * ceil
        rig.command(positions={"outer": 3e-3})                   # pulling again: tripped again
        for _ in range(400):
            rig.wait(0.01)
            if rig.fault is not None:
                break
        assert rig.fault is not None and rig.fault.code == FaultCode.TENSION_LIMIT


# -- velocity commands stop at the soft limits -----------------------------------------------
@pytest.mark.parametrize("axis, start, speed", [("inner_translation", 29.5e-3, 1e-3),
                                                ("base_insertion", 39.0e-3, 5e-3),
                                                ("base_insertion", 1.0e-3, -5e-3),
                                                ("inner_right", -3.5e-3, -1e-3)])
def test_velocity_stops_at_the_soft_limit_with_an_event(robot, axis, start, speed):
    with stiff(robot, initial_positions={axis: start}) as rig:
        i = rig.cfg.axis_index(axis)
        lim = rig.cfg.axes[i].max if speed > 0 else rig.cfg.axes[i].min
        rig.command(velocities={axis: speed})
        worst = 0.0
        for _ in range(200):
            rig.wait(0.01)
            worst = max(worst, (rig.true_positions[i] - lim) * np.sign(speed))
        assert worst * rig.cfg.axis_counts_per_unit[i] <= SOFT_LIMIT_COUNTS, worst
        evs = [e for e in rig.events() if e.code == FaultCode.TRAVEL_LIMIT]
        assert evs and evs[0].axis == axis and evs[0].severity == Severity.WARNING
        assert abs(rig.true_positions[i] - lim) * rig.cfg.axis_counts_per_unit[i] < 3


# -- stall check in counts -------------------------------------------------------------------
def _roll_moves(robot, n, seed=0, span_deg=90.0, settle=1.0):
    rng = np.random.default_rng(seed)
    stalls = 0
    with stiff(robot) as rig:
        vmax = rig.cfg.axes[rig.cfg.axis_index("base_roll")].max_speed
        for _ in range(n):
            target = math.radians(rng.uniform(-span_deg, span_deg))
            x = rig.read().position("base_roll")
            rig.command(positions={"base_roll": target})
            rig.wait(abs(target - x) / vmax + settle)
            if [e for e in rig.events() if e.code == FaultCode.STALL]:
                stalls += 1
                rig.clear_faults()
            assert abs(rig.read().position("base_roll") - target) < math.radians(0.05)
    return stalls


def test_no_false_stalls_on_base_roll(robot):
    assert _roll_moves(robot, 4, span_deg=45.0, settle=0.5) == 0


@pytest.mark.slow
def test_no_false_stalls_in_100_roll_moves(robot):
    """Acceptance of issue 19 (0 false stalls in 100 roll moves); 2-5 min."""
    assert _roll_moves(robot, 100, seed=1) == 0


def test_jammed_roll_still_stalls(robot):
    with stiff(robot) as rig:
        rig.inject_fault("jam", "base_roll")
        rig.command(positions={"base_roll": 0.5})
        rig.wait(1.0)
        evs = [e for e in rig.events() if e.code == FaultCode.STALL]
        assert evs and evs[0].axis == "base_roll"


def test_reconnecting_to_a_restarted_device_is_not_a_sensor_fault(robot):
    rig = stiff(robot)
    with rig:
        rig.command(positions={"outer": 1e-3})
        rig.wait(0.5)
    with rig:                                   # a new device whose clock starts at 0 again
        rig.wait(0.1)
        assert [e for e in rig.events() if e.code == FaultCode.SENSOR] == []
        rig.command(positions={"outer": 0.5e-3})

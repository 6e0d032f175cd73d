"""Rig config parsing and the unit conversions, against hand calculations."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from tolerances_hw import CONVERSION_REL

from hardware import conversions as cv
from hardware.errors import RigConfigError
from hardware.rig_config import rig_config, rig_config_from_dict
from tacter_ctrl.errors import TacterError
from tacter_ctrl.robot_file import load_robot


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def cfg(robot):
    return rig_config(robot)


def test_counts_per_meter_by_hand(cfg):
    # 12 counts per motor turn x 297.92 = 3575.04 counts per lead-screw turn, per 0.6 mm
    assert cfg.counts_per_output_rev == pytest.approx(3575.04, rel=CONVERSION_REL)
    assert cfg.counts_per_meter == pytest.approx(3575.04 / 0.6e-3, rel=CONVERSION_REL)
    # 0.168 um per count (DESIGN.md)
    assert 1 / cfg.counts_per_meter == pytest.approx(0.16783e-6, rel=1e-4)


def test_counts_and_meters(cfg):
    # 1 mm of stroke = 5958.4 counts -> rounds to 5958
    assert int(cv.meters_to_counts(1e-3, cfg)) == 5958
    assert float(cv.counts_to_meters(5958, cfg)) == pytest.approx(5958 * 0.6e-3 / 3575.04,
                                                                  rel=CONVERSION_REL)
    # a full 7 mm outer stroke
    assert int(cv.meters_to_counts(7e-3, cfg)) == round(7 / 0.6 * 3575.04)
    x = np.array([-0.5e-3, 0.0, 2.5e-3, 30e-3])
    back = cv.counts_to_meters(cv.meters_to_counts(x, cfg), cfg)
    assert np.all(np.abs(back - x) <= 0.5 / cfg.counts_per_meter + 1e-15)


def test_tension_from_force_by_hand(cfg):
    gamma = math.radians(52)
    assert cfg.tension_sensor.gamma == pytest.approx(gamma, rel=CONVERSION_REL)
    # 2 sin(104 deg) = 1.940591: T = 0.51530 F (DESIGN.md: T = 0.515 F_B)
    assert float(cv.force_to_tension(10.0, gamma)) == pytest.approx(10 / 1.9405913,
                                                                    rel=1e-7)
    assert cfg.tension_sensor.tension_per_force == pytest.approx(0.515, abs=5e-4)
    # 15 N sensor ~ 7.7 N of tension
    assert cfg.tension_sensor.tension_range == pytest.approx(7.73, abs=0.01)
    assert float(cv.tension_to_force(cv.force_to_tension(3.3, gamma), gamma)) == \
        pytest.approx(3.3, rel=CONVERSION_REL)


def test_signal_to_tension_with_calibration(robot):
    raw = copy.deepcopy(dict(robot.rig))
    raw["tension_sensor"] = dict(raw["tension_sensor"], sensors=[
        {"axis": "outer", "offset_v": 0.25, "gain_n_per_v": 6.29},
        {"axis": "inner_left", "offset_v": 0.30, "gain_n_per_v": 6.0},
        {"axis": "inner_right"}])
    cfg = rig_config_from_dict(raw, robot)
    sig = np.array([1.0, 0.30, 0.25])
    forces = cv.signals_to_forces(sig, cfg)
    # hand: 6.29 * 0.75 = 4.7175 N; 0 N; nominal gain 1/(12.24 mV/N * 13) at offset 0.25 V: 0 N
    assert forces == pytest.approx([4.7175, 0.0, 0.0], abs=1e-12)
    assert cfg.tension_sensor.sensors[2].gain == pytest.approx(1 / (12.24e-3 * 13),
                                                               rel=CONVERSION_REL)
    tens = cv.signals_to_tensions(sig, cfg)
    assert tens[0] == pytest.approx(4.7175 / (2 * math.sin(math.radians(104))),
                                    rel=CONVERSION_REL)
    t = np.array([1.0, 2.0, 3.0])
    assert cv.signals_to_tensions(cv.tensions_to_signals(t, cfg), cfg) == \
        pytest.approx(t, rel=1e-12)
    with pytest.raises(ValueError):
        cv.signals_to_forces(np.zeros(2), cfg)


def test_speeds_and_axes(cfg, robot):
    # 100 rpm output x 0.6 mm = 1.0 mm/s; 400 rpm/s -> 4 mm/s^2
    assert cfg.max_speed == pytest.approx(1.0e-3, rel=CONVERSION_REL)
    assert cfg.max_acceleration == pytest.approx(4.0e-3, rel=CONVERSION_REL)
    assert cfg.axis_names == ("outer", "inner_left", "inner_right", "inner_translation",
                              "base_insertion", "base_roll")
    outer = cfg.axes[0]
    assert (outer.kind, outer.max, outer.max_tension) == ("tendon", 7e-3, 7.7)
    tr = cfg.axes[3]
    assert (tr.kind, tr.target, tr.min, tr.max) == ("translation", "inner", 0.0, 0.030)
    assert cfg.sensor_axes == (0, 1, 2)
    # ceiling: min(sensor range 7.73 N, tendon 7.7 N)
    assert cfg.tension_ceiling("outer") == pytest.approx(7.7)


@pytest.mark.parametrize("edit, field", [
    (lambda r: r.pop("gear_ratio"), "gear_ratio"),
    (lambda r: r.update(lead_screw_pitch_mm=-1), "lead_screw_pitch_mm"),
    (lambda r: r.update(axes=["outer", "elbow"]), "axes"),
    (lambda r: r.update(wheels=3), "wheels"),
    (lambda r: r["tension_sensor"].update(gamma_deg=95), "tension_sensor.gamma_deg"),
    (lambda r: r.update(safety={"on_violation": "ignore"}), "safety.on_violation"),
    (lambda r: r["tension_sensor"].update(sensors=[{"axis": "inner_translation"}]),
     "tension_sensor.sensors[0].axis"),
])
def test_bad_rig_blocks_name_the_field(robot, edit, field):
    raw = copy.deepcopy(dict(robot.rig))
    edit(raw)
    with pytest.raises(RigConfigError) as exc:
        rig_config_from_dict(raw, robot, source="tacter.yaml")
    assert exc.value.field == field
    assert isinstance(exc.value, TacterError)
    assert f"rig.{field}" in str(exc.value)

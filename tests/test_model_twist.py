"""Relative twist between tubes (TactModel(twist=True)) against torsion closed forms."""

import math

import numpy as np
import pytest
from tolerances import CLOSED_FORM_VS_SHOOTING_M, JACOBIAN_FD_REL

from tacter_ctrl.model import TactModel
from tacter_ctrl.robot_file import load_robot, robot_from_dict


def two_tubes():
    """Two plain tubes, no tendons; the inner one 40 mm beyond the outer's 30 mm."""
    tube = {"youngs_modulus_gpa": 60, "shear_modulus_gpa": 23, "tendons": []}
    return robot_from_dict({"name": "pair", "tubes": [
        {"name": "outer", "length_mm": 30, "section": {"type": "tube", "outer_radius_mm": 1.0,
                                                         "inner_radius_mm": 0.8}, **tube},
        {"name": "inner", "length_mm": 80, "translation_mm": [0, 40],
         "section": {"type": "tube", "outer_radius_mm": 0.7, "inner_radius_mm": 0.5}, **tube}]})


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


@pytest.mark.parametrize("pre_twist", [0.0, 0.5, 1.2])
def test_pre_twisted_pair_under_tip_torque_matches_torsion_closed_form(pre_twist):
    robot = two_tubes()
    gj0, gj1 = robot.tubes[0].kbt[2, 2], robot.tubes[1].kbt[2, 2]
    l0, l1 = 0.03, 0.04
    torque = 0.3 * gj1 / (l0 + l1)
    locked = TactModel(robot, use_codegen=False)
    free = TactModel(robot, use_codegen=False, twist=True)
    act = locked.actuation(translations={"inner": l1}, rotations={"inner": pre_twist},
                           tip_moment=(0.0, 0.0, torque))
    fl, ft = locked.solve(act), free.solve(act)
    # Locked: the overlap twists as one shaft (GJ0 + GJ1), then the inner alone.
    want_locked = torque * l0 / (gj0 + gj1) + torque * l1 / gj1
    # Free: the outer tube's end is torque-free, so it does not twist; the inner carries the
    # torque over its whole length. The reported frame follows the outer tube in the overlap
    # and the inner beyond (its twist over the overlap, torque l0 / GJ1, is the relative angle).
    want_free = torque * l1 / gj1
    tol = CLOSED_FORM_VS_SHOOTING_M
    assert np.max(np.abs(fl.tip_rotation - rz(want_locked))) < tol / (l0 + l1)
    assert np.max(np.abs(ft.tip_rotation - rz(want_free))) < tol / (l0 + l1)
    assert np.max(np.abs(ft.tip_position - [0, 0, l0 + l1])) < tol
    # Torsion unknown: the outer tube carries none of the torque.
    assert abs(ft.shooting_state[3]) < 1e-9


@pytest.mark.parametrize("loaded", [False, True])
def test_in_plane_tacter_is_unchanged_by_twist(loaded):
    # Tendons and load in one plane excite no torsion: twist reproduces the locked model.
    robot = load_robot()
    locked = TactModel(robot, use_codegen=False)
    free = TactModel(robot, use_codegen=False, twist=True)
    act = locked.actuation(tensions={"outer": 4.0, "inner_left": 2.0},
                           translations={"inner": 0.02},
                           tip_force=(0.03, 0.0, -0.02) if loaded else None)
    fl, ft = locked.solve(act, method="shooting"), free.solve(act)
    assert np.max(np.abs(fl.tip_position - ft.tip_position)) < 1e-12
    assert np.max(np.abs(fl.tip_rotation - ft.tip_rotation)) < 1e-12
    assert np.max(np.abs(fl.backbone - ft.backbone)) < 1e-12
    assert np.max(np.abs(fl.tendon_strokes - ft.tendon_strokes)) < 1e-12


def test_out_of_plane_twist_moves_the_tip_and_jacobian_matches_fd():
    robot = load_robot()
    free = TactModel(robot, use_codegen=False, twist=True)
    locked = TactModel(robot, use_codegen=False)
    act = free.actuation(tensions={"outer": 4.0, "inner_right": 1.5},
                         translations={"inner": 0.015}, rotations={"inner": 0.7},
                         tip_force=(0.01, 0.02, 0.0))
    ft, fl = free.solve(act), locked.solve(act)
    assert ft.converged
    gap = np.linalg.norm(ft.tip_position - fl.tip_position)
    assert 1e-6 < gap < 5e-3  # the twist matters out of plane, but it is a correction
    jac = free.jacobian(act)
    for name, h in (("tension:inner_right", 1e-4), ("rotation:inner", 1e-5),
                    ("tip_force:y", 1e-5)):
        k = free.input_names.index(name)
        q = {"tension:inner_right": ("tensions", "inner_right"),
             "rotation:inner": ("rotations", "inner")}
        if name in q:
            field, key = q[name]
            base = {"tensions": {"outer": 4.0, "inner_right": 1.5},
                    "rotations": {"inner": 0.7}}
            plus = {f: dict(v) for f, v in base.items()}
            minus = {f: dict(v) for f, v in base.items()}
            plus[field][key] += h
            minus[field][key] -= h
            fp = free.solve(free.actuation(translations={"inner": 0.015},
                                           tip_force=(0.01, 0.02, 0.0), **plus))
            fm = free.solve(free.actuation(translations={"inner": 0.015},
                                           tip_force=(0.01, 0.02, 0.0), **minus))
        else:
            fp = free.solve(act.replace(tip_force=act.tip_force + [0, h, 0]))
            fm = free.solve(act.replace(tip_force=act.tip_force - [0, h, 0]))
        fd = (fp.tip_position - fm.tip_position) / (2 * h)
        norm = np.linalg.norm(jac.position[:, k])
        assert np.linalg.norm(jac.position[:, k] - fd) <= JACOBIAN_FD_REL * norm + 1e-9, name

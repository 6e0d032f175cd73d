"""Anisotropic bending: closed forms for a tip moment about each axis, section overrides."""

import math

import numpy as np
import pytest
from tolerances import CLOSED_FORM_VS_SHOOTING_M

from tacter_ctrl.model import TactModel
from tacter_ctrl.model.actuation import make_actuation_arrays
from tacter_ctrl.robot_file import load_robot, robot_from_dict

MM = 1e-3


def anisotropic_rod():
    return robot_from_dict({
        "name": "aniso", "tubes": [{
            "name": "rod", "length_mm": 80,
            "section": {"type": "custom", "area_mm2": 2.0, "second_moment_mm4": 0.02,
                        "second_moment_2_mm4": 0.15, "polar_moment_mm4": 0.05,
                        "outer_radius_mm": 1.0},
            "youngs_modulus_gpa": 60, "shear_modulus_gpa": 23, "tendons": []}]})


def arc_tip(axis, kappa, length):
    """Tip of an inextensible arc of curvature kappa about body axis x (0) or y (1)."""
    phi = kappa * length
    if axis == 0:
        return np.array([0.0, (math.cos(phi) - 1) / kappa, math.sin(phi) / kappa])
    return np.array([(1 - math.cos(phi)) / kappa, 0.0, math.sin(phi) / kappa])


@pytest.mark.parametrize("rotation_deg", [0.0, 90.0])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_tip_moment_about_each_axis_matches_closed_form(axis, rotation_deg):
    robot = anisotropic_rod()
    tube = robot.tubes[0]
    model = TactModel(robot, use_codegen=False)
    # Rotating the tube by 90 deg swaps its principal axes in the base frame.
    alpha = math.radians(rotation_deg)
    k = tube.kbt[axis, axis] if rotation_deg == 0 or axis == 2 else tube.kbt[1 - axis, 1 - axis]
    moment = np.zeros(3)
    moment[axis] = 0.6 * k / tube.length  # 0.6 rad of bend or twist
    act = make_actuation_arrays([], [0.0], [alpha], tip_moment=moment)
    fk = model.solve(act)
    assert fk.converged
    if axis == 2:
        want_p = np.array([0.0, 0.0, tube.length])
        c, s = math.cos(0.6), math.sin(0.6)
        want_r = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    else:
        want_p = arc_tip(axis, moment[axis] / k, tube.length)
        e = np.zeros(3)
        e[axis] = 0.6
        from scipy.spatial.transform import Rotation

        want_r = Rotation.from_rotvec(e).as_matrix()
    assert np.max(np.abs(fk.tip_position - want_p)) < CLOSED_FORM_VS_SHOOTING_M
    assert np.max(np.abs(fk.tip_rotation - want_r)) < CLOSED_FORM_VS_SHOOTING_M / tube.length


def test_sections_are_anisotropic_where_the_geometry_is():
    robot = load_robot()
    outer, inner = robot.tubes
    # Notched tube: the spine side bends far more easily than across (about x vs about y).
    assert outer.kbt[0, 0] > 5 * outer.kbt[1, 1]
    # Spine rods: in the rods' plane they bend on their own second moment; across, the rods'
    # offset adds A a^2 (paper: isotropy assumed, so the shipped file gives no offset).
    assert inner.kbt[0, 0] == pytest.approx(inner.kbt[1, 1])
    raw = {"type": "spine_rods", "rod_radius_mm": 0.115, "rod_count": 2,
           "outer_radius_mm": 1.51, "rod_offset_mm": 0.6}
    from tacter_ctrl.robot_file import _section

    sec = _section("<t>", "s", raw)
    a = 2 * math.pi * (0.115 * MM) ** 2
    assert sec.i_xx == pytest.approx(sec.i_yy + a * (0.6 * MM) ** 2)


def test_robot_file_gives_both_bending_stiffnesses():
    import yaml

    from tacter_ctrl.robot_file import default_robot_path

    raw = yaml.safe_load(default_robot_path().read_text())
    raw["tubes"][0]["section"].update(second_moment_mm4=0.2, second_moment_2_mm4=0.9)
    robot = robot_from_dict(raw)
    e = robot.tubes[0].youngs_modulus
    assert robot.tubes[0].kbt[1, 1] == pytest.approx(e * 0.2 * MM**4)
    assert robot.tubes[0].kbt[0, 0] == pytest.approx(e * 0.9 * MM**4)
    # Everything else still from the notch geometry (tendon arm from the neutral axis).
    assert robot.tendons[0].offset == pytest.approx(load_robot().tendons[0].offset)
    raw["tubes"][0]["section"]["second_moment_mm4"] = -1
    from tacter_ctrl.errors import RobotFileError

    with pytest.raises(RobotFileError, match=r"section\.second_moment_mm4.*> 0"):
        robot_from_dict(raw)

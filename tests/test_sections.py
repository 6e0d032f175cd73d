"""Section mechanics against numerical integration of the same cross-sections."""

import math

import numpy as np
import pytest
from tolerances import SECTION_QUADRATURE_REL

from tacter_ctrl.robot_file import load_robot
from tacter_ctrl.sections import NotchedTube, SpineRods, TubeSection, circular_segment

MM = 1e-3


def quadrature(inside, half_width, n=2000):
    """Area, centroid (x, y) and central second moments of the set ``inside(x, y)``."""
    h = 2 * half_width / n
    g = -half_width + h * (np.arange(n) + 0.5)
    x, y = np.meshgrid(g, g, indexing="ij")
    w = inside(x, y).astype(float) * h * h
    area = w.sum()
    cx, cy = (w * x).sum() / area, (w * y).sum() / area
    ixx = (w * (y - cy) ** 2).sum()
    iyy = (w * (x - cx) ** 2).sum()
    return area, cx, cy, ixx, iyy


@pytest.mark.parametrize("depth_mm", [2.93, 2.2, 3.4])
def test_notched_tube_matches_quadrature(depth_mm):
    ro, ri, d = 1.97 * MM, 1.60 * MM, depth_mm * MM
    sec = NotchedTube(ro, ri, d, 0.96 * MM, 1.96 * MM)
    c = d - ro

    def inside(x, y):
        r2 = x * x + y * y
        return (r2 <= ro * ro) & (r2 >= ri * ri) & (x <= -c)

    area, cx, cy, ixx, iyy = quadrature(inside, ro)
    tol = SECTION_QUADRATURE_REL
    assert sec.area == pytest.approx(area, rel=tol)
    assert sec.neutral_axis_offset == pytest.approx(-cx, rel=tol)
    assert abs(cy) < 1e-9
    assert sec.i_yy == pytest.approx(iyy, rel=tol)
    assert sec.i_xx == pytest.approx(ixx, rel=tol)


def test_paper_moment_arm_within_two_percent():
    robot = load_robot()
    arm = robot.tendons[0].offset
    assert arm == pytest.approx(3.06 * MM, rel=0.02)
    # The paper's printed I_na equals the second moment about the tube centre.
    sec = robot.tubes[0].section
    o = circular_segment(sec.outer_radius, sec.chord_offset)
    i = circular_segment(sec.inner_radius, sec.chord_offset)
    phi_o = 2 * math.acos(sec.chord_offset / sec.outer_radius)
    phi_i = 2 * math.acos(sec.chord_offset / sec.inner_radius)

    def paper_ina(r, phi):
        return r**4 / 8 * (phi - math.sin(phi) + 2 * math.sin(phi) * math.sin(phi / 2) ** 2)

    printed = paper_ina(sec.outer_radius, phi_o) - paper_ina(sec.inner_radius, phi_i)
    assert printed == pytest.approx(o.i_chord - i.i_chord, rel=1e-12)
    assert sec.i_yy == pytest.approx(printed - sec.area * sec.neutral_axis_offset**2, rel=1e-12)


def test_segment_limits_are_the_full_circle_and_nothing():
    full = circular_segment(2.0, -2.0)
    assert full.area == pytest.approx(math.pi * 4)
    assert full.i_chord == pytest.approx(math.pi * 16 / 4)
    nearly = circular_segment(2.0, -2.0 + 1e-9)
    assert nearly.area == pytest.approx(full.area, rel=1e-6)
    assert nearly.i_chord == pytest.approx(full.i_chord, rel=1e-6)
    assert nearly.i_sym == pytest.approx(full.i_sym, rel=1e-6)
    assert circular_segment(2.0, 2.0).area == 0.0


def test_spine_rods_follow_the_paper_and_the_parallel_axis_theorem():
    r = 0.115 * MM
    iso = SpineRods(r, 2, 1.51 * MM, 0.45 * MM)
    assert iso.area == pytest.approx(2 * math.pi * r**2)
    assert iso.i_yy == pytest.approx(math.pi * r**4 / 2)
    assert iso.i_xx == iso.i_yy
    off = SpineRods(r, 2, 1.51 * MM, 0.45 * MM, rod_offset=0.725 * MM)

    def inside(x, y):
        return ((x**2 + (y - 0.725 * MM) ** 2 <= r * r)
                | (x**2 + (y + 0.725 * MM) ** 2 <= r * r))

    area, _, _, ixx, iyy = quadrature(inside, 0.85 * MM, n=2500)
    assert off.area == pytest.approx(area, rel=SECTION_QUADRATURE_REL)
    assert off.i_xx == pytest.approx(ixx, rel=5 * SECTION_QUADRATURE_REL)
    assert off.i_yy == pytest.approx(iyy, rel=20 * SECTION_QUADRATURE_REL)  # tiny, pixelated


def test_tube_section():
    t = TubeSection(2 * MM, 1 * MM)
    assert t.area == pytest.approx(math.pi * 3 * MM**2)
    assert t.i_yy == pytest.approx(math.pi * 15 / 4 * MM**4)
    assert t.j == pytest.approx(2 * t.i_yy)


def test_disk_routed_robot_file_loads_and_solves():
    from model_fixtures import issue17_tdcr

    from tacter_ctrl.model import TactModel
    from tacter_ctrl.robot_file import default_robot_path

    path = default_robot_path().parent / "tdcr_disks.yaml"
    robot = load_robot(path)
    sec = robot.tubes[0].section
    assert sec.disk_radius == pytest.approx(12 * MM)
    assert sec.routing_radius == pytest.approx(12 * MM)
    assert sec.envelope_radius == pytest.approx(12 * MM)
    # The disks add no stiffness: the rod's own section values.
    assert sec.area == pytest.approx(math.pi * (0.7 * MM) ** 2)
    assert [td.offset for td in robot.tendons] == pytest.approx([10 * MM] * 6)
    # Same robot as the TDCR oracle fixture: same unloaded shape.
    ref = issue17_tdcr()
    tensions = {"p0": 1.5, "d180": 1.0}
    a = TactModel(robot, use_codegen=False)
    b = TactModel(ref, use_codegen=False)
    fa = a.solve(a.actuation(tensions=tensions))
    fb = b.solve(b.actuation(tensions={"s0t0": 1.5, "s1t1": 1.0}))
    assert np.max(np.abs(fa.tip_position - fb.tip_position)) < 1e-6
    assert np.all(fa.radius == pytest.approx(12 * MM))


def test_disk_radius_errors_name_the_field():
    import copy

    import yaml

    from tacter_ctrl.errors import RobotFileError
    from tacter_ctrl.robot_file import default_robot_path, robot_from_dict

    raw = yaml.safe_load((default_robot_path().parent / "tdcr_disks.yaml").read_text())
    no_disk = copy.deepcopy(raw)
    del no_disk["tubes"][0]["section"]["disk_radius_mm"]
    with pytest.raises(RobotFileError, match=r"tendons\[0\]\.offset_mm.*disk_radius_mm"):
        robot_from_dict(no_disk)
    small = copy.deepcopy(raw)
    small["tubes"][0]["section"]["disk_radius_mm"] = 8
    with pytest.raises(RobotFileError, match=r"tendons\[0\]\.offset_mm.*outside the disk"):
        robot_from_dict(small)
    tiny = copy.deepcopy(raw)
    tiny["tubes"][0]["section"]["disk_radius_mm"] = 0.5
    with pytest.raises(RobotFileError, match=r"section\.disk_radius_mm.*smaller"):
        robot_from_dict(tiny)
    bad = copy.deepcopy(raw)
    bad["tubes"][0]["section"]["disk_radius_mm"] = "big"
    with pytest.raises(RobotFileError, match=r"section\.disk_radius_mm.*number"):
        robot_from_dict(bad)

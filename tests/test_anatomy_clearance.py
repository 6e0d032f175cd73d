"""Body clearance semantics on an analytic scene (box lumen + critical ball)."""

from __future__ import annotations

import numpy as np
import pytest
from anatomy_fixtures import write_scene

from tacter_ctrl.anatomy import ClearanceField, load_scenario
from tacter_ctrl.errors import InputError


@pytest.fixture(scope="module")
def field(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scene")
    sc = load_scenario(write_scene(folder, sphere=((10, -30, 20), 4)))
    # 0.5 mm grid: these tests check semantics on an analytic scene, not the 0.25 mm default
    return ClearanceField.build(sc, cache=folder / "cache", spacing=0.5e-3)


def test_free_space_and_critical_distances(field):
    p = np.array([[0.010, -0.030, 0.028]])      # 8 mm above the ball centre
    d_ball = field.distance("ball", p)[0]
    assert d_ball == pytest.approx(4e-3, abs=0.1e-3)   # radius 4 (icosphere within 0.05 mm)
    d_cav = field.distance("cavity", p)[0]
    assert d_cav == pytest.approx(field.band, abs=1e-6)   # 10 mm from the walls: saturated
    far = np.array([[0.010, -0.030, 0.035]])
    assert field.distance("ball", far)[0] == pytest.approx(field.band)
    assert field.distance("ball", far, exact=True)[0] == pytest.approx(11e-3, abs=0.1e-3)


def test_body_clearance_reports_gap_slack_and_location(field):
    # a vertical body passing 3 mm beside the ball surface, radius 1 mm
    z = np.linspace(0.012, 0.028, 33)
    pts = np.column_stack([np.full_like(z, 0.017), np.full_like(z, -0.030), z])
    bc = field.body_clearance(pts, 1e-3)
    crit = bc["critical"]
    assert crit.clearance_structure == "ball"
    assert crit.clearance == pytest.approx(3e-3 - 1e-3, abs=0.1e-3)
    assert crit.slack == pytest.approx(3e-3 - 1e-3 - 1.5e-3, abs=0.1e-3)
    assert crit.clearance_point == 16                   # closest at the ball's equator
    fs = bc["free_space"]
    assert fs.clearance == pytest.approx(3e-3 - 1e-3, abs=1e-5)   # x = 17, wall at x = 20
    assert fs.slack == pytest.approx(3e-3 - 1e-3 - 0.5e-3, abs=1e-5)
    assert bc.ok
    # thicker body violates the critical margin first
    bc2 = field.body_clearance(pts, 2e-3)
    assert not bc2["critical"].ok and bc2.binding.role == "critical"


def test_body_outside_free_space_is_negative(field):
    pts = np.array([[0.025, -0.030, 0.010]])   # 5 mm outside the x = 20 mm wall
    pc = field.point_clearance(pts, np.array([1e-3]))
    assert pc["free_space"].gap[0] == pytest.approx(-5e-3 - 1e-3, abs=1e-5)


def test_per_point_radii_and_shape_errors(field):
    pts = np.array([[0.010, -0.030, 0.027], [0.010, -0.030, 0.028]])
    pc = field.point_clearance(pts, np.array([1e-3, 2e-3]))
    assert pc["critical"].gap[1] == pytest.approx(pc["critical"].gap[0], abs=0.2e-3)
    with pytest.raises(InputError, match="radii"):
        field.point_clearance(pts, np.array([1e-3, 2e-3, 3e-3]))
    with pytest.raises(InputError, match=r"\(n, 3\)"):
        field.body_clearance(pts[:, :2], 1e-3)


def test_role_distance_gradient_points_away_from_ball(field):
    p = np.array([[0.010, -0.030, 0.0265]])
    d, which, g = field.role_distance("critical", p, gradient=True)
    assert which[0] == 0
    assert g[0] @ np.array([0, 0, 1.0]) > 0.9

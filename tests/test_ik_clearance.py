"""Clearance constraints from a distance field (CasADi interpolant) with a synthetic sphere."""

import types

import casadi as ca
import numpy as np
import pytest
from tolerances_ik import ROUND_TRIP_M, SDF_INTERP_M

from tacter_ctrl.errors import InputError
from tacter_ctrl.ik import (
    ClearanceSpec,
    IKProblem,
    IKSolver,
    distance_field,
    field_from_grid,
    sphere_grid,
)

RADIUS = 0.003
MARGIN = 0.001


@pytest.fixture(scope="module")
def setup(robot, model):
    return robot, model, IKSolver(model)


def test_field_matches_sphere_distance_and_gradient():
    c = np.array([0.001, -0.002, 0.03])
    # gradient error: trilinear is piecewise linear, so O(h / r) (0.5 mm / 5.5 mm here);
    # the cubic B-spline is O(h^2 / r^2). The B-spline fit is slow on big grids: 1 mm grid.
    for method, step, grad_tol in (("linear", 0.0005, 0.15), ("bspline", 0.001, 0.02)):
        origin, h, values = sphere_grid(c, RADIUS, c - 0.01, c + 0.01, step)
        f = distance_field(values, origin, h, method=method)
        rng = np.random.default_rng(1)
        pts = c + rng.uniform(-0.008, 0.008, (50, 3))
        exact = np.linalg.norm(pts - c, axis=1) - RADIUS
        keep = exact > 0  # away from the centre (where the distance has a kink)
        got = np.asarray(f.map(50)(pts.T)).ravel()
        assert np.max(np.abs(got - exact)[keep]) <= SDF_INTERP_M
        p = ca.MX.sym("p", 3)
        grad = ca.Function("g", [p], [ca.jacobian(f(p), p)])
        x = c + np.array([0.005, 0.001, -0.002])
        g = np.asarray(grad(x)).ravel()
        assert np.linalg.norm(g - (x - c) / np.linalg.norm(x - c)) < grad_tol


def test_field_from_grid_object_and_axes():
    c = np.zeros(3)
    origin, h, values = sphere_grid(c, RADIUS, c - 0.005, c + 0.005, 0.001)
    grid = types.SimpleNamespace(origin=origin, spacing=h, values=values, name="sphere")
    axes = [origin[a] + h * np.arange(values.shape[a]) for a in range(3)]
    x = np.array([0.004, 0.001, 0.0])
    a = float(field_from_grid(grid)(x))
    b = float(distance_field(values, axes=axes)(x))
    assert a == pytest.approx(b, abs=1e-15)
    assert a == pytest.approx(np.linalg.norm(x) - RADIUS, abs=SDF_INTERP_M)


@pytest.mark.parametrize("kwargs, match", [
    ({"values": np.zeros((3, 3))}, "values: expected a"),
    ({"values": np.full((3, 3, 3), np.nan), "origin": np.zeros(3), "spacing": 1e-3},
     "must be finite"),
    ({"values": np.zeros((3, 3, 3)), "origin": np.zeros(3), "spacing": 0.0}, "spacing"),
    ({"values": np.zeros((3, 3, 3)), "origin": np.zeros(3), "spacing": 1e-3,
      "method": "cubic"}, "method"),
    ({"values": np.zeros((3, 3, 3))}, "origin and spacing, or axes"),
])
def test_bad_field_input(kwargs, match):
    with pytest.raises(InputError, match=match):
        distance_field(**kwargs)


def test_bad_clearance_spec():
    with pytest.raises(InputError, match="margin"):
        ClearanceSpec(field=distance_field(np.zeros((2, 2, 2)), np.zeros(3), 1e-3), margin=-1)
    with pytest.raises(InputError, match="clearance.field"):
        ClearanceSpec(field=lambda p: 0.0)


def test_ik_keeps_margin_from_sphere(setup):
    """A sphere placed 0.5 mm from the unconstrained solution's backbone: the constrained IK
    still reaches the target and keeps every node >= margin from the sphere."""
    _, model, solver = setup
    act = model.actuation(tensions={"outer": 4.0, "inner_right": 3.0},
                          translations={"inner": 0.02})
    target = model.solve(act, nodes=False).tip_position
    plain = solver.solve(IKProblem(target=target))
    fk0 = model.solve(plain.actuation)
    i = 2 * len(fk0.backbone) // 3
    centre = fk0.backbone[i] + fk0.frames[i][:, 0] * (RADIUS + 0.0005)
    dist0 = np.linalg.norm(fk0.backbone - centre, axis=1) - RADIUS
    assert dist0.min() < MARGIN - 1e-4  # the unconstrained solution violates the margin
    origin, h, values = sphere_grid(centre, RADIUS, centre - 0.012, centre + 0.012, 0.0005)
    spec = ClearanceSpec(field=distance_field(values, origin, h), margin=MARGIN, stride=1)
    res = solver.solve(IKProblem(target=target, clearance=spec))
    assert res.success, res.reason
    assert res.tip_error <= ROUND_TRIP_M
    assert res.min_clearance >= -1e-9
    fk = model.solve(res.actuation)
    dist = np.linalg.norm(fk.backbone - centre, axis=1) - RADIUS
    assert dist.min() >= MARGIN - SDF_INTERP_M


def test_ik_clearance_in_anatomy_frame_with_body_radius(setup):
    """The field lives in the anatomy frame; base_pose maps the body there; the body radius
    adds to the margin."""
    _, model, solver = setup
    pose = np.eye(4)
    pose[:3, 3] = [0.02, -0.01, 0.1]
    act = model.actuation(tensions={"outer": 2.0, "inner_left": 2.0},
                          translations={"inner": 0.025}, base_roll=0.5)
    target_b = model.solve(act, nodes=False).tip_position
    plain = solver.solve(IKProblem(target=target_b))
    fk0 = model.solve(plain.actuation)
    i = len(fk0.backbone) // 2
    centre_b = fk0.backbone[i] + fk0.frames[i][:, 0] * (RADIUS + 0.0015)
    centre_a = centre_b + pose[:3, 3]
    origin, h, values = sphere_grid(centre_a, RADIUS, centre_a - 0.012, centre_a + 0.012,
                                    0.0005)
    spec = ClearanceSpec(field=distance_field(values, origin, h), margin=0.0005,
                         body_radius=True, stride=1)
    res = solver.solve(IKProblem.in_anatomy(target_b + pose[:3, 3], pose, clearance=spec))
    assert res.success, res.reason
    fk = model.solve(res.actuation)
    gap = np.linalg.norm(fk.backbone - centre_b, axis=1) - RADIUS - fk.radius
    assert gap.min() >= 0.0005 - SDF_INTERP_M
    gap0 = np.linalg.norm(fk0.backbone - centre_b, axis=1) - RADIUS - fk0.radius
    assert gap0.min() < 0.0005 - 1e-4


def test_ik_clearance_with_tip_load(setup):
    """Clearance on the loaded (shooting) model: nodes of the loaded shape keep the margin."""
    _, model, solver = setup
    force = np.array([0.0, 0.03, 0.0])
    act = model.actuation(tensions={"outer": 4.0, "inner_right": 3.0},
                          translations={"inner": 0.02}, tip_force=force)
    target = model.solve(act, nodes=False).tip_position
    plain = solver.solve(IKProblem(target=target, tip_force=force))
    fk0 = model.solve(plain.actuation)
    i = 2 * len(fk0.backbone) // 3
    centre = fk0.backbone[i] + fk0.frames[i][:, 0] * (RADIUS + 0.0005)
    origin, h, values = sphere_grid(centre, RADIUS, centre - 0.012, centre + 0.012, 0.0005)
    spec = ClearanceSpec(field=distance_field(values, origin, h), margin=MARGIN, stride=1)
    res = solver.solve(IKProblem(target=target, tip_force=force, clearance=spec))
    assert res.success, res.reason
    fk = model.solve(res.actuation, method="shooting")
    assert np.linalg.norm(fk.tip_position - target) <= ROUND_TRIP_M
    assert (np.linalg.norm(fk.backbone - centre, axis=1) - RADIUS).min() >= MARGIN - SDF_INTERP_M
    assert (np.linalg.norm(fk0.backbone - centre, axis=1) - RADIUS).min() < MARGIN - 1e-4

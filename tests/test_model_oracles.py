"""The statics model against closed forms, published elastica values and an independent BVP."""

import math

import numpy as np
import pytest
from model_fixtures import elastica_rod, multi_segment_rod, stack
from oracles import elastica_tip, rucker_webster_bvp
from tolerances import (
    BVP_AGREEMENT_M,
    CLOSED_FORM_VS_SHOOTING_M,
    ELASTICA_REL,
    JACOBIAN_FD_REL,
    LINEAR_BEAM_REL,
)

from tacter_ctrl.model import TactModel
from tacter_ctrl.model.actuation import make_actuation_arrays, pack
from tacter_ctrl.robot_file import load_robot

MM = 1e-3


def random_actuation(robot, rng, load=0.0):
    tensions = np.array([rng.uniform(0, td.max_tension) for td in robot.tendons])
    trans = np.array([0.0] + [rng.uniform(*t.translation) for t in robot.tubes[1:]])
    rots = np.array([0.0] + [rng.uniform(-math.pi, math.pi) for _ in robot.tubes[1:]])
    force = rng.normal(size=3)
    force *= load / np.linalg.norm(force)
    return make_actuation_arrays(tensions, trans, rots, rng.uniform(0, 0.02),
                                 rng.uniform(-math.pi, math.pi), tip_force=force)


@pytest.mark.parametrize("n_tubes", [1, 2, pytest.param(3, marks=pytest.mark.slow)])
def test_closed_form_and_shooting_agree(n_tubes):
    robot = stack(n_tubes)
    model = TactModel(robot)
    rng = np.random.default_rng(100 + n_tubes)
    for _ in range(25):
        act = random_actuation(robot, rng)
        cf = model.solve(act, method="closed_form")
        sh = model.solve(act, method="shooting")
        assert sh.converged
        tol = CLOSED_FORM_VS_SHOOTING_M
        assert np.max(np.abs(cf.tip_position - sh.tip_position)) < tol
        assert np.max(np.abs(cf.backbone - sh.backbone)) < tol
        assert np.max(np.abs(cf.tip_rotation - sh.tip_rotation)) < tol / robot.max_length
        assert np.max(np.abs(cf.tendon_strokes - sh.tendon_strokes)) < tol
        assert np.max(np.abs(cf.internal_moment - sh.internal_moment)) < 1e-9
        assert np.max(np.abs(cf.internal_force - sh.internal_force)) < 1e-9


def test_shooting_recovers_from_a_bad_start():
    robot = stack(2)
    model = TactModel(robot)
    act = random_actuation(robot, np.random.default_rng(3))
    cf = model.solve(act)
    sh = model.solve(act, method="shooting", warm_start=np.array([0.3, -0.2, 0.1]))
    assert sh.converged and sh.iterations > 0
    assert np.max(np.abs(cf.tip_position - sh.tip_position)) < CLOSED_FORM_VS_SHOOTING_M


@pytest.mark.parametrize("step_mm", [1.0, 0.5])
@pytest.mark.parametrize("alpha", [1.0, 2.0, 5.0, 10.0])
def test_cantilever_elastica_matches_bisshopp_drucker(alpha, step_mm):
    robot = elastica_rod()
    length = robot.tubes[0].length
    ei = robot.tubes[0].kbt[1, 1]
    model = TactModel(robot, step=step_mm * MM)
    load = alpha * ei / length**2
    act = model.actuation(tip_force=(load, 0.0, 0.0))
    fk = model.solve(act)
    deflection, along = elastica_tip(alpha)
    assert fk.converged
    assert fk.tip_position[0] / length == pytest.approx(deflection, abs=ELASTICA_REL)
    assert fk.tip_position[2] / length == pytest.approx(along, abs=ELASTICA_REL)
    assert abs(fk.tip_position[1]) < 1e-12


def test_published_table_values():
    # Bisshopp & Drucker (1945), Table: PL^2/EI = 1 -> y/L = 0.30172, x/L = 0.94357 (and 10).
    assert elastica_tip(1.0) == pytest.approx((0.30172, 0.94357), abs=2e-5)
    assert elastica_tip(10.0) == pytest.approx((0.81061, 0.44500), abs=2e-5)


def test_small_tip_load_is_linear_beam_theory():
    robot = elastica_rod()
    length = robot.tubes[0].length
    ei = robot.tubes[0].kbt[1, 1]
    model = TactModel(robot)
    load = 1e-3 * ei / length**2
    fk = model.solve(model.actuation(tip_force=(0.0, load, 0.0)))
    assert fk.tip_position[1] == pytest.approx(load * length**3 / (3 * ei), rel=LINEAR_BEAM_REL)


def test_pure_end_moment_closes_the_circle():
    robot = elastica_rod()
    length = robot.tubes[0].length
    ei = robot.tubes[0].kbt[1, 1]
    model = TactModel(robot)
    fk = model.solve(model.actuation(tip_moment=(0.0, 2 * math.pi * ei / length, 0.0)))
    assert fk.converged
    assert np.linalg.norm(fk.tip_position) < ELASTICA_REL * length
    assert np.allclose(fk.tip_rotation, np.eye(3), atol=1e-9)
    # Halfway round it is a semicircle of radius L / (2 pi), toward +x.
    mid = fk.backbone[len(fk.backbone) // 2]
    assert mid == pytest.approx([length / math.pi, 0.0, 0.0], abs=1e-9)


def test_multi_segment_tendon_robot_closed_form():
    robot = multi_segment_rod()
    model = TactModel(robot)
    act = model.actuation(tensions={"a": 2.0, "b": 1.5, "c": 1.0})
    cf = model.solve(act)
    sh = model.solve(act, method="shooting")
    assert np.max(np.abs(cf.backbone - sh.backbone)) < CLOSED_FORM_VS_SHOOTING_M
    # Three regions of constant curvature: the last is bent by tendon c alone.
    tube = robot.tubes[0]
    r = robot.tendons[2].position
    u_last = np.array([-r[1], r[0]]) * 1.0 / tube.kbt[0, 0]
    rot = cf.frames
    s = cf.arc_length
    i, j = np.searchsorted(s, 0.075), np.searchsorted(s, 0.095)
    rel = rot[i].T @ rot[j]
    angle = math.acos(np.clip((np.trace(rel) - 1) / 2, -1, 1))
    assert angle == pytest.approx(np.linalg.norm(u_last) * (s[j] - s[i]), rel=1e-3)


@pytest.mark.parametrize("case", [0, pytest.param(1, marks=pytest.mark.slow),
                                  pytest.param(2, marks=pytest.mark.slow)])
def test_multi_segment_with_tip_wrench_matches_independent_bvp(case):
    robot = multi_segment_rod()
    model = TactModel(robot, step=0.5 * MM)
    rng = np.random.default_rng(case)
    tensions = rng.uniform(0.2, 2.0, size=3)
    force = rng.normal(size=3) * 0.15
    moment = rng.normal(size=3) * 2e-3
    act = make_actuation_arrays(tensions, [0.0], [0.0], tip_force=force, tip_moment=moment)
    fk = model.solve(act)
    tube = robot.tubes[0]
    tendons = [(np.array([*td.position, 0.0]), lam, td.end)
               for td, lam in zip(robot.tendons, tensions, strict=True)]
    p_ref, r_ref = rucker_webster_bvp(tube.kse, tube.kbt, tendons, tube.length, force, moment)
    assert np.max(np.abs(fk.tip_position - p_ref)) < BVP_AGREEMENT_M
    assert np.max(np.abs(fk.tip_rotation - r_ref)) < BVP_AGREEMENT_M / tube.length * 10


@pytest.mark.parametrize("loaded", [False, True])
def test_ad_jacobian_matches_finite_differences(loaded):
    robot = load_robot()
    model = TactModel(robot)
    act = model.actuation(tensions={"outer": 3.0, "inner_right": 1.2, "inner_left": 0.4},
                          translations={"inner": 0.012}, base_insertion=0.01, base_roll=0.3,
                          tip_force=(0.02, -0.01, 0.03) if loaded else None)
    jac = model.jacobian(act)
    q0 = pack(act)
    scale = np.ones_like(q0)
    n_t = len(robot.tendons)
    # Step sizes per input kind (N, m, rad, N, N m, m/s^2), large enough that the load
    # moment they add is far above the Newton tolerance (2e-12 N m).
    names = model.input_names
    for k, name in enumerate(names):
        kind = name.split(":")[0]
        scale[k] = {"tension": 1.0, "translation": 1e-2, "rotation": 1.0,
                    "base_insertion": 1e-2, "base_roll": 1.0, "tip_force": 1e-2,
                    "tip_moment": 1e-2, "gravity": 1e5}[kind]
    from tacter_ctrl.model.actuation import unpack_slices

    sl = unpack_slices(n_t, len(robot.tubes))

    def act_of(q):
        return make_actuation_arrays(q[sl["tensions"]], q[sl["translations"]],
                                     q[sl["rotations"]], q[sl["base"]][0], q[sl["base"]][1],
                                     q[sl["tip_force"]], q[sl["tip_moment"]], q[sl["gravity"]])

    skip = {names.index("translation:outer")}
    for k in range(len(q0)):
        if k in skip:
            continue
        h = 1e-6 * scale[k]
        qp, qm = q0.copy(), q0.copy()
        qp[k] += h
        qm[k] -= h
        fp = model.solve(act_of(qp), method="shooting")
        fm = model.solve(act_of(qm), method="shooting")
        dp = (fp.tip_position - fm.tip_position) / (2 * h)
        ds = (fp.tendon_strokes - fm.tendon_strokes) / (2 * h)
        dR = (fp.tip_rotation - fm.tip_rotation) / (2 * h) @ jac.fk.tip_rotation.T
        dw = np.array([dR[2, 1], dR[0, 2], dR[1, 0]])
        norm = max(np.linalg.norm(jac.position[:, k]), 1e-9)
        assert np.linalg.norm(jac.position[:, k] - dp) <= JACOBIAN_FD_REL * norm + 1e-9, name
        wn = max(np.linalg.norm(jac.orientation[:, k]), 1e-9)
        assert np.linalg.norm(jac.orientation[:, k] - dw) <= JACOBIAN_FD_REL * wn + 1e-7, name
        sn = max(np.linalg.norm(jac.strokes[:, k]), 1e-9)
        assert np.linalg.norm(jac.strokes[:, k] - ds) <= JACOBIAN_FD_REL * sn + 1e-9, name


@pytest.mark.parametrize("n_tubes", [1, 2, 3])
def test_symbolic_closed_form_matches_numeric(n_tubes):
    robot = stack(n_tubes)
    model = TactModel(robot)
    rng = np.random.default_rng(7)
    for _ in range(5):
        act = random_actuation(robot, rng)
        fk = model.solve(act)
        f = model.closed_form_function(model.topology(act), nodes=True)
        p, rot, strokes, pts = (np.asarray(a) for a in f(pack(act)))
        assert np.allclose(p.ravel(), fk.tip_position, atol=1e-12)
        assert np.allclose(rot, fk.tip_rotation, atol=1e-12)
        assert np.allclose(strokes.ravel(), fk.tendon_strokes, atol=1e-12)
        assert np.allclose(pts.T, fk.backbone, atol=1e-12)


def test_closed_form_jacobian_matches_shooting_jacobian():
    model = TactModel(load_robot())
    act = model.actuation(tensions={"outer": 3.0, "inner_left": 2.0},
                          translations={"inner": 0.02}, base_roll=0.4, base_insertion=0.01)
    full = model.jacobian(act)
    fast = model.jacobian(act, actuation_only=True)
    n_act = model.input_names.index("tip_force:x")
    assert np.allclose(fast.position[:, :n_act], full.position[:, :n_act], atol=1e-9)
    assert np.allclose(fast.orientation[:, :n_act], full.orientation[:, :n_act], atol=1e-7)
    assert np.allclose(fast.strokes[:, :n_act], full.strokes[:, :n_act], atol=1e-9)

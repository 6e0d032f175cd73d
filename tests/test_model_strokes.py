"""Strokes <-> tensions: hand calculation, round trips, slack tendons."""

import numpy as np
import pytest

from tacter_ctrl.model import TactModel
from tacter_ctrl.robot_file import load_robot


@pytest.fixture(scope="module")
def model():
    return TactModel(load_robot())


def test_outer_stroke_by_hand(model):
    # Outer tendon alone, inner sheathed: uniform curvature over L0 with the summed stiffness.
    robot = model.robot
    T = 4.0
    act = model.actuation(tensions={"outer": T})
    fk = model.solve(act, nodes=False)
    outer, inner = robot.tubes
    td = robot.tendons[0]
    kappa = T * td.offset / (outer.kbt[1, 1] + inner.kbt[1, 1])
    axial = T / (outer.kse[2, 2] + inner.kse[2, 2])
    L0 = outer.length
    path = L0 * (1 - axial) - kappa * td.offset * L0
    stretch = T * (td.free_length + td.end) / (td.youngs_modulus * td.wire_area)
    assert fk.tendon_strokes[0] == pytest.approx(L0 - path + stretch, rel=1e-12)


@pytest.mark.parametrize("loaded", [False, True])
def test_strokes_round_trip(model, loaded):
    rng = np.random.default_rng(11)
    for _ in range(8):
        ten = np.array([rng.uniform(0, 7.7), 0.0, 0.0])
        ten[1 + rng.integers(2)] = rng.uniform(0.1, 4.0)
        act = model.actuation(translations={"inner": rng.uniform(0, 0.03)},
                              tip_force=rng.normal(size=3) * 0.02 if loaded else None)
        act = act.replace(tensions=ten)
        strokes = model.solve(act, nodes=False).tendon_strokes
        got, fk = model.solve_strokes(strokes, act.replace(tensions=np.zeros(3)))
        assert got == pytest.approx(ten, abs=1e-6)
        assert fk.tendon_strokes == pytest.approx(strokes, abs=1e-9)


def test_slack_tendon_gets_zero_tension(model):
    act = model.actuation(translations={"inner": 0.02})
    # Pull the left tendon 1 mm and pay the right one out by 1 mm: more wire than its longer
    # path needs, so it goes slack (zero tension, its stroke above the command).
    ten, fk = model.solve_strokes(np.array([0.0, 1e-3, -1e-3]), act)
    assert ten[1] > 0 and ten[2] == 0.0 and ten[0] == 0.0
    assert fk.tendon_strokes[1] == pytest.approx(1e-3, abs=1e-12)
    assert -1e-3 < fk.tendon_strokes[2] < 0
    # Holding the right one at zero stroke instead resists: it is stretched and pulls back.
    ten0, _ = model.solve_strokes(np.array([0.0, 1e-3, 0.0]), act)
    assert ten0[2] > 0
    # Pull both: antagonistic co-contraction, both taut, strokes met exactly.
    ten, fk = model.solve_strokes(np.array([0.0, 1e-3, 0.2e-3]), act)
    assert ten[1] > 0 and ten[2] > 0
    assert fk.tendon_strokes[1:] == pytest.approx([1e-3, 0.2e-3], abs=1e-12)


def test_tension_lcp_meets_its_complementarity_conditions():
    """``solve_tension_lcp`` on random SPD compliances (1-5 tendons, taut and slack mixes):
    lambda >= 0, w = a + C lambda >= 0 and lambda . w = 0, to rounding (the all-taut fast
    path and the subset search alike)."""
    from tacter_ctrl.model.lcp import solve_tension_lcp

    rng = np.random.default_rng(7)
    taut = slack = 0
    for _ in range(2000):
        n = int(rng.integers(1, 6))
        A = rng.normal(size=(n, n)) * 1e-3
        C = A @ A.T + np.eye(n) * 1e-5
        a = rng.normal(size=n) * 1e-3
        lam = solve_tension_lcp(C, a)
        assert lam is not None
        w = a + C @ lam
        tol = 1e-9 * max(1.0, float(np.max(np.abs(a))))
        assert np.all(lam >= 0.0) and np.all(w >= -tol)
        assert np.all(np.minimum(lam * np.linalg.norm(C, 2), np.abs(w)) <= 1e-9)
        taut += bool(np.all(lam > 0))
        slack += bool(np.any(lam == 0))
    assert taut > 50 and slack > 50        # both paths exercised

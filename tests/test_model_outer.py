"""The outer robot's stroke-tension-bend relation (docs/model.md, "The outer robot")."""

import math

import numpy as np
import pytest

from tacter_ctrl.model import TactModel
from tacter_ctrl.robot_file import default_robot_path, load_robot

CEILING_N = 7.7  # 15 N FSS-SMT through the pulley unit (paper: T = F_B / (2 sin 2 gamma))


def bend_deg(fk):
    r = fk.tip_rotation
    return math.degrees(math.atan2(r[0, 2], r[2, 2]))


def test_shipped_outer_robot_is_stiff_at_the_tension_ceiling():
    # The finding the doc explains: with the paper's section values the outer robot bends
    # ~5 deg at 7.7 N and its 7 mm stroke needs ~45 N.
    model = TactModel(load_robot(), use_codegen=False)
    fk = model.solve(model.actuation(tensions={"outer": CEILING_N}))
    assert 4.5 < bend_deg(fk) < 6.0
    assert fk.tendon_strokes[0] < 1.3e-3
    tensions, _ = model.solve_strokes(np.array([7e-3, 0.0, 0.0]), model.actuation(),
                                      commanded=np.array([True, False, False]))
    assert 40.0 < tensions[0] < 50.0


def test_compliant_route_variant_makes_the_paper_stroke_within_the_ceiling():
    shipped = TactModel(load_robot(), use_codegen=False)
    variant = TactModel(load_robot(default_robot_path().parent / "tacter_compliant_route.yaml"),
                        use_codegen=False)
    tensions, fk = variant.solve_strokes(np.array([7e-3, 0.0, 0.0]), variant.actuation(),
                                         commanded=np.array([True, False, False]))
    assert tensions[0] <= CEILING_N
    assert fk.tendon_strokes[0] == pytest.approx(7e-3, abs=1e-6)
    # Same joint: the bend per newton is the shipped robot's.
    ref = shipped.solve(shipped.actuation(tensions={"outer": tensions[0]}))
    assert bend_deg(fk) == pytest.approx(bend_deg(ref), rel=1e-9)

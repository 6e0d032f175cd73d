"""The one coordinate map: names, aliases and round trips between the spaces (no solves)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tacter_ctrl.errors import InputError
from tacter_ctrl.model import pack
from tacter_ctrl.plans import Q_NAMES, CoordinateMap
from tacter_ctrl.plans.coordinates import axis_coordinate_name, file_key


@pytest.fixture(scope="module")
def cmap(robot):
    return CoordinateMap(robot)


def test_tacter_planner_names_are_the_plan_file_names(cmap):
    assert cmap.q_names == Q_NAMES
    # every column has a plan-file key (the keys old plan files carry)
    assert [file_key(n)[0] for n in Q_NAMES] == [
        "base_insertion_mm", "base_roll_deg", "outer_tension_n", "signed_inner_tension_n",
        "inner_translation_mm"]


def test_aliases_resolve_to_the_one_name(cmap):
    for alias, name in (("tension:outer", "outer_tension"),
                        ("tension:inner_left/inner_right", "signed_inner_tension"),
                        ("tension:inner_left", "signed_inner_tension"),
                        ("tension:inner_right", "signed_inner_tension"),
                        ("translation:inner", "inner_translation"),
                        ("rotation:inner", "inner_rotation"), ("base_roll", "base_roll")):
        assert cmap.canonical(alias) == name
    with pytest.raises(InputError, match="unknown input 'tension:middle'.*outer_tension"):
        cmap.canonical("tension:middle")


def test_pack_matches_the_model_packing_and_round_trips(cmap, model):
    rng = np.random.default_rng(3)
    Q = np.column_stack([rng.uniform(0, 0.02, 50), rng.uniform(-math.pi, math.pi, 50),
                         rng.uniform(0, 7.7, 50), rng.uniform(-7.7, 7.7, 50),
                         rng.uniform(0, 0.03, 50)])
    P = cmap.pack(Q)
    assert P.shape == (cmap.n_q, 50)
    for k in (0, 17, 49):   # independent oracle: the model's own packing of an Actuation
        ins, roll, t_out, t_sign, tr = Q[k]
        tens = {"outer": t_out, "inner_left": max(t_sign, 0.0), "inner_right": max(-t_sign, 0.0)}
        act = model.actuation(tensions=tens, translations={"inner": tr}, base_insertion=ins,
                              base_roll=roll)
        np.testing.assert_array_equal(P[:, k], pack(act))
    np.testing.assert_allclose(cmap.values(P), Q, rtol=0, atol=0)
    assert cmap.values(cmap.pack(Q[3])).shape == (5,)


def test_vector_from_ik_style_names_and_missing(cmap):
    named = {"tension:outer": 1.0, "tension:inner_left/inner_right": -2.0,
             "translation:inner": 0.01, "base_insertion": 0.002, "base_roll": 0.5}
    np.testing.assert_array_equal(cmap.vector(named), [0.002, 0.5, 1.0, -2.0, 0.01])
    with pytest.raises(InputError, match="values for inner_translation are missing"):
        cmap.vector({k: v for k, v in named.items() if k != "translation:inner"})


def test_rig_axes_name_the_coordinate_they_move(cmap, rig_cfg):
    moved = {a.name: cmap.axis_coordinate(a.kind, a.target) for a in rig_cfg.axes}
    assert moved["outer"] == "outer_tension"
    assert moved["inner_left"] == moved["inner_right"] == "signed_inner_tension"
    assert moved["inner_translation"] == "inner_translation" == axis_coordinate_name(
        "translation", "inner")
    with pytest.raises(InputError, match="moves nothing"):
        cmap.axis_coordinate("tendon", "middle")

"""Clearance of the executed body (issue 18 item 8): bodies recorded as true backbones and as
measured states give the same numbers, and those equal an independent closest-point query."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from tolerances_anatomy import EXACT_DISTANCE

from tacter_ctrl.control.executed_clearance import executed_bodies, executed_clearance


def _states(robot, insertions):
    """Measured states of a straight robot at base insertions (m), inner advanced 20 mm."""
    inner = robot.tubes[1].name
    return [{"tensions": {}, "translations": {inner: 20e-3}, "base": (float(s), 0.0)}
            for s in insertions]


@pytest.fixture(scope="module")
def typical(shipped_fields):
    return shipped_fields["typical"]


def test_true_and_measured_bodies_agree_and_match_closest_points(typical, model, robot):
    import trimesh

    sc = typical.scenario
    states = _states(robot, (0.0, 10e-3, 25e-3))
    by_state = SimpleNamespace(bodies={"t": np.array([0.0, 1.0, 2.0]), "samples": [0, 1, 2],
                                       "records": [("state", s) for s in states]})
    nodes = []
    for st in states:
        act = model.actuation(translations=st["translations"], base_insertion=st["base"][0],
                              base_roll=0.0)
        res = model.solve(act, nodes=True)
        nodes.append(("nodes", np.asarray(res.backbone), np.asarray(res.radius)))
    by_nodes = SimpleNamespace(bodies={"t": np.array([0.0, 1.0, 2.0]), "samples": [0, 1, 2],
                                       "records": nodes})
    a = executed_clearance(by_state, sc, typical, model)
    b = executed_clearance(by_nodes, sc, typical, model)
    assert a.source == "model at the measured state" and b.source == "true robot (simulation)"
    for n in a.gap:
        np.testing.assert_allclose(a.gap[n], b.gap[n], atol=1e-12)
    # independent oracle: trimesh's closest point on each critical mesh (all body points
    # are outside them), less the body radius
    _, _, bodies = executed_bodies(by_state, model, sc.entry)
    for s in sc.with_role("critical"):
        mesh = trimesh.Trimesh(s.vertices, s.faces, process=False)
        for i, (pts, r, _) in enumerate(bodies):
            _, d, _ = mesh.nearest.on_surface(pts)
            assert a.gap[s.name][i] == pytest.approx(float(np.min(d - r)),
                                                     abs=EXACT_DISTANCE * 1e3), s.name
    # deeper insertion comes closer to the sphenoid sinus' neighbours
    assert a.gap["pituitary"][2] < a.gap["pituitary"][0]
    summ = a.summary()
    assert set(summ["min_slack_mm"]) == {"free_space", "wall", "critical"}
    w = summ["structures"]["pituitary"]
    assert w["t_s"] == 2.0 and w["min_clearance_mm"] == pytest.approx(
        float(a.gap["pituitary"].min()) * 1e3, abs=1e-3)


def test_no_recorded_bodies_is_a_clear_error(typical, model):
    with pytest.raises(ValueError, match="recorded no bodies"):
        executed_clearance(SimpleNamespace(bodies=None), typical.scenario, typical, model)


def test_a_slack_tendon_read_slightly_negative_is_slack(typical, model, robot):
    """A measured state's sensor reads a little below zero around a slack tendon (-0.008 N
    on the emulator's bench, which stopped `tacter run` writing its report): the body is the
    one with that tendon at zero tension, not an error."""
    st = _states(robot, (10e-3,))[0]
    names = list(robot.tendon_names)
    neg = dict(st, tensions={names[0]: 0.04, names[1]: -0.008, names[2]: 0.12})
    zero = dict(st, tensions={names[0]: 0.04, names[1]: 0.0, names[2]: 0.12})
    one = {"t": np.array([0.0]), "samples": [0]}
    _, _, a = executed_bodies(SimpleNamespace(bodies={**one, "records": [("state", neg)]}),
                              model, typical.scenario.entry)
    _, _, b = executed_bodies(SimpleNamespace(bodies={**one, "records": [("state", zero)]}),
                              model, typical.scenario.entry)
    np.testing.assert_array_equal(a[0][0], b[0][0])

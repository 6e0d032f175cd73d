"""Goals that find the gap (planners/goals.py) on an analytic scene: free space a box, critical
spheres planted on the bodies of the naive IK goals, so that every naive goal collides and a
goal exists only where the body threads between them. No meshes: the slack grid is computed
from the closed-form distances, so the test checks the search, not the anatomy pipeline."""

from __future__ import annotations

import math
import re
import types

import numpy as np
import pytest
from tolerances_plan import GOAL_TOL

from planners.goals import body_part_slack
from planners.problem import compute_goals
from planners.space import BatchFK, make_space
from planners.validity import DEFAULT_INFLATE, BodyChecker, SlackGrid

#: The scene's grid spacing, m, and the trilinear interpolation error of a sphere's distance
#: at that spacing (h^2 / (8 R) for R = 1.2 mm, doubled): the oracle's tolerance.
H = 1e-3
GRID_ERR = 2 * H ** 2 / (8 * 1.2e-3)
TARGET = np.array([10e-3, 0.0, 60e-3])
LO, HI = np.array([-15e-3, -15e-3, -30e-3]), np.array([20e-3, 15e-3, 110e-3])


class _Grid(SlackGrid):
    """A slack grid from closed forms: inside the box by its distance to the faces, outside
    every sphere by its distance to it (margins 0)."""

    def __init__(self, spheres):
        self.origin, self.spacing = LO.copy(), H
        ax = [LO[a] + H * np.arange(int(round((HI[a] - LO[a]) / H)) + 1) for a in range(3)]
        P = np.stack(np.meshgrid(*ax, indexing="ij"), -1)
        v = np.minimum(P - LO, HI - P).min(-1)
        for c, r in spheres:
            v = np.minimum(v, np.linalg.norm(P - c, axis=-1) - r)
        self.values = v.astype(np.float32)
        self.outside = -5e-3


class _Shaft:
    """The shaft is clear at every insertion (the box reaches behind the base)."""

    def slack(self, insertion):
        return np.full(np.shape(insertion), np.inf)


class _Field:
    """The scene's per-structure clearance in closed form (names the binding sphere)."""

    def __init__(self, spheres):
        self.spheres = spheres

    def point_clearance(self, points, radius):
        from tacter_ctrl.anatomy.clearance import PointClearance

        p = np.atleast_2d(points)
        box = np.minimum(p - LO, HI - p).min(-1) - radius
        out = {"free_space": PointClearance("free_space", box, box, np.zeros(len(p), int),
                                            ("box",))}
        if self.spheres:
            d = np.stack([np.linalg.norm(p - c, axis=1) - r - radius for c, r in self.spheres])
            j = np.argmin(d, axis=0)
            g = d[j, np.arange(len(p))]
            out["critical"] = PointClearance("critical", g, g, j, tuple(
                f"sphere{i}" for i in range(len(self.spheres))))
        return out


def _env(model, fk, space, spheres):
    entry = types.SimpleNamespace(base_pose=lambda insertion=0.0, roll=0.0: np.eye(4))
    ck = BodyChecker(fk, _Grid(spheres), _Shaft(), inflate=DEFAULT_INFLATE)
    return types.SimpleNamespace(scenario=types.SimpleNamespace(entry=entry), space=space,
                                 checker=ck, fk=fk, model=model, field=_Field(spheres))


@pytest.fixture(scope="module")
def scene(model):
    fk = BatchFK(model, np.eye(4))
    space = make_space(fk, (0.0, 40e-3), (-math.pi, math.pi))
    free = _env(model, fk, space, [])
    naive = compute_goals(free, TARGET, GOAL_TOL)
    assert len(naive.q) >= 2, naive.reason
    # a 1.2 mm sphere on every naive goal's body, 8 mm behind its tip along the body
    nodes = fk.to_anatomy(fk.evaluate(naive.q)[2])
    spheres = []
    for n in nodes:
        s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(n, axis=0), axis=1))])
        spheres.append((n[int(np.searchsorted(s, s[-1] - 8e-3))], 1.2e-3))
    return model, fk, space, naive, spheres


def _oracle_slack(fk, q, spheres):
    """Exact body clearance (m) to the spheres and the box of configurations (k, 5)."""
    nodes = fk.to_anatomy(fk.evaluate(q)[2])
    d = np.minimum(nodes - LO, HI - nodes).min(-1)
    for c, r in spheres:
        d = np.minimum(d, np.linalg.norm(nodes - c, axis=-1) - r)
    return (d - fk.radius[None, :]).min(axis=1)


def test_goals_thread_between_obstacles_where_every_naive_goal_collides(scene):
    model, fk, space, naive, spheres = scene
    env = _env(model, fk, space, spheres)
    assert np.all(_oracle_slack(fk, naive.q, spheres) < 0)     # the naive goals collide
    goals = compute_goals(env, TARGET, GOAL_TOL)
    assert len(goals.q), goals.reason
    assert goals.candidates > len(naive.q)                      # it had to search
    tip = fk.to_anatomy(fk.evaluate(goals.q)[0])
    assert np.all(np.linalg.norm(tip - TARGET, axis=1) <= GOAL_TOL)
    assert np.all(env.checker.valid(goals.q))
    assert np.all(_oracle_slack(fk, goals.q, spheres) >= DEFAULT_INFLATE - GRID_ERR)
    # and bent: the inner robot carries tension (a straight robot cannot reach the target)
    assert np.all(np.abs(goals.q[:, 3]) > 0.1)


def test_blocked_target_reports_the_candidates_and_each_kind_of_failure(scene):
    model, fk, space, _, _ = scene
    # a sphere around the target itself: every goal's tip is inside it
    env = _env(model, fk, space, [(TARGET, 2e-3)])
    goals = compute_goals(env, TARGET, GOAL_TOL)
    assert not len(goals.q)
    assert goals.reason.startswith("blocked:"), goals.reason
    assert "inside critical 'sphere0'" in goals.reason, goals.reason
    m = re.search(r"(\d+) goal candidates tried", goals.reason)
    assert m and int(m.group(1)) >= 16, goals.reason          # the sweep ran
    m = re.search(r"(\d+) collide at the tip \(best slack (-?[\d.]+) mm at \[(.*?)\] mm\)",
                  goals.reason)
    assert m and int(m.group(1)) >= 1, goals.reason
    # the best tip slack is the oracle's: the tip sits inside the 2 mm sphere at best by
    # the sphere's radius less the body radius
    assert float(m.group(2)) * 1e-3 == pytest.approx(-2e-3 - fk.radius[-1], abs=0.1e-3)
    at = np.array([float(x) for x in m.group(3).split(",")]) * 1e-3      # where: the tip
    assert np.linalg.norm(at - TARGET) <= GOAL_TOL + 0.05e-3


def test_body_part_of_a_collision(scene):
    model, fk, space, naive, spheres = scene
    env = _env(model, fk, space, spheres)
    slack, parts = body_part_slack(env.checker, naive.q)
    assert np.all(slack < 0) and set(parts) <= {"outer", "inner", "tip"}
    assert np.allclose(slack, env.checker.evaluate(naive.q)[0])

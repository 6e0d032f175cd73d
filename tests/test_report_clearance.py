"""Reported clearances are exact mesh distances or flagged bounds (issue 14).

* a structure planted 8 mm from a body (beyond the grids' 5 mm band, where a grid value
  saturates) is reported at 8 mm, checked against a brute-force point-triangle oracle;
* a plan's every reported clearance (summary JSON, CLI text) equals the oracle's exact mesh
  distance at the reported point, and no body point is closer (fast case: one phantom and
  target; ``-m slow``: every shipped phantom and reachable target).
"""

from __future__ import annotations

import io
import re

import numpy as np
import pytest
from anatomy_fixtures import box_mesh, write_scene
from oracles import point_mesh_distance
from tolerances_anatomy import EXACT_DISTANCE, REPORTED_CLEARANCE

from tacter_ctrl.anatomy import ClearanceField, load_scenario
from tacter_ctrl.anatomy.clearance import free_space_approach, structure_approaches
from tacter_ctrl.anatomy.io_mesh import write_mesh

R_BODY = 1.5e-3


def _planted(tmp_path, cache):
    folder = tmp_path / "planted"
    folder.mkdir()
    extra = []
    # 'far' face at x = 19.5 mm: 9.5 mm from the body axis (x = 10, z = 20): gap 8 mm;
    # 'near' face at x = 6.5 mm: gap 2 mm (inside the band)
    for name, lo, hi in (("far", (19.5, -40, 15), (25, -20, 25)),
                         ("near", (2, -30, 18), (6.5, -10, 22))):
        v, f = box_mesh(lo, hi)
        write_mesh(folder / f"{name}.stl", v, f)
        extra.append({"name": name, "role": "critical", "mesh": f"{name}.stl"})
    path = write_scene(folder, cavity=((0, -50, 10), (20, 0, 30)), sphere=((3, -47, 12), 1),
                       targets=[{"name": "goal", "point_mm": [10, -40, 20]}],
                       extra_structures=extra)
    sc = load_scenario(path)
    field = ClearanceField.build(sc, spacing=0.5e-3, cache=cache)
    y = np.arange(-5.5, -45.0, -0.5) * 1e-3
    pts = np.stack([np.full_like(y, 10e-3), y, np.full_like(y, 20e-3)], axis=1)
    return sc, field, pts


def test_planted_structure_8mm_from_the_path_is_reported_exactly(tmp_path, sdf_cache):
    sc, field, pts = _planted(tmp_path, sdf_cache)
    r = np.full(len(pts), R_BODY)
    grid = {s.name: field.distance(s.name, pts) for s in sc.structures}
    # the grid alone saturates at the band: it cannot say 8 mm
    assert (grid["far"] - r).min() <= field.band - R_BODY + 1e-9 < 8e-3 - 1e-3
    app = structure_approaches(field, pts, r, grid)
    far, near = app["far"], app["near"]
    assert not far.lower_bound and not near.lower_bound
    assert abs(far.gap - 8e-3) <= REPORTED_CLEARANCE
    assert abs(near.gap - 2e-3) <= REPORTED_CLEARANCE
    assert -40e-3 <= far.body_point[1] <= -20e-3 and abs(far.surface_point[0] - 19.5e-3) < 1e-9
    for name, a in app.items():  # the minimum over every point, by brute force
        s = sc.structure(name)
        oracle = point_mesh_distance(pts, s.vertices, s.faces) - r
        assert abs(a.gap - oracle.min()) <= EXACT_DISTANCE, name
        assert abs(oracle[a.index] - a.gap) <= EXACT_DISTANCE
    # without grids at all (every value a lower bound) the answer is the same
    app2 = structure_approaches(field, pts, r)
    assert abs(app2["far"].gap - far.gap) <= EXACT_DISTANCE
    # free space: the cavity's inside distance saturates at the band everywhere (>= 5.5 mm)
    fs = free_space_approach(field, pts, r, grid)
    cav = sc.structure("cavity")
    inside = point_mesh_distance(pts, cav.vertices, cav.faces) - r
    assert abs(fs.gap - inside.min()) <= EXACT_DISTANCE and abs(fs.gap - 4.0e-3) < 1e-9


# --------------------------------------------------------------- plans on shipped phantoms
def _all_body_points(problem, result):
    from planners.postprocess import body_points

    Q = np.asarray(result.plan.trajectory.q)
    _, _, nodes_b = problem.fk.evaluate(Q)
    return body_points(problem, Q, problem.fk.to_anatomy(nodes_b))


def _check_plan(problem, result):
    """Every reported clearance against the brute-force exact distance."""
    from planners.pipeline import summary
    from tacter_ctrl.cli.cmd_plan import print_summary

    assert result.success, result.reason
    P, R, owner, _ = _all_body_points(problem, result)
    s = summary(result)
    sc = problem.scenario
    k = int(owner.max()) + 1
    every = np.isin(owner, np.arange(0, k, 10))
    for name, c in s["clearance"]["structures"].items():
        st = sc.structure(name)
        rep = c["clearance_mm"] * 1e-3
        # exact at the reported point (its radius: the body's there; where two tubes' nodes
        # coincide, at the outer tip, the larger radius)
        bp = np.asarray(c["body_point_mm"]) * 1e-3
        dist = np.linalg.norm(P - bp, axis=1)
        r_at = float(R[dist <= dist.min() + 2e-6].max())
        at = point_mesh_distance(bp[None], st.vertices, st.faces)[0] - r_at
        if c["clearance_lower_bound"]:
            assert rep <= at + REPORTED_CLEARANCE, name
        else:
            assert abs(rep - at) <= REPORTED_CLEARANCE, (name, rep, at)
        # no body point closer: every 10th sample and the reported one's neighbours, pruned
        # by the bounding box (a mesh is never nearer than its box)
        sel = every | (np.abs(owner - c["sample"]) <= 2)
        lo, hi = st.bounds
        box = np.linalg.norm(P - np.clip(P, lo, hi), axis=1) - R
        sel &= box <= rep + REPORTED_CLEARANCE
        if sel.any():
            d = point_mesh_distance(P[sel], st.vertices, st.faces) - R[sel]
            assert d.min() >= rep - REPORTED_CLEARANCE, (name, d.min(), rep)
    # the role minima are the structure minima; the text prints the same numbers
    crit = [c for c in s["clearance"]["structures"].values() if c["role"] == "critical"]
    assert abs(min(c["clearance_mm"] for c in crit) - s["min_clearance_mm"]["critical"]) < 1e-9
    buf = io.StringIO()
    print_summary(result, buf)
    text = buf.getvalue()
    for c in crit:
        m = re.search(rf"{c['structure']} (> )?([0-9.]+) mm at (on the shaft, )?s = ", text)
        assert m and abs(float(m.group(2)) - c["clearance_mm"]) < 1e-3, c["structure"]
        assert bool(m.group(1)) == c["clearance_lower_bound"]
    return s


def _problem(scn, target):
    from test_plan_planning import problem  # shares that module's problems (built once)

    return problem(scn, target)


def test_reported_plan_clearances_are_exact_fast_case():
    from planners.pipeline import plan

    pb = _problem("typical", "sellar_face")
    _check_plan(pb, plan(pb, seed=1))


@pytest.mark.slow
@pytest.mark.parametrize("scn", ["typical", "narrow", "deviated"])
@pytest.mark.parametrize("target", ["sphenoid_ostium", "sphenoid_sinus_center", "sellar_face"])
def test_reported_plan_clearances_are_exact_every_phantom(scn, target):
    from planners.pipeline import plan

    pb = _problem(scn, target)
    _check_plan(pb, plan(pb, seed=1))

"""Shipped phantoms: closed meshes, literature distances, plannable corridor, determinism."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from anatomy_fixtures import SHIPPED

from tacter_ctrl.anatomy import load_scenario, shipped_scenario
from tacter_ctrl.anatomy.clearance import INNER_RADIUS, OUTER_RADIUS, SHAFT_RADIUS
from tacter_ctrl.anatomy.phantom import REACH_BEYOND_BASE_MM, write_phantom

# Cited ranges (scenarios/README.md), mm / degrees.
COLUMELLA_TO_FACE = (65.0, 74.0)       # 69.7 +- 4.3 (MRI); issue: about 65-70
COLUMELLA_TO_SELLAR_FLOOR = (81.5, 91.0)  # 86.3 +- 4.6 (MRI)
INTERCAROTID = (14.0, 18.0)            # mean 16.2 (CT); ICA medial walls 7.4-9.0 from midline
OSTIUM_WIDTH = (2.0, 4.5)              # 3.1 mm mean, 1-6 mm range (CT)
OSTIUM_FROM_MIDLINE = (3.0, 7.0)       # medial margin 3.2 mm from midline + half width
TRAJECTORY_ANGLE = (25.0, 30.0)        # issue / 29.5 +- 3.3 deg (MRI, sellar floor)
SINUS_SIZE = (18.0, 24.0)              # about 20 x 22 x 22 mm


@pytest.fixture(scope="module", params=SHIPPED)
def scenario(request):
    return load_scenario(shipped_scenario(request.param))


def test_every_structure_watertight(scenario):
    for s in scenario.structures:
        assert s.mesh.is_watertight, s.name
        assert s.mesh.volume > 0, s.name


def test_key_distances_within_cited_ranges(scenario):
    col = scenario.landmarks["columella"]
    ostium = scenario.structure("sphenoid_ostium").mesh
    oc = ostium.bounds.mean(0)
    d_face = np.linalg.norm(oc - col) * 1e3
    assert COLUMELLA_TO_FACE[0] <= d_face <= COLUMELLA_TO_FACE[1]
    # the ostium sits in the sphenoid face: the anterior wall of the sinus is 1.5 mm behind
    sinus = scenario.structure("sphenoid_sinus").mesh
    assert 0 < (oc[1] - sinus.bounds[1, 1]) * 1e3 <= 3.0
    angle = np.degrees(np.arcsin((oc[2] - col[2]) / np.linalg.norm(oc - col)))
    assert TRAJECTORY_ANGLE[0] <= angle <= TRAJECTORY_ANGLE[1]
    width = (ostium.bounds[1, 0] - ostium.bounds[0, 0]) * 1e3
    assert OSTIUM_WIDTH[0] <= width <= OSTIUM_WIDTH[1]
    assert OSTIUM_FROM_MIDLINE[0] <= abs(oc[0]) * 1e3 <= OSTIUM_FROM_MIDLINE[1]
    # sellar floor: lowest point of the pituitary
    pit = scenario.structure("pituitary").mesh
    low = pit.vertices[np.argmin(pit.vertices[:, 2])]
    d_sella = np.linalg.norm(low - col) * 1e3
    assert COLUMELLA_TO_SELLAR_FLOOR[0] <= d_sella <= COLUMELLA_TO_SELLAR_FLOOR[1]
    # minimum intercarotid distance, surface to surface
    left, right = scenario.structure("carotid_left").mesh, scenario.structure("carotid_right").mesh
    _, dist, _ = right.nearest.on_surface(left.sample(4000, seed=0))
    icd = dist.min() * 1e3
    assert INTERCAROTID[0] <= icd <= INTERCAROTID[1]
    ext = (sinus.bounds[1] - sinus.bounds[0]) * 1e3
    assert np.all((ext >= SINUS_SIZE[0]) & (ext <= SINUS_SIZE[1]))


def test_required_targets_and_documented_unreachable(scenario):
    names = {t.name for t in scenario.targets}
    assert {"sphenoid_ostium", "sphenoid_sinus_center", "sellar_face"} <= names
    bad = [t for t in scenario.targets if not t.reachable]
    assert len(bad) == 1 and bad[0].reason
    reach = scenario.entry.insertion_range[1] + REACH_BEYOND_BASE_MM * 1e-3
    assert np.linalg.norm(bad[0].point - scenario.entry.point) > reach


@pytest.mark.parametrize("name", SHIPPED)
def test_straight_corridor_clears_every_margin(shipped_fields, name):
    """Shaft + outer robot straight along the entry axis up to the ostium: all slacks >= 0."""
    field = shipped_fields[name]
    sc = field.scenario
    e = sc.entry
    ost = sc.target("sphenoid_ostium").point
    reach_ost = float(np.dot(ost - e.point, e.direction))
    s = np.linspace(-25e-3, reach_ost + 4e-3, 600)
    pts = e.point + s[:, None] * e.direction
    radii = np.where(s < 0, SHAFT_RADIUS, OUTER_RADIUS)
    bc = field.body_clearance(pts, radii)
    for role in ("free_space", "wall", "critical"):
        assert bc[role].slack >= 0.0, (name, role, bc[role])
    # the corridor is tight but passable in the narrow scenario (< 0.6 mm of wall slack)
    if name == "narrow":
        assert bc["wall"].slack < 0.6e-3


@pytest.mark.parametrize("name", SHIPPED)
def test_ostium_opens_into_sinus_and_targets_are_free(shipped_fields, name):
    field = shipped_fields[name]
    sc = field.scenario
    a = sc.target("sphenoid_ostium").point
    b = sc.target("sphenoid_sinus_center").point
    # through the opening along the approach, then to the sinus centre (a bent inner robot)
    m = a + 6e-3 * sc.entry.direction
    u = np.linspace(0, 1, 100)[:, None]
    pts = np.vstack([a + u * (m - a), m + u * (b - m)])
    pc = field.point_clearance(pts, INNER_RADIUS)
    assert np.all(pc["free_space"].slack >= 0), name
    for t in sc.targets:
        d, _ = field.role_distance("free_space", t.point[None])
        assert (d[0] > 0) == t.reachable, t.name


def test_generator_is_deterministic_and_seeded(tmp_path):
    def digest(folder):
        h = hashlib.sha256()
        for f in sorted(folder.iterdir()):
            h.update(f.name.encode() + f.read_bytes())
        return h.hexdigest()

    a = write_phantom(tmp_path / "a", "typical", seed=0).parent
    b = write_phantom(tmp_path / "b", "typical", seed=0).parent
    c = write_phantom(tmp_path / "c", "typical", seed=5).parent
    assert digest(a) != digest(c)
    for f in a.iterdir():
        if f.suffix == ".ply":
            assert f.read_bytes() == (b / f.name).read_bytes()
    shipped = shipped_scenario("typical").parent
    for f in a.iterdir():
        if f.suffix == ".ply":
            assert f.read_bytes() == (shipped / f.name).read_bytes(), "regenerate shipped files"
    load_scenario(c / "scenario.yaml")


def test_shipped_files_are_small():
    for name in SHIPPED:
        folder = shipped_scenario(name).parent
        assert sum(f.stat().st_size for f in folder.iterdir()) < 400_000

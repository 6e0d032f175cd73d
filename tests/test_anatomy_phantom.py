"""Shipped phantoms: closed meshes, literature distances, plannable corridor, determinism."""

from __future__ import annotations

import hashlib
import math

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


# ----------------------------------------------------------- detailed and cohort phantoms
def _exact_slack(scenario, pts, radii):
    """Per-role minimum margin slack and its structure from exact mesh distances (libigl,
    pseudonormal sign on these closed meshes; no grids), m."""
    from tacter_ctrl.anatomy.sdf import exact_signed_distance

    out = {}
    for role in ("free_space", "wall", "critical"):
        structs = scenario.with_role(role)
        ds = np.array([exact_signed_distance(s.vertices, s.faces, pts, watertight=True)
                       * (-1 if s.positive_inside else 1) - s.margin - radii for s in structs])
        pick = np.argmax(ds, 0) if role == "free_space" else np.argmin(ds, 0)
        d = ds[pick, np.arange(len(pts))]
        i = int(np.argmin(d))
        out[role] = (float(d[i]), structs[pick[i]].name)
    return out


def _axis_to_face(sc):
    e = sc.entry
    face = sc.landmarks["ostium_center"]
    reach = float(np.dot(face - e.point, e.direction)) - 3.5e-3  # stop in front of the face
    s = np.linspace(-25e-3, reach, 400)
    return e.point + s[:, None] * e.direction, np.where(s < 0, SHAFT_RADIUS, OUTER_RADIUS)


def test_detailed_phantom_anatomy(tmp_path):
    """Scrolls keep the corridor width, the septum splits into cartilage and bone, the face
    is bone pierced only by the natural ostium, and the corridor still admits the robot."""
    from tacter_ctrl.anatomy.phantom import detailed_params

    prm = detailed_params("typical")
    sc = load_scenario(write_phantom(tmp_path, params=prm))
    names = {s.name for s in sc.structures}
    assert {"septal_cartilage", "bony_septum", "sphenoid_face", "ethmoid_bulla",
            "ethmoid_cell_1"} <= names and "sphenoidotomy" not in names and "septum" not in names
    for s in sc.structures:
        assert s.mesh.is_watertight and s.mesh.volume > 0, s.name
    mt = sc.structure("middle_turbinate").mesh
    medial = mt.vertices[:, 0].min() * 1e3
    assert medial == pytest.approx(prm.septum_half_thickness + prm.corridor_gap, abs=0.05)
    # a scroll, not a solid: much less volume than the ellipsoid of the same extents
    ext = (mt.bounds[1] - mt.bounds[0]) * 1e3
    assert mt.volume * 1e9 < 0.5 * math.pi / 6 * np.prod(ext)
    cart, bone = sc.structure("septal_cartilage").mesh, sc.structure("bony_septum").mesh
    assert cart.bounds[0, 1] < bone.bounds[1, 1]  # they overlap: no gap in the septum
    assert (cart.bounds[1, 1] - cart.bounds[0, 1]) * 1e3 == pytest.approx(
        prm.cartilage_length + 0.5)
    face = sc.structure("sphenoid_face").mesh
    plate = np.prod((face.bounds[1] - face.bounds[0]) * 1e3)
    hole = math.pi * (prm.ostium_width / 2) ** 2 * prm.face_thickness
    assert face.volume * 1e9 == pytest.approx(plate - hole, rel=2e-2)  # 24-gon hole
    slack = _exact_slack(sc, *_axis_to_face(sc))
    assert min(v for v, _ in slack.values()) >= 0.0, slack


def test_cohort_of_twenty_samples_the_literature(tmp_path):
    """20 cohort phantoms: every sampled dimension inside its truncation bounds, sample means
    within 3 standard errors of the cited means, the same person closed and opened, and every
    corridor admits the straight robot up to the face."""
    from tacter_ctrl.anatomy.phantom import (
        COHORT_DISTRIBUTIONS,
        STANDARD_SPHENOIDOTOMY_MM,
        build_phantom,
        cohort_params,
    )

    n = 20
    prms = [cohort_params(i, seed=0) for i in range(n)]
    assert prms[3] == cohort_params(3, seed=0)  # deterministic
    assert prms[3] != cohort_params(3, seed=1)
    values = {"ostium_distance": [p.ostium_distance for p in prms],
              "ostium_angle_deg": [p.ostium_angle_deg for p in prms],
              "intercarotid": [p.intercarotid for p in prms],
              "ostium_width": [p.ostium_width for p in prms]}
    for k, v in values.items():
        mean, sd, lo, hi = COHORT_DISTRIBUTIONS[k]
        assert lo <= min(v) and max(v) <= hi, k
        assert abs(np.mean(v) - mean) <= 3 * sd / math.sqrt(n), (k, np.mean(v))
    assert len({round(p.corridor_gap, 3) for p in prms}) == n  # they differ
    opened = cohort_params(5, seed=0, sphenoidotomy_mm=STANDARD_SPHENOIDOTOMY_MM)
    a, b = build_phantom(prms[5], 5), build_phantom(opened, 5)
    for (na, _, ma, _), (nb, _, mb, _) in zip(a.structures, b.structures, strict=True):
        assert na == nb and np.array_equal(ma.vertices, mb.vertices)
    for i in (0, 13):  # a straight and a deviated septum (all 20: the cohort study)
        sc = load_scenario(write_phantom(tmp_path, params=prms[i], seed=i))
        col = sc.landmarks["columella"]
        d_face = np.linalg.norm(sc.landmarks["ostium_center"] - col) * 1e3
        assert d_face == pytest.approx(prms[i].ostium_distance, abs=0.01)
        slack = _exact_slack(sc, *_axis_to_face(sc))
        assert min(v for v, _ in slack.values()) >= 0.0, (i, slack)

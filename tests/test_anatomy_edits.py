"""Virtual surgery (scenario edits): CSG volumes against closed forms, refusals, sealed targets,
the opening search (bisection over the standard ladder against a linear scan and a continuous
bisection of the same predicate).

Default run: a synthetic scene (cavity | 1.5 mm plate | sinus) on 0.5 mm grids. Slow tier: the
detailed phantom with its closed sphenoid face, planned (the issue's acceptance case).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from anatomy_fixtures import box_mesh, sphere_mesh
from tolerances_anatomy import CSG_VOLUME_REL, OPENING_SEARCH_MM, SEAL_LATTICE_MM

from tacter_ctrl.anatomy import ScenarioError, load_scenario
from tacter_ctrl.anatomy.edits import apply_edits, parse_edits, sealing
from tacter_ctrl.anatomy.io_mesh import write_mesh

PLATE = ((-15.0, -31.5, -15.0), (15.0, -30.0, 15.0))   # mm: the closed face, 1.5 mm thick
SECTIONS = 48                                           # cylinder facets of an opening


def _scene(folder: Path, edits=None, critical=None) -> Path:
    """Cavity (free, y -32..10) | plate (wall, y -31.5..-30) | sinus (free, y -50..-29.5)."""
    folder.mkdir(parents=True, exist_ok=True)
    parts = {"cavity": (box_mesh((-8, -32, -8), (8, 10, 8)), "free_space"),
             "sinus": (box_mesh((-10, -50, -10), (10, -29.5, 10)), "free_space"),
             "plate": (box_mesh(*PLATE), "wall")}
    if critical is not None:
        parts["artery"] = (sphere_mesh(*critical), "critical")
    structures = []
    for name, ((v, f), role) in parts.items():
        write_mesh(folder / f"{name}.stl", v, f)
        structures.append({"name": name, "role": role, "mesh": f"{name}.stl"})
    doc = {"name": "plate_scene", "units": "mm", "structures": structures,
           "entry": {"point_mm": [0, 5, 0], "direction": [0, -1, 0],
                     "roll_reference": [1, 0, 0], "insertion_mm": [0, 20]},
           "targets": [{"name": "sinus", "point_mm": [0, -40, 0]}]}
    if edits is not None:
        doc["edits"] = edits
    path = folder / "scenario.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _opening(dia: float, **kw) -> dict:
    return {"type": "sphenoidotomy", "center_mm": [0.0, -30.0, 0.0], "diameter_mm": dia, **kw}


def _polygon_area(r: float, n: int = SECTIONS) -> float:
    return 0.5 * n * r * r * math.sin(2 * math.pi / n)


def test_sphenoidotomy_cuts_a_disc_of_the_declared_size(tmp_path):
    closed = load_scenario(_scene(tmp_path / "a"))
    opened = load_scenario(_scene(tmp_path / "b", [_opening(10.0)]))
    a, b = closed.structure("plate").mesh, opened.structure("plate").mesh
    assert b.is_watertight
    removed = (a.volume - b.volume) * 1e9  # mm^3
    expected = _polygon_area(5.0) * 1.5    # a 48-gon prism through the 1.5 mm plate
    assert removed == pytest.approx(expected, rel=CSG_VOLUME_REL)
    (ap,) = opened.edits
    assert ap.cut == ("plate",) and ap.added == "sphenoidotomy_0"
    assert ap.removed_volume * 1e9 == pytest.approx(expected, rel=CSG_VOLUME_REL)
    # the axis comes from the face (its normal), not from the entry or a default
    assert abs(abs(ap.normal[1]) - 1.0) < 1e-9
    # inside the disc is open, just outside its rim is still bone
    from tacter_ctrl.anatomy.sdf import inside_mesh

    pts = np.array([[0, -30.75, 0], [4.5, -30.75, 0], [5.5, -30.75, 0]]) * 1e-3
    s = opened.structure("plate")
    assert inside_mesh(s.vertices, s.faces, pts).tolist() == [False, False, True]
    assert any(x.name == "sphenoidotomy_0" and x.role == "free_space"
               for x in opened.structures)


def test_septectomy_and_resection_remove_box_volumes(tmp_path):
    box = {"min_mm": [-20, -31, -3], "max_mm": [0, -25, 3]}
    sc = load_scenario(_scene(tmp_path, [{"type": "posterior_septectomy", **box},
                                         {"type": "resection", "structure": "plate",
                                          "min_mm": [10, -40, -20], "max_mm": [20, -20, 20]}]))
    sept, res = sc.edits
    # plate (x -15..15, y -31.5..-30) intersect box (x -20..0, y -31..-25, z -3..3)
    assert sept.removed_volume * 1e9 == pytest.approx(15 * 1.0 * 6, rel=CSG_VOLUME_REL)
    assert sept.added == "posterior_septectomy_0"
    assert res.removed_volume * 1e9 == pytest.approx(5 * 1.5 * 30, rel=CSG_VOLUME_REL)
    assert res.added is None
    assert sc.structure("plate").mesh.is_watertight


def test_lateralization_moves_the_wall_exactly(tmp_path):
    before = load_scenario(_scene(tmp_path / "a")).structure("plate")
    sc = load_scenario(_scene(tmp_path / "b", [{"type": "lateralization", "structure": "plate",
                                                "displacement_mm": [2.5, 0, -1]}]))
    after = sc.structure("plate")
    np.testing.assert_allclose(after.vertices - before.vertices, [[2.5e-3, 0, -1e-3]] *
                               len(before.vertices), atol=1e-15)
    assert after.content_hash != before.content_hash
    assert "lateralization of plate" in sc.edits[0].label


@pytest.mark.parametrize("edit, key, words", [
    ({"type": "drill"}, "edits[0].type", "unknown edit"),
    ({"type": "sphenoidotomy", "center_mm": [0, 0, 0]}, "edits[0].diameter_mm", "missing"),
    (_opening(60.0), "edits[0].diameter_mm", "wider than a sphenoid sinus"),
    (_opening(10.0, normal=[0, 0, 0]), "edits[0].normal", "zero"),
    ({"type": "resection", "min_mm": [0, 0, 0], "max_mm": [1, -1, 1]}, "edits[0].max_mm",
     "exceed"),
    ({"type": "lateralization", "structure": "nope", "displacement_mm": [1, 0, 0]},
     "edits[0].structure", "no structure 'nope'"),
    ({"type": "lateralization", "structure": "plate", "displacement_mm": [30, 0, 0]},
     "edits[0].displacement_mm", "20 mm"),
])
def test_bad_edits_name_the_key(tmp_path, edit, key, words):
    with pytest.raises(ScenarioError) as exc:
        load_scenario(_scene(tmp_path, [edit]))
    assert key in str(exc.value) and words in str(exc.value)


def test_critical_structures_are_never_cut_or_pushed(tmp_path):
    with pytest.raises(ScenarioError, match="critical structure 'artery'"):
        load_scenario(_scene(tmp_path / "a", [_opening(12.0)], critical=((3, -30.5, 0), 2)))
    sc = load_scenario(_scene(tmp_path / "b", critical=((3, -45, 0), 2)))
    with pytest.raises(ScenarioError, match="only walls"):
        apply_edits(sc.structures, parse_edits([{"type": "lateralization", "structure":
                                                 "artery", "displacement_mm": [1, 0, 0]}],
                                               "<t>"), "<t>")


@pytest.fixture(scope="module")
def plate_fields(tmp_path_factory, sdf_cache):
    """ClearanceFields (0.5 mm grids) of the plate scene closed and with 2 and 10 mm
    openings."""
    from tacter_ctrl.anatomy import ClearanceField

    root = tmp_path_factory.mktemp("plate")
    out = {}
    for dia in (None, 2.0, 10.0):
        edits = None if dia is None else [_opening(dia)]
        sc = load_scenario(_scene(root / str(dia), edits))
        out[dia] = ClearanceField.build(sc, spacing=0.5e-3)
    return out


def test_sealed_target_names_the_closed_wall(plate_fields):
    r = 1.61e-3  # inner robot 1.51 mm + the planner's 0.1 mm
    target = np.array([0, -40e-3, 0])
    closed = sealing(plate_fields[None], target, r)
    assert not closed.connected and closed.walls == ("plate",)
    assert "closed wall 'plate'" in closed.reason and "sphenoidotomy" in closed.reason
    # the body with its 0.5 mm wall margin needs 2 * 2.11 mm; openings more than two lattice
    # steps narrower or wider are called sealed and open
    need = 2 * (r * 1e3 + 0.5)
    assert 2.0 < need - 2 * SEAL_LATTICE_MM and 10.0 > need + 2 * SEAL_LATTICE_MM
    assert not sealing(plate_fields[2.0], target, r).connected
    assert sealing(plate_fields[10.0], target, r).connected


def test_opening_search_finds_the_smallest_ladder_step(tmp_path):
    """suggest_opening's ladder bisection against a linear scan of the ladder and a
    continuous bisection of the same monotone predicate (a body of radius r plus the wall
    margin passes a disc of diameter D when D >= 2 (r + m))."""
    from planners.surgery import STANDARD_OPENINGS_MM, suggest_opening

    need = 2 * (1.61 + 0.5)  # mm

    def passes(path: Path):
        doc = yaml.safe_load(Path(path).read_text())
        dia = max([e["diameter_mm"] for e in doc.get("edits") or []], default=0.0)
        return dia >= need, f"diameter {dia}"

    sug = suggest_opening(_scene(tmp_path, [_opening(6.0)]), "sinus", reachable=passes)
    linear = min(d for d in STANDARD_OPENINGS_MM if d >= need)
    lo, hi = 0.0, STANDARD_OPENINGS_MM[-1]
    while hi - lo > 0.01:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if mid >= need else (mid, hi)
    assert sug.diameter_mm == linear
    assert 0.0 <= sug.diameter_mm - hi <= OPENING_SEARCH_MM
    assert len(sug.trials) <= math.ceil(math.log2(len(STANDARD_OPENINGS_MM))) + 1
    assert "5 mm sphenoidotomy" in sug.message and "(4 mm fails)" in sug.message
    # the copy it points at declares the opening it suggests, at the declared centre
    doc = yaml.safe_load(Path(sug.scenario).read_text())
    assert doc["edits"][-1]["diameter_mm"] == sug.diameter_mm
    assert doc["edits"][-1]["center_mm"] == [0.0, -30.0, 0.0]



# ------------------------------------------------------------------ slow: planned phantom
@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_closed_face_acceptance(tmp_path, sdf_cache):
    """Issue 18's acceptance: a generated phantom with a closed sphenoid face. The sinus target
    fails naming the closed face; with a declared 12 mm sphenoidotomy it plans;
    ``suggest_opening`` answers within 1 mm of the smallest opening that plans, found here by
    an independent continuous bisection (plans at any diameter, not the ladder's)."""
    from planners.pipeline import plan
    from planners.problem import build_problem
    from planners.surgery import opening_site, scenario_with_edits, suggest_opening
    from tacter_ctrl.anatomy.phantom import detailed_params, write_phantom

    closed = write_phantom(tmp_path, params=detailed_params("typical"))
    opened = write_phantom(tmp_path, params=detailed_params("typical", sphenoidotomy_mm=12.0))
    target = "sphenoid_sinus_center"

    def plans(path) -> tuple[bool, str]:
        r = plan(build_problem(path, target), time_limit=5.0)
        return r.success, r.reason

    ok, why = plans(closed)
    assert not ok and "closed wall 'sphenoid_face'" in why, why
    ok, why = plans(opened)
    assert ok, why
    sug = suggest_opening(closed, target)
    assert sug.diameter_mm is not None and sug.diameter_mm <= 12.0, sug.message
    sc = load_scenario(closed)
    center, _ = opening_site(sc, sc.target(target).point, "sphenoid_face")
    site = [round(float(x) * 1e3, 4) for x in center]
    assert site == sug.center_mm or np.allclose(site, sug.center_mm, atol=1e-3)

    def works(dia: float) -> bool:
        copy = scenario_with_edits(closed, [{"type": "sphenoidotomy", "center_mm": site,
                                             "diameter_mm": dia}])
        return plans(copy)[0]

    lo, hi = 4.0, 20.0
    assert works(hi)
    while hi - lo > 0.5:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if works(mid) else (mid, hi)
    assert hi - OPENING_SEARCH_MM - 0.5 <= sug.diameter_mm <= hi + OPENING_SEARCH_MM, \
        (sug.diameter_mm, lo, hi, [t.__dict__ for t in sug.trials])


def test_slices_show_bone_edits_and_projected_targets(tmp_path):
    """A coronal slice through the opened plate: bone outside the airway, the wall around the
    disc and not inside it, the edit outlined, the target labelled with its distance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tacter_ctrl.anatomy.palette import BONE, EDIT, hex_rgb, role_rgb
    from tacter_ctrl.anatomy.views import draw_slice, draw_targets, slice_positions

    sc = load_scenario(_scene(tmp_path, [_opening(10.0)]))
    fig, ax = plt.subplots()
    y = -30.6e-3  # in the plate
    i, j = draw_slice(ax, sc, 1, y, lo=np.array([-20e-3, -20e-3]),
                      hi=np.array([20e-3, 20e-3]), pixel=0.5e-3, bone=True)
    draw_targets(ax, sc, 1, y, i, j)
    img = ax.images[0].get_array()[..., :3]
    px = {name: img[int(round((z + 20) / 0.5)), int(round((x + 20) / 0.5))]
          for name, (x, z) in {"disc": (0, 0), "plate": (12, 0), "outside": (18, 18)}.items()}
    wall = np.array(role_rgb("wall"))
    assert np.abs(px["plate"] - (0.05 * np.array(hex_rgb(BONE)) / 255 + 0.95 * wall)).max() < 0.02
    assert np.abs(px["outside"] - np.array(hex_rgb(BONE)) / 255).max() < 1e-6  # no lumen
    assert np.abs(px["disc"] - wall).max() > 0.2  # opened: air, not bone
    labels = [h.get_label() for h in ax._tacter_role_handles]
    assert "virtual surgery (edits)" in labels and "tissue / bone (outside the airway)" in labels
    assert any(c.get_edgecolor()[0][:3] == pytest.approx(np.array(hex_rgb(EDIT)) / 255)
               for c in ax.collections if hasattr(c, "get_edgecolor") and len(c.get_edgecolor()))
    texts = [t.get_text() for t in ax.texts]
    assert "sinus (-9.4 mm y)" in texts, texts  # target at y = -40 mm, slice at -30.6
    plt.close(fig)
    pos = slice_positions(sc)
    assert [len(pos[a]) for a in range(3)] == [3, 3, 3]


def test_label_map_structures_are_edited_as_voxels():
    """A 0.5 mm voxel plate: the sphenoidotomy clears the voxels whose centres are in the
    disc (count ~ area x thickness / voxel), a push shifts the mask by whole voxels, and the
    structures stay voxel-native."""
    from tacter_ctrl.anatomy.scenario import Structure
    from tacter_ctrl.anatomy.voxel_sdf import VoxelMask

    h = 0.5e-3
    aff = np.diag([h, h, h, 1.0])
    aff[:3, 3] = [-15e-3, -32e-3, -15e-3]        # voxel (0, 0, 0) centre
    mask = np.zeros((61, 8, 61), bool)
    mask[:, 1:4, :] = True                        # y = -31.5 .. -30.5 mm: 3 voxels thick
    plate = Structure("plate", "wall", 0.5e-3, None, None, volume=VoxelMask(mask, aff))
    edits = parse_edits([_opening(10.0, normal=[0, 1, 0]),
                         {"type": "lateralization", "structure": "plate",
                          "displacement_mm": [1.2, 0, 0]}], "<t>")
    out, (cut, push) = apply_edits([plate], edits, "<t>")
    after = next(s for s in out if s.name == "plate")
    assert after.is_volume and cut.cut == ("plate",) and push.moved == "plate"
    # every voxel centre within r of the axis in the 3 layers, on this lattice (exact count)
    i, k = np.meshgrid(np.arange(61), np.arange(61), indexing="ij")
    x, z = -15 + 0.5 * i, -15 + 0.5 * k
    in_disc = (x ** 2 + z ** 2) < 5.0 ** 2 - 0.2  # 48-gon: inscribed radius 4.989 mm
    n_expected = 3 * int(in_disc.sum())
    assert abs(cut.removed_volume * 1e9 / 0.125 - n_expected) <= 3 * 8  # rim voxels
    shifted = after.volume.mask
    assert not shifted[30 + 2, 2, 30] and shifted[30 + 2 + 12, 2, 30]  # centre open, rim bone
    assert shifted[2:, :, :].sum() == shifted.sum()                     # moved +2 voxels in x
    crit = Structure("nerve", "critical", 1.5e-3, None, None, volume=VoxelMask(mask, aff))
    with pytest.raises(ScenarioError, match="critical structure 'nerve'"):
        apply_edits([plate, crit], parse_edits([_opening(10.0, normal=[0, 1, 0])], "<t>"),
                    "<t>")

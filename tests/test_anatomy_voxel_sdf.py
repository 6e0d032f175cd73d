"""Voxel-native distance fields of label maps (issue 18): closed-form oracles, the grid path
through a scenario, caching, per-structure units and registration."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from tolerances_anatomy import GRID_VS_EXACT, VOXEL_SDF_DIAGONALS, VOXEL_SIGN_DIAGONALS

from tacter_ctrl.anatomy import ClearanceField, ScenarioError, load_scenario
from tacter_ctrl.anatomy.voxel_sdf import VoxelMask, lattice_signed_distance

H = np.array([0.5e-3, 0.5e-3, 0.7e-3])       # anisotropic voxels, m
SHAPE = (72, 72, 56)
CENTRE = np.array(SHAPE) * H / 2 + np.array([0.13e-3, -0.07e-3, 0.21e-3])  # off the lattice
ROT = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))[0]


def sphere(p):
    return np.linalg.norm(p, axis=-1) - 11e-3


BOX_HALF = np.array([9e-3, 7e-3, 8e-3])
CAP_A, CAP_B, CAP_R = np.array([-8e-3, -5e-3, -6e-3]), np.array([8e-3, 6e-3, 5e-3]), 5e-3


def box(p):
    q = np.abs(p) - BOX_HALF
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)


def rotated_box(p):
    return box(p @ ROT)


def capsule(p):
    pa, ba = p - CAP_A, CAP_B - CAP_A
    t = np.clip((pa @ ba) / (ba @ ba), 0, 1)
    return np.linalg.norm(pa - t[..., None] * ba, axis=-1) - CAP_R


SHAPES = {"sphere": sphere, "box": box, "rotated_box": rotated_box, "capsule": capsule}


def _lattice_points():
    ax = [np.arange(SHAPE[a]) * H[a] for a in range(3)]
    return np.stack(np.meshgrid(*ax, indexing="ij"), -1)


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_lattice_distance_matches_closed_form(name):
    true = SHAPES[name](_lattice_points() - CENTRE)
    mask = true < 0                       # voxelised by centre sampling, as a segmentation is
    sd = lattice_signed_distance(mask, H)
    diag = float(np.linalg.norm(H))
    band = np.abs(true) < 5e-3
    err = np.abs(sd - true)[band]
    assert err.max() <= VOXEL_SDF_DIAGONALS * diag, f"{name}: {err.max() / diag:.3f} diagonals"
    sure = np.abs(true) > VOXEL_SIGN_DIAGONALS * diag
    assert np.all(np.sign(sd[sure]) == np.sign(true[sure]))
    # the transform alone (no sub-voxel step) is the baseline: on curved and oblique surfaces
    # the refinement must not be worse near the surface, where it acts (on a face along a
    # grid axis the transform's midpoint is already the best a binary mask allows)
    if name != "box":
        near = np.abs(true) < 0.7e-3
        raw = lattice_signed_distance(mask, H, refine=False)
        assert np.mean(np.abs(sd - true)[near]) <= np.mean(np.abs(raw - true)[near]) + 1e-6


def test_file_edge_is_a_boundary():
    mask = np.ones((10, 10, 10), bool)    # a structure filling the file: outside beyond it
    sd = lattice_signed_distance(mask, np.full(3, 1e-3))
    assert sd[5, 5, 5] < -4e-3 and sd[0, 5, 5] < 0 and sd[0, 5, 5] > -1e-3


def _write_nifti(folder, affine_mm, labels):
    import nibabel as nib

    nib.save(nib.Nifti1Image(labels.astype(np.int16), affine_mm), str(folder / "map.nii.gz"))


def _doc(structures, **extra):
    doc = {"name": "vox", "units": "mm", "coordinates": "RAS",
           "label_maps": {"m": {"file": "map.nii.gz"}}, "structures": structures,
           "entry": {"point_mm": [20, 12, 20], "direction": [0, 1, 0],
                     "roll_reference": [0, 0, 1]},
           "targets": [{"name": "goal", "point_mm": [20, 20, 20]}]}
    doc.update(extra)
    return doc


def _capsule_scene(tmp_path):
    """A capsule of free space (label 1) and a ball (label 2) on 0.5 x 0.5 x 0.7 mm voxels."""
    pts = _lattice_points()
    lab = np.zeros(SHAPE, np.int16)
    lab[capsule(pts - CENTRE) < 0] = 1
    ball_c = CENTRE + np.array([0, 0, 14e-3])
    lab[np.linalg.norm(pts - ball_c, axis=-1) < 3e-3] = 2
    aff = np.diag([*(H * 1e3), 1.0])
    _write_nifti(tmp_path, aff, lab)
    p = tmp_path / "scenario.yaml"
    p.write_text(yaml.safe_dump(_doc([
        {"name": "lumen", "role": "free_space", "label_map": "m", "label": 1},
        {"name": "ball", "role": "critical", "label_map": "m", "label": 2}],
        entry={"point_mm": [float(c) for c in CENTRE * 1e3], "direction": [1, 0, 0],
               "roll_reference": [0, 0, 1]},
        targets=[{"name": "goal", "point_mm": [float(c) for c in CENTRE * 1e3 + 2]}])))
    return p, ball_c


def test_label_map_scenario_field_is_voxel_native_and_cached(tmp_path):
    path, ball_c = _capsule_scene(tmp_path)
    sc = load_scenario(path)
    lumen = sc.structure("lumen")
    assert lumen.is_volume and "vertices" not in lumen.__dict__   # nothing was meshed
    cache = tmp_path / "cache"
    field = ClearanceField.build(sc, cache=cache)
    assert "vertices" not in lumen.__dict__
    assert not any(field.cache_hits.values())
    rng = np.random.default_rng(0)
    diag = float(np.linalg.norm(H))
    tol = VOXEL_SDF_DIAGONALS * diag + GRID_VS_EXACT
    p = rng.uniform(CENTRE - 14e-3, CENTRE + 14e-3, (4000, 3))
    true_lumen = -capsule(p - CENTRE)          # safe distance: positive inside the lumen
    d = field.distance("lumen", p)
    sel = np.abs(true_lumen) < 4e-3
    assert np.max(np.abs(d - true_lumen)[sel]) <= tol
    true_ball = np.linalg.norm(p - ball_c, axis=1) - 3e-3
    d = field.distance("ball", p)
    sel = np.abs(true_ball) < 4e-3
    assert np.max(np.abs(d - true_ball)[sel]) <= tol
    again = ClearanceField.build(load_scenario(path), cache=cache)
    assert all(again.cache_hits.values())
    np.testing.assert_array_equal(again.grids["lumen"].values, field.grids["lumen"].values)
    # the view surface comes on demand, and lies on the voxels' boundary
    v = lumen.vertices
    assert np.max(np.abs(capsule(v - CENTRE))) <= VOXEL_SDF_DIAGONALS * diag


def test_per_structure_units_and_registration(tmp_path):
    """One structure in metres with its own registration, one in mm: they land where the
    scenario says, without pre-transforming the files."""
    import nibabel as nib

    lab = np.zeros((40, 40, 40), np.int16)
    lab[10:30, 10:30, 10:30] = 1
    nib.save(nib.Nifti1Image(lab, np.diag([1.0, 1.0, 1.0, 1.0])), str(tmp_path / "mm.nii.gz"))
    nib.save(nib.Nifti1Image(lab, np.diag([1e-3, 1e-3, 1e-3, 1.0])), str(tmp_path / "m.nii.gz"))
    shift = [[1, 0, 0, 50], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    doc = _doc([{"name": "a", "role": "free_space", "label_map": "mm", "label": 1},
                {"name": "b", "role": "free_space", "label_map": "m", "label": 1, "units": "m",
                 "registration": {"matrix": shift}}],
               label_maps={"mm": {"file": "mm.nii.gz"}, "m": {"file": "m.nii.gz"}})
    p = tmp_path / "scenario.yaml"
    p.write_text(yaml.safe_dump(doc))
    sc = load_scenario(p)
    np.testing.assert_allclose(sc.structure("a").bounds * 1e3, [[9.5] * 3, [29.5] * 3])
    np.testing.assert_allclose(sc.structure("b").bounds * 1e3,
                               [[59.5, 9.5, 9.5], [79.5, 29.5, 29.5]], atol=1e-9)
    doc["structures"][1]["units"] = "furlong"
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(ScenarioError, match=r"structures\[1\]\.units"):
        load_scenario(p)
    doc["structures"][1]["units"] = "m"
    doc["structures"][1]["registration"] = {"matrix": [[2, 0, 0, 0], [0, 1, 0, 0],
                                                       [0, 0, 1, 0], [0, 0, 0, 1]]}
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(ScenarioError, match=r"structures\[1\]\.registration\.matrix.*rotation"):
        load_scenario(p)


def test_label_map_wall_needs_no_watertight_surface(tmp_path):
    """A wall cut by the file's edge (open as a mesh) is a solid: the voxels say inside."""
    lab = np.zeros((40, 40, 40), np.int16)
    lab[:, :, :8] = 2                      # a slab touching four faces of the file
    lab[5:35, 5:35, 12:35] = 1
    _write_nifti(tmp_path, np.eye(4), lab)
    p = tmp_path / "scenario.yaml"
    p.write_text(yaml.safe_dump(_doc([
        {"name": "air", "role": "free_space", "label_map": "m", "label": 1},
        {"name": "bone", "role": "wall", "label_map": "m", "label": 2}])))
    sc = load_scenario(p)
    bone = sc.structure("bone")
    assert bone.contains(np.array([[20e-3, 20e-3, 3e-3]]))[0]
    assert not bone.contains(np.array([[20e-3, 20e-3, 20e-3]]))[0]
    field = ClearanceField.build(sc, cache=False)
    d = field.distance("bone", np.array([[20e-3, 20e-3, 12e-3]]))   # 4.5 mm above its top
    assert abs(d[0] - 4.5e-3) <= 0.5e-3 + GRID_VS_EXACT


def test_sheared_volume_is_refused():
    with pytest.raises(ValueError, match="not orthogonal"):
        VoxelMask(np.ones((2, 2, 2), bool), np.array([[1, 0.5, 0, 0], [0, 1, 0, 0],
                                                     [0, 0, 1, 0], [0, 0, 0, 1.0]]))

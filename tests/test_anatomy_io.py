"""Import round trips: Slicer STL headers (LPS/RAS), .seg.nrrd segmentations, NIfTI maps."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from anatomy_fixtures import box_mesh, sphere_mesh
from tolerances_anatomy import MARCHING_CUBES, MESH_ROUNDTRIP

from tacter_ctrl.anatomy import ScenarioError, load_scenario
from tacter_ctrl.anatomy.io_mesh import LPS_TO_RAS, detect_space, read_mesh, write_mesh


def _scenario(folder, structures, label_maps=None, coordinates="RAS", target=(10, -50, 20),
              entry=(10, -2, 10)):
    doc = {"name": "io", "units": "mm", "coordinates": coordinates, "structures": structures,
           "entry": {"point_mm": list(entry), "direction": [0, -1, 0],
                     "roll_reference": [0, 0, 1]},
           "targets": [{"name": "goal", "point_mm": list(target)}]}
    if label_maps:
        doc["label_maps"] = label_maps
    p = folder / "scenario.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


@pytest.mark.parametrize("fmt", ["stl", "ply", "obj"])
@pytest.mark.parametrize("space", ["LPS", "RAS"])
def test_mesh_header_roundtrip(tmp_path, fmt, space):
    v, f = sphere_mesh((10, -30, 20), 4)
    written = v @ LPS_TO_RAS if space == "LPS" else v   # file holds coords in its own space
    path = write_mesh(tmp_path / f"ball.{fmt}", written, f, space=space)
    assert detect_space(path) == space
    got, faces, sp = read_mesh(path, convention="RAS")
    assert sp == space
    from scipy.spatial import cKDTree

    # every vertex read back is an original vertex (STL stores unmerged triangles)
    dist, _ = cKDTree(v).query(got)
    assert dist.max() < MESH_ROUNDTRIP * 1e3 * 50      # float32 storage in mm
    assert len(faces) == len(f)
    np.testing.assert_allclose(got.min(0), v.min(0), atol=1e-4)


def test_slicer_lps_and_ras_stls_load_to_same_scenario_geometry(tmp_path):
    cv, cf = box_mesh((0, -60, 0), (20, 0, 40))
    bv, bf = sphere_mesh((10, -30, 20), 4)
    write_mesh(tmp_path / "cavity.stl", cv @ LPS_TO_RAS, cf, space="LPS")
    write_mesh(tmp_path / "ball.stl", bv, bf, space="RAS")
    p = _scenario(tmp_path, [
        {"name": "cavity", "role": "free_space", "mesh": "cavity.stl"},
        {"name": "ball", "role": "critical", "mesh": "ball.stl"}])
    sc = load_scenario(p)
    np.testing.assert_allclose(sc.structure("cavity").bounds * 1e3,
                               [[0, -60, 0], [20, 0, 40]], atol=1e-4)
    np.testing.assert_allclose(sc.structure("ball").mesh.centroid * 1e3, [10, -30, 20],
                               atol=1e-3)
    # the same files in an LPS scenario: everything flips x and y
    p2 = _scenario(tmp_path, [
        {"name": "cavity", "role": "free_space", "mesh": "cavity.stl"},
        {"name": "ball", "role": "critical", "mesh": "ball.stl"}], coordinates="LPS",
        target=(-10, 50, 20), entry=(-10, 2, 10))
    sc2 = load_scenario(p2)
    np.testing.assert_allclose(sc2.structure("ball").mesh.centroid * 1e3, [-10, 30, 20],
                               atol=1e-3)


def _label_volume():
    """1 mm voxels: label 1 = box cavity, label 2 = ball; returns (labels, ijk->ras affine)."""
    shape = (24, 64, 44)
    ijk = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1)
    affine = np.eye(4)
    affine[:3, 3] = [-2.0, -62.0, -2.0]           # voxel (0,0,0) centre in RAS mm
    ras = ijk + affine[:3, 3]
    lab = np.zeros(shape, np.uint8)
    inside_box = np.all((ras >= [0, -60, 0]) & (ras <= [20, 0, 40]), axis=-1)
    lab[inside_box] = 1
    lab[np.linalg.norm(ras - [10, -30, 20], axis=-1) <= 4.0] = 2
    return lab, affine


def test_seg_nrrd_roundtrip(tmp_path):
    import nrrd

    lab, affine_ras = _label_volume()
    # Slicer stores LPS: flip the axes of the affine
    affine = np.diag([-1.0, -1.0, 1.0, 1.0]) @ affine_ras
    header = {"space": "left-posterior-superior", "space directions": affine[:3, :3].T,
              "space origin": affine[:3, 3], "kinds": ["domain"] * 3,
              "Segment0_Name": "cavity", "Segment0_LabelValue": "1", "Segment0_Layer": "0",
              "Segment1_Name": "ball", "Segment1_LabelValue": "2", "Segment1_Layer": "0"}
    nrrd.write(str(tmp_path / "seg.seg.nrrd"), lab, header)
    # the cavity label is the box minus the ball: use a separate box-only segment via layers
    p = _scenario(tmp_path, [
        {"name": "ball", "role": "critical", "label_map": "seg", "segment": "ball"},
        {"name": "cavity", "role": "free_space", "label_map": "seg", "label": 1}],
        label_maps={"seg": {"file": "seg.seg.nrrd"}})
    sc = load_scenario(p)
    ball = sc.structure("ball")
    np.testing.assert_allclose(ball.mesh.centroid * 1e3, [10, -30, 20], atol=MARCHING_CUBES * 1e3)
    b = sc.structure("cavity").bounds * 1e3
    np.testing.assert_allclose(b, [[0, -60, 0], [20, 0, 40]], atol=MARCHING_CUBES * 1e3)
    assert sc.structure("cavity").mesh.is_watertight


def test_nifti_roundtrip_with_label_table(tmp_path):
    import nibabel as nib

    lab, affine = _label_volume()
    nib.save(nib.Nifti1Image(lab, affine), str(tmp_path / "labels.nii.gz"))
    (tmp_path / "labels.txt").write_text("# value name r g b a\n1 cavity 128 128 255 255\n"
                                         "2 ball 255 0 0 255\n")
    p = _scenario(tmp_path, [
        {"name": "ball", "role": "critical", "label_map": "ct", "segment": "ball"},
        {"name": "cavity", "role": "free_space", "label_map": "ct", "segment": "cavity"}],
        label_maps={"ct": {"file": "labels.nii.gz", "label_table": "labels.txt"}})
    sc = load_scenario(p)
    np.testing.assert_allclose(sc.structure("ball").mesh.centroid * 1e3, [10, -30, 20],
                               atol=MARCHING_CUBES * 1e3)
    vol = abs(sc.structure("ball").mesh.volume) * 1e9
    assert vol == pytest.approx(4 / 3 * np.pi * 4 ** 3, rel=0.2)


def test_unknown_segment_names_the_file(tmp_path):
    import nibabel as nib

    lab, affine = _label_volume()
    nib.save(nib.Nifti1Image(lab, affine), str(tmp_path / "labels.nii.gz"))
    p = _scenario(tmp_path, [
        {"name": "ball", "role": "critical", "label_map": "ct", "segment": "carotid"}],
        label_maps={"ct": {"file": "labels.nii.gz"}})
    with pytest.raises(ScenarioError, match=r"labels\.nii\.gz.*no segment 'carotid'"):
        load_scenario(p)

"""`tacter scenario import` (issue 18): TotalSegmentator-style folders and Slicer .seg.nrrd
files become scenarios that `scenario check` accepts; a flipped file is flagged."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tacter_ctrl.anatomy import ScenarioError, load_scenario
from tacter_ctrl.anatomy.importer import import_scenario, role_for
from tacter_ctrl.cli.main import main

#: RAS mm grid of the synthetic head: x (right +) -24..24, y (anterior +) -80..8,
#: z (superior +) -20..24, 1 mm voxels.
LO = np.array([-24.0, -80.0, -20.0])
SHAPE = (49, 89, 45)
AFFINE = np.diag([1.0, 1.0, 1.0, 1.0])
AFFINE[:3, 3] = LO


def _points():
    ax = [LO[a] + np.arange(SHAPE[a]) for a in range(3)]
    return np.stack(np.meshgrid(*ax, indexing="ij"), -1)


def _masks(flip=False):
    p = _points()
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    cav = (x > 1) & (x < 11) & (y > -52) & (y < 0) & (z > -10) & (z < 10)
    sinus = (np.abs(x) < 10) & (y > -72) & (y < -48) & (z > -4) & (z < 16)
    side = -1 if not flip else 1
    car_l = ((x - side * 16) ** 2 + (y + 66) ** 2 < 4) & (z > -15) & (z < 20)
    car_r = ((x + side * 16) ** 2 + (y + 66) ** 2 < 4) & (z > -15) & (z < 20)
    optic = ((x + 5) ** 2 + (z - 20) ** 2 < 2) & (y > -75) & (y < -60)
    # the face's skin: a 3 mm layer at y 0..3 with the nostril open around the entry line
    skin = (y > 0) & (y < 3) & ((x - 6) ** 2 + z ** 2 > 16)
    return {"nasal_cavity_right": cav, "sphenoid_sinus": sinus,
            "internal_carotid_artery_left": car_l, "internal_carotid_artery_right": car_r,
            "optic_nerve_left": optic, "skin": skin}


def _markups(path, lps=False):
    pts = {"nostril": [6.0, -2.0, 0.0], "sella": [0.0, -62.0, 6.0]}
    conv = np.array([-1.0, -1.0, 1.0]) if lps else np.ones(3)
    doc = {"@schema": "https://raw.githubusercontent.com/slicer/slicer/main/Modules/Loadable/"
                      "Markups/Resources/Schema/markups-schema-v1.0.3.json#",
           "markups": [{"type": "Fiducial", "coordinateSystem": "LPS" if lps else "RAS",
                        "controlPoints": [{"label": k, "position": (np.array(v) * conv)
                                           .tolist()} for k, v in pts.items()]}]}
    path.write_text(json.dumps(doc))
    return path


def _totalseg_folder(folder, flip=False):
    import nibabel as nib

    folder.mkdir()
    for name, m in _masks(flip).items():
        img = nib.Nifti1Image(m.astype(np.uint8), AFFINE)
        img.set_qform(AFFINE, code=1)
        img.set_sform(AFFINE, code=1)
        nib.save(img, str(folder / f"{name}.nii.gz"))
    return folder


def test_role_mapping():
    assert role_for("internal_carotid_artery_left") == "critical"
    assert role_for("nasal_cavity_right") == "free_space"
    assert role_for("Segment_7", "54066008") == "wall"          # SNOMED: nasal septum
    assert role_for("skin") is None and role_for("mystery") is None


def test_import_totalsegmentator_folder_then_check(tmp_path, capsys):
    src = _totalseg_folder(tmp_path / "seg")
    out = tmp_path / "patient"
    code = main(["scenario", "import", str(src), "-o", str(out), "--markups",
                 str(_markups(tmp_path / "points.mrk.json"))])
    assert code == 0
    cap = capsys.readouterr()
    err = cap.err
    assert "flip" not in err and "skin" in err           # the skin is skipped, said so
    assert "approach region: cut from 'skin'" in cap.out  # ... and the approach cut from it
    assert "crosses the entry line" not in err
    sc = load_scenario(out / "scenario.yaml")
    roles = {s.name: s.role for s in sc.structures}
    assert roles["internal_carotid_artery_left"] == "critical"
    assert roles["nasal_cavity_right"] == "free_space" and roles["approach"] == "free_space"
    assert all(s.is_volume for s in sc.structures if s.name != "approach")
    assert main(["scenario", "check", str(out / "scenario.yaml")]) == 0


def test_existing_output_refused_then_replaced_with_force(tmp_path):
    src = _totalseg_folder(tmp_path / "seg")
    out = tmp_path / "patient"
    out.mkdir()
    (out / "old.txt").write_text("x")
    marks = _markups(tmp_path / "points.mrk.json")
    with pytest.raises(ScenarioError, match="exists"):
        import_scenario(src, out, markups=marks)
    import_scenario(src, out, markups=marks, force=True)
    assert not (out / "old.txt").exists() and (out / "scenario.yaml").is_file()
    assert not list(tmp_path.glob(".patient*"))          # no temporary folders left


def test_flipped_folder_warns_left_right(tmp_path):
    src = _totalseg_folder(tmp_path / "seg", flip=True)
    res = import_scenario(src, tmp_path / "p", markups=_markups(tmp_path / "m.mrk.json"))
    assert any("left/right flip" in w for w in res.warnings), res.warnings


def test_missing_orientation_header_warns(tmp_path):
    import nibabel as nib

    src = _totalseg_folder(tmp_path / "seg")
    p = src / "optic_nerve_left.nii.gz"
    img = nib.load(str(p))
    bare = nib.Nifti1Image(np.asarray(img.dataobj), None)
    bare.set_qform(None, code=0)
    bare.set_sform(None, code=0)
    nib.save(bare, str(p))
    res = import_scenario(src, tmp_path / "p", markups=_markups(tmp_path / "m.mrk.json"),
                          roles={"optic_nerve_left": "skip"})
    assert any("no orientation" in w for w in res.warnings)


def test_import_seg_nrrd_with_snomed_terms(tmp_path):
    import nrrd

    masks = _masks()
    order = ["nasal_cavity_right", "sphenoid_sinus", "internal_carotid_artery_left",
             "internal_carotid_artery_right"]
    codes = {"nasal_cavity_right": "279549004", "sphenoid_sinus": "24999009",
             "internal_carotid_artery_left": "86117002",
             "internal_carotid_artery_right": "86117002"}
    lab = np.zeros(SHAPE, np.uint8)
    for v, n in enumerate(order, 1):
        lab[masks[n]] = v
    lps = np.diag([-1.0, -1.0, 1.0, 1.0]) @ AFFINE        # Slicer writes LPS
    header = {"space": "left-posterior-superior", "space directions": lps[:3, :3].T,
              "space origin": lps[:3, 3], "kinds": ["domain"] * 3}
    for i, n in enumerate(order):
        # names that say nothing: the SNOMED type code decides the role
        header[f"Segment{i}_Name"] = f"Segment_{i + 1}" if i < 2 else n
        header[f"Segment{i}_LabelValue"] = str(i + 1)
        header[f"Segment{i}_Layer"] = "0"
        header[f"Segment{i}_Tags"] = ("TerminologyEntry:Segmentation category and type - 3D "
                                      "Slicer General Anatomy list~SCT^123037004^Anatomical "
                                      f"Structure~SCT^{codes[n]}^{n}~^^~Anatomic codes~^^~|")
    nrrd.write(str(tmp_path / "head.seg.nrrd"), lab, header)
    res = import_scenario(tmp_path / "head.seg.nrrd", tmp_path / "p",
                          markups=_markups(tmp_path / "m.mrk.json", lps=True))
    assert res.structures["segment_1"] == "free_space"        # from SNOMED 279549004
    assert not any("flip" in w for w in res.warnings), res.warnings
    assert main(["scenario", "check", str(res.path)]) == 0


def test_ct_air_connected_to_the_nostril_is_the_airway(tmp_path, capsys):
    import nibabel as nib

    masks = _masks()
    p = _points()
    ct = np.full(SHAPE, 40.0, np.float32)                     # soft tissue
    ct[masks["nasal_cavity_right"] | masks["sphenoid_sinus"]] = -1000.0
    pocket = np.linalg.norm(p - np.array([-15.0, -20.0, 0.0]), axis=-1) < 3   # sealed air
    ct[pocket] = -1000.0
    img = nib.Nifti1Image(ct, AFFINE)
    img.set_qform(AFFINE, code=1)
    nib.save(img, str(tmp_path / "ct.nii.gz"))
    src = tmp_path / "seg"
    src.mkdir()
    for n in ("internal_carotid_artery_left", "internal_carotid_artery_right"):
        nib.save(nib.Nifti1Image(masks[n].astype(np.uint8), AFFINE), str(src / f"{n}.nii.gz"))
    out = tmp_path / "ct_patient"
    assert main(["scenario", "import", str(src), "--ct", str(tmp_path / "ct.nii.gz"), "-o",
                 str(out), "--markups", str(_markups(tmp_path / "m.mrk.json"))]) == 0
    # no skin segment: the approach region is cut from the CT's tissue (all of it in front
    # of this synthetic face, so the entry line is reported crossing it)
    cap = capsys.readouterr()
    assert "approach region: cut from CT at or above -400 HU" in cap.out
    assert "crosses the entry line" in cap.err
    sc = load_scenario(out / "scenario.yaml")
    air = sc.structure("airway_ct")
    assert air.role == "free_space"
    assert air.contains(np.array([[6e-3, -30e-3, 0.0], [0.0, -60e-3, 6e-3]])).all()
    assert not air.contains(np.array([[-15e-3, -20e-3, 0.0]]))[0]   # the sealed pocket
    assert main(["scenario", "import", "--ct", str(tmp_path / "ct.nii.gz"), "-o",
                 str(tmp_path / "x"), "--hu", "-2000", "--markups",
                 str(tmp_path / "m.mrk.json")]) == 2
    assert "not in air below -2000 HU" in capsys.readouterr().err

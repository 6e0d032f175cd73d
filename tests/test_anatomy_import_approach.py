"""`tacter scenario import` derives the approach region from the skin and the entry (issue 18):
the air in front of the nostril, clipped where it would enter the face; without a skin the
default cylinder stays and the import says so."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from tolerances_anatomy import APPROACH_NARROWEST

from tacter_ctrl.anatomy import load_scenario
from tacter_ctrl.anatomy.importer import import_scenario

#: RAS mm lattice of the synthetic face: x -15..15, y (anterior +) -45..30, z -15..15, 0.5 mm.
H = 0.5
LO = np.array([-15.0, -45.0, -15.0])
SHAPE = (61, 151, 61)
AFFINE = np.diag([H, H, H, 1.0])
AFFINE[:3, 3] = LO
ENTRY = np.array([0.0, -1.0, 0.0])
TARGET = np.array([0.0, -35.0, 0.5])      # a little superior: nostril below the "sella"


def _face(nostril_mm: float, solid_body: bool = False):
    """Masks of a face at y = 0 with a box nose (|x| < 7, -9 < z < 7, 0 <= y < 13) pierced by a
    straight nostril of radius ``nostril_mm`` on the entry line, and the nasal airway behind
    it. The skin is the body's outline: head and nose less the nostril and the airway; with
    ``solid_body`` a ``body`` mask that also covers the airway (segmentations disagree: the
    airway segment says air)."""
    ax = [LO[a] + H * np.arange(SHAPE[a]) for a in range(3)]
    x, y, z = np.meshgrid(*ax, indexing="ij")
    airway = (np.abs(x) < 4) & (np.abs(z) < 4) & (y > -42) & (y < 0.5)
    nose = (np.abs(x) < 7) & (z > -9) & (z < 7) & (y >= 0) & (y < 13)
    nostril = (x ** 2 + z ** 2 < nostril_mm ** 2) & (y > -1) & (y < 13.5)
    if solid_body:
        return {"nasal_cavity": airway, "body": ((y < 0) | nose) & ~nostril}
    skin = ((y < 0) | nose) & ~nostril & ~airway
    return {"nasal_cavity": airway, "skin": skin}


def _write(folder, masks):
    import nibabel as nib

    folder.mkdir(parents=True)
    for name, m in masks.items():
        img = nib.Nifti1Image(m.astype(np.uint8), AFFINE)
        img.set_qform(AFFINE, code=1)
        img.set_sform(AFFINE, code=1)
        nib.save(img, str(folder / f"{name}.nii.gz"))
    marks = folder.parent / "points.mrk.json"
    marks.write_text(json.dumps({"markups": [{"type": "Fiducial", "coordinateSystem": "RAS",
                                              "controlPoints": [
                                                  {"label": "nostril",
                                                   "position": ENTRY.tolist()},
                                                  {"label": "deep",
                                                   "position": TARGET.tolist()}]}]}))
    return folder, marks


def _line(sc, out_mm: float, n: int = 101) -> np.ndarray:
    """(n, 3) m: the straight shaft's line from the entry point to ``out_mm`` in front."""
    e = sc.entry
    return e.point - np.linspace(0.0, out_mm * 1e-3, n)[:, None] * e.direction


def _skin_lookup(folder):
    """Skin voxels of the source file by nearest voxel, independent of the importer."""
    import nibabel as nib

    skin = np.asarray(nib.load(str(folder / "skin.nii.gz")).dataobj) > 0

    def inside(p_m):
        ijk = np.rint((p_m * 1e3 - LO) / H).astype(int)
        ok = np.all((ijk >= 0) & (ijk < SHAPE), axis=1)
        out = np.zeros(len(p_m), bool)
        out[ok] = skin[tuple(ijk[ok].T)]
        return out
    return inside


def _straight_slack(path):
    """Slack (m) and the checker's words for the straight robot at insertion 0."""
    from planners.problem import _environment

    env = _environment(path, 0.1e-3)
    q = np.zeros(5)
    slack, _, _, _ = env.checker.evaluate(q[None])
    return float(slack[0]), env.checker.describe(q, env.field)


def _replace_approach(path, out, block=None):
    """A copy of the imported scenario without the derived region (or with the default
    ``approach:`` block instead)."""
    doc = yaml.safe_load(path.read_text())
    doc["structures"] = [s for s in doc["structures"] if s["name"] != "approach"]
    doc["label_maps"].pop("approach")
    doc["label_maps"] = {k: {"file": str(path.parent / v["file"])}
                         for k, v in doc["label_maps"].items()}
    doc["robot"] = str(path.parent / doc["robot"])
    if block is not None:
        doc["approach"] = block
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


def test_derived_region_is_the_air_in_front_of_the_nostril(tmp_path):
    src, marks = _write(tmp_path / "seg", _face(3.5))
    res = import_scenario(src, tmp_path / "p", markups=marks)
    assert res.approach["source"] == "'skin'", res.approach
    assert not any("approach" in w or "no skin" in w for w in res.warnings), res.warnings
    doc = yaml.safe_load(res.path.read_text())
    assert "approach" not in doc and doc["label_maps"]["approach"]
    sc = load_scenario(res.path)
    ap = sc.structure("approach")
    assert ap.role == "free_space" and ap.is_volume
    # the straight shaft's line, entry to 25 mm out (the planner's check) and beyond
    assert ap.contains(_line(sc, 39.0)).all()
    # no voxel of the region is skin
    vm = ap.volume
    centres = vm.to_world(np.argwhere(vm.mask))
    assert not _skin_lookup(src)(centres).any()
    # clipped to the nostril inside the nose (y 0..13 mm), the full 5 mm radius in front of it
    side = np.array([[4.5e-3, 6e-3, 0.0], [0.0, 6e-3, -4.5e-3]])
    assert not ap.contains(side).any()
    assert ap.contains(side + [0.0, 14e-3, 0.0]).all()
    assert res.approach["clear_length_mm"] == pytest.approx(40.0, abs=0.2)
    # the narrowest place is the nostril (3.5 mm radius; voxel staircase of the skin)
    assert abs(res.approach["narrowest_mm"] - 3.5) <= APPROACH_NARROWEST
    assert 0.0 <= res.approach["narrowest_at_mm"] <= 14.5


@pytest.mark.parametrize("solid_body", [False, True], ids=["skin", "body_over_airway"])
def test_straight_insertion_passes_with_the_region_and_fails_without(tmp_path, solid_body):
    src, marks = _write(tmp_path / "seg", _face(3.5, solid_body))
    res = import_scenario(src, tmp_path / "p", markups=marks)
    assert res.approach["source"] == ("'body'" if solid_body else "'skin'")
    slack, _ = _straight_slack(res.path)
    assert slack > 0.0
    bare = _replace_approach(res.path, tmp_path / "bare.yaml")
    slack, words = _straight_slack(bare)
    assert slack < 0.0
    assert words.startswith("shaft at [0.0, "), words


def test_narrow_nostril_blocks_the_shaft_where_the_default_let_it_pass(tmp_path):
    """A 2 mm nostril is narrower than the shaft (1.97 mm + 0.5 mm margin): the derived region
    says so and the straight insertion fails at the shaft; the old default cylinder, blind to
    the face, passed it."""
    src, marks = _write(tmp_path / "seg", _face(2.0))
    res = import_scenario(src, tmp_path / "p", markups=marks)
    assert any("straight insertion will not pass" in w for w in res.warnings), res.warnings
    assert res.approach["narrowest_mm"] < 2.47
    slack, words = _straight_slack(res.path)
    assert slack < 0.0 and words.startswith("shaft at [0.0, "), words
    default = _replace_approach(res.path, tmp_path / "default.yaml", block={})
    assert _straight_slack(default)[0] > 0.0


def test_without_a_skin_the_default_stays_and_the_import_says_so(tmp_path, capsys):
    from tacter_ctrl.cli.main import main

    masks = _face(3.5)
    masks.pop("skin")
    src, marks = _write(tmp_path / "seg", masks)
    assert main(["scenario", "import", str(src), "-o", str(tmp_path / "p"), "--markups",
                 str(marks)]) == 0
    cap = capsys.readouterr()
    assert "no skin or body segment" in cap.err and "default cylinder" in cap.err
    assert "approach region: the default cylinder" in cap.out
    doc = yaml.safe_load((tmp_path / "p" / "scenario.yaml").read_text())
    assert doc["approach"] == {"length_mm": 40.0, "depth_mm": 5.0, "radius_mm": 5.0}


def test_entry_line_through_the_face_is_reported(tmp_path):
    """A markup whose insertion line leaves through the cheek, not the nostril."""
    src, _ = _write(tmp_path / "seg", _face(3.5))
    marks = tmp_path / "m.mrk.json"
    target = ENTRY + np.array([-4.0, -14.0, 0.5])    # 16 deg aside: out through the nose
    marks.write_text(json.dumps({"markups": [{"coordinateSystem": "RAS", "controlPoints": [
        {"label": "nostril", "position": ENTRY.tolist()},
        {"label": "deep", "position": target.tolist()}]}]}))
    res = import_scenario(src, tmp_path / "p", markups=marks)
    assert res.approach["clear_length_mm"] < 25.0
    assert any("crosses the entry line" in w for w in res.warnings), res.warnings

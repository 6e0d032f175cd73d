"""Cached reloads of label maps read no voxels (issue 18: a 500^3 map reloads in <= 2 s): a
label's content hash, voxel box and count are memoised under the file's identity (path, size,
mtime, ctime, inode); the voxels are read on first use and checked against the memo. The
memo must never outlive the content it describes."""

from __future__ import annotations

import os
import pickle

import numpy as np
import pytest
import yaml

from tacter_ctrl.anatomy import ClearanceField, ScenarioError, load_scenario
from tacter_ctrl.anatomy.voxel_sdf import VoxelMask

N = 40
AFFINE = np.diag([0.5, 0.5, 0.5, 1.0])


def _labels(shift: int = 0) -> np.ndarray:
    """uint8 labels: a 10-voxel airway box (1), moved ``shift`` voxels along i, in bone (2)."""
    lab = np.full((N, N, N), 2, np.uint8)
    lab[10 + shift:20 + shift, 12:22, 5:35] = 1
    return lab


def _write_map(path, lab) -> None:
    import nibabel as nib

    nib.save(nib.Nifti1Image(lab, AFFINE), str(path))     # .nii: the size never changes


def _scene(folder) -> object:
    _write_map(folder / "map.nii", _labels())
    doc = {"name": "memo", "units": "mm", "label_maps": {"m": {"file": "map.nii"}},
           "structures": [{"name": "airway", "role": "free_space", "label_map": "m",
                           "label": 1},
                          {"name": "bone", "role": "wall", "label_map": "m", "label": 2}],
           "entry": {"point_mm": [7.0, 8.5, 3.0], "direction": [0, 0, 1],
                     "roll_reference": [1, 0, 0]},
           "targets": [{"name": "t", "point_mm": [7.0, 8.5, 15.0]}]}
    (folder / "scenario.yaml").write_text(yaml.safe_dump(doc))
    return folder / "scenario.yaml"


def _eager_hash(lab: np.ndarray, value: int, affine_m: np.ndarray) -> str:
    """Content hash of the label from the voxels themselves (no file, no memo)."""
    return VoxelMask(np.asarray(lab) == value, affine_m).content_hash


def _file_labels(path) -> np.ndarray:
    import nibabel as nib

    return np.asarray(nib.load(str(path)).dataobj)


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    """Memos of this module in a folder of its own (one test forges them)."""
    monkeypatch.setenv("TACTER_CACHE_DIR", str(tmp_path / "cache"))


def _affine_m() -> np.ndarray:
    a = AFFINE.copy()
    a[:3, :] *= 1e-3
    return a


def test_cached_reload_reads_no_voxels_and_matches_the_eager_hash(tmp_path):
    path = _scene(tmp_path)
    first = load_scenario(path)
    ClearanceField.build(first, cache=tmp_path / "grids")
    again = load_scenario(path)
    field = ClearanceField.build(again, cache=tmp_path / "grids")
    assert all(field.cache_hits.values())
    for s in again.structures:
        assert "mask" not in s.volume.__dict__, s.name          # nothing was read
    air = again.structure("airway").volume
    assert air.content_hash == _eager_hash(_file_labels(tmp_path / "map.nii"), 1, _affine_m())
    assert air.voxel_count == 10 * 10 * 30
    # outside the structure's box an inside test needs no voxels either
    assert not again.structure("airway").contains(np.array([[1e-3, 1e-3, 1e-3]]))[0]
    assert "mask" not in air.__dict__
    # first use reads the voxels (and checks them against the memo)
    assert again.structure("airway").contains(np.array([[7e-3, 8.5e-3, 10e-3]]))[0]
    assert air.mask.sum() == 3000
    # a lazy scenario pickles (worker processes) and reads its voxels on the other side
    back = pickle.loads(pickle.dumps(load_scenario(path)))
    assert back.structure("bone").volume.mask.sum() == N ** 3 - 3000


def test_rewritten_file_of_the_same_size_and_mtime_is_not_taken_for_the_old(tmp_path):
    path = _scene(tmp_path)
    old = load_scenario(path)
    old_hash = old.structure("airway").content_hash
    ClearanceField.build(old, cache=tmp_path / "grids")
    f = tmp_path / "map.nii"
    st = os.stat(f)
    _write_map(f, _labels(shift=3))                 # other content, same size
    assert os.stat(f).st_size == st.st_size
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))    # even with the old mtime
    new = load_scenario(path)
    h = new.structure("airway").content_hash
    assert h != old_hash
    assert h == _eager_hash(_file_labels(f), 1, _affine_m())
    field = ClearanceField.build(new, cache=tmp_path / "grids")
    assert not field.cache_hits["airway"]
    # the grid is the new airway's: inside the moved box, outside the old one's first rows
    inside_new = np.array([[(21 + 0.5) * 0.5e-3, 8.5e-3, 10e-3]])
    assert field.distance("airway", inside_new)[0] > 0
    assert field.distance("airway", np.array([[5.5e-3, 8.5e-3, 10e-3]]))[0] < 0


def test_file_changed_after_loading_is_refused_when_read(tmp_path):
    path = _scene(tmp_path)
    load_scenario(path)                              # memoises: the next load reads nothing
    sc = load_scenario(path)
    assert "mask" not in sc.structure("airway").volume.__dict__
    _write_map(tmp_path / "map.nii", _labels(shift=2))
    with pytest.raises(ScenarioError, match="changed since the scenario was loaded"):
        _ = sc.structure("airway").volume.mask


def test_memo_that_disagrees_with_the_voxels_is_caught_on_reading(tmp_path):
    import json

    from tacter_ctrl.fileio import cache_dir

    path = _scene(tmp_path)
    load_scenario(path)                              # memoises both labels
    memos = list(cache_dir("labels").glob("*.json"))
    assert len(memos) == 2                           # airway and bone (boxes at load)
    for m in memos:                                  # forge every memo's hash
        d = json.loads(m.read_text())
        d["content_hash"] = "0" * 64
        m.write_text(json.dumps(d))
    sc = load_scenario(path)
    assert sc.structure("airway").content_hash == "0" * 64
    for _ in range(2):                               # and stays refused
        with pytest.raises(ValueError, match="differ from the ones its cached facts"):
            _ = sc.structure("airway").volume.mask


def test_seg_nrrd_reload_reads_no_voxels(tmp_path):
    """A layered 3D Slicer segmentation (gzip-encoded, LPS) by segment name: the header gives
    the geometry and segment table, the memo the rest."""
    import nrrd

    lab = np.zeros((2, N, N, N), np.uint8)
    lab[0][_labels() == 1] = 1
    lab[1, 2:8, 2:8, 2:8] = 3
    header = {"space": "left-posterior-superior", "kinds": ["list", "domain", "domain",
                                                              "domain"],
              "space directions": np.array([[np.nan] * 3, [-0.5, 0, 0], [0, -0.5, 0],
                                            [0, 0, 0.5]]),
              "space origin": np.zeros(3), "encoding": "gzip"}
    for i, (name, layer, value) in enumerate((("air", 0, 1), ("nerve", 1, 3))):
        header.update({f"Segment{i}_Name": name, f"Segment{i}_Layer": str(layer),
                       f"Segment{i}_LabelValue": str(value)})
    nrrd.write(str(tmp_path / "seg.seg.nrrd"), lab, header)
    doc = {"name": "nrrd", "units": "mm", "label_maps": {"s": {"file": "seg.seg.nrrd"}},
           "structures": [{"name": "air", "role": "free_space", "label_map": "s",
                           "segment": "air"},
                          {"name": "nerve", "role": "critical", "label_map": "s",
                           "segment": "nerve"}],
           "entry": {"point_mm": [7.0, 8.5, 3.0], "direction": [0, 0, 1],
                     "roll_reference": [1, 0, 0]},
           "targets": [{"name": "t", "point_mm": [7.0, 8.5, 15.0]}]}
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(doc))
    eager = load_scenario(path)                       # memo miss: reads the voxels
    hashes = {s.name: s.content_hash for s in eager.structures}
    again = load_scenario(path)
    for s in again.structures:
        assert s.content_hash == hashes[s.name]
        assert "mask" not in s.volume.__dict__, s.name
    assert again.structure("nerve").volume.voxel_count == 6 ** 3
    np.testing.assert_array_equal(again.structure("air").volume.mask,
                                  eager.structure("air").volume.mask)

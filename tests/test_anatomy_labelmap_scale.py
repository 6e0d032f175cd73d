"""Acceptance of issue 18 at scale (slow tier): a label-map scenario of 400^3 voxels with a
convoluted airway, built here from noise-free shapes, is ready (load + distance grids) in
<= 60 s, and once cached a plan's loading (scenario, grids, slack grid, checker) takes <= 5 s
and the plan succeeds. Wall-clock limits are the issue's acceptance numbers."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

ROBOTS = Path(__file__).resolve().parents[1] / "scenarios" / "robots"
N = 400
VOXEL_MM = 0.25


def convoluted_airway(n: int = N, voxel_mm: float = VOXEL_MM) -> tuple[np.ndarray, np.ndarray]:
    """(n, n, n) uint8 labels (1 airway, 2 bone) and the voxel -> RAS mm affine: a straight
    corridor along -y from the file's anterior face, a helical tube winding round it, side
    cells and a sinus ball at its end, inside a bone block."""
    ax = (np.arange(n, dtype=np.float32) - n / 2) * voxel_mm
    x, y, z = np.meshgrid(ax, ax, ax, indexing="ij", sparse=True)
    half = n * voxel_mm / 2
    corridor = (x ** 2 + z ** 2 < 5.5 ** 2) & (y > -20)
    t = (y + half) / (2 * half) * 6 * np.pi
    helix = ((x - 14 * np.cos(t)) ** 2 + (z - 14 * np.sin(t)) ** 2 < 3.0 ** 2)
    cells = (((x - 8) ** 2 + (y % 12 - 6) ** 2 + z ** 2) < 2.5 ** 2)
    sinus = x ** 2 + (y + 28) ** 2 + z ** 2 < 11.0 ** 2
    air = corridor | helix | cells | sinus
    lab = np.full((n, n, n), 2, np.uint8)
    lab[air] = 1
    aff = np.diag([voxel_mm, voxel_mm, voxel_mm, 1.0])
    aff[:3, 3] = -half
    return lab, aff


def _write(folder: Path) -> Path:
    import nibabel as nib

    lab, aff = convoluted_airway()
    nib.save(nib.Nifti1Image(lab, aff), str(folder / "head.nii"))
    shutil.copy(ROBOTS / "tacter.yaml", folder / "tacter.yaml")
    half = N * VOXEL_MM / 2
    doc = {"name": "convoluted", "units": "mm", "coordinates": "RAS", "robot": "tacter.yaml",
           "label_maps": {"head": {"file": "head.nii"}},
           "structures": [{"name": "airway", "role": "free_space", "label_map": "head",
                           "label": 1},
                          {"name": "bone", "role": "wall", "label_map": "head", "label": 2}],
           "entry": {"point_mm": [0.0, half - 3.0, 0.0], "direction": [0, -1, 0],
                     "roll_reference": [0, 0, 1], "insertion_mm": [0, 45]},
           "approach": {"radius_mm": 5},
           "targets": [{"name": "sinus", "point_mm": [0.0, -26.0, 0.0]}]}
    path = folder / "scenario.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_400_cubed_label_map_ready_in_60_s_and_plan_loads_in_5_s(tmp_path):
    from planners import problem as pp
    from tacter_ctrl.anatomy import ClearanceField, load_scenario

    path = _write(tmp_path)
    t0 = time.perf_counter()
    sc = load_scenario(path)
    field = ClearanceField.build(sc)
    ready = time.perf_counter() - t0
    assert not any(field.cache_hits.values())
    assert ready <= 60.0, f"label map ready in {ready:.1f} s (> 60 s)"
    pp._ENV_CACHE.clear()
    t0 = time.perf_counter()
    env = pp._environment(path, pp.DEFAULT_INFLATE)
    loading = time.perf_counter() - t0
    assert all(env.field.cache_hits.values())
    assert loading <= 5.0, f"plan loading took {loading:.1f} s (> 5 s)"
    import tacter_ctrl as tc

    plan = tc.plan_to(path, "sinus", time_limit=5.0)
    assert plan.success, plan.reason
    print(f"\n{N}^3 label map: ready {ready:.1f} s, plan loading {loading:.1f} s")

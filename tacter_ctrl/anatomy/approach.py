"""The approach region: free space in front of the nostril that the shaft occupies (issue 18).

Segmentations stop at the skin, the robot's shaft does not: the planner checks the shaft
25 mm in front of the entry point. The region is a voxel lattice in the entry frame (its z
axis the insertion direction, origin at the entry point):

- :func:`approach_lattice`: the cylinder on the entry line, ``length`` out of the patient to
  ``depth`` into it, of ``radius`` (the scenario's ``approach:`` block, and the candidate
  below);
- :func:`derive_approach`: that cylinder less the voxels a ``blocked`` rule says are tissue
  (the skin / body segment; a CT's voxels at or above the air threshold), keeping the part
  6-connected to the entry: the air in front of the nostril, clipped where it would enter the
  face. ``tacter scenario import`` writes it as a label map (``labels/approach.nii.gz``).

Voxels of :data:`APPROACH_VOXEL` (0.2 mm): the cylinder is thin and its distance grid comes
from the voxel path (:mod:`~tacter_ctrl.anatomy.voxel_sdf`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["APPROACH_VOXEL", "SHAFT_CHECKED", "DerivedApproach", "approach_lattice",
           "derive_approach"]

#: Voxel size of the approach region, m.
APPROACH_VOXEL = 0.2e-3
#: Length of the shaft the planner checks in front of the entry point, m (the planners'
#: ``SHAFT_OUTSIDE``; this layer cannot import them).
SHAFT_CHECKED = 25e-3


def approach_lattice(pose: np.ndarray, length: float, depth: float, radius: float,
                     voxel: float = APPROACH_VOXEL) -> tuple[np.ndarray, np.ndarray]:
    """The cylinder on the entry line as voxels in the entry frame.

    Parameters
    ----------
    pose : (4, 4) float
        Entry frame in the anatomy frame (the base pose at insertion 0), translation in m.
    length, depth, radius : float, m
        Out of the patient (along -z), into it (+z), and the cylinder's radius.
    voxel : float, m

    Returns
    -------
    mask : (I, J, K) bool
        True inside the cylinder (voxel centres).
    affine : (4, 4) float
        Voxel index -> anatomy frame, m.
    """
    h = float(voxel)
    nr = int(np.ceil(radius / h)) + 2
    i = np.arange(-nr, nr + 1) * h
    zk = np.arange(int(np.floor(-length / h)) - 2, int(np.ceil(depth / h)) + 3) * h
    xx, yy, zz = np.meshgrid(i, i, zk, indexing="ij", sparse=True)
    mask = (xx ** 2 + yy ** 2 <= radius ** 2) & (zz >= -length) & (zz <= depth)
    rot = np.asarray(pose, float)[:3, :3]
    affine = np.eye(4)
    affine[:3, :3] = rot * h
    affine[:3, 3] = np.asarray(pose, float)[:3, 3] + rot @ np.array([i[0], i[0], zk[0]])
    return np.ascontiguousarray(mask), affine


@dataclass(frozen=True)
class DerivedApproach:
    """The approach region cut out of the patient's face.

    Attributes
    ----------
    mask : (I, J, K) bool — the region's voxels (entry frame lattice).
    affine : (4, 4) float — voxel index -> anatomy frame, m.
    clear_length : float, m
        How far out of the patient the entry line stays in the region (up to ``length``).
    narrowest : float, m
        Smallest distance from the entry line to the region's boundary over the shaft's
        checked length in front of the entry (or over ``clear_length`` when shorter).
    narrowest_at : float, m — where, out from the entry point along the line.
    removed : int — cylinder voxels taken out (tissue, or not connected to the entry).
    """

    mask: np.ndarray
    affine: np.ndarray
    clear_length: float
    narrowest: float
    narrowest_at: float
    removed: int


def derive_approach(pose: np.ndarray, blocked: Callable[[np.ndarray], np.ndarray], *,
                    length: float, depth: float, radius: float,
                    voxel: float = APPROACH_VOXEL) -> DerivedApproach | None:
    """The cylinder of :func:`approach_lattice` less tissue, connected to the entry.

    Parameters
    ----------
    pose : (4, 4) float — entry frame (base pose at insertion 0), m.
    blocked : callable
        ``blocked(points)`` with points (n, 3) in m, anatomy frame -> (n,) bool, True where
        the point is tissue (skin, body, not air).
    length, depth, radius, voxel : float, m — as :func:`approach_lattice`.

    Returns
    -------
    DerivedApproach, or None when the entry point and the entry line for 1 mm in front of it
    are all tissue (the markup is not in the nostril).
    """
    from scipy import ndimage

    from tacter_ctrl.anatomy.voxel_sdf import _edt

    cyl, affine = approach_lattice(pose, length, depth, radius, voxel)
    idx = np.nonzero(cyl)
    ijk = np.stack(idx, 1).astype(float)
    pts = np.einsum("ij,nj->ni", affine[:3, :3], ijk) + affine[:3, 3]   # no BLAS: see
    # voxel_sdf._affine_apply
    free = np.zeros_like(cyl)
    free[idx] = ~np.asarray(blocked(pts), bool)
    inv = np.linalg.inv(affine)
    entry = np.asarray(pose, float)[:3, 3]
    centre = np.rint(inv[:3, :3] @ entry + inv[:3, 3]).astype(int)   # the entry's voxel
    axis_i, axis_j, k0 = int(centre[0]), int(centre[1]), int(centre[2])
    seed = next((k for k in range(k0, max(k0 - int(round(1e-3 / voxel)), 0) - 1, -1)
                 if free[axis_i, axis_j, k]), None)
    if seed is None:
        return None
    comp, _ = ndimage.label(free)
    region = comp == comp[axis_i, axis_j, seed]
    # out along the line (-z, decreasing k) from the entry
    line = region[axis_i, axis_j, :k0 + 1][::-1]
    out = np.flatnonzero(~line)
    clear = (out[0] - 1 if len(out) else len(line) - 1) * voxel
    clear = float(min(clear, length))
    # distance from the line to the region's edge (half a voxel inside the nearest voxel
    # centre outside it) over the checked shaft
    # (the lattice has two voxels of margin round the cylinder: its border is outside)
    dist = np.maximum(_edt(region, np.full(3, voxel)) - 0.5 * voxel, 0.0)
    reach = min(SHAFT_CHECKED, clear)
    ks = np.arange(k0, k0 - int(np.floor(reach / voxel)) - 1, -1)
    ks = ks[ks >= 0]
    d_line = dist[axis_i, axis_j, ks]
    j = int(np.argmin(d_line))
    return DerivedApproach(mask=region, affine=affine, clear_length=clear,
                           narrowest=float(d_line[j]), narrowest_at=float((k0 - ks[j]) * voxel),
                           removed=int(cyl.sum() - region.sum()))

"""Voxel-native signed distances of label-map structures (no surface mesh involved).

A label-map structure is a :class:`VoxelMask`: a boolean voxel array and the voxel-index ->
anatomy-frame affine (metres, after units, LPS/RAS and registration). Its surface is the 0.5
level of the mask's indicator, as a 3D Slicer or marching-cubes surface would be; its signed
distance is computed on the voxel lattice itself, at the map's (possibly anisotropic) spacing:

1. **Far field**: Euclidean distance transforms of the mask and its complement (the ``edt``
   package when installed, multi-threaded; scipy's ``distance_transform_edt`` otherwise), with
   anisotropic sampling. A voxel's distance to the nearest voxel of the other side, less half
   the spacing along the axis that dominates the offset, is its distance to the boundary.
2. **Sub-voxel correction near the surface**: the indicator smoothed by a Gaussian of
   :data:`SMOOTH_VOXELS` voxels crosses 0.5 on the surface; within :data:`NEAR_VOXELS` voxels of
   it the distance is ``sigma_n * Phi^-1(phi)``, exact for a plane (``phi`` the smoothed
   indicator, ``sigma_n`` the smoothing width along its gradient, ``Phi`` the normal CDF). This
   removes the staircase of a voxelised oblique or curved surface.

The lattice is cropped to the structure's voxels plus the band (voxels beyond the file count as
outside the structure). :func:`voxel_distance_grid` resamples it trilinearly onto the product's
:class:`~tacter_ctrl.anatomy.sdf.DistanceGrid` (``scipy.ndimage.affine_transform``, no
coordinate arrays), so planners, slack grid and controller see the same grid type as for
meshes. Accuracy (tests/tolerances_anatomy.py): within a fraction of a voxel of the closed-form
distance of the shape that was voxelised; a binary mask cannot say where inside its boundary
voxel a surface runs, so half a voxel is the information limit for surfaces along a grid axis.

Grids are cached by the mask's content hash (mask bits, shape, affine) and the grid parameters
in ``cache_dir("sdf")``, like mesh grids; surfaces for views (marching cubes) are cached in
``cache_dir("mesh")``.

A mask read from a label-map file can be *lazy* (:class:`MaskSource`): its content hash, voxel
box and voxel count are memoised in ``cache_dir("labels")`` under the file's identity (path,
size, modification and change times, inode; :func:`~tacter_ctrl.anatomy.io_volume.file_stat_key`),
the label and the affine, so a cached reload reads no voxels (a 500^3 map: 250 MB and two
comparisons of 125 M voxels per structure). The voxels are read on first use of
:attr:`VoxelMask.mask` (a grid or surface to build, an inside test within the structure's box,
an edit), and their content hash is then checked against the memo's.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import time
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tacter_ctrl.fileio import atomic_write
from tacter_ctrl.fileio import cache_dir as _cache_dir

__all__ = ["NEAR_VOXELS", "SMOOTH_VOXELS", "VOXEL_SDF_VERSION", "MaskSource", "VoxelMask",
           "cached_voxel_grid", "lattice_signed_distance", "voxel_distance_grid"]

if TYPE_CHECKING:
    from tacter_ctrl.anatomy.io_volume import LabelFile

log = logging.getLogger(__name__)

VOXEL_SDF_VERSION = 1
#: Gaussian width of the smoothed indicator, voxels (per axis): wide enough to average the
#: staircase of a voxelised oblique surface, narrow enough not to round off features (a
#: sphere of radius R voxels shrinks by ~sigma^2 / 2R).
SMOOTH_VOXELS = 0.8
#: Shell around the surface where the sub-voxel value replaces the transform's, voxels.
NEAR_VOXELS = 1.5


#: Version of the memoised mask facts (content hash, voxel box, voxel count).
MASK_MEMO_VERSION = 1


@dataclass(frozen=True, eq=False)
class MaskSource:
    """Where the voxels of a lazily read mask come from: one label of a label-map file.

    Attributes
    ----------
    file : LabelFile — the label map (:func:`~tacter_ctrl.anatomy.io_volume.open_label_map`).
    layer, value : int — the label.
    structure : str — the structure's name, for error messages.
    """

    file: LabelFile
    layer: int
    value: int
    structure: str

    @property
    def shape(self) -> tuple:
        """(I, J, K): the mask's shape, from the file's header."""
        return tuple(self.file.shape[1:])

    @property
    def key(self) -> str:
        """The bits' identity: the file's stat key and the label."""
        return f"{self.file.stat_key}|{self.layer}|{self.value}"

    def load(self) -> np.ndarray:
        """(I, J, K) bool: read the file and select the label."""
        return self.file.mask(self.layer, self.value, self.structure)


def _affine_apply(a: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(n, 3) points through the (4, 4) affine ``a``. ``einsum``, not ``@``: OpenBLAS's
    threads make an (n, 3) @ (3, 3) product 10x slower on a loaded machine (0.3 s for 540 k
    points against 0.03 s)."""
    return np.einsum("ij,nj->ni", a[:3, :3], np.asarray(p, float)) + a[:3, 3]


def _mask_hash(m: np.ndarray, affine: np.ndarray) -> str:
    """SHA-256 of the mask bits, its shape and the affine."""
    h = hashlib.sha256()
    # hash the bits in memory order (NIfTI arrays are Fortran-ordered: no 125 MB copy),
    # with the order in the key so a transposed twin never shares an entry
    order = "F" if (m.flags.f_contiguous and not m.flags.c_contiguous) else "C"
    h.update(repr((tuple(m.shape), order)).encode())
    h.update(np.packbits(m.ravel(order="K" if order == "F" else "C")).tobytes())
    h.update(np.round(np.asarray(affine, float) * 1e9).astype("<i8").tobytes())
    return h.hexdigest()


def _index_box(m: np.ndarray, source: str) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = [], []
    for ax in range(3):
        other = tuple(a for a in range(3) if a != ax)
        nz = np.flatnonzero(m.any(axis=other))
        if not len(nz):
            raise ValueError(f"{source}: the structure has no voxels")
        lo.append(nz[0])
        hi.append(nz[-1])
    return np.array(lo), np.array(hi)


@dataclass(frozen=True, eq=False)
class VoxelMask:
    """One structure of a label map: its voxels and where they are.

    Attributes
    ----------
    mask : (I, J, K) bool
        True inside the structure. With ``lazy`` given, pass None: the voxels are read on
        first access (see the module docstring).
    affine : (4, 4) float
        Voxel index (i, j, k, 1) -> anatomy frame, metres. Its 3x3 part must have orthogonal
        columns (any voxel sizes, rotations and flips; no shear).
    source : str
        File and label it came from.
    lazy : MaskSource or None
        The file and label the voxels come from (their facts are memoised under it).
    """

    mask: np.ndarray
    affine: np.ndarray
    source: str = "<memory>"
    lazy: MaskSource | None = field(default=None, repr=False)

    def __post_init__(self):
        if self.mask is None:
            if self.lazy is None:
                raise ValueError("a VoxelMask needs a mask or a lazy source")
            if len(self.lazy.shape) != 3:
                raise ValueError(f"mask must be 3-D, the file has shape {self.lazy.shape}")
            object.__delattr__(self, "mask")     # read on first access (__getattr__)
        else:
            m = np.asarray(self.mask)
            if m.ndim != 3 or m.dtype != bool:
                raise ValueError(f"mask must be a 3-D bool array, got {m.dtype} {m.shape}")
        a = np.asarray(self.affine, float)
        if a.shape != (4, 4) or not np.all(np.isfinite(a)):
            raise ValueError("affine must be a finite (4, 4) matrix")
        cols = a[:3, :3]
        gram = cols.T @ cols
        off = gram - np.diag(np.diag(gram))
        if np.max(np.abs(off)) > 1e-6 * np.max(np.diag(gram)):
            raise ValueError(f"{self.source}: voxel axes are not orthogonal (sheared volume): "
                             "resample the label map onto an orthogonal grid")

    def __getattr__(self, name: str):
        lazy = self.__dict__.get("lazy")
        if name != "mask" or lazy is None:
            raise AttributeError(name)
        m = lazy.load()
        if not isinstance(m, np.ndarray):
            raise TypeError(f"{self.source}: the mask source gave {type(m).__name__}")
        if m.shape != lazy.shape or m.dtype != bool:
            raise ValueError(f"{self.source}: read {m.dtype} {m.shape}, the header said "
                             f"{lazy.shape}")
        facts = self.__dict__.get("_facts")
        if facts is not None and facts.get("memo") and \
                _mask_hash(m, self.affine) != facts["content_hash"]:
            raise ValueError(f"{self.source}: the label map's voxels differ from the ones its "
                             f"cached facts were made from; delete {_cache_dir('labels')} and "
                             "load the scenario again")
        object.__setattr__(self, "mask", m)
        return m

    def moved(self, affine: np.ndarray, source: str | None = None) -> VoxelMask:
        """The same voxels with another affine (units, registration); a lazy mask stays
        lazy."""
        src = self.source if source is None else source
        if "mask" not in self.__dict__ and self.lazy is not None:
            return VoxelMask.from_source(self.lazy, affine, src)
        return VoxelMask(self.mask, affine, src, self.lazy)

    @classmethod
    def from_source(cls, lazy: MaskSource, affine: np.ndarray, source: str) -> VoxelMask:
        """A mask whose voxels are read from ``lazy`` on first use."""
        return cls(None, affine, source, lazy)  # type: ignore[arg-type]

    @cached_property
    def _facts(self) -> dict[str, Any]:
        """Content hash, voxel box and count: a lazy mask's from the memo when it has them
        (no voxels read), else from the voxels (then memoised)."""
        path = None
        if self.lazy is not None:
            key = repr((self.lazy.key, np.round(np.asarray(self.affine, float) * 1e9)
                        .astype(np.int64).tolist(), MASK_MEMO_VERSION))
            path = _cache_dir("labels") / f"{hashlib.sha256(key.encode()).hexdigest()[:32]}.json"
            try:
                d = json.loads(path.read_text())
                return {"content_hash": str(d["content_hash"]), "voxels": int(d["voxels"]),
                        "index_box": (np.array(d["index_box"][0], int),
                                      np.array(d["index_box"][1], int)), "memo": True}
            except FileNotFoundError:
                pass
            except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
                log.warning("label memo %s unreadable (%s): reading the voxels", path, exc)
        m = self.mask
        facts: dict[str, Any] = {"content_hash": _mask_hash(m, self.affine),
                 "index_box": _index_box(m, self.source), "voxels": int(np.count_nonzero(m)),
                 "memo": False}
        if path is not None:
            doc = {"content_hash": facts["content_hash"], "voxels": facts["voxels"],
                   "index_box": [facts["index_box"][0].tolist(),
                                 facts["index_box"][1].tolist()]}
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                atomic_write(path, json.dumps(doc).encode(), durable=False)
            except OSError as exc:
                log.info("label memo %s not written (%s)", path, exc)
        return facts

    @property
    def voxel_count(self) -> int:
        """Number of voxels in the structure."""
        return self._facts["voxels"]

    @cached_property
    def spacing(self) -> np.ndarray:
        """(3,) float, m: voxel size along i, j, k."""
        return np.linalg.norm(np.asarray(self.affine, float)[:3, :3], axis=0)

    @property
    def content_hash(self) -> str:
        """SHA-256 of the mask bits, its shape and the affine: the cache key."""
        return self._facts["content_hash"]

    @property
    def index_box(self) -> tuple[np.ndarray, np.ndarray]:
        """First and last voxel index (inclusive) holding the structure, per axis."""
        return self._facts["index_box"]

    @cached_property
    def bounds(self) -> np.ndarray:
        """(2, 3) float, m: bounding box of the structure's voxels (their cubes, not centres)."""
        lo, hi = self.index_box
        corners = np.array([[x, y, z] for x in (lo[0] - 0.5, hi[0] + 0.5)
                            for y in (lo[1] - 0.5, hi[1] + 0.5)
                            for z in (lo[2] - 0.5, hi[2] + 0.5)])
        w = self.to_world(corners)
        return np.array([w.min(0), w.max(0)])

    def to_world(self, ijk: np.ndarray) -> np.ndarray:
        """(n, 3) voxel index coordinates -> (n, 3) anatomy points, m."""
        return _affine_apply(np.asarray(self.affine, float), ijk)

    def to_index(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) anatomy points (m) -> (n, 3) fractional voxel indices."""
        return _affine_apply(np.linalg.inv(np.asarray(self.affine, float)), points)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool: points (n, 3, m) in a voxel of the structure (nearest voxel; outside
        the volume counts as outside): the label map's point-in-structure rule."""
        idx = np.rint(self.to_index(points)).astype(np.int64)
        lo, hi = self.index_box       # no voxel of the structure beyond its box
        ok = np.all((idx >= lo) & (idx <= hi), axis=1)
        out = np.zeros(len(idx), bool)
        if ok.any():
            i = idx[ok]
            out[ok] = self.mask[i[:, 0], i[:, 1], i[:, 2]]
        return out

    @cached_property
    def _face_tree(self):
        """KD-tree of the centres of the voxel faces between the structure and the rest
        (the staircase surface), anatomy frame."""
        from scipy.spatial import cKDTree

        lo, hi = self.index_box
        crop = np.pad(self.mask[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1, lo[2]:hi[2] + 1], 1)
        pts = []
        for ax in range(3):
            a = np.swapaxes(crop, 0, ax)
            diff = np.nonzero(a[1:] != a[:-1])
            ijk = np.stack(diff, 1).astype(float)
            ijk[:, 0] += 0.5
            ijk[:, [0, ax]] = ijk[:, [ax, 0]]
            pts.append(ijk)
        ijk = np.concatenate(pts) - 1.0 + lo
        return cKDTree(self.to_world(ijk))

    def staircase_distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (positive outside, m) to the nearest voxel-face centre of the
        structure's boundary and that centre: the slow exact method beside the grid, used
        outside the grid's box (within half a face diagonal of the staircase surface).

        Returns
        -------
        d : (n,) float, m;  closest : (n, 3) float, m
        """
        p = np.asarray(points, float)
        dist, i = self._face_tree.query(p, workers=2)
        closest = self._face_tree.data[i]
        return np.where(self.contains(p), -dist, dist), np.array(closest)

    def surface(self, cache: Path | str | None | bool = None) -> tuple[np.ndarray, np.ndarray]:
        """Closed surface for views (marching cubes at 0.5 of the cropped mask), cached by
        content hash in ``cache_dir("mesh")``.

        Returns
        -------
        vertices : (n, 3) float, m, anatomy frame;  faces : (m, 3) int64, outward
        """
        key = self.content_hash[:32]
        path = None
        if cache is not False:
            folder = Path(cache) if cache is not None else _cache_dir("mesh")
            path = folder / f"{key}.npz"
            if path.is_file():
                try:
                    with np.load(path) as z:
                        return z["vertices"], z["faces"]
                except (OSError, ValueError, KeyError) as exc:
                    log.warning("mesh cache entry %s unreadable (%s): rebuilding", path, exc)
        v, f = _marching_cubes(self)
        if path is not None:
            buf = io.BytesIO()
            np.savez(buf, vertices=v, faces=f)
            try:
                atomic_write(path, buf.getvalue(), durable=False)
            except OSError as exc:
                log.info("mesh cache %s not written (%s)", path, exc)
        return v, f


def _marching_cubes(vm: VoxelMask) -> tuple[np.ndarray, np.ndarray]:
    from skimage.measure import marching_cubes

    lo, hi = vm.index_box
    crop = vm.mask[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1, lo[2]:hi[2] + 1]
    verts, faces, _, _ = marching_cubes(np.pad(crop, 1).astype(np.float32), level=0.5)
    verts = vm.to_world(verts - 1.0 + lo)
    faces = faces.astype(np.int64)
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    if np.einsum("ij,ij->i", a, np.cross(b, c)).sum() < 0:
        faces = faces[:, ::-1].copy()
    return verts, faces


# ------------------------------------------------------------------------ lattice distances
def _edt(mask: np.ndarray, spacing: np.ndarray) -> np.ndarray:
    """Distance (float32, m) from each True voxel to the nearest False voxel centre (0 on
    False voxels); the ``edt`` package when installed (several times faster), else scipy."""
    try:
        import edt as _edt_pkg
    except ImportError:  # optional accelerator
        _edt_pkg = None
    if _edt_pkg is not None:
        return _edt_pkg.edt(np.ascontiguousarray(mask, dtype=np.uint8),
                            anisotropy=tuple(float(s) for s in spacing),
                            black_border=False, parallel=2).astype(np.float32, copy=False)
    from scipy import ndimage

    return ndimage.distance_transform_edt(mask, sampling=spacing).astype(np.float32)


def _central_gradient(a: np.ndarray, idx, h: np.ndarray) -> np.ndarray:
    """(n, 3) central differences of ``a`` at the voxels ``idx`` (index arrays, none on the
    array's border), per metre."""
    g = np.empty((len(idx[0]), 3), np.float32)
    for ax in range(3):
        up, dn = list(idx), list(idx)
        up[ax] = idx[ax] + 1
        dn[ax] = idx[ax] - 1
        g[:, ax] = (a[tuple(up)] - a[tuple(dn)]) / (2.0 * h[ax])
    return g


def lattice_signed_distance(mask: np.ndarray, spacing, *, band: float | None = None,
                            refine: bool = True) -> np.ndarray:
    """Signed distance of every voxel centre to the mask's surface, positive OUTSIDE, m.

    Parameters
    ----------
    mask : (I, J, K) bool
        Voxels beyond the array count as outside.
    spacing : (3,) float, m
        Voxel size per axis (anisotropic allowed).
    band : float or None, m
        Values beyond +-band may be clipped to it (None: no clipping).
    refine : bool
        Apply the sub-voxel correction near the surface (False: transform only; kept as the
        baseline the tests compare against).

    Returns
    -------
    (I, J, K) float32, m
    """
    from scipy import ndimage
    from scipy.special import ndtri

    h = np.asarray(spacing, float)
    padded = np.pad(mask, 1)  # the file's edge is a boundary (outside beyond it)
    d_out = _edt(~padded, h)
    d_in = _edt(padded, h)
    # the surface runs half way between unlike voxel centres: less half a voxel (the mean
    # spacing: the direction to the nearest unlike voxel is not known without a feature
    # transform; near the surface the sub-voxel step below takes over)
    half = np.float32(0.5 * float(h.mean()))
    sl = (slice(1, -1),) * 3
    d_out = d_out[sl]
    d_in = d_in[sl]
    sd = np.where(mask, d_in, d_out)
    sd -= half
    np.maximum(sd, 0.0, out=sd)
    np.negative(sd, out=sd, where=mask)
    del d_out, d_in
    if refine:
        near_w = NEAR_VOXELS * float(h.max())
        near = np.abs(sd) <= near_w
        idx = np.nonzero(near)
        if len(idx[0]):
            phi = ndimage.gaussian_filter(padded.astype(np.float32), SMOOTH_VOXELS,
                                          mode="constant", truncate=3.0)
            ii = [a + 1 for a in idx]
            p0 = phi[tuple(ii)]
            grad = _central_gradient(phi, ii, h)
            del phi
            gn = np.linalg.norm(grad, axis=1)
            ok = (gn > 1e-9) & (p0 > 0.02) & (p0 < 0.98)
            n = grad[ok] / gn[ok, None]
            sigma_n = np.sqrt(((n * (SMOOTH_VOXELS * h)) ** 2).sum(1))
            # phi rises inward: inside (phi > 0.5) is negative distance
            sub = -(sigma_n * ndtri(p0[ok].astype(np.float64))).astype(np.float32)
            vals = sd[idx]
            # where the plane model and the transform disagree by more than half a voxel
            # (edges, corners, thin parts) the transform's value is kept
            agree = np.abs(sub - vals[ok]) <= 0.5 * float(h.min())
            cur = vals[ok]
            cur[agree] = sub[agree]
            vals[ok] = cur
            sd[idx] = vals
    if band is not None:
        np.clip(sd, -band, band, out=sd)
    return sd


def voxel_distance_grid(name: str, vm: VoxelMask, lo: np.ndarray, hi: np.ndarray, *,
                        positive_inside: bool, spacing: float, band: float):
    """The :class:`~tacter_ctrl.anatomy.sdf.DistanceGrid` of a label-map structure over the
    box [lo, hi] (m): the lattice distance (cropped to the box's voxels plus the band)
    resampled trilinearly onto the product grid; positive on the allowed side, +-band."""
    from scipy import ndimage

    from tacter_ctrl.anatomy.sdf import DistanceGrid, grid_box

    origin, shape = grid_box(lo, hi, spacing)
    upper = origin + spacing * (np.array(shape) - 1)
    # voxel index box covering the grid box plus the band, clipped to the structure's reach
    corners = np.array([[x, y, z] for x in (origin[0], upper[0]) for y in (origin[1], upper[1])
                        for z in (origin[2], upper[2])])
    ci = vm.to_index(corners)
    pad = np.ceil(band / vm.spacing).astype(int) + 2
    i0 = np.floor(ci.min(0)).astype(int) - pad
    i1 = np.ceil(ci.max(0)).astype(int) + pad
    slo, shi = vm.index_box
    i0 = np.maximum(i0, slo - pad)
    i1 = np.minimum(i1, shi + pad)
    sign = -1.0 if positive_inside else 1.0
    outside_val = np.float32(sign * band)  # far from the structure (or beyond the file)
    if np.any(i1 < i0):
        values = np.full(shape, outside_val, np.float32)
        return DistanceGrid(name, origin, float(spacing), values, float(band),
                            bool(positive_inside))
    crop = np.zeros(tuple(int(x) for x in i1 - i0 + 1), bool)
    src_lo = np.maximum(i0, 0)
    src_hi = np.minimum(i1, np.array(vm.mask.shape) - 1)
    if np.all(src_hi >= src_lo):
        crop[tuple(slice(a - b, c - b + 1) for a, b, c in zip(src_lo, i0, src_hi,
                                                                strict=True))] = \
            vm.mask[tuple(slice(a, c + 1) for a, c in zip(src_lo, src_hi, strict=True))]
    t0 = time.perf_counter()
    sd = lattice_signed_distance(crop, vm.spacing, band=band)
    t1 = time.perf_counter()
    if sign < 0:
        np.negative(sd, out=sd)
    inv = np.linalg.inv(np.asarray(vm.affine, float))
    mat = inv[:3, :3] * spacing
    offset = inv[:3, :3] @ origin + inv[:3, 3] - i0
    diag = np.allclose(mat, np.diag(np.diag(mat)), atol=1e-12 * np.abs(mat).max())
    values = ndimage.affine_transform(sd, np.diag(mat) if diag else mat, offset=offset,
                                      output_shape=tuple(shape), output=np.float32, order=1,
                                      mode="constant", cval=float(outside_val), prefilter=False)
    log.debug("%s: lattice %s %.1f s, resample %s %.1f s", name, sd.shape, t1 - t0, shape,
              time.perf_counter() - t1)
    return DistanceGrid(name, origin, float(spacing), values, float(band),
                        bool(positive_inside))


def cached_voxel_grid(name: str, vm: VoxelMask, lo: np.ndarray, hi: np.ndarray, *,
                      positive_inside: bool, spacing: float, band: float,
                      cache: Path | str | None | bool = None):
    """:func:`voxel_distance_grid` through the distance-grid cache (key: the mask's content
    hash, this module's version and the grid parameters). Returns (grid, cache hit)."""
    from tacter_ctrl.anatomy.sdf import cached_build

    def build():
        return voxel_distance_grid(name, vm, lo, hi, positive_inside=positive_inside,
                                   spacing=spacing, band=band)

    return cached_build(name, f"{vm.content_hash}:voxel{VOXEL_SDF_VERSION}", lo, hi, build,
                        positive_inside=positive_inside, spacing=spacing, band=band,
                        cache=cache)

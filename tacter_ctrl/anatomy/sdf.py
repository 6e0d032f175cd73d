"""Signed-distance grids of closed meshes: build (narrow band), cache on disk, interpolate.

A :class:`DistanceGrid` samples the signed distance of one structure on a regular grid
(default spacing 0.25 mm) over a box, saturated at +-``band`` (default 5 mm): a stored
magnitude of ``band`` means "at least band". Values are positive on the side the robot may
occupy: OUTSIDE a solid (wall, critical, target region) and INSIDE a free-space lumen.

Build: exact distances on a coarse grid (stride 4) decide which coarse cells can hold
|d| < band (1-Lipschitz bound); only the fine nodes of those cells are computed exactly (libigl
AABB tree when installed, else trimesh; pseudonormal sign on watertight meshes, winding
number otherwise), the rest are set to +-band. Grids are
cached as ``.npz`` (parameters) + ``.npy`` (values, memory-mapped on load) in
``$TACTER_CACHE_DIR/sdf`` (default ``~/.cache/tacter/sdf``) under a key made
of the mesh content hash and the grid parameters.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tacter_ctrl.fileio import atomic_write
from tacter_ctrl.fileio import cache_dir as _cache_dir

SDF_VERSION = 1
DEFAULT_SPACING = 0.25e-3
DEFAULT_BAND = 5e-3
_COARSE = 4
_CHUNK = 1_000_000

log = logging.getLogger(__name__)
#: what a person waiting should hear (the CLI prints its INFO records on stderr)
progress_log = logging.getLogger("tacter.progress")


def cache_dir() -> Path:
    """Distance-grid cache folder: ``$TACTER_CACHE_DIR/sdf`` or ``~/.cache/tacter/sdf``
    (the product's one cache rule, :func:`tacter_ctrl.fileio.cache_dir`)."""
    return _cache_dir("sdf")


class RegularGrid:
    """Values on a regular 3-D grid and their trilinear interpolation: the one grid class of
    the product (distance grids, the combined slack grid).

    Subclasses provide ``origin`` ((3,) float, m, position of node (0, 0, 0)), ``spacing``
    (float, m, the same on every axis) and ``values`` ((nx, ny, nz) float, node (i, j, k) at
    ``origin + spacing * (i, j, k)``).
    """

    origin: np.ndarray
    spacing: float
    values: np.ndarray

    @property
    def shape(self) -> tuple[int, int, int]:
        """Number of nodes per axis."""
        return tuple(self.values.shape)

    @property
    def upper(self) -> np.ndarray:
        """(3,) float, m: position of the last node."""
        return self.origin + self.spacing * (np.array(self.values.shape) - 1)

    @property
    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Node coordinates per axis, m (for e.g. ``casadi.interpolant``, with values
        flattened in Fortran order)."""
        return tuple(self.origin[a] + self.spacing * np.arange(self.values.shape[a])
                     for a in range(3))

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool: which points (n, 3, m) lie inside the grid box."""
        f = (np.asarray(points, float) - self.origin) / self.spacing
        return np.all((f >= 0.0) & (f <= np.array(self.values.shape) - 1), axis=1)

    def interpolate(self, points: np.ndarray, gradient: bool = False,
                    outside: float | None = None):
        """Trilinear interpolation of the grid.

        Parameters
        ----------
        points : (n, 3) float, m, anatomy frame
            Points outside the box are clamped to it (check :meth:`contains` first) unless
            ``outside`` is given.
        gradient : bool
            Also return the gradient of the trilinear interpolant.
        outside : float or None
            Value (gradient 0) at points outside the box, instead of clamping.

        Returns
        -------
        d : (n,) float, m
        grad : (n, 3) float, only when ``gradient``
        """
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points must have shape (n, 3), got {p.shape}")
        shape = np.array(self.values.shape)
        f = (p - self.origin) * (1.0 / self.spacing)
        out_box = None
        if outside is not None:
            out_box = ~np.all((f >= 0.0) & (f <= shape - 1), axis=1)
        np.clip(f, 0.0, shape - 1, out=f)
        i0 = np.minimum(f.astype(np.intp), shape - 2)
        t = f - i0
        v = self.values
        sx, sy = shape[1] * shape[2], shape[2]
        base = i0[:, 0] * sx + i0[:, 1] * sy + i0[:, 2]
        flat = v.reshape(-1)
        c000 = flat[base]
        c001 = flat[base + 1]
        c010 = flat[base + sy]
        c011 = flat[base + sy + 1]
        c100 = flat[base + sx]
        c101 = flat[base + sx + 1]
        c110 = flat[base + sx + sy]
        c111 = flat[base + sx + sy + 1]
        tx, ty, tz = t[:, 0], t[:, 1], t[:, 2]
        c00 = c000 + (c001 - c000) * tz
        c01 = c010 + (c011 - c010) * tz
        c10 = c100 + (c101 - c100) * tz
        c11 = c110 + (c111 - c110) * tz
        c0 = c00 + (c01 - c00) * ty
        c1 = c10 + (c11 - c10) * ty
        d = c0 + (c1 - c0) * tx
        if out_box is not None and out_box.any():
            d[out_box] = outside
        if not gradient:
            return d
        gx = c1 - c0
        gy = (c01 - c00) * (1 - tx) + (c11 - c10) * tx
        gz0 = (c001 - c000) * (1 - ty) + (c011 - c010) * ty
        gz1 = (c101 - c100) * (1 - ty) + (c111 - c110) * ty
        gz = gz0 * (1 - tx) + gz1 * tx
        grad = np.stack([gx, gy, gz], axis=1) * (1.0 / self.spacing)
        if out_box is not None:
            grad[out_box] = 0.0
        return d, grad


@dataclass(frozen=True, eq=False)
class DistanceGrid(RegularGrid):
    """Signed distance of one structure sampled on a regular grid.

    Attributes
    ----------
    name : str
        Structure name.
    origin : (3,) float, m, anatomy frame
        Position of node (0, 0, 0).
    spacing : float, m
        Node spacing (same on every axis).
    values : (nx, ny, nz) float32, m
        Signed distance at the nodes, positive on the allowed side, saturated at +-band.
        Node (i, j, k) is at ``origin + spacing * (i, j, k)``.
    band : float, m
        Saturation magnitude.
    positive_inside : bool
        True for free space (inside is allowed), False for solids.
    """

    name: str
    origin: np.ndarray
    spacing: float
    values: np.ndarray
    band: float
    positive_inside: bool


def exact_signed_distance(vertices: np.ndarray, faces: np.ndarray,
                          points: np.ndarray, *, watertight: bool | None = None) -> np.ndarray:
    """Exact signed distance, positive OUTSIDE the closed mesh, m.

    Uses libigl's AABB tree when installed, else trimesh. The sign comes from the
    angle-weighted pseudonormal of the closest feature on a watertight mesh (exact there, and
    the cheapest: one tree query a point) and from the winding number otherwise (robust to
    holes, about 10x slower on large meshes).

    Parameters
    ----------
    vertices : (v, 3) float, m;  faces : (f, 3) int;  points : (n, 3) float, m
    watertight : bool or None
        Whether the mesh is closed and consistently oriented (None: check it).
    """
    points = np.ascontiguousarray(points, dtype=float)
    out = np.empty(len(points))
    try:
        import igl
    except ImportError:  # optional accelerator: fall back to trimesh
        igl = None
    if igl is not None:
        v = np.ascontiguousarray(vertices, dtype=float)
        f = np.ascontiguousarray(faces, dtype=np.int64)
        if watertight is None:
            watertight = _is_watertight(v, f)
        sign = (igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL if watertight
                else igl.SIGNED_DISTANCE_TYPE_WINDING_NUMBER)
        for a in range(0, len(points), _CHUNK):
            out[a:a + _CHUNK] = igl.signed_distance(points[a:a + _CHUNK], v, f,
                                                    sign_type=sign)[0]
        return out
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    for a in range(0, len(points), _CHUNK):
        out[a:a + _CHUNK] = -trimesh.proximity.signed_distance(mesh, points[a:a + _CHUNK])
    return out


def _is_watertight(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Closed, edge-manifold and consistently wound (every directed edge once, reversed once)."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    return bool(mesh.is_watertight and mesh.is_winding_consistent)


def inside_mesh(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(n,) bool: points strictly inside a closed mesh: the product's one point-in-mesh rule.

    The generalised winding number (libigl; trimesh's ray test without it) is robust for
    points on grid lines through vertices and edges, where ray casting double-counts.

    Parameters
    ----------
    vertices : (v, 3) float, m;  faces : (f, 3) int;  points : (n, 3) float, m
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {p.shape}")
    try:
        import igl
    except ImportError:  # optional accelerator
        import trimesh

        return np.asarray(trimesh.Trimesh(vertices, faces, process=False).contains(p), bool)
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    return np.abs(np.asarray(igl.winding_number(v, f, p)).ravel()) > 0.5


def grid_box(lo: np.ndarray, hi: np.ndarray, spacing: float) -> tuple[np.ndarray, tuple]:
    """Origin and node counts of the grid covering [lo, hi]; counts are 4k + 1."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    cells = np.maximum(np.ceil((hi - lo) / spacing / _COARSE - 1e-9).astype(int), 1) * _COARSE
    return lo.copy(), tuple(int(c) + 1 for c in cells)


def build_grid(name: str, vertices: np.ndarray, faces: np.ndarray, lo: np.ndarray,
               hi: np.ndarray, *, positive_inside: bool, spacing: float = DEFAULT_SPACING,
               band: float = DEFAULT_BAND) -> DistanceGrid:
    """Build the narrow-band distance grid of a closed mesh over the box [lo, hi] (m)."""
    origin, shape = grid_box(lo, hi, spacing)
    shape_a = np.array(shape)
    sign = -1.0 if positive_inside else 1.0
    watertight = _is_watertight(np.asarray(vertices, float), np.asarray(faces))
    # 1. coarse nodes (stride 4), exact
    cshape = (shape_a - 1) // _COARSE + 1
    cpts = _lattice(origin, _COARSE * spacing, cshape)
    cd = exact_signed_distance(vertices, faces, cpts,
                               watertight=watertight).reshape(tuple(cshape))
    # 2. coarse cells that may hold |d| < band (Lipschitz: |d| >= min corner |d| - half diag)
    a = np.abs(cd)
    cmin = a[:-1, :-1, :-1]
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                cmin = np.minimum(cmin, a[dx:dx + cshape[0] - 1, dy:dy + cshape[1] - 1,
                                          dz:dz + cshape[2] - 1])
    half_diag = _COARSE * spacing * np.sqrt(3.0) / 2.0
    active = cmin - half_diag <= band
    # 3. fine nodes: saturated everywhere, sign from the nearest coarse node
    near = [np.minimum((np.arange(n) + _COARSE // 2) // _COARSE, cn - 1)
            for n, cn in zip(shape, cshape, strict=True)]
    csign = np.where(cd[np.ix_(*near)] < 0, -1.0, 1.0).astype(np.float32)
    values = (np.float32(sign * band) * csign).ravel()
    # 4. exact values at the nodes of active cells (the fine nodes of a cell, both faces)
    rep = np.repeat(np.repeat(np.repeat(active, _COARSE, 0), _COARSE, 1), _COARSE, 2)
    mask = np.zeros(shape, dtype=bool)
    m = rep.shape
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                mask[dx:dx + m[0], dy:dy + m[1], dz:dz + m[2]] |= rep
    flat = np.flatnonzero(mask)
    if len(flat):
        ijk = np.empty((len(flat), 3))
        ijk[:, 0], rest = np.divmod(flat, shape[1] * shape[2])
        ijk[:, 1], ijk[:, 2] = np.divmod(rest, shape[2])
        pts = origin + spacing * ijk
        d = exact_signed_distance(vertices, faces, pts, watertight=watertight)
        values[flat] = np.clip(sign * d, -band, band)
    return DistanceGrid(name, origin, float(spacing), values.reshape(shape), float(band),
                        bool(positive_inside))


def _lattice(origin: np.ndarray, step: float, counts) -> np.ndarray:
    """(prod(counts), 3) node positions of a regular lattice, C order (x slowest)."""
    axes = [origin[a] + step * np.arange(counts[a]) for a in range(3)]
    out = np.empty((int(np.prod(counts)), 3))
    grid = out.reshape(*(int(c) for c in counts), 3)
    grid[..., 0] = axes[0][:, None, None]
    grid[..., 1] = axes[1][None, :, None]
    grid[..., 2] = axes[2][None, None, :]
    return out


def grid_key(content_hash: str, lo: np.ndarray, hi: np.ndarray, spacing: float, band: float,
             positive_inside: bool) -> str:
    """Cache key: mesh content hash + grid parameters + format version."""
    h = hashlib.sha256()
    h.update(content_hash.encode())
    h.update(np.round(np.concatenate([lo, hi]) / spacing * 1e3).astype("<i8").tobytes())
    h.update(repr((round(spacing, 12), round(band, 12), positive_inside, SDF_VERSION)).encode())
    return h.hexdigest()[:32]


def cached_grid(name: str, vertices: np.ndarray, faces: np.ndarray, content_hash: str,
                lo: np.ndarray, hi: np.ndarray, *, positive_inside: bool,
                spacing: float = DEFAULT_SPACING, band: float = DEFAULT_BAND,
                cache: Path | str | None | bool = None) -> tuple[DistanceGrid, bool]:
    """Load the grid from the cache or build and store it.

    Parameters
    ----------
    cache : Path, str, None or False
        Folder; ``None`` means :func:`cache_dir`; ``False`` disables caching.

    Returns
    -------
    grid : DistanceGrid
    hit : bool
        True when it came from the cache.
    """
    def build() -> DistanceGrid:
        return build_grid(name, vertices, faces, lo, hi, positive_inside=positive_inside,
                          spacing=spacing, band=band)

    return cached_build(name, content_hash, lo, hi, build, positive_inside=positive_inside,
                        spacing=spacing, band=band, cache=cache)


def cached_build(name: str, content_hash: str, lo: np.ndarray, hi: np.ndarray, build, *,
                 positive_inside: bool, spacing: float, band: float,
                 cache: Path | str | None | bool = None) -> tuple[DistanceGrid, bool]:
    """Load the grid keyed by ``content_hash`` and the grid parameters from the cache, or
    make it with ``build()`` (a callable returning the :class:`DistanceGrid`) and store it:
    the one cache of meshes' and label maps' grids (one builder per entry)."""
    key = grid_key(content_hash, lo, hi, spacing, band, positive_inside)
    if cache is False:
        return build(), False
    folder = Path(cache) if cache is not None else cache_dir()
    path = folder / f"{key}.npz"
    grid = _load_cached(name, path)
    if grid is not None:
        return grid, True
    # one builder per entry: processes sharing the cache (pool workers, test workers) wait
    # for the first instead of building the same grid again
    with _entry_lock(folder, key):
        grid = _load_cached(name, path)
        if grid is not None:
            return grid, True
        shape = np.ceil((np.asarray(hi) - np.asarray(lo)) / spacing).astype(int) + 1
        progress_log.info("building the distance grid of %s (%d x %d x %d points; first use of "
                          "this scene, later runs load it from %s)", name, *shape, folder)
        grid = build()
        # values as a plain .npy beside the .npz (memory-mapped on load: a 100 M-node label
        # map grid reloads in milliseconds, not seconds); the .npz is written last, so its
        # presence marks a complete entry
        vbuf = io.BytesIO()
        np.save(vbuf, np.ascontiguousarray(grid.values, dtype=np.float32))
        buf = io.BytesIO()
        np.savez(buf, origin=grid.origin, spacing=grid.spacing, band=grid.band,
                 positive_inside=grid.positive_inside)
        try:
            atomic_write(path.with_suffix(".npy"), vbuf.getvalue(), durable=False)
            atomic_write(path, buf.getvalue(), durable=False)  # a cache: rebuilt if lost
        except OSError as exc:
            log.info("distance-grid cache %s not written (%s): kept in memory only", path, exc)
    return grid, False


def _load_cached(name: str, path: Path) -> DistanceGrid | None:
    """The cached grid at ``path``, or None when absent or unreadable (then rebuilt)."""
    if not path.is_file():
        return None
    try:
        with np.load(path) as z:
            if "values" in z:  # entries written before the values moved to a .npy
                values = z["values"].astype(np.float32)
            else:
                values = np.load(path.with_suffix(".npy"), mmap_mode="r")
                if values.dtype != np.float32 or values.ndim != 3:
                    raise ValueError(f"values are {values.dtype} {values.shape}")
            return DistanceGrid(name, z["origin"], float(z["spacing"]), values,
                                float(z["band"]), bool(z["positive_inside"]))
    except (OSError, ValueError, KeyError) as exc:
        log.warning("distance-grid cache entry %s unreadable (%s): rebuilding it", path, exc)
        return None


@contextlib.contextmanager
def _entry_lock(folder: Path, key: str):
    """Exclusive advisory lock on one cache entry (no lock when the folder is read-only)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fh = open(folder / f"{key}.lock", "a+b")
    except OSError:
        yield
        return
    try:
        try:
            import fcntl

            fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        except (ImportError, OSError):
            pass  # no advisory locks here: at worst two processes build the same grid
        yield
    finally:
        fh.close()

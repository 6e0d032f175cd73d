"""Label-map files: 3D Slicer ``.seg.nrrd`` segmentations and NIfTI label maps.

A label map is read into a :class:`LabelVolume` (integer voxels, voxel-to-space affine, space
name, segment table). :func:`label_surface` turns one label into a closed triangle mesh with
marching cubes (scikit-image), in the volume's space and length unit.

3D Slicer ``.seg.nrrd`` keys used: ``space`` (``left-posterior-superior`` or
``right-anterior-superior``), ``space directions``, ``space origin`` and, per segment N,
``SegmentN_Name``, ``SegmentN_LabelValue`` and ``SegmentN_Layer`` (4-D files hold one layer
per axis-0 index). NIfTI world coordinates are RAS by definition (the ``qform``/``sform``).
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tacter_ctrl.anatomy.errors import ScenarioError

_NRRD_SPACES = {
    "left-posterior-superior": "LPS", "lps": "LPS",
    "right-anterior-superior": "RAS", "ras": "RAS",
}


@dataclass(frozen=True, eq=False)
class LabelVolume:
    """An integer label map with its geometry.

    Attributes
    ----------
    labels : (L, I, J, K) int
        Label values; ``L`` layers (1 for plain 3-D maps).
    affine : (4, 4) float
        Voxel index (i, j, k, 1) -> space coordinates in the file's unit (mm for Slicer/NIfTI).
    space : str
        ``"LPS"`` or ``"RAS"``.
    segments : dict[str, tuple[int, int]]
        Segment name -> (layer, label value).
    source : str
        File the volume came from.
    """

    labels: np.ndarray
    affine: np.ndarray
    space: str
    segments: dict = field(default_factory=dict)
    source: str = "<memory>"


def read_seg_nrrd(path: str | Path) -> LabelVolume:
    """Read a 3D Slicer segmentation (``.seg.nrrd``, 3-D or layered 4-D)."""
    import nrrd

    path = _existing(path)
    try:
        data, header = nrrd.read(str(path))
    except Exception as exc:
        raise ScenarioError(str(path), "", f"cannot read NRRD ({exc})") from exc
    affine, space, segments, layered = _nrrd_geometry(header, path, data.ndim)
    return LabelVolume(np.asarray(data if layered else data[None]), affine, space, segments,
                       str(path))


def _nrrd_geometry(header: dict, path: Path, ndim: int
                   ) -> tuple[np.ndarray, str, dict[str, tuple[int, int]], bool]:
    """Affine, space, segment table and whether the data are layered (4-D) from an NRRD
    header; the data's dimension ``ndim``."""
    space_name = str(header.get("space", "left-posterior-superior")).lower()
    if space_name not in _NRRD_SPACES:
        raise ScenarioError(str(path), "space", f"unsupported NRRD space {space_name!r}: "
                            "use left-posterior-superior or right-anterior-superior")
    try:
        directions = np.asarray(header.get("space directions"), dtype=float)
    except (TypeError, ValueError):
        directions = np.zeros(0)
    if directions.ndim != 2:
        raise ScenarioError(str(path), "space directions", "missing or malformed")
    spatial_rows = np.all(np.isfinite(directions), axis=1)
    directions = directions[spatial_rows]
    layered = ndim == 4 and spatial_rows.sum() == 3 and not spatial_rows[0]
    if ndim != 3 and not layered:
        raise ScenarioError(str(path), "", f"expected a 3-D or layered 4-D label map, got "
                            f"sizes {list(header.get('sizes', []))}")
    try:
        origin = np.asarray(header.get("space origin", np.zeros(3)), dtype=float)
    except (TypeError, ValueError):
        origin = np.zeros(0)
    if directions.shape != (3, 3) or origin.shape != (3,):
        raise ScenarioError(str(path), "space directions", "expected three 3-vectors and a "
                            "3-vector 'space origin'")
    affine = np.eye(4)
    affine[:3, :3] = directions.T
    affine[:3, 3] = origin
    _check_affine(affine, path, "the NRRD header's 'space directions' / 'space origin'")
    segments: dict[str, tuple[int, int]] = {}
    i = 0
    while f"Segment{i}_Name" in header or f"Segment{i}_ID" in header:
        name = str(header.get(f"Segment{i}_Name", header.get(f"Segment{i}_ID")))
        value = int(header.get(f"Segment{i}_LabelValue", i + 1))
        layer = int(header.get(f"Segment{i}_Layer", 0))
        segments[name] = (layer, value)
        i += 1
    return affine, _NRRD_SPACES[space_name], segments, layered


def read_nifti_labels(path: str | Path, label_table: str | Path | None = None) -> LabelVolume:
    """Read a NIfTI label map (world coordinates RAS) with an optional label table file."""
    import nibabel as nib

    path = _existing(path)
    try:
        img = nib.load(str(path))
        data = np.asarray(img.dataobj)
    except Exception as exc:
        raise ScenarioError(str(path), "", f"cannot read NIfTI ({exc})") from exc
    if data.ndim == 4 and data.shape[3] == 1:
        data = data[..., 0]
    if data.ndim != 3:
        raise ScenarioError(str(path), "", f"expected a 3-D label map, got shape {data.shape}")
    if np.issubdtype(data.dtype, np.floating):
        if not np.all(np.isfinite(data)) or np.any(data != np.round(data)):
            raise ScenarioError(str(path), "", "label map holds non-integer values: save it "
                                "as an integer label map")
    segments = read_label_table(label_table) if label_table is not None else {}
    affine = np.asarray(img.affine, float)
    _check_affine(affine, path, "the NIfTI header's sform/qform (srow_x/y/z or pixdim and "
                  "quatern_*)")
    # integer maps keep their dtype (a 500^3 map as int64 is 1 GB and seconds to convert)
    labels = data if np.issubdtype(data.dtype, np.integer) else np.rint(data).astype(np.int32)
    return LabelVolume(labels[None], affine, "RAS", segments, str(path))


@dataclass(frozen=True, eq=False)
class LabelFile:
    """A label-map file known from its header; its voxels are read on demand (:meth:`read`).

    Opening a scenario reads only headers: on a cached reload the distance grids, view
    surfaces and the masks' content hashes, boxes and voxel counts (memoised under
    :attr:`stat_key`, see :class:`~tacter_ctrl.anatomy.voxel_sdf.MaskSource`) are enough.

    Attributes
    ----------
    path : Path
    affine : (4, 4) float — voxel index -> space coordinates, file unit.
    space : str — ``"LPS"`` or ``"RAS"``.
    segments : dict[str, tuple[int, int]] — segment name -> (layer, label value).
    shape : (4,) int — (layers, I, J, K).
    label_table : Path or None
    stat_key : str
        The file's identity when opened: resolved path, size, modification and change
        times (ns), inode and device. A rewrite changes it (the change time even when the
        modification time is set back).
    """

    path: Path
    affine: np.ndarray
    space: str
    segments: dict
    shape: tuple
    label_table: Path | None
    stat_key: str

    @property
    def source(self) -> str:
        """The file, as error messages name it."""
        return str(self.path)

    def read(self) -> LabelVolume:
        """All voxels (:func:`read_seg_nrrd` / :func:`read_nifti_labels`); refused when the
        file changed since it was opened."""
        if file_stat_key(self.path) != self.stat_key:
            raise ScenarioError(str(self.path), "", "the label map changed since the scenario "
                                "was loaded: load the scenario again")
        low = self.path.name.lower()
        vol = read_seg_nrrd(self.path) if low.endswith(".nrrd") else \
            read_nifti_labels(self.path, self.label_table)
        if tuple(vol.labels.shape) != tuple(self.shape):
            raise ScenarioError(str(self.path), "", f"voxels {vol.labels.shape} do not match "
                                f"the header {self.shape}: load the scenario again")
        return vol

    def mask(self, layer: int, value: int, structure: str | None = None) -> np.ndarray:
        """(I, J, K) bool: the voxels of one label (:func:`label_mask` of :meth:`read`)."""
        return label_mask(self.read(), layer, value, structure)


def file_stat_key(path: str | Path) -> str:
    """Identity of a file's current content for memos: resolved path, size, mtime and ctime
    (ns), inode, device."""
    p = Path(path).resolve()
    st = p.stat()
    return f"{p}|{st.st_size}|{st.st_mtime_ns}|{st.st_ctime_ns}|{st.st_ino}|{st.st_dev}"


def open_label_map(path: str | Path, label_table: str | Path | None = None) -> LabelFile:
    """A label map's header (``.seg.nrrd`` / ``.nrrd`` or ``.nii`` / ``.nii.gz``) without its
    voxels: geometry, segment table and the file's :func:`file_stat_key`."""
    path = _existing(path)
    key = file_stat_key(path)
    if path.name.lower().endswith(".nrrd"):
        import nrrd

        try:
            header = nrrd.read_header(str(path))
        except Exception as exc:
            raise ScenarioError(str(path), "", f"cannot read NRRD ({exc})") from exc
        sizes = tuple(int(x) for x in header.get("sizes", ()))
        affine, space, segments, layered = _nrrd_geometry(header, path, len(sizes))
        shape = sizes if layered else (1, *sizes)
    else:
        import nibabel as nib

        try:
            img = nib.load(str(path))
            shape = tuple(int(x) for x in img.shape)
        except Exception as exc:
            raise ScenarioError(str(path), "", f"cannot read NIfTI ({exc})") from exc
        if len(shape) == 4 and shape[3] == 1:
            shape = shape[:3]
        if len(shape) != 3:
            raise ScenarioError(str(path), "", f"expected a 3-D label map, got shape {shape}")
        affine = np.asarray(img.affine, float)
        _check_affine(affine, path, "the NIfTI header's sform/qform (srow_x/y/z or pixdim "
                      "and quatern_*)")
        space, shape = "RAS", (1, *shape)
        segments = read_label_table(label_table) if label_table is not None else {}
    return LabelFile(path, affine, space, segments, shape,
                     Path(label_table) if label_table is not None else None, key)


def _check_affine(affine: np.ndarray, path: Path, fix: str) -> None:
    """Refuse a voxel-to-space affine that is not finite or not invertible (a zero voxel size
    or a degenerate direction would fold the volume flat and every surface with it)."""
    m = affine[:3, :3]
    if not np.all(np.isfinite(affine)):
        raise ScenarioError(str(path), "", f"voxel-to-space affine has NaN or infinite "
                            f"entries: fix {fix}")
    scale = float(np.max(np.linalg.norm(m, axis=0))) or 1.0
    det = float(np.linalg.det(m))
    if abs(det) <= 1e-9 * scale**3:
        sizes = np.round(np.linalg.norm(m, axis=0), 6).tolist()
        raise ScenarioError(str(path), "", f"voxel-to-space affine is singular (determinant "
                            f"{det:.3g}, voxel sizes {sizes}): fix {fix}")


def read_label_table(path: str | Path) -> dict[str, tuple[int, int]]:
    """Parse a label table: one ``value name [r g b [a]]`` line per label (3D Slicer colour
    table), or ITK-SNAP label descriptions (``value r g b a vis msh "name"``); ``#`` comments.

    Returns name -> (layer 0, value).
    """
    path = _existing(path)
    table: dict[str, tuple[int, int]] = {}
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        try:
            tokens = shlex.split(line)
            value = int(tokens[0])
            name = tokens[-1] if len(tokens) >= 8 else tokens[1]
        except (ValueError, IndexError) as exc:
            raise ScenarioError(str(path), f"line {lineno}", "expected 'value name [r g b a]'"
                                ) from exc
        table[name] = (0, value)
    return table


def label_mask(volume: LabelVolume, layer: int, value: int, structure: str | None = None
               ) -> np.ndarray:
    """The voxels (bool, the volume's shape) equal to ``value`` in ``layer``; a missing layer or
    an empty label is refused naming the ``structure`` it was asked for (when given)."""
    of = "" if structure is None else f"; structure {structure!r}"
    if not 0 <= layer < volume.labels.shape[0]:
        raise ScenarioError(volume.source, "", f"segment layer {layer} does not exist (file has "
                            f"{volume.labels.shape[0]}{of})")
    mask = volume.labels[layer] == value
    if not mask.any():
        raise ScenarioError(volume.source, "", f"label value {value} has no voxels{of}: check "
                            "the label number or the segment name")
    return mask


def label_surface(volume: LabelVolume, layer: int, value: int) -> tuple[np.ndarray, np.ndarray]:
    """Closed surface of the voxels equal to ``value`` in ``layer`` (marching cubes, level 0.5).

    Returns
    -------
    vertices : (n, 3) float, file unit, volume's space
    faces : (m, 3) int, outward-facing (positive enclosed volume)
    """
    from skimage.measure import marching_cubes

    mask = label_mask(volume, layer, value)
    padded = np.pad(mask, 1).astype(np.float32)
    verts, faces, _, _ = marching_cubes(padded, level=0.5)
    verts = verts - 1.0
    verts = verts @ volume.affine[:3, :3].T + volume.affine[:3, 3]
    faces = faces.astype(np.int64)
    if _signed_volume(verts, faces) < 0:
        faces = faces[:, ::-1].copy()
    return verts, faces


def _signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _existing(path: str | Path) -> Path:
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(str(path), "", "file not found: check the path (relative paths are "
                            "resolved against the scenario file's folder)")
    return path

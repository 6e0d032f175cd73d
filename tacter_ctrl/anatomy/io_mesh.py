"""Surface mesh files (STL, OBJ, PLY): reading with 3D Slicer space headers, atomic writing.

3D Slicer writes ``SPACE=LPS`` (default since Slicer 4.11) or ``SPACE=RAS`` into the header of
the model files it exports: the 80-byte header of a binary STL, the ``solid`` line of an ASCII
STL, a ``#`` comment in OBJ and a ``comment`` line in PLY. :func:`read_mesh` finds it and
converts the vertices into the requested anatomical convention (LPS <-> RAS negates x and y).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from tacter_ctrl.anatomy.errors import ScenarioError
from tacter_ctrl.fileio import atomic_write

MESH_SUFFIXES = (".stl", ".obj", ".ply")
_SPACE_RE = re.compile(rb"SPACE\s*=\s*(LPS|RAS)", re.IGNORECASE)
#: Diagonal matrix taking LPS coordinates to RAS (and back: it is its own inverse).
LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0])


def detect_space(path: str | Path) -> str | None:
    """Return ``"LPS"`` or ``"RAS"`` when the file's header declares it, else ``None``.

    Only the first 4 KiB are read (headers live there in every supported format).
    """
    with open(path, "rb") as fh:
        head = fh.read(4096)
    m = _SPACE_RE.search(head)
    return m.group(1).decode().upper() if m else None


def read_mesh(
    path: str | Path, *, convention: str, default_space: str | None = None
) -> tuple[np.ndarray, np.ndarray, str]:
    """Read a triangle mesh and express it in the scenario's convention.

    Parameters
    ----------
    path : str or Path
        ``.stl``, ``.obj`` or ``.ply`` file.
    convention : {"RAS", "LPS"}
        Coordinate convention wanted (the scenario's).
    default_space : {"RAS", "LPS"} or None
        Space assumed when the header does not say; ``None`` means the scenario's convention.

    Returns
    -------
    vertices : (n, 3) float
        In the file's length unit, in ``convention`` coordinates.
    faces : (m, 3) int
    space : str
        The space the file was read as (header, else ``default_space``, else ``convention``).

    Raises
    ------
    ScenarioError
        Missing file, unsupported suffix, unreadable, empty or NaN-bearing mesh.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise ScenarioError(str(path), "", "mesh file not found: check the path (relative paths "
                            "are resolved against the scenario file's folder)")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ScenarioError(str(path), "", f"unsupported mesh format {path.suffix!r}: use one "
                            f"of {', '.join(MESH_SUFFIXES)}")
    if path.suffix.lower() == ".stl":
        _check_stl(path)
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types for corrupt files
        if isinstance(exc, ImportError):   # a text decoder it wanted for a garbled file
            why = f"it is not a readable {path.suffix[1:].upper()} file"
        else:
            why = " ".join(f"{type(exc).__name__}: {exc}".split())[:200]
        raise ScenarioError(str(path), "", f"cannot read mesh ({why}); re-export it") from None
    vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=float)
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(vertices) == 0 or len(faces) == 0:
        raise ScenarioError(str(path), "", "mesh is empty (no triangles): export the segment "
                            "again and check that it is not blank")
    if not np.all(np.isfinite(vertices)):
        bad = int(np.count_nonzero(~np.isfinite(vertices).all(axis=1)))
        raise ScenarioError(str(path), "", f"{bad} vertices are NaN or infinite: repair or "
                            "re-export the mesh")
    space = detect_space(path) or default_space or convention
    space = space.upper()
    if space not in ("RAS", "LPS"):
        raise ScenarioError(str(path), "", f"unknown space {space!r}: use RAS or LPS")
    if space != convention.upper():
        vertices = vertices @ LPS_TO_RAS
    return vertices, faces, space


def _check_stl(path: Path) -> None:
    """Refuse a file that is neither a binary STL of consistent size nor ASCII STL text."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(84)
    if size >= 84:
        n = int.from_bytes(head[80:84], "little")
        if size == 84 + 50 * n:
            return                                   # a binary STL of n triangles
    if head[:5].lower() == b"solid" and all(32 <= b < 127 or b in (9, 10, 13) for b in head):
        return                                       # ASCII STL: trimesh parses it
    announced = (f"its header announces {int.from_bytes(head[80:84], 'little')} triangles "
                 f"({84 + 50 * int.from_bytes(head[80:84], 'little')} bytes)" if size >= 84
                 else "it is shorter than an STL header (84 bytes)")
    raise ScenarioError(str(path), "", f"not an STL file: {size} bytes, {announced}, and it "
                        "is not ASCII STL ('solid ...'); the file is damaged or another format: "
                        "re-export the mesh")


def write_mesh(path: str | Path, vertices: np.ndarray, faces: np.ndarray,
               space: str | None = None) -> Path:
    """Write a mesh atomically (temporary file then ``os.replace``).

    Parameters
    ----------
    path : str or Path
        Destination; format from the suffix (binary STL and binary PLY).
    vertices : (n, 3) float
        In the unit wanted in the file (mm for scenarios).
    faces : (m, 3) int
    space : {"RAS", "LPS"} or None
        Written into the header the way 3D Slicer does (``SPACE=...``) when given.
    """
    import trimesh

    path = Path(path)
    mesh = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=False)
    suffix = path.suffix.lower()
    if suffix == ".stl":
        data = trimesh.exchange.stl.export_stl(mesh)
        if space:
            header = f"SPACE={space}".encode().ljust(80, b" ")
            data = header + data[80:]
    elif suffix == ".ply":
        data = trimesh.exchange.ply.export_ply(mesh, encoding="binary")
        if space:
            data = data.replace(b"format binary_little_endian 1.0\n",
                                f"format binary_little_endian 1.0\ncomment SPACE={space}\n"
                                .encode(), 1)
    elif suffix == ".obj":
        text = trimesh.exchange.obj.export_obj(mesh, include_normals=False)
        data = ((f"# SPACE={space}\n" if space else "") + text).encode()
    else:
        raise ScenarioError(str(path), "", f"unsupported mesh format {path.suffix!r}")
    atomic_write_bytes(path, data)
    return path


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`tacter_ctrl.fileio.atomic_write`)."""
    atomic_write(path, data)

"""Anatomy scenarios: frozen dataclasses and the YAML loader.

A scenario file (YAML, lengths in mm) names the structures of one patient or phantom, each with
a role, the entry (robot base pose at insertion 0), the targets and the robot file. Loading
returns a :class:`Scenario` in SI units (metres) in the scenario's anatomy frame.

Roles and signs (used everywhere in :mod:`tacter_ctrl.anatomy`):

``free_space``
    A lumen the robot must stay INSIDE (airway, vestibule, sphenoidotomy, sinus). Several
    free-space structures form a union. Signed distance is positive inside.
``wall`` and ``critical``
    Solids the robot must stay OUT of (turbinates, septum; carotids, optic nerves, pituitary).
    Signed distance is positive outside.
``target_region``
    Informational solid (e.g. the natural sphenoid ostium); positive outside; not a constraint.

So for every constraint structure the "safe" distance is positive where the robot may be.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from tacter_ctrl.anatomy.approach import approach_lattice
from tacter_ctrl.anatomy.errors import ScenarioError
from tacter_ctrl.anatomy.sdf import inside_mesh as _inside_mesh
from tacter_ctrl.anatomy.voxel_sdf import MaskSource, VoxelMask
from tacter_ctrl.yaml_io import Fields, check_color, check_vector, load_yaml_file

ROLES = ("wall", "critical", "free_space", "target_region")
#: Roles that constrain the robot (used by the clearance queries).
CONSTRAINT_ROLES = ("free_space", "wall", "critical")
DEFAULT_MARGIN_MM = {"critical": 1.5, "wall": 0.5, "free_space": 0.5, "target_region": 0.0}
UNIT_SCALE = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
#: Plausible extent of an anatomy scene (largest bounding-box side), mm.
SCENE_EXTENT_MM = (10.0, 1000.0)
#: Largest clearance margin accepted, mm: wider than the nasal airway leaves no free space.
MAX_MARGIN_MM = 20.0
#: Environment variable that lets mesh and label-map paths leave the scenario's folder
#: (set by the CLI's ``--allow-outside``; inherited by worker processes).
ALLOW_OUTSIDE_ENV = "TACTER_ALLOW_OUTSIDE"
#: Top-level key of scenario copies made by tacter itself (feasibility robot variants): the
#: scenario the copy was made from; its folder is where the copy's data files must be.
DERIVED_FROM_KEY = "derived_from"

_TOP_KEYS = {"name", "description", "units", "coordinates", "structures", "entry", "targets",
             "robot", "registration", "label_maps", "landmarks_mm", "clearance_region_mm",
             "generator", "edits", "approach", "image_registration", DERIVED_FROM_KEY}
_STRUCT_KEYS = {"name", "role", "mesh", "label_map", "label", "segment", "margin_mm", "snomed",
                "color", "space", "description", "units", "registration"}
_ENTRY_KEYS = {"point_mm", "direction", "roll_reference", "insertion_mm"}
_TARGET_KEYS = {"name", "point_mm", "approach", "reachable", "reason", "description"}


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Structure:
    """One anatomical structure: a closed triangle mesh, or the voxels of a label map.

    Attributes
    ----------
    name : str
    role : str
        One of :data:`ROLES`.
    margin : float
        Clearance margin, m (defaults: critical 1.5 mm, wall and free_space 0.5 mm).
    vertices : (n, 3) float, m, anatomy frame
    faces : (m, 3) int
        Outward-facing triangles. For a label-map structure (``volume`` given, ``vertices``
        and ``faces`` None) they are the view surface, made on first use (marching cubes,
        cached by content hash); distances and inside tests never use them.
    source : str
        File (and label) it came from.
    snomed : str or None
        SNOMED CT concept id.
    color : (3,) float in [0, 1] or None
    volume : VoxelMask or None
        The structure's voxels (label maps): the source of its distance field and of
        :meth:`contains`; None for mesh structures.
    """

    name: str
    role: str
    margin: float
    vertices: np.ndarray | None
    faces: np.ndarray | None
    source: str = "<memory>"
    snomed: str | None = None
    color: tuple[float, float, float] | None = None
    volume: VoxelMask | None = None

    def __post_init__(self):
        if self.vertices is None or self.faces is None:
            if self.volume is None:
                raise ValueError(f"structure {self.name!r} needs a mesh or a volume")
            # made on first access (``__getattr__``): a label map needs no surface to plan
            object.__delattr__(self, "vertices")
            object.__delattr__(self, "faces")

    def __getattr__(self, name: str):
        if name in ("vertices", "faces") and self.__dict__.get("volume") is not None:
            v, f = self.volume.surface()
            object.__setattr__(self, "vertices", _ro(v))
            object.__setattr__(self, "faces", np.asarray(f, np.int64))
            return self.__dict__[name]
        raise AttributeError(name)

    @property
    def is_volume(self) -> bool:
        """True for a label-map structure (voxel-native distances)."""
        return self.volume is not None

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool: points (n, 3, m) inside the structure: the voxel lookup of a label map,
        else the mesh's winding number (:func:`~tacter_ctrl.anatomy.sdf.inside_mesh`)."""
        if self.volume is not None:
            return self.volume.contains(points)
        return _inside_mesh(self.vertices, self.faces, points)

    @property
    def positive_inside(self) -> bool:
        """True for free space (signed distance positive inside), else positive outside."""
        return self.role == "free_space"

    @cached_property
    def mesh(self):
        """The structure as a ``trimesh.Trimesh`` (m); built on first use."""
        import trimesh

        return trimesh.Trimesh(np.array(self.vertices), np.array(self.faces), process=False)

    @cached_property
    def content_hash(self) -> str:
        """SHA-256 of the vertices (float64, m) and faces (int64), or of the voxels and their
        affine: the distance-cache key."""
        if self.volume is not None:
            return self.volume.content_hash
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.vertices, dtype="<f8").tobytes())
        h.update(np.ascontiguousarray(self.faces, dtype="<i8").tobytes())
        return h.hexdigest()

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float, m: min and max corner of the bounding box."""
        if self.volume is not None:
            return self.volume.bounds
        return np.array([self.vertices.min(axis=0), self.vertices.max(axis=0)])


@dataclass(frozen=True, eq=False)
class Entry:
    """The robot base pose at insertion 0 and the insertion range.

    The base frame's origin is at ``point`` at insertion 0; its z axis is ``direction``;
    its x axis (toward the outer robot's tendon, the bending side at roll 0) is
    ``roll_reference``. Base insertion ``s`` moves the origin to ``point + s * direction``;
    base roll turns x about z (right-handed).

    Attributes
    ----------
    point : (3,) float, m, anatomy frame
    direction : (3,) float, unit
    roll_reference : (3,) float, unit, orthogonal to ``direction``
    insertion_range : (2,) float, m
        Allowed base insertion, (min, max).
    """

    point: np.ndarray
    direction: np.ndarray
    roll_reference: np.ndarray
    insertion_range: np.ndarray

    def base_pose(self, insertion: float = 0.0, roll: float = 0.0) -> np.ndarray:
        """Return the (4, 4) base frame in the anatomy frame (m) for insertion (m), roll (rad)."""
        z = self.direction
        x0 = self.roll_reference
        y0 = np.cross(z, x0)
        c, s = np.cos(roll), np.sin(roll)
        x = c * x0 + s * y0
        y = np.cross(z, x)
        pose = np.eye(4)
        pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, y, z
        pose[:3, 3] = self.point + insertion * z
        return pose


@dataclass(frozen=True, eq=False)
class Target:
    """A named goal point for the robot tip.

    Attributes
    ----------
    name : str
    point : (3,) float, m, anatomy frame
    approach : (3,) float, unit, or None
        Preferred tip direction at the target.
    reachable : bool
        False for targets shipped on purpose out of TACTER's reach.
    reason : str or None
        Why the target cannot be reached (documented for ``reachable: false``).
    """

    name: str
    point: np.ndarray
    approach: np.ndarray | None = None
    reachable: bool = True
    reason: str | None = None


@dataclass(frozen=True, eq=False)
class Scenario:
    """A loaded anatomy scenario (SI units, anatomy frame).

    Attributes
    ----------
    name : str
    source : Path or None
        The scenario file.
    coordinates : str
        ``"RAS"`` or ``"LPS"``: the anatomy frame's convention.
    units : str
        Length unit of the mesh and label-map files (YAML values are always mm).
    structures : tuple of Structure
    entry : Entry
    targets : tuple of Target
    robot_file : Path or None
    registration : (4, 4) float
        File coordinates (after the convention change) -> anatomy frame; translation in m.
    landmarks : dict[str, (3,) float], m
    clearance_region : (2, 3) float, m
        Box where the robot travels; distance grids are built over it.
    description : str
    edits : tuple of :class:`~tacter_ctrl.anatomy.edits.AppliedEdit`
        Virtual surgery applied at load (the ``edits:`` list), in order.
    """

    name: str
    source: Path | None
    coordinates: str
    units: str
    structures: tuple[Structure, ...]
    entry: Entry
    targets: tuple[Target, ...]
    robot_file: Path | None = None
    registration: np.ndarray = field(default_factory=lambda: np.eye(4))
    landmarks: dict = field(default_factory=dict)
    clearance_region: np.ndarray | None = None
    description: str = ""
    edits: tuple = ()

    def structure(self, name: str) -> Structure:
        """Return the structure called ``name`` (ScenarioError listing the names if absent)."""
        for s in self.structures:
            if s.name == name:
                return s
        raise ScenarioError(str(self.source), "structures", f"no structure {name!r}; have "
                            f"{', '.join(s.name for s in self.structures)}")

    def target(self, name: str) -> Target:
        """Return the target called ``name``."""
        for t in self.targets:
            if t.name == name:
                return t
        raise ScenarioError(str(self.source), "targets", f"no target {name!r}; have "
                            f"{', '.join(t.name for t in self.targets)}")

    def with_role(self, role: str) -> tuple[Structure, ...]:
        """Structures whose role is ``role``."""
        return tuple(s for s in self.structures if s.role == role)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float, m: bounding box of all structures."""
        b = np.array([s.bounds for s in self.structures])
        return np.array([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])


# ----------------------------------------------------------------------------------- loading
def load_scenario(path: str | Path, *, validate_targets: bool = True,
                  allow_outside: bool | None = None) -> Scenario:
    """Load and validate a scenario YAML file.

    Parameters
    ----------
    path : str or Path
        Scenario file; relative mesh, label-map and robot paths resolve against its folder.
    validate_targets : bool
        Check that targets lie in the scene and outside every critical structure.
    allow_outside : bool or None
        Accept mesh and label-map paths outside the scenario's folder (absolute paths, ``../``
        out of it, symbolic links leading out). None: only when ``$TACTER_ALLOW_OUTSIDE`` is
        ``1`` (the CLI's ``--allow-outside``). The robot file may live elsewhere (the shipped
        scenarios share ``scenarios/robots``); it is read as a robot file.

    Raises
    ------
    ScenarioError
        With the file, the key and the fix for every problem found.
    """
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(str(path), "", "scenario file not found")
    doc = load_yaml_file(path, ScenarioError, what="scenario file")
    if not isinstance(doc, dict):
        raise ScenarioError(str(path), "", "expected a mapping at the top level")
    return scenario_from_dict(doc, source=path, validate_targets=validate_targets,
                              allow_outside=allow_outside)


def derived_copy_folder() -> Path:
    """Private folder for scenario copies tacter writes itself (``$TMPDIR/tacter-feasibility-
    <uid>``). Only copies inside it may name the scenario they came from
    (:data:`DERIVED_FROM_KEY`) and read that scenario's data files."""
    return Path(tempfile.gettempdir()) / f"tacter-feasibility-{os.getuid()}"


def _data_root(doc: dict, source: Path | None, src: str) -> Path:
    """Folder the scenario's data files must be in: its own, or the one it was copied from."""
    base = source.parent if source is not None else Path.cwd()
    origin = doc.get(DERIVED_FROM_KEY)
    if origin is None:
        return base
    private = derived_copy_folder().resolve()
    if source is None or not Path(source).resolve().is_relative_to(private):
        raise ScenarioError(src, DERIVED_FROM_KEY, "only scenario copies that tacter writes "
                            f"into {private} may name another scenario: remove the key")
    if not isinstance(origin, str) or not Path(origin).is_file():
        raise ScenarioError(src, DERIVED_FROM_KEY, f"{origin!r} is not a scenario file")
    return Path(origin).parent


def _inside(raw: Any, root: Path, base_dir: Path, src: str, where: str,
            allow_outside: bool) -> Path:
    """The data file ``raw`` (relative to ``base_dir``), refused outside ``root``."""
    if not isinstance(raw, str) or not raw.strip():
        raise ScenarioError(src, where, f"expected a file path, got {raw!r}")
    path = base_dir / raw
    if allow_outside:
        return path
    real, top = path.resolve(), root.resolve()
    if not real.is_relative_to(top):
        how = "an absolute path" if Path(raw).is_absolute() else f"it resolves to {real}"
        raise ScenarioError(src, where, f"{raw!r} is outside the scenario's folder {top} "
                            f"({how}): copy the file into the folder and give a relative path, "
                            "or pass --allow-outside if you trust this scenario")
    return path


def scenario_from_dict(doc: dict[str, Any], *, source: Path | None = None,
                       validate_targets: bool = True,
                       allow_outside: bool | None = None) -> Scenario:
    """Build a :class:`Scenario` from an already parsed document (see :func:`load_scenario`)."""
    src = str(source) if source is not None else "<dict>"
    base_dir = source.parent if source is not None else Path.cwd()
    if allow_outside is None:
        allow_outside = os.environ.get(ALLOW_OUTSIDE_ENV, "") == "1"
    top = Fields(src, "", doc, {"name", "structures", "entry", "targets"},
                 _TOP_KEYS, error=ScenarioError)
    root = _data_root(doc, source, src)
    top.text("name")
    top.text("description")
    units = top.string("units", "mm", choices=tuple(UNIT_SCALE))
    scale = UNIT_SCALE[units]
    coords = top.string("coordinates", "RAS").upper()
    if coords not in ("RAS", "LPS"):
        raise ScenarioError(src, "coordinates", f"unknown convention {coords!r}: use RAS or LPS")
    registration = _registration(doc.get("registration"), src)
    top.mapping("image_registration")       # provenance of a registered scenario (registered.py)
    label_maps = _label_map_specs(top.mapping("label_maps"), src, base_dir, root,
                                  allow_outside)

    raw = doc["structures"]
    if not isinstance(raw, list) or not raw:
        raise ScenarioError(src, "structures", "expected a non-empty list of structures")
    structures: list[Structure] = []
    seen: set[str] = set()
    loaded_maps: dict[str, Any] = {}
    for i, sd in enumerate(raw):
        where = f"structures[{i}]"
        if not isinstance(sd, dict):
            raise ScenarioError(src, where, "expected a mapping")
        _check_keys(sd, _STRUCT_KEYS, src, where)
        name = sd.get("name")
        if not name or not isinstance(name, str):
            raise ScenarioError(src, f"{where}.name", "every structure needs a name")
        if name in seen:
            raise ScenarioError(src, f"{where}.name", f"duplicate structure name {name!r}")
        seen.add(name)
        role = sd.get("role")
        if role not in ROLES:
            raise ScenarioError(src, f"{where}.role", f"unknown role {role!r} for {name!r}: use "
                                f"one of {', '.join(ROLES)}")
        sf = Fields(src, where, sd, error=ScenarioError)
        margin_mm = sf.number("margin_mm", DEFAULT_MARGIN_MM[role], nonnegative=True,
                              hi=MAX_MARGIN_MM, unit="mm",
                              why="wider than the nasal airway: nothing would be reachable")
        for key in ("mesh", "label_map", "segment", "space"):
            if key in sd:
                sf.string(key)
        if "label" in sd:
            sf.integer("label", lo=0)
        if sd.get("snomed") is not None and (not isinstance(sd["snomed"], str | int)
                                             or isinstance(sd["snomed"], bool)):
            sf.fail("snomed", f"expected a SNOMED CT concept id, got {sd['snomed']!r}")
        sf.text("description")
        s_scale, s_reg = _structure_frame(sd, sf, where, src, scale, registration)
        geom, faces, origin = _structure_geometry(sd, where, src, base_dir, coords, label_maps,
                                                  loaded_maps, root, allow_outside)
        if isinstance(geom, VoxelMask):
            structures.append(_volume_structure(name, role, margin_mm * 1e-3, geom, s_scale,
                                                s_reg, origin, sd, src, where))
            continue
        verts = geom * s_scale
        verts = verts @ s_reg[:3, :3].T + s_reg[:3, 3]
        structures.append(_make_structure(name, role, margin_mm * 1e-3, verts, faces, origin,
                                          sd, src, where))
    _check_extent(structures, units, src)
    structures, applied_edits = _scenario_edits(doc, structures, src)

    entry = _entry(doc["entry"], src)
    if doc.get("approach") is not None:
        if any(s.name == APPROACH_NAME for s in structures):
            raise ScenarioError(src, "approach", f"a structure is already called "
                                f"{APPROACH_NAME!r}: rename it or drop the approach block")
        structures.append(_approach_structure(doc["approach"], entry, src))
    targets = _targets(doc["targets"], src)
    landmarks = {str(k): _ro(_vec3(v, src, f"landmarks_mm.{k}") * 1e-3)
                 for k, v in top.mapping("landmarks_mm").items()}
    robot = doc.get("robot")
    robot_file = None
    if robot is not None:
        top.string("robot")
        robot_file = (base_dir / str(robot)).resolve()
        if not robot_file.is_file():
            raise ScenarioError(src, "robot", f"robot file {robot_file} not found: fix the "
                                "relative path (resolved against the scenario's folder)")
    scen_bounds = np.array([[s.bounds[0] for s in structures],
                            [s.bounds[1] for s in structures]])
    bounds = np.array([scen_bounds[0].min(0), scen_bounds[1].max(0)])
    region = doc.get("clearance_region_mm")
    if region is not None:
        if not isinstance(region, dict) or set(region) != {"min", "max"}:
            raise ScenarioError(src, "clearance_region_mm", "expected {min: [x,y,z], max: ...}")
        lo = _vec3(region["min"], src, "clearance_region_mm.min") * 1e-3
        hi = _vec3(region["max"], src, "clearance_region_mm.max") * 1e-3
        if np.any(hi <= lo):
            raise ScenarioError(src, "clearance_region_mm", "max must exceed min on every axis")
        clearance_region = np.array([lo, hi])
    else:
        free = [s for s in structures if s.role == "free_space"] or structures
        clearance_region = np.array([np.min([s.bounds[0] for s in free], axis=0) - 5e-3,
                                     np.max([s.bounds[1] for s in free], axis=0) + 5e-3])
    scenario = Scenario(
        name=str(doc["name"]), source=source, coordinates=coords, units=units,
        structures=tuple(structures), entry=entry, targets=tuple(targets),
        robot_file=robot_file, registration=_ro(registration), landmarks=landmarks,
        clearance_region=_ro(clearance_region), description=str(doc.get("description", "")),
        edits=applied_edits,
    )
    if validate_targets:
        _check_points(scenario, bounds, src)
    return scenario


def _check_keys(d: dict, allowed: set[str], src: str, where: str) -> None:
    unknown = sorted(set(d) - allowed)
    if unknown:
        prefix = f"{where}." if where else ""
        raise ScenarioError(src, f"{prefix}{unknown[0]}", f"unknown key; allowed keys are "
                            f"{', '.join(sorted(allowed))}")


def _vec3(v: Any, src: str, where: str) -> np.ndarray:
    return np.array(check_vector(v, 3, lambda p: _fail(src, where, p)))


def _unit(v: Any, src: str, where: str) -> np.ndarray:
    a = _vec3(v, src, where)
    n = np.linalg.norm(a)
    if n < 1e-12:
        raise ScenarioError(src, where, "direction must not be zero")
    return a / n


def _registration(reg: Any, src: str, where: str = "registration") -> np.ndarray:
    if reg is None:
        return np.eye(4)
    if isinstance(reg, dict) and set(reg) - {"matrix"}:
        raise ScenarioError(src, f"{where}.{sorted(set(reg) - {'matrix'})[0]}", "unknown key: "
                            "give the registration as {matrix: [[...], [...], [...], [...]]}")
    mat = reg.get("matrix") if isinstance(reg, dict) else reg
    try:
        m = np.asarray(mat, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(src, where, "expected a 4x4 matrix") from exc
    if m.shape != (4, 4) or not np.all(np.isfinite(m)) or not np.allclose(m[3], [0, 0, 0, 1]):
        raise ScenarioError(src, f"{where}.matrix", "expected a 4x4 homogeneous matrix "
                            "(rows; translation in mm; last row 0 0 0 1)")
    r = m[:3, :3]
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
        raise ScenarioError(src, f"{where}.matrix", "rotation part must be a proper "
                            "rotation (orthonormal, det +1)")
    out = m.copy()
    out[:3, 3] *= 1e-3
    return out


def _label_map_specs(spec: Any, src: str, base_dir: Path, root: Path,
                     allow_outside: bool) -> dict[str, dict]:
    if not isinstance(spec, dict):
        raise ScenarioError(src, "label_maps", "expected a mapping name -> {file, label_table}")
    out = {}
    for name, d in spec.items():
        if isinstance(d, str):
            d = {"file": d}
        w = f"label_maps.{name}"
        f = Fields(src, w, d, {"file"}, {"label_table"}, error=ScenarioError)
        table = f.get("label_table")
        out[str(name)] = {
            "file": _inside(d["file"], root, base_dir, src, f"{w}.file", allow_outside),
            "label_table": _inside(table, root, base_dir, src, f"{w}.label_table",
                                   allow_outside) if table else None}
    return out


def _load_label_map(name: str, spec: dict, src: str):
    from tacter_ctrl.anatomy import io_volume

    path = Path(spec["file"])
    lower = path.name.lower()
    if lower.endswith((".nrrd", ".nii", ".nii.gz")):    # the header: voxels read on demand
        return io_volume.open_label_map(path, spec["label_table"])
    raise ScenarioError(src, f"label_maps.{name}.file", f"unsupported label map {path.name}: "
                        "use .seg.nrrd, .nrrd, .nii or .nii.gz")


def _structure_geometry(sd, where, src, base_dir, coords, label_maps, loaded_maps, root,
                        allow_outside):
    from tacter_ctrl.anatomy import io_mesh

    has_mesh = "mesh" in sd
    has_map = "label_map" in sd
    if has_mesh == has_map:
        raise ScenarioError(src, where, f"structure {sd['name']!r} needs exactly one of 'mesh' "
                            "or 'label_map' (+ 'label' or 'segment')")
    space = sd.get("space")
    if space is not None and str(space).upper() not in ("RAS", "LPS"):
        raise ScenarioError(src, f"{where}.space", f"unknown space {space!r}: use RAS or LPS")
    if has_mesh:
        path = _inside(sd["mesh"], root, base_dir, src, f"{where}.mesh", allow_outside)
        v, f, _ = io_mesh.read_mesh(path, convention=coords,
                                    default_space=str(space).upper() if space else None)
        return v, f, str(path)
    mname = str(sd["label_map"])
    if mname not in label_maps:
        raise ScenarioError(src, f"{where}.label_map", f"label map {mname!r} is not declared "
                            "under label_maps")
    if mname not in loaded_maps:
        loaded_maps[mname] = _load_label_map(mname, label_maps[mname], src)
    vol = loaded_maps[mname]
    if "label" in sd:
        layer, value = 0, int(sd["label"])
        if "segment" in sd:
            raise ScenarioError(src, where, "give 'label' or 'segment', not both")
    elif "segment" in sd:
        seg = str(sd["segment"])
        if seg not in vol.segments:
            have = ", ".join(vol.segments) or "none (add a label table or use label: N)"
            raise ScenarioError(vol.source, "", f"no segment {seg!r} (structure "
                                f"{sd['name']!r}); segments: {have}")
        layer, value = vol.segments[seg]
    else:
        raise ScenarioError(src, where, "a label-map structure needs 'label' or 'segment'")
    if not 0 <= layer < vol.shape[0]:
        raise ScenarioError(vol.source, "", f"segment layer {layer} does not exist (file has "
                            f"{vol.shape[0]}; structure {sd['name']!r})")
    lazy = MaskSource(vol, layer, value, str(sd["name"]))
    affine = np.array(vol.affine, float)
    if vol.space != coords:
        flip = np.eye(4)
        flip[:3, :3] = io_mesh.LPS_TO_RAS
        affine = flip @ affine
    origin = f"{vol.source}#{value}"
    try:
        vm = VoxelMask.from_source(lazy, affine, origin)  # affine in the file's unit
    except ValueError as exc:
        raise ScenarioError(vol.source, "", str(exc)) from exc
    return vm, None, origin


def _make_structure(name, role, margin, verts, faces, origin, sd, src, where) -> Structure:
    import trimesh

    mesh = trimesh.Trimesh(verts, faces, process=True)
    if role != "target_region":
        if not mesh.is_watertight:
            raise ScenarioError(origin, "", f"{role} mesh {name!r} is not watertight (has holes "
                                "or non-manifold edges): close it (e.g. Slicer 'Fill holes' / "
                                "meshfix) so that inside and outside are defined")
        if mesh.volume < 0:
            mesh.invert()
        if mesh.volume <= 0:
            raise ScenarioError(origin, "", f"mesh {name!r} encloses no volume")
    color = sd.get("color")
    if color is not None:
        color = check_color(color, lambda p: _fail(src, f"{where}.color", p))
    snomed = sd.get("snomed")
    return Structure(name=name, role=role, margin=margin, vertices=_ro(mesh.vertices),
                     faces=np.array(mesh.faces, dtype=np.int64), source=origin,
                     snomed=str(snomed) if snomed is not None else None, color=color)


# ------------------------------------------------------------ approach region (issue 18)
#: Name of the free-space structure an ``approach:`` block makes.
APPROACH_NAME = "approach"
#: Defaults of the approach region, mm: longer than the shaft length the planner checks in
#: front of the entry (25 mm); reaching 5 mm into the patient so it joins the airway; 5 mm
#: radius (the 1.97 mm shaft, its 0.5 mm margin and room to roll and tilt).
APPROACH_DEFAULTS_MM = {"length_mm": 40.0, "depth_mm": 5.0, "radius_mm": 5.0}


def _approach_structure(spec: Any, entry: Entry, src: str) -> Structure:
    """The free space in front of the nostril the shaft occupies (segmentations stop at the
    skin): a cylinder on the entry line from ``length_mm`` outside the entry point to
    ``depth_mm`` inside it, of ``radius_mm``; a free-space lumen joined to the airway by the
    union of free spaces. Voxels of :data:`~tacter_ctrl.anatomy.approach.APPROACH_VOXEL`
    in the entry frame (its distance grid comes from the fast voxel path: a mesh grid of this
    thin cylinder costs ~1 M exact queries)."""
    if spec is True:
        spec = {}
    f = Fields(src, "approach", spec, (), {"length_mm", "depth_mm", "radius_mm", "margin_mm"},
               error=ScenarioError)
    length = f.number("length_mm", APPROACH_DEFAULTS_MM["length_mm"], positive=True,
                      unit="mm") * 1e-3
    depth = f.number("depth_mm", APPROACH_DEFAULTS_MM["depth_mm"], nonnegative=True,
                     unit="mm") * 1e-3
    radius = f.number("radius_mm", APPROACH_DEFAULTS_MM["radius_mm"], positive=True,
                      unit="mm") * 1e-3
    margin = f.number("margin_mm", DEFAULT_MARGIN_MM["free_space"], nonnegative=True,
                      hi=MAX_MARGIN_MM, unit="mm") * 1e-3
    if radius <= margin:
        f.fail("radius_mm", f"{radius * 1e3:g} mm leaves no room inside its {margin * 1e3:g} "
               "mm margin: give a radius larger than the shaft radius plus the margin")
    mask, affine = approach_lattice(entry.base_pose(0.0, 0.0), length, depth, radius)
    vm = VoxelMask(np.ascontiguousarray(mask), affine, f"{src}#approach")
    return Structure(name=APPROACH_NAME, role="free_space", margin=margin, vertices=None,
                     faces=None, source=f"{src}#approach", volume=vm)


# ------------------------------------------- per-structure units/registration, label maps
def _structure_frame(sd: dict, sf: Fields, where: str, src: str, scale: float,
                     registration: np.ndarray) -> tuple[float, np.ndarray]:
    """A structure's file unit (m per file unit) and registration ((4, 4), translation in
    m): its own ``units`` / ``registration`` when given, else the scenario's. Two sources (one
    in metres, one in mm; each with its own registration) combine without pre-transforming
    files."""
    if "units" in sd:
        unit = sf.string("units", choices=tuple(UNIT_SCALE))
        scale = UNIT_SCALE[unit]
    if "registration" in sd:
        registration = _registration(sd["registration"], src, f"{where}.registration")
    return scale, registration


def _volume_structure(name, role, margin, vm: VoxelMask, scale: float, reg: np.ndarray,
                      origin: str, sd: dict, src: str, where: str) -> Structure:
    """A label-map structure: its voxels placed in the anatomy frame (no surface is made:
    inside and outside come from the voxels, so walls need no watertight mesh)."""
    s = np.eye(4)
    s[:3, :3] *= scale
    s[:3, 3] = 0.0
    affine = reg @ s @ np.asarray(vm.affine, float)
    placed = vm.moved(affine, origin)
    color = sd.get("color")
    if color is not None:
        color = check_color(color, lambda p: _fail(src, f"{where}.color", p))
    snomed = sd.get("snomed")
    return Structure(name=name, role=role, margin=margin, vertices=None, faces=None,
                     source=origin, snomed=str(snomed) if snomed is not None else None,
                     color=color, volume=placed)


def _fail(src: str, where: str, problem: str):
    raise ScenarioError(src, where, problem)


def _check_extent(structures: list[Structure], units: str, src: str) -> None:
    lo = np.min([s.bounds[0] for s in structures], axis=0)
    hi = np.max([s.bounds[1] for s in structures], axis=0)
    extent_mm = float(np.max(hi - lo)) * 1e3
    in_file = extent_mm / (UNIT_SCALE[units] * 1e3)
    low, high = SCENE_EXTENT_MM
    if extent_mm < low:
        guess = ("the files look like metres: set 'units: m'" if in_file < 1.0
                 else "check the file unit")
        raise ScenarioError(src, "units", f"the scene is {in_file:.4g} {units} across, far "
                            f"smaller than a head ({low:g}-{high:g} mm): {guess}")
    if extent_mm > high:
        guess = ("the files look like millimetres: set 'units: mm'" if units == "m"
                 else "check the file unit (micrometres?) or the registration")
        raise ScenarioError(src, "units", f"the scene is {in_file:.4g} {units} across "
                            f"({extent_mm:.4g} mm), larger than a head: {guess}")


def _entry(e: Any, src: str) -> Entry:
    if not isinstance(e, dict):
        raise ScenarioError(src, "entry", "expected a mapping with point_mm, direction, "
                            "roll_reference, insertion_mm")
    _check_keys(e, _ENTRY_KEYS, src, "entry")
    for k in ("point_mm", "direction", "roll_reference"):
        if k not in e:
            raise ScenarioError(src, f"entry.{k}", "required key is missing")
    point = _vec3(e["point_mm"], src, "entry.point_mm") * 1e-3
    z = _unit(e["direction"], src, "entry.direction")
    r = _vec3(e["roll_reference"], src, "entry.roll_reference")
    r = r - np.dot(r, z) * z
    if np.linalg.norm(r) < 1e-6:
        raise ScenarioError(src, "entry.roll_reference", "must not be parallel to the "
                            "insertion direction")
    r /= np.linalg.norm(r)
    ins = np.array(Fields(src, "entry", e, error=ScenarioError).pair("insertion_mm",
                                                                      (0.0, 45.0)))
    return Entry(_ro(point), _ro(z), _ro(r), _ro(ins * 1e-3))


def _targets(raw: Any, src: str) -> list[Target]:
    if not isinstance(raw, list):
        raise ScenarioError(src, "targets", "expected a list of targets")
    out, seen = [], set()
    for i, td in enumerate(raw):
        where = f"targets[{i}]"
        if not isinstance(td, dict):
            raise ScenarioError(src, where, "expected a mapping")
        _check_keys(td, _TARGET_KEYS, src, where)
        tf = Fields(src, where, td, error=ScenarioError)
        name = tf.string("name") if "name" in td else None
        if not name or name in seen:
            raise ScenarioError(src, f"{where}.name", "targets need unique names")
        seen.add(name)
        if "point_mm" not in td:
            raise ScenarioError(src, f"{where}.point_mm", "required key is missing")
        p = _vec3(td["point_mm"], src, f"{where}.point_mm") * 1e-3
        a = td.get("approach")
        a = _ro(_unit(a, src, f"{where}.approach")) if a is not None else None
        reachable = tf.boolean("reachable", True)
        reason = tf.text("reason", "") or None
        if not reachable and not reason:
            raise ScenarioError(src, f"{where}.reason", "an unreachable target must say why")
        out.append(Target(str(name), _ro(p), a, reachable, str(reason) if reason else None))
    return out


def _check_points(scenario: Scenario, bounds: np.ndarray, src: str) -> None:
    tol = 1e-3
    lo, hi = bounds[0] - tol, bounds[1] + tol
    crit = scenario.with_role("critical")
    named = [(f"target {t.name!r}", t.point) for t in scenario.targets]
    named.append(("entry point", scenario.entry.point))
    for label, p in named:
        if np.any(p < lo) or np.any(p > hi):
            raise ScenarioError(src, "targets" if label != "entry point" else "entry.point_mm",
                                f"{label} at {np.round(p * 1e3, 2).tolist()} mm lies outside "
                                f"the scene (bounds {np.round(bounds * 1e3, 1).tolist()} mm): "
                                "check its coordinates, convention and units")
        for s in crit:
            if s.contains(p[None])[0]:
                raise ScenarioError(src, "targets" if label != "entry point" else "entry",
                                    f"{label} at {np.round(p * 1e3, 2).tolist()} mm lies inside "
                                    f"critical structure {s.name!r}: move it out")


# ------------------------------------------------------------------- virtual surgery (edits)
def _scenario_edits(doc: dict, structures: list[Structure], src: str):
    """Apply the scenario's ``edits:`` (virtual surgery, :mod:`tacter_ctrl.anatomy.edits`) to
    the loaded structures; returns (structures, applied edits)."""
    raw = doc.get("edits")
    if raw is None:
        return structures, ()
    from tacter_ctrl.anatomy.edits import apply_edits, parse_edits

    return apply_edits(structures, parse_edits(raw, src), src)

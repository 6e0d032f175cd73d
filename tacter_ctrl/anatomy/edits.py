"""Virtual surgery: scenario edits that remove or move tissue before planning.

A scenario may declare ``edits:`` (a list, applied in order at load, lengths in mm in the
anatomy frame)::

    edits:
      - {type: sphenoidotomy, center_mm: [4.8, -59.9, 31.8], diameter_mm: 12}
        # optional: normal: [0, 1, 0] (default: the normal of the nearest wall there),
        #           depth_mm: 4 (thickness of the cut, centred on center_mm), walls: [names]
      - {type: posterior_septectomy, min_mm: [-2, -60, 5], max_mm: [2, -45, 30]}
      - {type: lateralization, structure: middle_turbinate, displacement_mm: [2.5, 0, 0]}
      - {type: resection, structure: middle_turbinate, min_mm: [...], max_mm: [...]}

Semantics (constructive solid geometry on the closed meshes, exact surfaces, manifold3d
through trimesh):

* ``sphenoidotomy``: a disc (cylinder of ``diameter_mm``, ``depth_mm`` thick along the
  normal) is cut out of every wall it touches (or the listed ``walls``), and the disc becomes
  free space (a lumen joined to the union), so the sinus behind the face opens to the cavity.
* ``posterior_septectomy``: the box is cut out of the walls it touches and becomes free space.
* ``lateralization``: the structure (a wall) is pushed by ``displacement_mm``; the space it
  left is free where a lumen already covers it.
* ``resection``: the box is cut out of the structure (or of every wall it touches); it
  becomes free space only with ``free_space: true``.

Critical structures are never cut or moved: an edit whose region reaches one is refused with
the structure's name (a surgeon does not resect a carotid). Label-map structures (voxel
masks, :class:`~tacter_ctrl.anatomy.voxel_sdf.VoxelMask`) are edited as voxels: the voxels
whose centres lie in the region are cleared, a push shifts the mask by whole voxels (the
displacement rounded to the voxel grid), so they keep their voxel-native distance fields.
The applied edits are kept on the scenario (:attr:`Scenario.edits`) for views and plan
reports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tacter_ctrl.anatomy.errors import ScenarioError

#: Edit types and their keys (required, optional).
EDIT_TYPES = {
    "sphenoidotomy": ({"center_mm", "diameter_mm"}, {"normal", "depth_mm", "walls"}),
    "posterior_septectomy": ({"min_mm", "max_mm"}, {"walls", "free_space"}),
    "lateralization": ({"structure", "displacement_mm"}, set()),
    "resection": ({"min_mm", "max_mm"}, {"structure", "free_space"}),
}
#: Default thickness of a sphenoidotomy cut, mm (sphenoid face 1-2 mm, centred on the point).
DEFAULT_DEPTH_MM = 4.0
#: How far the free space of a sphenoidotomy reaches in front of and behind the cut, mm: the
#: opening then overlaps the lumens on both sides deeply, so the free-space union has no seam
#: at the face (a point is scored by its best lumen).
OPENING_REACH_MM = 6.0
#: Largest opening accepted, mm (wider than a sphenoid sinus).
MAX_OPENING_MM = 40.0


@dataclass(frozen=True, eq=False)
class Edit:
    """One declared edit (SI, anatomy frame).

    Attributes
    ----------
    kind : str — one of :data:`EDIT_TYPES`.
    index : int — position in the scenario's ``edits`` list.
    center : (3,) float, m or None — sphenoidotomy centre.
    diameter, depth : float, m — sphenoidotomy size (0 otherwise).
    normal : (3,) float or None — sphenoidotomy axis (None: from the nearest wall).
    box : (2, 3) float, m or None — septectomy / resection box.
    structure : str or None — the structure moved or resected.
    displacement : (3,) float, m or None.
    walls : tuple of str or None — structures to cut (None: every wall the region touches).
    free_space : bool — the region becomes free space.
    """

    kind: str
    index: int
    center: np.ndarray | None = None
    diameter: float = 0.0
    depth: float = 0.0
    normal: np.ndarray | None = None
    box: np.ndarray | None = None
    structure: str | None = None
    displacement: np.ndarray | None = None
    walls: tuple | None = None
    free_space: bool = False

    def with_diameter(self, diameter: float) -> Edit:
        """The same sphenoidotomy with another diameter (m)."""
        return Edit(self.kind, self.index, self.center, float(diameter), self.depth,
                    self.normal, self.box, self.structure, self.displacement, self.walls,
                    self.free_space)

    def to_doc(self) -> dict:
        """The edit as a scenario-file entry (mm)."""
        d: dict = {"type": self.kind}
        if self.kind == "sphenoidotomy":
            d["center_mm"] = _mm(self.center)
            d["diameter_mm"] = round(self.diameter * 1e3, 4)
            d["depth_mm"] = round(self.depth * 1e3, 4)
            if self.normal is not None:
                d["normal"] = [round(float(x), 6) for x in self.normal]
        if self.box is not None:
            d["min_mm"], d["max_mm"] = _mm(self.box[0]), _mm(self.box[1])
        if self.structure is not None:
            d["structure"] = self.structure
        if self.displacement is not None:
            d["displacement_mm"] = _mm(self.displacement)
        if self.walls is not None:
            d["walls"] = list(self.walls)
        if self.kind in ("posterior_septectomy", "resection"):
            d["free_space"] = self.free_space
        return d


@dataclass(frozen=True, eq=False)
class AppliedEdit:
    """What an edit did (for views and reports).

    Attributes
    ----------
    edit : Edit
    label : str — one line for people, mm.
    cut : tuple of str — structures the region was cut out of.
    removed : tuple of str — structures removed entirely.
    added : str or None — the free-space structure added (the region), if any.
    moved : str or None — the structure pushed.
    region : (v, 3) float, m and (f, 3) int, or None — the region's mesh (drawn by views).
    normal : (3,) float or None — the sphenoidotomy axis used.
    removed_volume : float, m^3 — tissue volume taken out of the cut structures.
    """

    edit: Edit
    label: str
    cut: tuple
    removed: tuple
    added: str | None
    moved: str | None
    region_vertices: np.ndarray | None
    region_faces: np.ndarray | None
    normal: np.ndarray | None
    removed_volume: float

    def to_dict(self) -> dict:
        """JSON/YAML-friendly summary (mm, mm^3)."""
        return {"type": self.edit.kind, "label": self.label, "cut": list(self.cut),
                "removed": list(self.removed), "added": self.added, "moved": self.moved,
                "removed_volume_mm3": round(self.removed_volume * 1e9, 2),
                **self.edit.to_doc()}


def _mm(a) -> list:
    return [round(float(x) * 1e3, 4) for x in np.asarray(a, float)]


# ------------------------------------------------------------------------------- parsing
def parse_edits(raw, src: str) -> tuple[Edit, ...]:
    """Read the ``edits:`` list of a scenario file (mm) into :class:`Edit` objects (SI).

    Raises
    ------
    ScenarioError
        Naming ``edits[i].key`` and the fix.
    """
    from tacter_ctrl.yaml_io import Fields

    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise ScenarioError(src, "edits", "expected a list of edits ({type: sphenoidotomy, "
                            "center_mm: [x, y, z], diameter_mm: 12}, ...)")
    out = []
    for i, d in enumerate(raw):
        where = f"edits[{i}]"
        if not isinstance(d, dict) or "type" not in d:
            raise ScenarioError(src, where, "expected a mapping with a type: "
                                f"{', '.join(EDIT_TYPES)}")
        kind = d["type"]
        if kind not in EDIT_TYPES:
            raise ScenarioError(src, f"{where}.type", f"unknown edit {kind!r}: use one of "
                                f"{', '.join(EDIT_TYPES)}")
        req, opt = EDIT_TYPES[kind]
        f = Fields(src, where, d, req | {"type"}, req | opt | {"type"}, error=ScenarioError)
        walls = None
        if "walls" in d:
            w = d["walls"]
            if not isinstance(w, list) or not all(isinstance(x, str) for x in w) or not w:
                raise ScenarioError(src, f"{where}.walls", "expected a list of structure names")
            walls = tuple(w)
        if kind == "sphenoidotomy":
            dia = f.number("diameter_mm", lo=0.5, hi=MAX_OPENING_MM, unit="mm",
                           why="wider than a sphenoid sinus")
            depth = f.number("depth_mm", DEFAULT_DEPTH_MM, lo=0.2, hi=20.0, unit="mm",
                             why="thicker than the sphenoid face and rostrum")
            normal = None
            if "normal" in d:
                normal = _unit(d["normal"], src, f"{where}.normal")
            out.append(Edit(kind, i, center=_vec(d["center_mm"], src, f"{where}.center_mm") * 1e-3,
                            diameter=dia * 1e-3, depth=depth * 1e-3, normal=normal, walls=walls,
                            free_space=True))
        elif kind in ("posterior_septectomy", "resection"):
            lo = _vec(d["min_mm"], src, f"{where}.min_mm") * 1e-3
            hi = _vec(d["max_mm"], src, f"{where}.max_mm") * 1e-3
            if np.any(hi <= lo):
                raise ScenarioError(src, f"{where}.max_mm", "max_mm must exceed min_mm on "
                                    "every axis")
            structure = f.string("structure") if "structure" in d else None
            out.append(Edit(kind, i, box=np.array([lo, hi]), structure=structure, walls=walls,
                            free_space=f.boolean("free_space", kind == "posterior_septectomy")))
        else:  # lateralization
            disp = _vec(d["displacement_mm"], src, f"{where}.displacement_mm") * 1e-3
            if np.linalg.norm(disp) > 20e-3:
                raise ScenarioError(src, f"{where}.displacement_mm", "a push of more than 20 mm "
                                    "leaves the nasal cavity: give the displacement in mm")
            out.append(Edit(kind, i, structure=f.string("structure"), displacement=disp))
    return tuple(out)


def _vec(v, src: str, where: str) -> np.ndarray:
    from tacter_ctrl.yaml_io import check_vector

    def fail(problem):
        raise ScenarioError(src, where, problem)

    return np.array(check_vector(v, 3, fail), float)


def _unit(v, src: str, where: str) -> np.ndarray:
    a = _vec(v, src, where)
    n = float(np.linalg.norm(a))
    if n < 1e-12:
        raise ScenarioError(src, where, "the normal must not be zero")
    return a / n


# ------------------------------------------------------------------------------ applying
def _trimesh(s):
    import trimesh

    return trimesh.Trimesh(np.asarray(s.vertices) * 1e3, np.asarray(s.faces), process=False)


def _boxes_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all(a[0] <= b[1]) and np.all(b[0] <= a[1]))


def face_normal_at(structures, point: np.ndarray, radius: float, names=None
                   ) -> tuple[np.ndarray, str]:
    """Axis of the wall surface around ``point`` (m) within ``radius`` (m), and the wall.

    The nearest wall is taken; its triangles within ``radius`` of the point vote with their
    area (capped at the disc's area) for a direction (principal axis of sum a n n^T), so
    the rim of a natural ostium in the face does not tilt the axis of the opening.
    """
    from trimesh.triangles import closest_point

    p = np.asarray(point, float) * 1e3
    best = None
    for s in structures:
        if s.role != "wall" or (names is not None and s.name not in names):
            continue
        m = _trimesh(s)
        _, dist, _ = m.nearest.on_surface(p[None])
        if best is None or dist[0] < best[0]:
            best = (float(dist[0]), m, s.name)
    if best is None:
        raise ValueError("no wall structure to take a normal from")
    m = best[1]
    r = max(radius * 1e3, best[0] + 1e-6)
    tris = m.triangles
    cp = closest_point(tris, np.repeat(p[None], len(tris), 0))
    near = np.linalg.norm(cp - p, axis=1) <= r
    w = np.minimum(m.area_faces[near], np.pi * r * r)
    n = m.face_normals[near]
    tensor = (n * w[:, None]).T @ n
    axis = np.linalg.eigh(tensor)[1][:, -1]
    return axis / np.linalg.norm(axis), best[2]


def region_mesh(edit: Edit, structures, src: str = "<edits>"):
    """The region an edit removes and the region it makes free (closed trimeshes, mm; the same
    except for a sphenoidotomy, whose free part reaches :data:`OPENING_REACH_MM` further on
    both sides), and the axis used (or None)."""
    import trimesh

    from tacter_ctrl.anatomy.phantom import _box, _cylinder

    if edit.kind == "sphenoidotomy":
        n = edit.normal
        if n is None:
            try:
                n, _ = face_normal_at(structures, edit.center, edit.diameter / 2, edit.walls)
            except ValueError as exc:
                raise ScenarioError(src, f"edits[{edit.index}]", "a sphenoidotomy needs a wall "
                                    "to open (or give normal:)") from exc
        c = edit.center * 1e3
        h = edit.depth * 1e3 / 2
        r = edit.diameter * 1e3 / 2
        f = h + OPENING_REACH_MM
        return (_cylinder(c - h * n, c + h * n, r, sections=48),
                _cylinder(c - f * n, c + f * n, r, sections=48), n)
    if edit.box is not None:
        box = _box(edit.box[0] * 1e3, edit.box[1] * 1e3)
        return box, box, None
    return trimesh.Trimesh(), trimesh.Trimesh(), None


def apply_edits(structures, edits, src: str = "<edits>"):
    """Apply ``edits`` in order to a list of :class:`Structure` (m).

    Returns
    -------
    structures : list of Structure — cut, moved, removed and added as declared.
    applied : tuple of AppliedEdit

    Raises
    ------
    ScenarioError
        An edit names an unknown structure, pushes or cuts a critical structure, or cuts
        nothing.
    """
    structures = list(structures)
    applied = []
    for e in edits:
        if e.kind == "lateralization":
            structures, a = _push(structures, e, src)
        else:
            structures, a = _cut(structures, e, src)
        applied.append(a)
    return structures, tuple(applied)


def _named(structures, name: str, e: Edit, src: str):
    for s in structures:
        if s.name == name:
            return s
    raise ScenarioError(src, f"edits[{e.index}].structure", f"no structure {name!r}; have "
                        f"{', '.join(s.name for s in structures)}")


def _push(structures, e: Edit, src: str):
    from dataclasses import replace

    s = _named(structures, e.structure, e, src)
    if s.role != "wall":
        raise ScenarioError(src, f"edits[{e.index}].structure", f"{s.name!r} is a {s.role} "
                            "structure: only walls (turbinates, septum) can be pushed")
    if s.is_volume:
        moved = _push_volume(s, e)
    else:
        v = np.asarray(s.vertices) + e.displacement
        v.setflags(write=False)
        moved = replace(s, vertices=v, source=f"{s.source} (pushed by edit {e.index})")
    out = [moved if x is s else x for x in structures]
    d = np.round(e.displacement * 1e3, 2).tolist()
    label = f"lateralization of {s.name} by {d} mm"
    return out, AppliedEdit(e, label, (), (), None, s.name, None, None, None, 0.0)


def _voxel_centres(vol) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices and anatomy positions (m) of a mask's voxels that are set."""
    flat = np.flatnonzero(vol.mask)
    ijk = np.stack(np.unravel_index(flat, vol.mask.shape), 1).astype(float)
    a = np.asarray(vol.affine, float)
    return flat, ijk @ a[:3, :3].T + a[:3, 3]


def _volume_in_region(s, region_m) -> np.ndarray:
    """Flat indices of the structure's voxels whose centres lie in the region (mesh, m)."""
    from tacter_ctrl.anatomy.sdf import inside_mesh

    flat, pts = _voxel_centres(s.volume)
    lo, hi = region_m[0].min(0), region_m[0].max(0)
    near = np.all((pts >= lo) & (pts <= hi), axis=1)
    if not near.any():
        return flat[:0]
    inside = inside_mesh(region_m[0], region_m[1], pts[near])
    return flat[near][inside]


def _with_mask(s, mask: np.ndarray, note: str):
    from tacter_ctrl.anatomy.scenario import Structure
    from tacter_ctrl.anatomy.voxel_sdf import VoxelMask

    vol = VoxelMask(mask, s.volume.affine, f"{s.volume.source} ({note})")
    return Structure(s.name, s.role, s.margin, None, None, f"{s.source} ({note})", s.snomed,
                     s.color, volume=vol)


def _push_volume(s, e: Edit):
    """A label-map wall shifted by the displacement rounded to whole voxels."""
    a = np.asarray(s.volume.affine, float)[:3, :3]
    shift = np.rint(np.linalg.solve(a, e.displacement)).astype(int)
    src = s.volume.mask
    mask = np.zeros_like(src)
    dst = tuple(slice(max(k, 0), src.shape[i] + min(k, 0)) for i, k in enumerate(shift))
    org = tuple(slice(max(-k, 0), src.shape[i] - max(k, 0)) for i, k in enumerate(shift))
    mask[dst] = src[org]
    if not mask.any():
        raise ValueError(f"the push moves {s.name!r} out of its label map")
    return _with_mask(s, mask, f"pushed by edit {e.index}, {shift.tolist()} voxels")


def _refuse_critical(structures, e: Edit, region, region_m, rb, src: str) -> None:
    """ScenarioError when the edit's region reaches a critical structure."""
    import trimesh

    for s in structures:
        if s.role != "critical" or not _boxes_overlap(np.asarray(s.bounds), rb):
            continue
        if s.is_volume:
            cut_mm3 = len(_volume_in_region(s, region_m)) * _voxel_mm3(s)
        else:
            cut_mm3 = trimesh.boolean.intersection([_trimesh(s), region],
                                                   engine="manifold").volume
        if cut_mm3 > 1e-6:
            raise ScenarioError(src, f"edits[{e.index}]", f"the {e.kind} would cut critical "
                                f"structure {s.name!r} ({cut_mm3:.2f} mm^3): make it "
                                "smaller or move it")


def _cut_one(s, e: Edit, region, region_m):
    """(structure after the cut or None when removed entirely, removed volume m^3); the
    structure itself and 0 when the region misses it."""
    import trimesh

    from tacter_ctrl.anatomy.scenario import Structure

    if s.is_volume:
        hit = _volume_in_region(s, region_m)
        if not len(hit):
            return s, 0.0
        mask = s.volume.mask.copy()
        mask.flat[hit] = False
        dv = len(hit) * _voxel_mm3(s) * 1e-9
        return (_with_mask(s, mask, f"cut by edit {e.index}: {e.kind}") if mask.any()
                else None), dv
    before = _trimesh(s)
    after = trimesh.boolean.difference([before, region], engine="manifold")
    dv = float(before.volume - (after.volume if len(after.faces) else 0.0))
    if dv <= 1e-6:
        return s, 0.0
    if len(after.faces) == 0 or after.volume <= 1e-6:
        return None, dv * 1e-9
    v = np.asarray(after.vertices, float) * 1e-3
    v.setflags(write=False)
    return Structure(s.name, s.role, s.margin, v, np.asarray(after.faces, np.int64),
                     f"{s.source} (cut by edit {e.index}: {e.kind})", s.snomed,
                     s.color), dv * 1e-9


def _cut(structures, e: Edit, src: str):
    from tacter_ctrl.anatomy.scenario import DEFAULT_MARGIN_MM, Structure

    region, free_region, normal = region_mesh(e, structures, src)
    rb = np.array(region.bounds) * 1e-3
    if e.structure is not None:
        _named(structures, e.structure, e, src)
    names = e.walls if e.walls is not None else ((e.structure,) if e.structure else None)
    for n in names or ():
        _named(structures, n, e, src)
    region_m = (np.asarray(region.vertices, float) * 1e-3, np.asarray(region.faces, np.int64))
    _refuse_critical(structures, e, region, region_m, rb, src)
    out, cut, removed, vol = [], [], [], 0.0
    for s in structures:
        wanted = s.role == "wall" and (names is None or s.name in names)
        if not wanted or not _boxes_overlap(np.asarray(s.bounds), rb):
            out.append(s)
            continue
        after, dv = _cut_one(s, e, region, region_m)
        vol += dv
        if after is None:
            removed.append(s.name)
        else:
            out.append(after)
            if dv > 0:
                cut.append(s.name)
    if not cut and not removed and not e.free_space:
        raise ScenarioError(src, f"edits[{e.index}]", f"the {e.kind} region touches no "
                            "wall: check its coordinates (mm, anatomy frame)")
    added = None
    if e.free_space:
        added = f"{e.kind}_{e.index}"
        v = np.asarray(free_region.vertices, float) * 1e-3
        v.setflags(write=False)
        out.append(Structure(added, "free_space", DEFAULT_MARGIN_MM["free_space"] * 1e-3, v,
                             np.asarray(free_region.faces, np.int64),
                             f"<edit {e.index}: {e.kind}>"))
    return out, AppliedEdit(e, _label(e, cut, removed), tuple(cut), tuple(removed), added, None,
                            region_m[0], region_m[1], normal, vol)


def _voxel_mm3(s) -> float:
    return float(np.prod(s.volume.spacing)) * 1e9


def _label(e: Edit, cut, removed) -> str:
    what = ", ".join(list(cut) + [f"{r} (all)" for r in removed]) or "no wall"
    if e.kind == "sphenoidotomy":
        c = np.round(e.center * 1e3, 1).tolist()
        return f"sphenoidotomy {e.diameter * 1e3:.1f} mm at {c} mm (cuts {what})"
    lo, hi = (np.round(e.box * 1e3, 1)).tolist()
    return f"{e.kind.replace('_', ' ')} box {lo}..{hi} mm (cuts {what})"


def describe(applied) -> list[str]:
    """One line per applied edit (for plan summaries and reports)."""
    return [a.label for a in applied]


# ---------------------------------------------------------------------- sealed targets
#: Lattice spacing of the connectivity check, m.
SEAL_SPACING = 1.0e-3


@dataclass(frozen=True)
class Sealing:
    """Whether free space connects the entry to a target for a body of radius ``radius``.

    Attributes
    ----------
    connected : bool
    walls : tuple of str — walls each of which, removed alone, would connect them (the
        closed faces); empty when connected or when no single wall does.
    radius : float, m — body radius checked (margins added per structure).
    reason : str — one sentence for people ("" when connected).
    """

    connected: bool
    walls: tuple
    radius: float
    reason: str


def _lattice_slacks(field, spacing: float):
    """(free slack, {wall name: slack}, other-solid slack, origin, spacing) on a lattice over
    the clearance region: d - margin per structure (free: max over lumens)."""
    sc = field.scenario
    region = np.asarray(sc.clearance_region, float)
    shape = tuple(int(n) for n in np.floor((region[1] - region[0]) / spacing) + 1)
    axes = [region[0][a] + spacing * np.arange(shape[a]) for a in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    free = np.full(len(pts), -np.inf)
    other = np.full(len(pts), np.inf)
    walls = {}
    for s in sc.structures:
        if s.role not in ("free_space", "wall", "critical"):
            continue
        g = field.grids.get(s.name)
        sat = (-field.band if s.positive_inside else field.band)
        d = np.full(len(pts), sat)
        if g is not None:
            inside = g.contains(pts)
            d[inside] = g.interpolate(pts[inside])
        d = d - s.margin
        if s.role == "free_space":
            np.maximum(free, d, out=free)
        elif s.role == "wall":
            walls[s.name] = d
        else:
            np.minimum(other, d, out=other)
    return free.reshape(shape), {k: v.reshape(shape) for k, v in walls.items()}, \
        other.reshape(shape), region[0], spacing


def sealing(field, target: np.ndarray, radius: float, *, start: np.ndarray | None = None,
            spacing: float = SEAL_SPACING) -> Sealing:
    """Is ``target`` (3,) m joined to the entry through free space for a body of ``radius``?

    Nodes of a lattice over the clearance region are passable where every structure's
    margin slack (grid distance less margin) is at least ``radius``; the entry's and the
    target's passable nodes (within 3 lattice cells) must share a 6-connected component. When
    they do not, each wall is dropped in turn: the walls whose removal alone joins them are
    the closed faces named in the reason.
    """
    sc = field.scenario
    start = sc.entry.point if start is None else np.asarray(start, float)
    free, walls, other, origin, h = _lattice_slacks(field, spacing)
    reach = 3 * h

    def joined(free_, solid):
        from scipy import ndimage

        lab, _ = ndimage.label(np.minimum(np.minimum(free_, other), solid) >= radius)
        a = {int(v) for v in np.unique(lab[_box_slices(lab.shape, origin, h, start, reach)])}
        b = {int(v) for v in np.unique(lab[_box_slices(lab.shape, origin, h, target, reach)])}
        return bool((a & b) - {0})

    def solids(skip=None):
        rest = [v for n, v in walls.items() if n != skip]
        return np.min(np.stack(rest), 0) if rest else np.full(free.shape, np.inf)

    if joined(free, solids()):
        return Sealing(True, (), radius, "")
    # each wall opened in turn: its volume and the band the body cannot use next to it
    # become air (free), so a seam between the lumens on its two sides does not hide the
    # passage; the other walls stay
    opening = [n for n, slack in walls.items()
               if joined(np.where(slack < radius + h, np.inf, free), solids(n))]
    r_mm = radius * 1e3
    if opening:
        what = " or ".join(repr(n) for n in opening)
        reason = (f"sealed: the target lies behind the closed wall {what}: free space does not "
                  f"join it to the entry for a body of radius {r_mm:.2f} mm with its margins "
                  "(declare an opening in the scenario's edits:, e.g. a sphenoidotomy, or run "
                  "'tacter plan --suggest-opening')")
    else:
        reason = (f"sealed: free space does not join the target to the entry for a body of "
                  f"radius {r_mm:.2f} mm with its margins, and no single wall removed would")
    return Sealing(False, tuple(opening), radius, reason)


def _box_slices(shape, origin, spacing, point, reach):
    idx = np.round((np.asarray(point) - origin) / spacing).astype(int)
    k = int(np.ceil(reach / spacing))
    lo = np.maximum(idx - k, 0)
    hi = np.minimum(idx + k + 1, shape)
    return tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))

"""Parametric nasal-cavity phantoms for endoscopic endonasal (transsphenoidal) approaches.

The generator is deterministic: the same variant and seed give the same files byte for byte.
Each structure is one convex primitive (box, ellipsoid, cylinder, capsule), so every mesh is
closed and manifold without boolean operations; free space is the UNION of the lumens
(external approach, nostril/vestibule, right nasal cavity, sphenoidotomy, sphenoid sinus).

Frame (RAS, mm): origin at the base of the columella, +x patient right (the robot uses the
right nostril), +y anterior (the approach goes toward -y), +z superior; the nasal floor is the
plane z = 0. Dimensions come from the literature cited in ``scenarios/README.md``.

Only the right nasal cavity (the working side) is modelled; the septum is its medial wall.
The natural sphenoid ostium (about 3 mm) is smaller than the robot (3.94 mm diameter), so the
free space includes a sphenoidotomy (the ostium enlarged along the approach, as done in every
endoscopic transsphenoidal approach); the natural ostium is kept as a ``target_region``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from tacter_ctrl.anatomy.palette import ROLE_COLORS

#: Robot reach beyond the base, mm: outer flexible 30 + inner translation 30 (assumed lengths,
#: DESIGN.md). The tip is never farther than insertion_max + REACH_BEYOND_BASE_MM from entry.
REACH_BEYOND_BASE_MM = 60.0
VARIANTS = ("typical", "narrow", "deviated")


@dataclass(frozen=True)
class PhantomParams:
    """Phantom dimensions, mm and degrees (see scenarios/README.md for sources)."""

    name: str = "typical"
    description: str = "Typical adult nasal cavity, sellar-type sphenoid sinus"
    ostium_distance: float = 68.0       # columella -> ostium centre (on the sphenoid face)
    ostium_angle_deg: float = 28.0      # elevation of columella -> ostium above the floor
    ostium_lateral: float = 4.8         # ostium centre from the midline
    ostium_width: float = 3.0           # natural ostium diameter
    opening_radius: float = 5.0         # sphenoidotomy radius
    face_thickness: float = 1.5         # sphenoid face (anterior sinus wall)
    sinus_size: tuple = (20.0, 22.0, 22.0)  # width (x), depth (y), height (z)
    sellar_floor_distance: float = 86.0  # columella -> sellar floor
    sellar_bone: float = 1.0            # sellar floor bone between sinus roof and gland
    pituitary_size: tuple = (13.0, 10.0, 8.0)  # width, AP, height
    intercarotid: float = 16.0          # minimum distance between the cavernous ICAs
    carotid_radius: float = 2.5
    septum_half_thickness: float = 1.0
    cavity_width: float = 12.0          # septum face -> lateral wall
    cavity_height: float = 42.0
    corridor_gap: float = 7.0           # septum face -> middle turbinate medial face
    corridor_y: float = -33.0           # middle turbinate centre (y)
    middle_turbinate: tuple = (5.0, 32.0, 13.0)   # extents x, y, z
    middle_turbinate_z: float = 19.0
    inferior_turbinate: tuple = (9.0, 42.0, 10.0)
    inferior_turbinate_z: float = 7.0
    vestibule_radius: float = 4.0
    entry: tuple = (1.0, 3.0)           # nostril entry point: y and z (x from the corridor)
    corridor_x: float | None = None     # x of the trajectory at corridor_y (None: gap centre)
    deviation: tuple | None = None      # septal deviation ellipsoid (cx,cy,cz, ax,ay,az) or None
    insertion_max: float = 45.0
    jitter: float = 0.3                 # seeded perturbation amplitude, mm (landmark-preserving)
    # Options of the detailed generator (the shipped variants leave them off; see
    # :func:`detailed_params` and :func:`cohort_params`):
    detailed: bool = False              # turbinate scrolls, two-part septum, ethmoid cells
    face_closed: bool = False           # bony sphenoid face; no opening unless an edit declares one
    sphenoidotomy_mm: float | None = None  # declared sphenoidotomy diameter (edits:) or None
    turbinate_bone: float = 1.5         # scroll thickness of the turbinates, mm
    cartilage_length: float = 28.0      # columella side: quadrangular cartilage, then bone, mm


def variant_params(variant: str) -> PhantomParams:
    """Parameters of a shipped variant: ``typical``, ``narrow`` or ``deviated``."""
    base = PhantomParams()
    if variant == "typical":
        return base
    if variant == "narrow":
        return replace(base, name="narrow", description="Narrow corridor: 5.6 mm between "
                       "septum and middle turbinate, small vestibule and sphenoidotomy",
                       septum_half_thickness=0.75, corridor_gap=5.6, ostium_lateral=3.55,
                       corridor_x=3.55, opening_radius=3.6, vestibule_radius=3.4,
                       cavity_width=10.0, ostium_distance=66.0, sellar_floor_distance=84.0,
                       intercarotid=15.0)
    if variant == "deviated":
        return replace(base, name="deviated", description="Septum deviated to the right: a "
                       "bulge narrows the corridor to about 5.5 mm and pushes it laterally",
                       corridor_gap=7.8, ostium_lateral=6.0, corridor_x=6.0,
                       opening_radius=4.5, deviation=(0.0, -26.0, 16.0, 3.2, 12.0, 9.0),
                       ostium_distance=70.0, sellar_floor_distance=88.0)
    raise ValueError(f"unknown phantom variant {variant!r}: use one of {', '.join(VARIANTS)}")


#: Standard sphenoidotomy of the cohort study and of ``--face closed`` phantoms, mm: the
#: 10-15 mm opening of a standard endoscopic transsphenoidal approach (scenarios/README.md).
STANDARD_SPHENOIDOTOMY_MM = 12.0

#: Literature-sampled variation of the cohort phantoms: name -> (mean, sd, lo, hi), mm or deg
#: (truncated normal; sources and the assumed values in scenarios/README.md).
COHORT_DISTRIBUTIONS = {
    "ostium_distance": (69.7, 4.25, 62.0, 76.0),    # columella -> anterior sphenoid wall
    "sellar_offset": (16.5, 2.0, 12.5, 20.5),       # sellar floor minus face distance
    "ostium_angle_deg": (29.45, 3.25, 24.0, 35.0),  # columella-sellar line above the floor
    "ostium_width": (3.1, 0.9, 1.5, 4.5),
    "ostium_medial_margin": (3.2, 1.5, 0.5, 6.0),   # medial margin of the ostium from midline
    "intercarotid": (16.2, 2.0, 12.5, 20.0),        # minimal intercarotid distance
    "corridor_gap": (7.0, 0.8, 5.6, 8.6),           # septum -> middle turbinate (assumed)
    "middle_turbinate_length": (30.0, 3.9, 24.0, 36.0),
    "sinus_width": (20.0, 2.0, 17.0, 23.0),
    "sinus_depth": (22.0, 2.0, 18.5, 24.0),
    "sinus_height": (22.0, 2.0, 18.5, 24.0),
    "vestibule_radius": (4.0, 0.3, 3.5, 4.6),
}
#: Room kept between the cohort's entry axis and the septum / middle turbinate, mm: the outer
#: robot's radius 1.97 mm + the 0.5 mm wall margin + 0.3 mm.
COHORT_AXIS_ROOM_MM = 2.77
#: Share of cohort phantoms with a septal deviation toward the working side.
COHORT_DEVIATION_RATE = 0.25


def detailed_params(variant: str = "typical", *, face_closed: bool = True,
                    sphenoidotomy_mm: float | None = None, name: str | None = None
                    ) -> PhantomParams:
    """A shipped variant's dimensions with the detailed anatomy: turbinate scrolls, a
    cartilaginous and a bony septum, ethmoid cells and (``face_closed``) a bony sphenoid face
    pierced only by the natural ostium. ``sphenoidotomy_mm`` declares an opening (a scenario
    edit, applied at load) of that diameter around the ostium."""
    base = variant_params(variant)
    if sphenoidotomy_mm is not None and not face_closed:
        raise ValueError("a declared sphenoidotomy needs a closed face (face_closed=True)")
    suffix = "closed" if face_closed else "open"
    if sphenoidotomy_mm is not None:
        suffix = f"sphenoidotomy{sphenoidotomy_mm:g}"
    return replace(base, name=name or f"{variant}_detailed_{suffix}",
                   description=base.description + "; detailed anatomy (turbinate scrolls, "
                   "two-part septum, ethmoid cells" + (", closed sphenoid face" if face_closed
                                                       else "") + ")",
                   detailed=True, face_closed=face_closed, sphenoidotomy_mm=sphenoidotomy_mm)


def _truncnorm(rng, mean: float, sd: float, lo: float, hi: float) -> float:
    for _ in range(1000):
        x = rng.normal(mean, sd)
        if lo <= x <= hi:
            return float(x)
    return float(np.clip(mean, lo, hi))


def cohort_params(index: int, seed: int = 0, *, sphenoidotomy_mm: float | None = None
                  ) -> PhantomParams:
    """Parameters of cohort phantom ``index``: detailed anatomy, closed sphenoid face, and the
    landmark dimensions drawn from :data:`COHORT_DISTRIBUTIONS` (deterministic in ``seed``
    and ``index``; the same person whatever ``sphenoidotomy_mm``)."""
    rng = np.random.default_rng([int(seed), int(index), 18])
    d = {k: _truncnorm(rng, *v) for k, v in COHORT_DISTRIBUTIONS.items()}
    deviated = bool(rng.uniform() < COHORT_DEVIATION_RATE)
    bulge = float(rng.uniform(1.0, 2.0))
    base = PhantomParams()
    s = base.septum_half_thickness
    gap = d["corridor_gap"] + (bulge if deviated else 0.0)
    # the entry axis runs parallel to the septum at the ostium's distance from the midline,
    # clamped into the corridor (septum or bulge .. middle turbinate) with room for the robot
    # and its margins: a surgeon's line of sight to the face
    room = COHORT_AXIS_ROOM_MM
    lateral = float(np.clip(d["ostium_medial_margin"] + d["ostium_width"] / 2,
                            s + (bulge if deviated else 0.0) + room, s + gap - room))
    corridor_x = lateral
    tag = f"cohort_{index:02d}"
    name = tag + ("_closed" if sphenoidotomy_mm is None else f"_sphenoidotomy{sphenoidotomy_mm:g}")
    return replace(
        base, name=name, description=f"Cohort phantom {index} (seed {seed}): literature-sampled "
        f"dimensions{', septal deviation' if deviated else ''}, closed sphenoid face",
        ostium_distance=d["ostium_distance"],
        sellar_floor_distance=d["ostium_distance"] + d["sellar_offset"],
        ostium_angle_deg=d["ostium_angle_deg"], ostium_width=d["ostium_width"],
        ostium_lateral=lateral, intercarotid=d["intercarotid"], corridor_gap=gap,
        corridor_x=corridor_x,
        middle_turbinate=(base.middle_turbinate[0], d["middle_turbinate_length"],
                          base.middle_turbinate[2]),
        sinus_size=(d["sinus_width"], d["sinus_depth"], d["sinus_height"]),
        vestibule_radius=d["vestibule_radius"],
        deviation=(0.0, -26.0, 16.0, s + bulge, 12.0, 9.0) if deviated else None,
        detailed=True, face_closed=True, sphenoidotomy_mm=sphenoidotomy_mm)


def write_cohort(out_dir: str | Path, count: int = 20, seed: int = 0, *,
                 sphenoidotomy_mm: float | None = STANDARD_SPHENOIDOTOMY_MM) -> list[Path]:
    """Write ``count`` cohort phantoms, each twice when ``sphenoidotomy_mm`` is given (closed
    face, and the same person with the declared opening); returns the scenario files."""
    out = []
    for i in range(count):
        out.append(write_phantom(out_dir, params=cohort_params(i, seed), seed=seed * 1000 + i))
        if sphenoidotomy_mm is not None:
            out.append(write_phantom(out_dir, params=cohort_params(
                i, seed, sphenoidotomy_mm=sphenoidotomy_mm), seed=seed * 1000 + i))
    return out


# --------------------------------------------------------------------------------- geometry
def _box(lo, hi):
    import trimesh

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo,
                                transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def _ellipsoid(center, semi_axes, subdivisions=2):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    m.vertices = m.vertices * np.asarray(semi_axes, float) + np.asarray(center, float)
    return m


def _cylinder(p0, p1, radius, sections=24):
    import trimesh

    return trimesh.creation.cylinder(radius=radius, segment=np.array([p0, p1], float),
                                     sections=sections)


def _capsule(p0, p1, radius):
    import trimesh

    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    m = trimesh.creation.capsule(height=length, radius=radius, count=[16, 8])
    rot = trimesh.geometry.align_vectors([0, 0, 1], axis / length)
    rot[:3, 3] = (p0 + p1) / 2
    m.apply_transform(rot)
    return m


def _scroll(medial_x: float, y_center: float, z_center: float, length: float, radius: float,
            thickness: float, arc_deg: tuple[float, float], sections: int = 11, arc_n: int = 14):
    """A turbinate scroll: a curled bony lamina, convex toward the septum (medial, -x).

    The cross-section (x-z plane) is an annular sector of outer ``radius`` whose most medial
    point is at ``medial_x`` (at full size), spanning ``arc_deg`` (degrees from +x, 180 =
    medial); it is lofted along y over ``length`` with an elliptic taper to 15 % at the ends
    (like the ellipsoid it replaces), so the medial face is never nearer the septum than
    ``medial_x``. Closed, manifold and consistently wound.
    """
    import trimesh

    cx = medial_x + radius
    a = np.radians(np.linspace(arc_deg[0], arc_deg[1], arc_n))
    u = np.linspace(-1.0, 1.0, sections)
    scale = 0.15 + 0.85 * np.sqrt(np.clip(1.0 - u ** 2, 0.0, 1.0))
    rings = []
    for ui, sc in zip(u, scale, strict=True):
        ro, ri = radius * sc, max(radius * sc - thickness, 0.3)
        outer = np.stack([cx + ro * np.cos(a), np.full(arc_n, y_center + ui * length / 2),
                          z_center + ro * np.sin(a)], 1)
        inner = np.stack([cx + ri * np.cos(a), np.full(arc_n, y_center + ui * length / 2),
                          z_center + ri * np.sin(a)], 1)
        rings.append(np.vstack([outer, inner[::-1]]))  # closed outline, 2 * arc_n points
    m = 2 * arc_n
    v = np.vstack(rings)
    faces = []
    for k in range(sections - 1):
        b0, b1 = k * m, (k + 1) * m
        for j in range(m):
            j1 = (j + 1) % m
            faces += [[b0 + j, b0 + j1, b1 + j1], [b0 + j, b1 + j1, b1 + j]]
    for k, flip in ((0, True), (sections - 1, False)):  # caps: strip between the two arcs
        b = k * m
        for j in range(arc_n - 1):
            o0, o1, i0, i1 = b + j, b + j + 1, b + m - 1 - j, b + m - 2 - j
            tri = [[o0, i0, o1], [o1, i0, i1]]
            faces += [t[::-1] for t in tri] if flip else tri
    mesh = trimesh.Trimesh(v, np.array(faces), process=True)
    trimesh.repair.fix_normals(mesh)  # one consistent, outward winding (caps and strips)
    if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0):
        raise RuntimeError("turbinate scroll mesh is not closed and consistently wound")
    return mesh


def _septum_parts(p: PhantomParams, y_face: float) -> list:
    """The septum as its anterior cartilaginous part (quadrangular cartilage) and posterior
    bony part (perpendicular plate of the ethmoid and vomer), overlapping by 1 mm."""
    s = p.septum_half_thickness
    y_c = -3.0 - p.cartilage_length
    return [("septal_cartilage", "wall", _box([-s, y_c - 0.5, 0.0], [s, -3.0, p.cavity_height]),
             {"description": "quadrangular cartilage (anterior septum)"}),
            ("bony_septum", "wall", _box([-s, y_face, 0.0], [s, y_c + 0.5, p.cavity_height]),
             {"description": "perpendicular plate of the ethmoid and vomer (posterior "
                             "septum): the part a posterior septectomy removes"})]


def _sphenoid_face(p: PhantomParams, ostium: np.ndarray, s_lo: np.ndarray, s_hi: np.ndarray):
    """The bony anterior wall of the sphenoid sinus, pierced only by the natural ostium
    (``ostium_width``, narrower than the robot): it seals the sinus from the nasal cavity."""
    import trimesh

    y_face = ostium[1]
    lo = [min(s_lo[0], -p.septum_half_thickness) - 1.0, y_face - p.face_thickness,
          min(0.0, s_lo[2]) - 1.0]
    hi = [max(s_hi[0], p.septum_half_thickness + p.cavity_width) + 1.0, y_face,
          max(p.cavity_height, s_hi[2]) + 1.0]
    plate = _box(lo, hi)
    hole = _cylinder(ostium + [0, 1.0, 0], ostium - [0, p.face_thickness + 1.0, 0],
                     p.ostium_width / 2, sections=24)
    face = trimesh.boolean.difference([plate, hole], engine="manifold")
    return ("sphenoid_face", "wall", face,
            {"description": "anterior wall of the sphenoid sinus (closed: open it with a "
                            "sphenoidotomy edit)"})


def _turbinate_scrolls(p: PhantomParams, mt_jitter, it_jitter) -> list:
    """Middle and inferior turbinates as scrolls curling laterally (bony laminae)."""
    s = p.septum_half_thickness
    mx, my, mz = p.middle_turbinate
    ix, iy, iz = p.inferior_turbinate
    middle = _scroll(s + p.corridor_gap, p.corridor_y, p.middle_turbinate_z, my + 2 * mt_jitter[0],
                     mz / 2 + mt_jitter[1], p.turbinate_bone, (75.0, 290.0))
    inferior = _scroll(s + p.cavity_width - ix + 2.0, p.corridor_y + it_jitter,
                       p.inferior_turbinate_z, iy, iz / 2, p.turbinate_bone, (60.0, 300.0))
    return [("middle_turbinate", "wall", middle,
             {"description": "middle turbinate (scroll, convex toward the septum)"}),
            ("inferior_turbinate", "wall", inferior,
             {"description": "inferior turbinate (scroll)"})]


def _ethmoid_cells(p: PhantomParams, y_face: float, seed: int) -> list:
    """Ethmoid bulla and posterior ethmoid cells on the lateral wall above the middle
    turbinate (bony labyrinth: solids to the robot), lateral to the corridor."""
    rng = np.random.default_rng([int(seed), 7])  # own stream: the base jitter is unchanged
    s = p.septum_half_thickness
    lat = s + p.cavity_width
    top = p.middle_turbinate_z + p.middle_turbinate[2] / 2
    medial_limit = s + p.corridor_gap + 1.5  # never into the septum-turbinate corridor
    out = []
    ax = max(lat - medial_limit, 1.5)
    out.append(("ethmoid_bulla", "wall",
                _ellipsoid([lat, p.corridor_y + 8.0, top + 3.5], [ax, 5.0, 4.0]),
                {"description": "ethmoid bulla"}))
    ys = np.linspace(p.corridor_y - 6.0, y_face + 5.0, 3)
    for k, y in enumerate(ys, 1):
        r = float(rng.uniform(2.5, 3.5))
        out.append((f"ethmoid_cell_{k}", "wall",
                    _ellipsoid([lat + 1.0, y, top + 6.0 + float(rng.uniform(-1, 1))],
                               [max(min(r, lat + 1.0 - medial_limit), 1.0), r, r]),
                    {"description": "posterior ethmoid cell"}))
    return out


@dataclass(frozen=True)
class PhantomGeometry:
    """Generated phantom: meshes (mm) with roles, plus entry, targets and landmarks (mm)."""

    params: PhantomParams
    structures: tuple        # (name, role, trimesh.Trimesh, extra yaml dict)
    entry_point: np.ndarray
    direction: np.ndarray
    targets: tuple           # (name, point, approach or None, reachable, reason)
    landmarks: dict


def build_phantom(params: PhantomParams, seed: int = 0) -> PhantomGeometry:
    """Build the phantom geometry for ``params``; ``seed`` drives a small jitter (mm) of the
    turbinates and vessels that keeps the literature landmarks and the corridor width."""
    rng = np.random.default_rng(seed)
    j = params.jitter

    def jit(n=1):
        return rng.uniform(-j, j, n) if n > 1 else float(rng.uniform(-j, j))

    p = params
    th = math.radians(p.ostium_angle_deg)
    lyz = math.sqrt(p.ostium_distance ** 2 - p.ostium_lateral ** 2)
    ostium = np.array([p.ostium_lateral, -lyz * math.cos(th), lyz * math.sin(th)])
    y_face = ostium[1]
    s = p.septum_half_thickness
    # Sphenoid sinus box: anterior wall behind the face, ostium at mid-height of the face.
    sw, sd, sh = p.sinus_size
    s_front = y_face - p.face_thickness
    s_lo = np.array([-sw / 2, s_front - sd, ostium[2] - sh / 2])
    s_hi = np.array([sw / 2, s_front, ostium[2] + sh / 2])
    # Pituitary: floor on the sinus roof + bone, at the cited columella distance.
    pw, pd, ph = p.pituitary_size
    floor_z = s_hi[2] + p.sellar_bone
    floor_y = -math.sqrt(p.sellar_floor_distance ** 2 - floor_z ** 2)
    pit_c = np.array([0.0, floor_y, floor_z + ph / 2])
    # Entry: trajectory through the corridor centre at corridor_y, aimed at the ostium.
    ey, ez = p.entry
    xc = p.corridor_x if p.corridor_x is not None else s + p.corridor_gap / 2
    t = (p.corridor_y - ey) / (ostium[1] - ey)
    ex = (xc - t * ostium[0]) / (1 - t)
    entry = np.array([ex, ey, ez])
    direction = (ostium - entry) / np.linalg.norm(ostium - entry)

    st = []  # (name, role, mesh, extra)
    st.append(("external_approach", "free_space",
               _cylinder(entry - 30 * direction, entry + 1 * direction, 6.0), {}))
    st.append(("nostril_vestibule", "free_space",
               _cylinder(entry - 6 * direction, entry + 16 * direction, p.vestibule_radius),
               {}))
    # closed face: the cavity and the sinus lumens meet inside the bony face, which seals them
    cav_back = y_face - p.face_thickness - 0.5 if p.face_closed else y_face
    st.append(("nasal_cavity", "free_space",
               _box([s, cav_back, 0.0], [s + p.cavity_width, -4.0, p.cavity_height]),
               {"snomed": "279549004"}))
    if not p.face_closed:
        st.append(("sphenoidotomy", "free_space",
                   _cylinder(ostium - 8.0 * direction, ostium + 7.0 * direction,
                             p.opening_radius), {}))
    sinus_hi = np.array([s_hi[0], y_face + 0.5, s_hi[2]]) if p.face_closed else s_hi
    st.append(("sphenoid_sinus", "free_space", _box(s_lo, sinus_hi), {"snomed": "24999009"}))
    if p.detailed:
        st += _septum_parts(p, y_face)
    else:
        st.append(("septum", "wall", _box([-s, y_face, 0.0], [s, -3.0, p.cavity_height]), {}))
    if p.face_closed:
        st.append(_sphenoid_face(p, ostium, s_lo, s_hi))
    if p.deviation is not None:
        cx, cy, cz, ax, ay, az = p.deviation
        st.append(("septal_deviation", "wall", _ellipsoid([cx, cy, cz], [ax, ay, az]), {}))
    mx, my, mz = p.middle_turbinate
    mt_j = (jit(), jit())
    ix, iy, iz = p.inferior_turbinate
    it_j = jit()
    if p.detailed:
        st += _turbinate_scrolls(p, mt_j, it_j)
        st += _ethmoid_cells(p, y_face, seed)
    else:
        st.append(("middle_turbinate", "wall",
                   _ellipsoid([s + p.corridor_gap + mx / 2, p.corridor_y, p.middle_turbinate_z],
                              [mx / 2, my / 2 + mt_j[0], mz / 2 + mt_j[1]]), {}))
        st.append(("inferior_turbinate", "wall",
                   _ellipsoid([s + p.cavity_width - ix / 2 + 2.0, p.corridor_y + it_j,
                               p.inferior_turbinate_z], [ix / 2, iy / 2, iz / 2]), {}))
    st.append(("sphenoid_ostium", "target_region",
               _cylinder(ostium + [0, 0.75, 0], ostium - [0, p.face_thickness + 0.75, 0],
                         p.ostium_width / 2, sections=16), {}))
    st.append(("pituitary", "critical", _ellipsoid(pit_c, [pw / 2, pd / 2, ph / 2]),
               {"snomed": "56329008"}))
    # Cavernous ICAs: horizontal segments lateral to the gland, minimum gap = intercarotid.
    r = p.carotid_radius
    xi = p.intercarotid / 2 + r
    zi = pit_c[2] - 1.0 + jit()
    for side, sx in (("right", 1.0), ("left", -1.0)):
        st.append((f"carotid_{side}", "critical",
                   _capsule([sx * xi, pit_c[1] + 8.0, zi], [sx * xi, pit_c[1] - 8.0, zi - 4.0],
                            r), {"snomed": "86117002"}))
    chiasm_c = np.array([0.0, pit_c[1] + 2.0, pit_c[2] + ph / 2 + 6.0])
    st.append(("optic_chiasm", "critical", _ellipsoid(chiasm_c, [7.0, 4.0, 2.0]), {}))
    for side, sx in (("right", 1.0), ("left", -1.0)):
        st.append((f"optic_nerve_{side}", "critical",
                   _capsule(chiasm_c + [sx * 4.5, 2.5, 0.0],
                            [sx * 12.0, y_face + 2.0, s_hi[2] + 5.0], 2.0),
                   {"snomed": "18234004"}))
    # Prepontine cistern target 8 mm beyond the robot's reach; basilar artery 3.5 mm behind it.
    sinus_c = (s_lo + s_hi) / 2
    reach = p.insertion_max + REACH_BEYOND_BASE_MM
    far = reach + 8.0
    unreach_y = entry[1] - math.sqrt(far ** 2 - entry[0] ** 2 - (sinus_c[2] - entry[2]) ** 2)
    basilar_y = unreach_y - 3.5
    st.append(("basilar_artery", "critical",
               _capsule([0, basilar_y, s_lo[2] - 10.0], [0, basilar_y, s_hi[2] + 8.0], 1.5),
               {"snomed": "59011009"}))

    sellar_face = np.array([0.0, floor_y, s_hi[2] - 2.5])
    unreachable = np.array([0.0, unreach_y, sinus_c[2]])
    dist_unreach = float(np.linalg.norm(unreachable - entry))
    reason = (f"prepontine cistern behind the clivus: {dist_unreach:.1f} mm from the entry "
              f"point, beyond the reach of {reach:.0f} mm (insertion {p.insertion_max:.0f} mm + "
              f"outer 30 mm + inner 30 mm), and outside the free space (behind clival bone)")
    targets = (
        ("sphenoid_ostium", ostium, direction, True, None),
        ("sphenoid_sinus_center", sinus_c, None, True, None),
        ("sellar_face", sellar_face, _unit(sellar_face - ostium), True, None),
        ("prepontine_cistern", unreachable, None, False, reason),
    )
    landmarks = {"columella": np.zeros(3), "sellar_floor": np.array([0.0, floor_y, floor_z]),
                 "ostium_center": ostium}
    return PhantomGeometry(p, tuple(st), entry, direction, targets, landmarks)


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _robot_relpath(folder: Path) -> str:
    """Path of the shipped TACTER robot file relative to ``folder`` (POSIX separators)."""
    import importlib.resources
    import os

    robot = Path(str(importlib.resources.files("scenarios"))) / "robots" / "tacter.yaml"
    return Path(os.path.relpath(robot.resolve(), folder.resolve())).as_posix()


_COLORS = ROLE_COLORS


#: Options of the detailed generator: written to the scenario's generator block only when set
#: (the shipped variants' files stay as they were).
_DETAIL_KEYS = ("detailed", "face_closed", "sphenoidotomy_mm", "turbinate_bone",
                "cartilage_length")


def _params_doc(params: PhantomParams) -> dict:
    default = PhantomParams()
    out = {}
    for k, v in asdict(params).items():
        if k in _DETAIL_KEYS and not params.detailed and v == getattr(default, k):
            continue
        out[k] = list(v) if isinstance(v, tuple) else v
    return out


def write_phantom(out_dir: str | Path, variant: str = "typical", seed: int = 0,
                  params: PhantomParams | None = None) -> Path:
    """Generate a phantom and write ``out_dir/<name>/scenario.yaml`` with binary PLY meshes.

    Parameters
    ----------
    out_dir : str or Path
        Parent folder; the scenario goes into ``out_dir/<params.name>``.
    variant : str
        One of :data:`VARIANTS` (ignored when ``params`` is given).
    seed : int
        Jitter seed (deterministic).
    params : PhantomParams or None
        Custom parameters.

    Returns
    -------
    Path of the written scenario file. Files are written atomically.
    """
    import yaml

    from tacter_ctrl.anatomy.io_mesh import atomic_write_bytes, write_mesh

    params = params or variant_params(variant)
    geo = build_phantom(params, seed)
    folder = Path(out_dir) / params.name
    folder.mkdir(parents=True, exist_ok=True)

    def r(a, nd=3):
        return [round(float(x), nd) for x in a]

    structures = []
    for name, role, mesh, extra in geo.structures:
        fname = f"{name}.ply"
        v = np.round(np.asarray(mesh.vertices), 4)
        write_mesh(folder / fname, v, mesh.faces)
        d = {"name": name, "role": role, "mesh": fname, "color": _COLORS[role]}
        d.update(extra)
        structures.append(d)
    targets = []
    for name, point, approach, reachable, reason in geo.targets:
        d = {"name": name, "point_mm": r(point)}
        if approach is not None:
            d["approach"] = r(approach, 5)
        if not reachable:
            d["reachable"] = False
            d["reason"] = reason
        targets.append(d)
    roll_ref = np.array([0.0, 0.0, 1.0])
    doc = {
        "name": params.name,
        "description": params.description + " (generated by tacter_ctrl.anatomy.phantom; "
                       "regenerate with 'tacter scenario generate')",
        "units": "mm",
        "coordinates": "RAS",
        "robot": _robot_relpath(folder),
        "entry": {"point_mm": r(geo.entry_point), "direction": r(geo.direction, 6),
                  "roll_reference": r(roll_ref, 6), "insertion_mm": [0.0, params.insertion_max]},
        "targets": targets,
        "landmarks_mm": {k: r(v) for k, v in geo.landmarks.items()},
        "structures": structures,
        **({"edits": [{"type": "sphenoidotomy", "center_mm": r(geo.landmarks["ostium_center"]),
                       "diameter_mm": float(params.sphenoidotomy_mm)}]}
           if params.sphenoidotomy_mm is not None else {}),
        "generator": {"variant": params.name, "seed": int(seed),
                      "params": _params_doc(params)},
    }
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)
    header = ("# Generated phantom scenario (RAS, mm). Free space = union of the free_space\n"
              "# structures (robot stays inside); wall/critical = solids (robot stays out).\n")
    path = folder / "scenario.yaml"
    atomic_write_bytes(path, (header + text).encode())
    return path

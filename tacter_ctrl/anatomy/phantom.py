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
    st.append(("nasal_cavity", "free_space",
               _box([s, y_face, 0.0], [s + p.cavity_width, -4.0, p.cavity_height]),
               {"snomed": "279549004"}))
    st.append(("sphenoidotomy", "free_space",
               _cylinder(ostium - 8.0 * direction, ostium + 7.0 * direction, p.opening_radius),
               {}))
    st.append(("sphenoid_sinus", "free_space", _box(s_lo, s_hi), {"snomed": "24999009"}))
    st.append(("septum", "wall", _box([-s, y_face, 0.0], [s, -3.0, p.cavity_height]), {}))
    if p.deviation is not None:
        cx, cy, cz, ax, ay, az = p.deviation
        st.append(("septal_deviation", "wall", _ellipsoid([cx, cy, cz], [ax, ay, az]), {}))
    mx, my, mz = p.middle_turbinate
    st.append(("middle_turbinate", "wall",
               _ellipsoid([s + p.corridor_gap + mx / 2, p.corridor_y, p.middle_turbinate_z],
                          [mx / 2, my / 2 + jit(), mz / 2 + jit()]), {}))
    ix, iy, iz = p.inferior_turbinate
    st.append(("inferior_turbinate", "wall",
               _ellipsoid([s + p.cavity_width - ix / 2 + 2.0, p.corridor_y + jit(),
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
        "generator": {"variant": params.name, "seed": int(seed),
                      "params": {k: (list(v) if isinstance(v, tuple) else v)
                                 for k, v in asdict(params).items()}},
    }
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)
    header = ("# Generated phantom scenario (RAS, mm). Free space = union of the free_space\n"
              "# structures (robot stays inside); wall/critical = solids (robot stays out).\n")
    path = folder / "scenario.yaml"
    atomic_write_bytes(path, (header + text).encode())
    return path

"""Pictures of a scenario: filled PNG slices (matplotlib, Agg), a GLB scene and an offline
interactive 3D view (plotly HTML).

``write_views`` writes ``sagittal.png`` (through the working corridor: the entry and the
first target), ``coronal.png`` and ``axial.png`` (through the middle turbinate: septum, any
septal deviation and the turbinates in section), ``slices.png`` (three slices per axis:
:func:`slice_positions`), ``scene.glb`` (trimesh scene, mm) and ``scene.html`` (plotly,
JavaScript embedded, camera looking down the nasal corridor). Slices paint tissue and bone
outside the airway, outline the scenario's virtual surgery (edits) dashed, and project the
targets with their signed distance from the plane (filled when on it).

Slices are *filled*: every structure's cross-section is painted in its role colour
(:mod:`tacter_ctrl.anatomy.palette`; free space first, then walls, targets and critical
structures on top) from an inside test (libigl winding number) on a 0.2 mm pixel grid, with
its outline; :func:`draw_slice` is shared with the plan report's tip-path picture.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from tacter_ctrl.anatomy.io_mesh import atomic_write_bytes
from tacter_ctrl.anatomy.palette import BONE, EDIT, ENTRY, TARGET, hex_rgb, role_color, role_rgb
from tacter_ctrl.anatomy.scenario import Scenario
from tacter_ctrl.anatomy.view3d import DIRECTIONS

#: Paint order of the roles (later on top).
ROLE_ORDER = ("free_space", "wall", "target_region", "critical")
#: Fill opacity per role in slices.
FILL_ALPHA = {"free_space": 0.45, "wall": 0.95, "target_region": 0.95, "critical": 0.95}
#: Pixel size of filled slices, m.
SLICE_PIXEL = 0.2e-3
_AXIS_NAMES = ("sagittal", "coronal", "axial")


def axis_label(scenario: Scenario, a: int) -> str:
    """'y (mm) -> A' for axis index a, in the scenario's convention."""
    d = DIRECTIONS.get(scenario.coordinates, ("x", "y", "z"))
    return f"{'xyz'[a]} (mm) \u2192 {d[a]}"


def _mask(vertices, faces, bounds, P, axis, value, shape):
    """(h, w) bool: pixels P (n, 3) inside a closed mesh (bounding-box pre-filter)."""
    from tacter_ctrl.anatomy.sdf import inside_mesh

    sb = np.asarray(bounds, float)
    if not (sb[0, axis] <= value <= sb[1, axis]):
        return None
    near = np.all((P >= sb[0] - 1e-9) & (P <= sb[1] + 1e-9), axis=1)
    if not near.any():
        return None
    inside = np.zeros(len(P), bool)
    inside[near] = inside_mesh(vertices, faces, P[near])
    m = inside.reshape(shape)
    return m if m.any() else None


def draw_slice(ax, scenario: Scenario, axis: int, value: float, lo=None, hi=None,
               pixel: float = SLICE_PIXEL, labels: bool = True, *, bone: bool = False,
               edits: bool = True) -> tuple[int, int]:
    """Paint the structures' cross-sections with the plane ``coordinate[axis] = value`` (m)
    into a matplotlib axes, in mm, filled by role colour with outlines.

    Parameters
    ----------
    ax : matplotlib Axes
    scenario : Scenario
    axis : int — 0: sagittal (x = value), 1: coronal (y), 2: axial (z).
    value : float, m
    lo, hi : (2,) float, m or None — extent in the plane's two axes (default: the
        scenario's bounds).
    pixel : float, m
    labels : bool — write structure names at their sections.
    bone : bool — paint everything outside the free-space lumens as tissue and bone
        (:data:`~tacter_ctrl.anatomy.palette.BONE`), as a CT shows it: the airway is then the
        only light region and a closed wall between two lumens shows as bone.
    edits : bool — outline the regions changed by the scenario's virtual surgery (dashed,
        :data:`~tacter_ctrl.anatomy.palette.EDIT`).

    Returns
    -------
    (i, j) : the anatomy axes drawn horizontally and vertically.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    keep = [a for a in range(3) if a != axis]
    b = np.asarray(scenario.bounds, float)
    lo = b[0, keep] if lo is None else np.asarray(lo, float)
    hi = b[1, keep] if hi is None else np.asarray(hi, float)
    u = np.arange(lo[0], hi[0] + pixel / 2, pixel)
    v = np.arange(lo[1], hi[1] + pixel / 2, pixel)
    U, V = np.meshgrid(u, v)
    P = np.empty((U.size, 3))
    P[:, keep[0]], P[:, keep[1]], P[:, axis] = U.ravel(), V.ravel(), value
    shape = (len(v), len(u))
    rgba = np.ones((len(v), len(u), 4))
    present = []
    extent = (lo[0] * 1e3, u[-1] * 1e3, lo[1] * 1e3, v[-1] * 1e3)
    order = sorted(scenario.structures, key=lambda s: ROLE_ORDER.index(s.role)
                   if s.role in ROLE_ORDER else -1)
    masks = []
    for s in order:
        m = _mask(s.vertices, s.faces, s.bounds, P, axis, value, shape)
        if m is not None:
            masks.append((s, m))
    if bone:
        air = np.zeros(shape, bool)
        for s, m in masks:
            if s.role == "free_space":
                air |= m
        rgba[~air, :3] = np.array(hex_rgb(BONE)) / 255.0
    for s, m in masks:
        a = FILL_ALPHA.get(s.role, 0.8)
        c = np.array(role_rgb(s.role))
        rgba[m, :3] = (1 - a) * rgba[m, :3] + a * c
        if s.role not in present:
            present.append(s.role)
    ax.imshow(rgba, origin="lower", extent=extent, interpolation="nearest", zorder=0)
    for s, m in masks:
        ax.contour(u * 1e3, v * 1e3, m.astype(float), levels=[0.5], colors=[role_color(s.role)],
                   linewidths=0.8 if s.role == "free_space" else 1.0, zorder=1,
                   alpha=0.9)
        if labels and s.role != "free_space":
            jj, ii = np.nonzero(m)
            ax.annotate(s.name.replace("_", " "), (u[int(ii.mean())] * 1e3,
                                                    v[int(jj.mean())] * 1e3),
                        fontsize=6, ha="center", va="center", color="k", zorder=5)
    handles = [Patch(facecolor=role_color(r), edgecolor="none", label=r.replace("_", " "))
               for r in ROLE_ORDER if r in present]
    if bone:
        handles.insert(0, Patch(facecolor=BONE, edgecolor="#bbbbbb",
                                label="tissue / bone (outside the airway)"))
    shown_edit = False
    for e in scenario.edits if edits else ():
        if e.region_vertices is None:
            continue
        lo3, hi3 = e.region_vertices.min(0), e.region_vertices.max(0)
        m = _mask(e.region_vertices, e.region_faces, np.array([lo3, hi3]), P, axis, value,
                  shape)
        if m is None:
            continue
        ax.contour(u * 1e3, v * 1e3, m.astype(float), levels=[0.5], colors=[EDIT],
                   linewidths=1.4, linestyles="dashed", zorder=4)
        shown_edit = True
    if shown_edit:
        handles.append(Line2D([], [], color=EDIT, ls="--", label="virtual surgery (edits)"))
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel(axis_label(scenario, keep[0]))
    ax.set_ylabel(axis_label(scenario, keep[1]))
    ax._tacter_role_handles = handles  # legend entries for callers
    return keep[0], keep[1]


#: Targets within this distance of a slice are drawn filled (on the slice), others hollow, m.
ON_SLICE = 1.0e-3


def draw_targets(ax, scenario: Scenario, axis: int, value: float, i: int, j: int,
                 fontsize: float = 7) -> None:
    """Targets projected onto the slice, each labelled with its signed distance from the
    plane (mm, along the slice's normal axis); filled when within :data:`ON_SLICE`."""
    placed: list = []
    for t in scenario.targets:
        q = t.point[[i, j]] * 1e3
        off = float(t.point[axis] - value) * 1e3
        # a label per line: stack those whose anchors share a line (3 mm) within 25 mm
        stack = sum(1 for p in placed if abs(p[1] - q[1]) < 3.0 and abs(p[0] - q[0]) < 25.0)
        placed.append(q)
        on = abs(off) <= ON_SLICE * 1e3
        marker = "D" if t.reachable else "X"
        ax.plot(*q, marker, ms=5, markeredgecolor=TARGET,
                markerfacecolor=TARGET if on else "none", zorder=6)
        where = "on the slice" if on else f"{off:+.1f} mm {'xyz'[axis]}"
        ax.annotate(f"{t.name} ({where})", q, fontsize=fontsize, color=TARGET,
                    xytext=(4, 4 + 1.4 * fontsize * stack), textcoords="offset points",
                    zorder=6)


def _slice_png(scenario: Scenario, axis: int, value: float, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 7), dpi=110)
    i, j = draw_slice(ax, scenario, axis, value, bone=True)
    handles = list(ax._tacter_role_handles)
    e = scenario.entry
    if e is not None:
        p = e.point[[i, j]] * 1e3
        d = e.direction[[i, j]]
        (h,) = ax.plot(*p, "^", color=ENTRY, ms=8, label="entry (projected)")
        ax.annotate("", p + 20 * d, p, arrowprops={"arrowstyle": "->", "color": ENTRY})
        handles.append(h)
    draw_targets(ax, scenario, axis, value, i, j)
    handles += _target_handles()
    ax.set_title(title)
    ax.legend(handles=handles, fontsize=7, loc="lower right")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return path


def _target_handles():
    from matplotlib.lines import Line2D

    return [Line2D([], [], ls="none", marker="D", color=TARGET, label="target on the slice"),
            Line2D([], [], ls="none", marker="D", markerfacecolor="none", color=TARGET,
                   label="target off the slice (distance)")]


def slice_positions(scenario: Scenario) -> dict:
    """Three slice positions per axis (m) with a name each, from the scenario's landmarks:
    sagittal through the working corridor, the midline and lateral to the corridor; coronal
    through the middle turbinate, the sphenoid face and the sinus; axial through the middle
    turbinate, the ostium and the pituitary. Missing landmarks fall back to the scene's
    quartiles."""
    names = {s.name for s in scenario.structures}
    tnames = {t.name for t in scenario.targets}
    b = np.asarray(scenario.bounds, float)

    def q(a, f):
        return float(b[0, a] + f * (b[1, a] - b[0, a]))

    def centre(name, a):
        return float(np.asarray(scenario.structure(name).bounds, float)[:, a].mean())

    ost = scenario.landmarks.get("ostium_center")
    if ost is None and "sphenoid_ostium" in tnames:
        ost = scenario.target("sphenoid_ostium").point
    e = scenario.entry
    xc = float(0.5 * (e.point[0] + ost[0])) if (e is not None and ost is not None) else q(0, .5)
    out = {0: [(xc, "working corridor"), (0.0 if b[0, 0] < 0 < b[1, 0] else q(0, .3),
                                          "midline"), (xc + 5e-3, "lateral to the corridor")]}
    mt = "middle_turbinate" in names
    sinus = "sphenoid_sinus" in names
    out[1] = [(centre("middle_turbinate", 1) if mt else q(1, .7), "middle turbinate"),
              (float(ost[1]) - 0.7e-3 if ost is not None else q(1, .4), "sphenoid face"),
              (centre("sphenoid_sinus", 1) if sinus else q(1, .2), "sphenoid sinus")]
    out[2] = [(centre("middle_turbinate", 2) if mt else q(2, .3), "middle turbinate"),
              (float(ost[2]) if ost is not None else q(2, .5), "ostium"),
              (centre("pituitary", 2) if "pituitary" in names else q(2, .7), "pituitary")]
    return out


def _montage(scenario: Scenario, path: Path, pixel: float = 0.6e-3) -> Path:
    """Nine slices (three per axis, :func:`slice_positions`) with bone, edits and the
    targets projected with their distances, in one PNG."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    pos = slice_positions(scenario)
    fig, axes = plt.subplots(3, 3, figsize=(16, 15), dpi=90)
    handles = {}
    for axis in range(3):
        for k, (value, what) in enumerate(pos[axis]):
            ax = axes[axis, k]
            i, j = draw_slice(ax, scenario, axis, value, pixel=pixel, labels=False, bone=True)
            for h in ax._tacter_role_handles:
                handles.setdefault(h.get_label(), h)
            draw_targets(ax, scenario, axis, value, i, j, fontsize=6)
            ax.set_title(f"{_AXIS_NAMES[axis]} {'xyz'[axis]} = {value * 1e3:.1f} mm ({what})",
                         fontsize=9)
            ax.tick_params(labelsize=7)
            ax.xaxis.label.set_size(8)
            ax.yaxis.label.set_size(8)
    for h in _target_handles():
        handles[h.get_label()] = h
    fig.legend(handles=list(handles.values()), loc="lower center", ncol=4, fontsize=9)
    fig.suptitle(f"{scenario.name}: slices with bone, virtual surgery and projected targets",
                 fontsize=13)
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return path


def write_views(scenario: Scenario, out_dir: str | Path) -> list[Path]:
    """Write the filled PNG slices, GLB scene and HTML view into ``out_dir``; returns the
    paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = [s.name for s in scenario.structures]
    ref = scenario.target("sphenoid_ostium") if "sphenoid_ostium" in \
        [t.name for t in scenario.targets] else (scenario.targets[0] if scenario.targets
                                                 else None)
    e = scenario.entry
    x = (0.5 * (e.point[0] + ref.point[0])) if (e is not None and ref is not None) else \
        float(np.mean(scenario.bounds[:, 0]))
    if "middle_turbinate" in names:
        mt = np.asarray(scenario.structure("middle_turbinate").bounds, float)
        y, z = float(mt[:, 1].mean()), float(mt[:, 2].mean())
        where = "middle turbinate"
    else:
        c = np.asarray(scenario.bounds, float).mean(axis=0)
        y, z, where = float(c[1]), float(c[2]), "scenario centre"
    paths = [
        _slice_png(scenario, 0, x, out / "sagittal.png",
                   f"{scenario.name}: sagittal slice x = {x * 1e3:.1f} mm (working corridor)"),
        _slice_png(scenario, 1, y, out / "coronal.png",
                   f"{scenario.name}: coronal slice y = {y * 1e3:.1f} mm (through the {where})"),
        _slice_png(scenario, 2, z, out / "axial.png",
                   f"{scenario.name}: axial slice z = {z * 1e3:.1f} mm (through the {where})"),
    ]
    paths.append(_montage(scenario, out / "slices.png"))
    paths.append(_glb(scenario, out / "scene.glb"))
    paths.append(_html(scenario, out / "scene.html"))
    return paths


def _glb(scenario: Scenario, path: Path) -> Path:
    import trimesh

    from tacter_ctrl.anatomy.palette import hex_rgb

    scene = trimesh.Scene()
    for s in scenario.structures:
        m = trimesh.Trimesh(s.vertices * 1e3, s.faces, process=False)
        alpha = 70 if s.role == "free_space" else 255
        rgba = [*hex_rgb(role_color(s.role)), alpha]
        m.visual = trimesh.visual.ColorVisuals(m, face_colors=np.tile(rgba, (len(s.faces), 1)))
        scene.add_geometry(m, node_name=s.name, geom_name=s.name)
    atomic_write_bytes(path, scene.export(file_type="glb"))
    return path


def _html(scenario: Scenario, path: Path) -> Path:
    """The plotly 3D view (offline HTML) with the camera down the nasal corridor."""
    from tacter_ctrl.anatomy.view3d import corridor_camera, scene_figure, write_html

    fig = scene_figure(scenario, f"tacter scenario {scenario.name}: view down the nasal "
                       "corridor (drag to rotate, scroll to zoom)")
    if scenario.entry is not None:
        fig.update_layout(scene_camera=corridor_camera(scenario))
    return write_html(fig, path)

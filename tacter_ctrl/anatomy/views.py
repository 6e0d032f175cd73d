"""Pictures of a scenario: filled PNG slices (matplotlib, Agg), a GLB scene and an offline
interactive 3D view (plotly HTML).

``write_views`` writes ``sagittal.png`` (through the working corridor: the entry and the
first target), ``coronal.png`` and ``axial.png`` (through the middle turbinate: septum, any
septal deviation and the turbinates in section), ``scene.glb`` (trimesh scene, mm) and
``scene.html`` (plotly, JavaScript embedded, camera looking down the nasal corridor).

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
from tacter_ctrl.anatomy.palette import ENTRY, TARGET, role_color, role_rgb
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


def draw_slice(ax, scenario: Scenario, axis: int, value: float, lo=None, hi=None,
               pixel: float = SLICE_PIXEL, labels: bool = True) -> tuple[int, int]:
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

    Returns
    -------
    (i, j) : the anatomy axes drawn horizontally and vertically.
    """
    from matplotlib.patches import Patch

    from tacter_ctrl.anatomy.sdf import inside_mesh

    keep = [a for a in range(3) if a != axis]
    b = np.asarray(scenario.bounds, float)
    lo = b[0, keep] if lo is None else np.asarray(lo, float)
    hi = b[1, keep] if hi is None else np.asarray(hi, float)
    u = np.arange(lo[0], hi[0] + pixel / 2, pixel)
    v = np.arange(lo[1], hi[1] + pixel / 2, pixel)
    U, V = np.meshgrid(u, v)
    P = np.empty((U.size, 3))
    P[:, keep[0]], P[:, keep[1]], P[:, axis] = U.ravel(), V.ravel(), value
    rgba = np.ones((len(v), len(u), 4))
    present = []
    extent = (lo[0] * 1e3, u[-1] * 1e3, lo[1] * 1e3, v[-1] * 1e3)
    order = sorted(scenario.structures, key=lambda s: ROLE_ORDER.index(s.role)
                   if s.role in ROLE_ORDER else -1)
    masks = []
    for s in order:
        sb = np.asarray(s.bounds, float)
        if not (sb[0, axis] <= value <= sb[1, axis]):
            continue
        near = np.all((P >= sb[0] - 1e-9) & (P <= sb[1] + 1e-9), axis=1)
        if not near.any():
            continue
        inside = np.zeros(len(P), bool)
        inside[near] = inside_mesh(s.vertices, s.faces, P[near])
        m = inside.reshape(len(v), len(u))
        if not m.any():
            continue
        a = FILL_ALPHA.get(s.role, 0.8)
        c = np.array(role_rgb(s.role))
        rgba[m, :3] = (1 - a) * rgba[m, :3] + a * c
        masks.append((s, m))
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
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel(axis_label(scenario, keep[0]))
    ax.set_ylabel(axis_label(scenario, keep[1]))
    handles = [Patch(facecolor=role_color(r), edgecolor="none", label=r.replace("_", " "))
               for r in ROLE_ORDER if r in present]
    ax._tacter_role_handles = handles  # legend entries for callers
    return keep[0], keep[1]


def _slice_png(scenario: Scenario, axis: int, value: float, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 7), dpi=110)
    i, j = draw_slice(ax, scenario, axis, value)
    handles = list(ax._tacter_role_handles)
    e = scenario.entry
    if e is not None:
        p = e.point[[i, j]] * 1e3
        d = e.direction[[i, j]]
        (h,) = ax.plot(*p, "^", color=ENTRY, ms=8, label="entry (projected)")
        ax.annotate("", p + 20 * d, p, arrowprops={"arrowstyle": "->", "color": ENTRY})
        handles.append(h)
    for t in scenario.targets:
        q = t.point[[i, j]] * 1e3
        ax.plot(*q, "D" if t.reachable else "x", color=TARGET, ms=5)
        ax.annotate(t.name, q, fontsize=7, color=TARGET, xytext=(4, 4),
                    textcoords="offset points")
    ax.set_title(title)
    ax.legend(handles=handles, fontsize=7, loc="lower right")
    fig.tight_layout()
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

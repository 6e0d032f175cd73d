"""Interactive 3D views (plotly) written as one self-contained HTML file that works offline.

:func:`scene_figure` draws a scenario's structures as meshes coloured by role
(:mod:`tacter_ctrl.anatomy.palette`), the entry and the targets, with axes in mm labelled with
the anatomical directions of the scenario's convention (RAS: +x right, +y anterior,
+z superior). Callers add robot bodies (:func:`tube_mesh`), tip paths, markers and animation
frames; :func:`write_html` embeds plotly's JavaScript (``include_plotlyjs=True``) so the page
loads from disk with no network.

plotly is imported only when a view is made (an optional heavy part that fails late).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from tacter_ctrl.anatomy.palette import EDIT, ENTRY, TARGET, role_color
from tacter_ctrl.anatomy.scenario import Scenario

#: Mesh opacity per role (free space faint so the corridor's walls show through it).
OPACITY = {"free_space": 0.12, "wall": 0.55, "critical": 0.9, "target_region": 0.9}
#: Anatomical direction of +x, +y, +z per convention.
DIRECTIONS = {"RAS": ("R", "A", "S"), "LPS": ("L", "P", "S")}


def _plotly():
    try:
        import plotly.graph_objects as go
    except ImportError as exc:  # pragma: no cover - plotly is a dependency
        raise ImportError("the 3D HTML views need plotly: pip install plotly") from exc
    return go


def axis_titles(convention: str) -> tuple[str, str, str]:
    """Axis titles in mm with the anatomical direction each axis points to."""
    d = DIRECTIONS.get(convention, ("x", "y", "z"))
    return tuple(f"{a} (mm) \u2192 {b}" for a, b in zip("xyz", d, strict=True))


def tube_mesh(nodes: np.ndarray, radii, sections: int = 12):
    """Triangle mesh of a tube of varying radius along a polyline.

    Parameters
    ----------
    nodes : (n, 3) float — centreline (any length unit; radii in the same unit)
    radii : (n,) float or float
    sections : int — vertices per ring

    Returns
    -------
    vertices : (n * sections, 3) float;  faces : (2 * (n - 1) * sections, 3) int
    """
    p = np.asarray(nodes, float)
    r = np.broadcast_to(np.asarray(radii, float), (len(p),))
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2:
        raise ValueError(f"nodes must have shape (n >= 2, 3), got {p.shape}")
    t = np.gradient(p, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    ref = np.where(np.abs(t[:, [2]]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    a = np.cross(t, ref)
    a /= np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    b = np.cross(t, a)
    ang = np.linspace(0.0, 2 * math.pi, sections, endpoint=False)
    ring = np.cos(ang)[None, :, None] * a[:, None, :] + np.sin(ang)[None, :, None] * b[:, None, :]
    v = (p[:, None, :] + r[:, None, None] * ring).reshape(-1, 3)
    i = np.arange(len(p) - 1)[:, None] * sections
    j = np.arange(sections)[None, :]
    j1 = (j + 1) % sections
    f1 = np.stack([i + j, i + j1, i + sections + j], -1)
    f2 = np.stack([i + j1, i + sections + j1, i + sections + j], -1)
    return v, np.concatenate([f1.reshape(-1, 3), f2.reshape(-1, 3)])


def mesh_trace(vertices, faces, color: str, name: str, opacity: float = 1.0,
               legendgroup: str | None = None, showlegend: bool = True, hover: str = ""):
    """A plotly Mesh3d of a triangle mesh (vertices in mm)."""
    go = _plotly()
    v = np.asarray(vertices, float)
    f = np.asarray(faces, int)
    return go.Mesh3d(x=v[:, 0], y=v[:, 1], z=v[:, 2], i=f[:, 0], j=f[:, 1], k=f[:, 2],
                     color=color, opacity=opacity, name=name, flatshading=True,
                     legendgroup=legendgroup or name, showlegend=showlegend,
                     hovertemplate=(hover or name) + "<extra></extra>",
                     lighting={"ambient": 0.55, "diffuse": 0.8, "specular": 0.1})


def line_trace(points_mm, color: str, name: str, width: float = 4, dash: str = "solid",
               showlegend: bool = True):
    """A plotly 3D polyline (mm)."""
    go = _plotly()
    p = np.asarray(points_mm, float)
    return go.Scatter3d(x=p[:, 0], y=p[:, 1], z=p[:, 2], mode="lines", name=name,
                        line={"color": color, "width": width, "dash": dash},
                        showlegend=showlegend, hoverinfo="name")


def marker_trace(points_mm, color: str, name: str, text=None, size: float = 6,
                 symbol: str = "circle", showlegend: bool = True):
    """Labelled 3D markers (mm)."""
    go = _plotly()
    p = np.atleast_2d(np.asarray(points_mm, float))
    return go.Scatter3d(x=p[:, 0], y=p[:, 1], z=p[:, 2],
                        mode="markers+text" if text is not None else "markers",
                        text=text, textposition="top center", name=name,
                        marker={"color": color, "size": size, "symbol": symbol},
                        textfont={"color": color, "size": 11}, showlegend=showlegend)


def scene_figure(scenario: Scenario, title: str, roles=None):
    """A plotly Figure of a scenario: one mesh per structure (colour and opacity by role,
    one legend entry per role), the regions of its virtual surgery (edits, teal), the entry
    point and direction, the targets.

    Parameters
    ----------
    scenario : Scenario
    title : str
    roles : iterable of str or None — only these roles (default: all).
    """
    go = _plotly()
    fig = go.Figure()
    shown: set = set()
    for s in scenario.structures:
        if roles is not None and s.role not in roles:
            continue
        fig.add_trace(mesh_trace(s.vertices * 1e3, s.faces, role_color(s.role),
                                 s.role.replace("_", " "), OPACITY.get(s.role, 0.5),
                                 legendgroup=s.role, showlegend=s.role not in shown,
                                 hover=f"{s.name} ({s.role})"))
        shown.add(s.role)
    for k, a in enumerate(getattr(scenario, "edits", ())):
        if a.region_vertices is None:
            continue
        fig.add_trace(mesh_trace(a.region_vertices * 1e3, a.region_faces, EDIT,
                                 "virtual surgery (edits)", 0.35, legendgroup="edits",
                                 showlegend=k == 0, hover=a.label))
    e = scenario.entry
    if e is not None:
        p = e.point * 1e3
        fig.add_trace(line_trace(np.stack([p - 25 * e.direction, p]), ENTRY, "entry", width=3,
                                 dash="dash"))
        fig.add_trace(marker_trace(p, ENTRY, "entry point", text=["entry"], size=4,
                                   showlegend=False))
    if scenario.targets:
        fig.add_trace(marker_trace(np.stack([t.point * 1e3 for t in scenario.targets]), TARGET,
                                   "targets", text=[t.name for t in scenario.targets], size=4,
                                   symbol="diamond"))
    xt, yt, zt = axis_titles(scenario.coordinates)
    fig.update_layout(
        title={"text": title, "x": 0.01, "font": {"size": 14}},
        scene={"xaxis": {"title": {"text": xt}}, "yaxis": {"title": {"text": yt}},
               "zaxis": {"title": {"text": zt}}, "aspectmode": "data"},
        margin={"l": 0, "r": 0, "t": 40, "b": 0}, paper_bgcolor="white",
        legend={"x": 0.0, "y": 0.94, "bgcolor": "rgba(255,255,255,0.7)"})
    return fig


def corridor_camera(scenario: Scenario, back: float = 0.03, ahead: float = 0.045) -> dict:
    """A plotly camera looking down the nasal corridor: eye ``back`` m in front of the entry
    point on the entry line, looking at the point ``ahead`` m along it, superior up."""
    b = np.asarray(scenario.bounds, float)
    mid = 0.5 * (b[0] + b[1])
    span = float(np.max(b[1] - b[0]))  # aspectmode 'data': scene units = span / 2 ... scaled
    e = scenario.entry

    def scene_units(p):
        return {k: float(v) for k, v in zip("xyz", (np.asarray(p) - mid) / span * 2.0,
                                            strict=True)}

    eye = e.point - back * e.direction
    center = e.point + ahead * e.direction
    return {"eye": scene_units(eye), "center": scene_units(center),
            "up": {"x": 0.0, "y": 0.0, "z": 1.0}, "projection": {"type": "perspective"}}


def write_html(fig, path: str | Path) -> Path:
    """Write ``fig`` as one self-contained HTML file (plotly.js embedded; no network),
    atomically. Returns the path."""
    from tacter_ctrl.anatomy.io_mesh import atomic_write_bytes

    path = Path(path)
    html = fig.to_html(include_plotlyjs=True, full_html=True, auto_play=False,
                       default_width="100%", default_height="94vh",
                       config={"displaylogo": False, "responsive": True})
    atomic_write_bytes(path, html.encode())
    return path


__all__ = ["axis_titles", "corridor_camera", "line_trace", "marker_trace", "mesh_trace",
           "scene_figure", "tube_mesh", "write_html"]

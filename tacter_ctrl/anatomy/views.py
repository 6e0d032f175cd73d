"""Pictures of a scenario: PNG slices (matplotlib, Agg), a GLB scene and a standalone HTML view.

``write_views`` writes ``axial.png`` (through the sphenoid ostium or the first target),
``sagittal.png`` (through the entry point, i.e. the working corridor), ``scene.glb`` (trimesh
scene, mm) and ``scene.html`` (a dependency-free canvas viewer: drag to rotate, wheel to zoom;
works offline).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tacter_ctrl.anatomy.io_mesh import atomic_write_bytes
from tacter_ctrl.anatomy.scenario import Scenario

_ROLE_COLORS = {"free_space": (0.45, 0.65, 0.85), "wall": (0.75, 0.55, 0.35),
                "critical": (0.85, 0.15, 0.1), "target_region": (0.2, 0.6, 0.25)}


def _color(s):
    return s.color if s.color is not None else _ROLE_COLORS[s.role]


def _slice_png(scenario: Scenario, axis: int, value: float, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    import trimesh
    from matplotlib.collections import LineCollection

    normal = np.zeros(3)
    normal[axis] = 1.0
    origin = np.zeros(3)
    origin[axis] = value
    keep = [a for a in range(3) if a != axis]
    labels = "xyz"
    fig, ax = plt.subplots(figsize=(8, 7), dpi=110)
    handles = {}
    for s in scenario.structures:
        segs = trimesh.intersections.mesh_plane(s.mesh, normal, origin)
        if len(segs) == 0:
            continue
        lc = LineCollection(segs[:, :, keep] * 1e3, colors=[_color(s)],
                            linewidths=2.0 if s.role == "critical" else 1.3,
                            linestyles="--" if s.role == "free_space" else "-")
        ax.add_collection(lc)
        c = segs.reshape(-1, 3).mean(0)[keep] * 1e3
        ax.annotate(s.name, c, fontsize=6, color=_color(s), ha="center")
        handles.setdefault(s.role, lc)
    e = scenario.entry
    p = e.point[keep] * 1e3
    d = e.direction[keep]
    ax.plot(*p, "k^", ms=8, label="entry")
    ax.annotate("", p + 20 * d, p, arrowprops={"arrowstyle": "->", "color": "k"})
    for t in scenario.targets:
        q = t.point[keep] * 1e3
        ax.plot(*q, "o" if t.reachable else "x", color="m", ms=6)
        ax.annotate(t.name, q, fontsize=7, color="m", xytext=(4, 4), textcoords="offset points")
    b = scenario.bounds * 1e3
    ax.set_xlim(b[0, keep[0]] - 5, b[1, keep[0]] + 5)
    ax.set_ylim(b[0, keep[1]] - 5, b[1, keep[1]] + 5)
    ax.set_aspect("equal")
    conv = scenario.coordinates
    ax.set_xlabel(f"{labels[keep[0]]} mm ({conv})")
    ax.set_ylabel(f"{labels[keep[1]]} mm ({conv})")
    ax.set_title(title)
    ax.legend(list(handles.values()) + [ax.lines[0]], list(handles) + ["entry"], fontsize=7,
              loc="lower right")
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return path


def write_views(scenario: Scenario, out_dir: str | Path) -> list[Path]:
    """Write the PNG slices, GLB scene and HTML viewer into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = [t.name for t in scenario.targets]
    ref = scenario.target("sphenoid_ostium") if "sphenoid_ostium" in names else (
        scenario.targets[0] if scenario.targets else None)
    z = ref.point[2] if ref is not None else scenario.entry.point[2]
    paths = [
        _slice_png(scenario, 2, z, out / "axial.png",
                   f"{scenario.name}: axial slice z = {z * 1e3:.1f} mm"),
        _slice_png(scenario, 0, scenario.entry.point[0], out / "sagittal.png",
                   f"{scenario.name}: sagittal slice x = {scenario.entry.point[0] * 1e3:.1f} mm"
                   " (corridor)"),
    ]
    paths.append(_glb(scenario, out / "scene.glb"))
    paths.append(_html(scenario, out / "scene.html"))
    return paths


def _glb(scenario: Scenario, path: Path) -> Path:
    import trimesh

    scene = trimesh.Scene()
    for s in scenario.structures:
        m = trimesh.Trimesh(s.vertices * 1e3, s.faces, process=False)
        alpha = 70 if s.role == "free_space" else 255
        rgba = [int(255 * c) for c in _color(s)] + [alpha]
        m.visual = trimesh.visual.ColorVisuals(m, face_colors=np.tile(rgba, (len(s.faces), 1)))
        scene.add_geometry(m, node_name=s.name, geom_name=s.name)
    atomic_write_bytes(path, scene.export(file_type="glb"))
    return path


_HTML = """<!DOCTYPE html><html><head><meta charset="utf-8"><title>%(title)s</title>
<style>body{margin:0;font:12px sans-serif}#c{display:block}#l{position:absolute;top:4px;left:6px}
</style></head><body><div id="l">%(title)s: drag to rotate, wheel to zoom. Free space shown as
wireframe, solids shaded; magenta: targets, black: entry.</div><canvas id="c"></canvas><script>
const D=%(data)s;const c=document.getElementById('c'),g=c.getContext('2d');
let W,H,yaw=0.9,pitch=0.3,zoom=1;function rs(){W=c.width=innerWidth;H=c.height=innerHeight;dr();}
const ctr=D.center;function pr(p){let x=p[0]-ctr[0],y=p[1]-ctr[1],z=p[2]-ctr[2];
let cy=Math.cos(yaw),sy=Math.sin(yaw),cp=Math.cos(pitch),sp=Math.sin(pitch);
let X=cy*x-sy*y,Y=sy*x+cy*y;let Z=z;let Y2=cp*Y-sp*Z,Z2=sp*Y+cp*Z;
let s=zoom*Math.min(W,H)/D.size;return [W/2+s*X,H/2-s*Z2,Y2];}
function dr(){g.fillStyle='#fff';g.fillRect(0,0,W,H);let tris=[];
for(const m of D.meshes){const P=m.v.map(pr);for(const f of m.f){
const a=P[f[0]],b=P[f[1]],d=P[f[2]];
const nx=(b[0]-a[0])*(d[1]-a[1])-(b[1]-a[1])*(d[0]-a[0]);
tris.push([(a[2]+b[2]+d[2])/3,a,b,d,m,nx]);}}
tris.sort((p,q)=>q[0]-p[0]);for(const t of tris){const m=t[4];g.beginPath();
g.moveTo(t[1][0],t[1][1]);
g.lineTo(t[2][0],t[2][1]);g.lineTo(t[3][0],t[3][1]);g.closePath();
if(m.wire){g.strokeStyle='rgba('+m.c.join(',')+',0.25)';g.stroke();}else{
const k=0.45+0.55*Math.min(1,Math.abs(t[5])/200);
g.fillStyle='rgb('+m.c.map(x=>Math.round(x*k)).join(',')+')';
g.fill();}}
for(const p of D.points){const q=pr(p.x);g.fillStyle=p.col;g.fillRect(q[0]-3,q[1]-3,6,6);
g.fillText(p.name,q[0]+5,q[1]-5);}}
let drag=null;c.onmousedown=e=>drag=[e.clientX,e.clientY];onmouseup=()=>drag=null;
onmousemove=e=>{if(!drag)return;yaw+=(e.clientX-drag[0])*0.01;pitch+=(e.clientY-drag[1])*0.01;
drag=[e.clientX,e.clientY];dr();};c.onwheel=e=>{zoom*=e.deltaY<0?1.1:0.9;dr();e.preventDefault();};
onresize=rs;rs();</script></body></html>"""


def _html(scenario: Scenario, path: Path) -> Path:
    meshes = []
    for s in scenario.structures:
        meshes.append({"name": s.name, "v": np.round(s.vertices * 1e3, 2).tolist(),
                       "f": np.asarray(s.faces).tolist(),
                       "c": [int(255 * c) for c in _color(s)],
                       "wire": s.role == "free_space"})
    b = scenario.bounds * 1e3
    points = [{"name": "entry", "x": (scenario.entry.point * 1e3).round(2).tolist(),
               "col": "#000"}]
    points += [{"name": t.name, "x": (t.point * 1e3).round(2).tolist(), "col": "#c0c"}
               for t in scenario.targets]
    data = {"meshes": meshes, "points": points, "center": ((b[0] + b[1]) / 2).tolist(),
            "size": float(np.max(b[1] - b[0]))}
    html = _HTML % {"title": f"tacter scenario {scenario.name}",
                    "data": json.dumps(data, separators=(",", ":"))}
    atomic_write_bytes(path, html.encode())
    return path

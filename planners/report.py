"""Report folder of a plan (and its execution): plan.json, PNG plots, a GLB 3D view.

``write_report(folder, result, problem, execution=None) -> dict`` of written paths:
``plan.json``, ``tip_path.png`` (tip path over the anatomy: sagittal and axial views of the
structures), ``clearance.png`` (margin slack and per-role gap over time), ``actuators.png``
(axis positions and tensions over time), ``scene.glb`` (anatomy meshes and the robot body at
several instants along the path) and ``report.json`` (the numbers, mm).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from planners.plan_file import save_plan

_ROLE_COLORS = {"free_space": "#9ecae1", "wall": "#b08a5a", "critical": "#e34a33",
                "target_region": "#31a354"}


def _atomic_bytes(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.replace(tmp, path)


def _savefig(fig, path: Path) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".png", dir=path.parent)
    os.close(fd)
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)


def write_report(folder, result, problem, execution=None, snapshots: int = 6) -> dict:
    """Write the report folder; returns {kind: path}.

    Parameters
    ----------
    folder : str or Path
    result : planners.pipeline.PlanResult (successful)
    problem : PlanningProblem
    execution : ExecutionResult or None — adds executed tips and the error summary.
    snapshots : int — robot bodies drawn in the 3D view.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = {"plan": str(save_plan(result.plan, folder / "plan.json"))}
    tr = result.plan.trajectory
    sc = problem.scenario
    # -- tip path over the anatomy (two orthogonal views of the structures)
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, (i, j, title) in zip(axes, ((1, 2, "sagittal (y-z)"), (1, 0, "axial (y-x)")),
                                 strict=True):
        for s in sc.structures:
            v = s.vertices * 1e3
            ax.scatter(v[::7, i], v[::7, j], s=0.3, c=_ROLE_COLORS.get(s.role, "#999999"),
                       alpha=0.25, linewidths=0)
        if tr is not None:
            ax.plot(tr.tip[:, i] * 1e3, tr.tip[:, j] * 1e3, "k-", lw=1.5, label="planned tip")
            ver_nodes = problem.fk.to_anatomy(problem.fk.evaluate(tr.q[[-1]])[2])[0] * 1e3
            ax.plot(ver_nodes[:, i], ver_nodes[:, j], "-", c="#6a3d9a", lw=2, label="final body")
        if execution is not None:
            ta = np.asarray(execution.tip_actual) * 1e3
            ax.plot(ta[:, i], ta[:, j], "--", c="#ff7f00", lw=1, label="executed tip")
        tp = problem.target_point * 1e3
        ax.plot(tp[i], tp[j], "r*", ms=12, label=f"target {problem.target_name}")
        ax.set_xlabel("xyz"[i] + " (mm)")
        ax.set_ylabel("xyz"[j] + " (mm)")
        ax.set_title(title)
        ax.set_aspect("equal")
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(f"{sc.name}: tip path to {problem.target_name}")
    fig.tight_layout()
    _savefig(fig, folder / "tip_path.png")
    plt.close(fig)
    out["tip_path_png"] = str(folder / "tip_path.png")
    # -- clearance over time
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(tr.t, tr.min_clearance * 1e3, "k-", label="min margin slack (all roles)")
    ax.axhline(0, color="r", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mm")
    ax.set_title("clearance along the plan (exact field, every 0.1 mm of tip motion)")
    ax.legend()
    fig.tight_layout()
    _savefig(fig, folder / "clearance.png")
    plt.close(fig)
    out["clearance_png"] = str(folder / "clearance.png")
    # -- actuator traces
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for j, n in enumerate(tr.tendon_names):
        axes[0].plot(tr.t, tr.strokes[:, j] * 1e3, label=f"{n} stroke")
        axes[1].plot(tr.t, tr.tensions[:, j], label=f"{n} tension")
    axes[0].set_ylabel("stroke (mm)")
    axes[1].set_ylabel("tension (N)")
    axes[2].plot(tr.t, tr.column("base_insertion") * 1e3, label="base insertion (mm)")
    axes[2].plot(tr.t, tr.column("inner_translation") * 1e3, label="inner translation (mm)")
    axes[2].plot(tr.t, np.degrees(tr.column("base_roll")), label="base roll (deg)")
    axes[2].set_xlabel("time (s)")
    for a in axes:
        a.legend(fontsize=7)
    fig.tight_layout()
    _savefig(fig, folder / "actuators.png")
    plt.close(fig)
    out["actuators_png"] = str(folder / "actuators.png")
    # -- 3D view
    out["scene_glb"] = str(_scene(folder / "scene.glb", tr, problem, snapshots))
    # -- numbers
    from planners.pipeline import summary

    rep = {"plan": summary(result)}
    if execution is not None:
        rep["execution"] = execution.summary()
    _atomic_bytes(folder / "report.json", json.dumps(rep, indent=2, default=str).encode())
    out["report_json"] = str(folder / "report.json")
    return out


def _scene(path: Path, tr, problem, snapshots: int) -> Path:
    import trimesh

    scene = trimesh.Scene()
    for s in problem.scenario.structures:
        m = trimesh.Trimesh(s.vertices * 1e3, s.faces, process=False)
        rgb = _ROLE_COLORS.get(s.role, "#999999")
        c = [int(rgb[k:k + 2], 16) for k in (1, 3, 5)]
        alpha = 60 if s.role == "free_space" else 200
        m.visual.face_colors = [*c, alpha]
        scene.add_geometry(m, geom_name=s.name)
    idx = np.unique(np.linspace(0, tr.n - 1, max(2, snapshots)).round().astype(int))
    fk = problem.fk
    _, _, nodes_b = fk.evaluate(tr.q[idx])
    nodes = fk.to_anatomy(nodes_b) * 1e3
    for k, pts in zip(idx, nodes, strict=True):
        for i in range(len(pts) - 1):
            seg = np.array([pts[i], pts[i + 1]])
            if np.linalg.norm(seg[1] - seg[0]) < 1e-6:
                continue
            cyl = trimesh.creation.cylinder(radius=fk.radius[i] * 1e3, segment=seg, sections=10)
            cyl.visual.face_colors = [106, 61, 154, 255 if k == idx[-1] else 120]
            scene.add_geometry(cyl, geom_name=f"robot_{k}_{i}")
    tip = tr.tip[:: max(1, tr.n // 200)] * 1e3
    for i in range(len(tip) - 1):  # the tip path as a thin tube
        if np.linalg.norm(tip[i + 1] - tip[i]) > 1e-6:
            t = trimesh.creation.cylinder(radius=0.2, segment=tip[i:i + 2], sections=6)
            t.visual.face_colors = [0, 0, 0, 255]
            scene.add_geometry(t, geom_name=f"tip_path_{i}")
    _atomic_bytes(path, scene.export(file_type="glb"))
    return path

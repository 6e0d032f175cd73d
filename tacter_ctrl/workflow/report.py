"""The run report: a plan and its execution, as an object and as a report folder.

Top layer (below the CLI): it covers planning and execution, so it lives here and not in
``planners`` (which only plan). :class:`RunReport` is what :func:`tacter_ctrl.workflow.run`
and :func:`tacter_ctrl.workflow.report` return; :func:`write_report` writes the folder:

* ``plan.json`` — the plan file;
* ``report.html`` — one interactive 3D view, offline (plotly, JavaScript embedded): anatomy
  by role colour, the robot body at key times and animated along the run (play / slider),
  planned and executed tip paths, the target, the closest approach to every critical
  structure with its exact distance; axes in mm with the anatomical directions;
* ``tip_path.png`` — the tip path over *filled* anatomy slices (sagittal and axial through
  the path), the robot body at a few times, closest approaches;
* ``clearance.png`` — surface clearance over time per role and per critical structure, the
  margins drawn, the exact closest approaches marked;
* ``actuators.png`` — tendon strokes (um when small) and tensions (mN when small), base
  insertion and inner translation (mm), base roll (degrees, its own axes);
* ``scene.glb`` — anatomy and robot bodies for 3D tools;
* ``executed_clearance.png`` (with an execution) — margin slack of the *executed* body over
  time per role and surface gap per critical structure (the true robot in simulation, the
  model at the measured state on a bench; :mod:`tacter_ctrl.control.executed_clearance`);
* ``report.json`` — the numbers (mm, s): ``plan`` (the plan summary), one entry per section
  that returns numbers (``execution``: the run's summary; ``executed_clearance``: per structure
  and role, minimum, where and when), and ``report`` (the seconds each
  section took, ``<section>_s``, and ``total_s``, ``html_bytes``).

**Sections.** Everything after ``plan.json`` is a :class:`Section`: a name and a function of
the :class:`ReportContext` (plan, problem, verification, exact closest approaches, the
execution) returning the files it wrote and, optionally, its numbers for ``report.json``.
:data:`PLAN_SECTIONS` always run; :data:`EXECUTION_SECTIONS` only with an execution. A new
part of the report (e.g. clearance over time of the *executed* run per structure) is one more
:class:`Section` appended to :data:`EXECUTION_SECTIONS`; nothing else changes. Every file is
written atomically with ``0o666`` less the umask (:mod:`tacter_ctrl.fileio`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tacter_ctrl.anatomy.palette import (
    EXECUTED_TIP,
    MARGIN,
    PLANNED_TIP,
    ROBOT,
    TARGET,
    hex_rgb,
    role_color,
)
from tacter_ctrl.fileio import atomic_output, atomic_write
from tacter_ctrl.plans import save_plan

__all__ = ["EXECUTION_SECTIONS", "PLAN_SECTIONS", "ReportContext", "RunReport", "Section",
           "write_report"]

#: Robot bodies drawn at key times (static pictures and 3D view).
SNAPSHOTS = 5
#: Animation frames of the 3D view.
FRAMES = 40


def _savefig(fig, path: Path) -> None:
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")


def _snapshot_indices(n: int, k: int = SNAPSHOTS) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, max(2, k)).round().astype(int))


# ------------------------------------------------------------------------------ sections
@dataclass(frozen=True, eq=False)
class ReportContext:
    """What every report section reads (SI, anatomy frame).

    Attributes
    ----------
    folder : Path — the report folder (exists).
    result : planners.pipeline.PlanResult (successful).
    problem : planners.problem.PlanningProblem — scenario, fields, target.
    execution : ExecutionResult or None.
    verification : planners.postprocess verification of the planned samples (body nodes
        ``(n, n_nodes, 3)`` m, gaps per role and per structure over time).
    calls : dict structure name -> exact closest approach over the planned path.
    snapshots : (k,) int — trajectory samples whose robot body is drawn.
    """

    folder: Path
    result: Any
    problem: Any
    execution: Any
    verification: Any
    calls: dict
    snapshots: np.ndarray

    @property
    def trajectory(self):
        """The planned trajectory (SI)."""
        return self.result.plan.trajectory


@dataclass(frozen=True)
class Section:
    """One part of the report folder.

    name : str — its key in ``report.json`` (numbers) and ``report.<name>_s`` (seconds).
    write : callable(ReportContext) -> (files, numbers): files ``{kind: path}`` written,
        numbers a JSON-ready dict (mm, s) or None.
    """

    name: str
    write: Callable[[ReportContext], tuple[dict[str, str], dict | None]]


def _pictures(ctx: ReportContext) -> tuple[dict[str, str], None]:
    tr, ver, pb, f = ctx.trajectory, ctx.verification, ctx.problem, ctx.folder
    return {"tip_path_png": str(_tip_path_png(f / "tip_path.png", tr, ver, pb, ctx.calls,
                                              ctx.execution, ctx.snapshots)),
            "clearance_png": str(_clearance_png(f / "clearance.png", tr, ver, pb, ctx.calls)),
            "actuators_png": str(_actuators_png(f / "actuators.png", tr))}, None


def _html_view(ctx: ReportContext) -> tuple[dict[str, str], None]:
    return {"report_html": str(_html(ctx.folder / "report.html", ctx.trajectory,
                                     ctx.verification, ctx.problem, ctx.calls, ctx.execution,
                                     ctx.snapshots))}, None


def _glb_scene(ctx: ReportContext) -> tuple[dict[str, str], None]:
    return {"scene_glb": str(_scene(ctx.folder / "scene.glb", ctx.trajectory,
                                    ctx.verification, ctx.problem, ctx.snapshots))}, None


def _execution_summary(ctx: ReportContext) -> tuple[dict[str, str], dict]:
    return {}, ctx.execution.summary()


def _executed_clearance(ctx: ReportContext) -> tuple[dict[str, str], dict | None]:
    """Clearance of the executed body per structure over time (the true robot in simulation,
    the model at the measured state on a bench): ``executed_clearance.png`` + numbers."""
    from tacter_ctrl.control.executed_clearance import clearance_png, executed_clearance

    if not getattr(ctx.execution, "bodies", None):
        return {}, None
    pb = ctx.problem
    ec = executed_clearance(ctx.execution, pb.scenario, pb.field, pb.model)
    path = ctx.folder / "executed_clearance.png"
    clearance_png(path, ec)
    return {"executed_clearance_png": str(path)}, ec.summary()


#: Sections of every report (the plan), in order; ``png``/``html``/``glb`` name their timing.
PLAN_SECTIONS: tuple[Section, ...] = (Section("png", _pictures), Section("html", _html_view),
                                      Section("glb", _glb_scene))
#: Sections written only with an execution, after the plan's.
EXECUTION_SECTIONS: tuple[Section, ...] = (Section("execution", _execution_summary),
                                           Section("executed_clearance", _executed_clearance))


def write_report(folder, result, problem, execution=None, snapshots: int = SNAPSHOTS,
                 sections: tuple[Section, ...] | None = None) -> dict:
    """Write the report folder; returns {kind: path}.

    Parameters
    ----------
    folder : str or Path
    result : planners.pipeline.PlanResult (successful)
    problem : PlanningProblem
    execution : ExecutionResult or None — adds executed tips and the error summary.
    snapshots : int — robot bodies drawn at key times.
    sections : sections to write after ``plan.json`` (default :data:`PLAN_SECTIONS`, then
        :data:`EXECUTION_SECTIONS` when ``execution`` is given).
    """
    import matplotlib

    matplotlib.use("Agg")
    from planners.pipeline import closest_calls, summary
    from planners.postprocess import verify

    t_start = time.perf_counter()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = {"plan": str(save_plan(result.plan, folder / "plan.json"))}
    tr = result.plan.trajectory
    ver = result.verification
    if ver is None:  # a plan read from a file: re-verify its samples
        ver = verify(problem, np.asarray(tr.q))
    calls = result.clearance or closest_calls(ver, tr.t)[0]
    ctx = ReportContext(folder, result, problem, execution, ver, calls,
                        _snapshot_indices(tr.n, snapshots))
    if sections is None:
        sections = PLAN_SECTIONS + (EXECUTION_SECTIONS if execution is not None else ())
    rep: dict[str, Any] = {"plan": summary(result)}
    timing = {}
    for sec in sections:
        t0 = time.perf_counter()
        files, numbers = sec.write(ctx)
        timing[f"{sec.name}_s"] = time.perf_counter() - t0
        out.update(files)
        if numbers is not None:
            rep[sec.name] = numbers
    timing["total_s"] = time.perf_counter() - t_start
    rep["report"] = {k: round(v, 4) for k, v in timing.items()}
    if (folder / "report.html").is_file():
        rep["report"]["html_bytes"] = (folder / "report.html").stat().st_size
    out["report_json"] = str(atomic_write(folder / "report.json",
                                          json.dumps(rep, indent=2, default=str)))
    return out


# ---------------------------------------------------------------------------- the object
@dataclass(frozen=True, eq=False)
class RunReport:
    """A plan and (optionally) its execution, ready to write or look at.

    plan : Plan (SI); execution : ExecutionResult or None (SI); plan_result :
    planners.pipeline.PlanResult; problem : planners.problem.PlanningProblem (scenario,
    fields, target). :meth:`to_json` and :meth:`write` give mm at this edge.
    """

    plan: Any
    execution: Any
    plan_result: Any
    problem: Any

    @property
    def success(self) -> bool:
        """Planned, and (when executed) the run completed."""
        return bool(self.plan.success) and (self.execution is None or
                                            bool(self.execution.completed))

    @property
    def scenario(self):
        """The scenario (anatomy frame) the plan was made in."""
        return self.problem.scenario

    def to_json(self) -> dict:
        """JSON-ready dict, mm and s: ``{"plan": ..., "execution": ... or None}`` (the
        ``report.json`` of the report folder)."""
        from planners.pipeline import summary

        return {"plan": summary(self.plan_result),
                "execution": None if self.execution is None else self.execution.summary()}

    def write(self, folder: str | Path) -> dict[str, str]:
        """Write the report folder (:func:`write_report`: plan.json, tip_path.png,
        clearance.png, actuators.png, report.html, scene.glb, report.json); returns
        {kind: path}. A failed plan writes only plan.json."""
        if self.plan.trajectory is None:
            folder = Path(folder)
            folder.mkdir(parents=True, exist_ok=True)
            return {"plan": str(save_plan(self.plan, folder / "plan.json"))}
        return write_report(folder, self.plan_result, self.problem, self.execution)

    def plot(self, fig=None):
        """Planned and executed tip (y-z view, mm) and the tip error over time (mm).

        Returns
        -------
        matplotlib.figure.Figure
        """
        import matplotlib.pyplot as plt

        fig = fig or plt.figure(figsize=(10, 4))
        ax1, ax2 = fig.subplots(1, 2)
        tr = self.plan.trajectory
        if tr is not None:
            ax1.plot(tr.tip[:, 1] * 1e3, tr.tip[:, 2] * 1e3, "k-", label="planned tip")
        ex = self.execution
        if ex is not None:
            ta = np.asarray(ex.tip_actual) * 1e3
            ax1.plot(ta[:, 1], ta[:, 2], "--", c="#ff7f00", label=f"executed ({ex.truth})")
            ax2.plot(ex.t, np.asarray(ex.errors) * 1e3, "o-", ms=3, label="at the samples")
            if ex.tick_t is not None:
                ax2.plot(ex.tick_t, ex.tick_errors * 1e3, "-", lw=0.6, label="every tick")
            ax2.legend(fontsize=7)
        tp = self.problem.target_point * 1e3
        ax1.plot(tp[1], tp[2], "r*", ms=10, label=f"target {self.problem.target_name}")
        ax1.set_xlabel("y (mm)")
        ax1.set_ylabel("z (mm)")
        ax1.set_aspect("equal")
        ax1.legend(fontsize=7)
        ax2.set_xlabel("run time (s)")
        ax2.set_ylabel("tip error (mm)")
        fig.tight_layout()
        return fig



def _critical_calls(calls: dict) -> list:
    return sorted((c for c in calls.values() if c.role == "critical"), key=lambda c: c.gap)


def _call_text(c) -> str:
    where = "shaft, " if c.arc < 0 else ""
    return (f"{c.name} {'> ' if c.lower_bound else ''}{c.gap * 1e3:.2f} mm "
            f"({where}s = {c.arc * 1e3:.0f} mm, t = {c.t:.1f} s)")


# ----------------------------------------------------------------------- tip path picture
def _tip_path_png(path: Path, tr, ver, problem, calls, execution, idx) -> Path:
    import matplotlib.pyplot as plt

    from tacter_ctrl.anatomy.views import draw_slice

    sc = problem.scenario
    body = ver.nodes  # (k, n, 3) m
    allp = np.concatenate([body.reshape(-1, 3), problem.target_point[None]])
    lo = np.maximum(allp.min(0) - 12e-3, sc.bounds[0])
    hi = np.minimum(allp.max(0) + 12e-3, sc.bounds[1])
    x_mid = float(np.median(tr.tip[:, 0]))
    z_mid = float(np.median(tr.tip[:, 2]))
    views = [(0, x_mid, f"sagittal slice x = {x_mid * 1e3:.1f} mm (through the path)"),
             (2, z_mid, f"axial slice z = {z_mid * 1e3:.1f} mm (through the path)")]
    if "middle_turbinate" in [s.name for s in sc.structures]:
        y_mt = float(np.mean(sc.structure("middle_turbinate").bounds[:, 1]))
        views.append((1, y_mt, f"coronal slice y = {y_mt * 1e3:.1f} mm (middle turbinate)"))
    fig, axes = plt.subplots(1, len(views), figsize=(6.5 + 4.2 * (len(views) - 1), 6.2),
                             gridspec_kw={"width_ratios": [1.6] + [1] * (len(views) - 1)})
    crit = _critical_calls(calls)[:3]
    for ax, (axis, value, title) in zip(axes, views, strict=True):
        keep = [a for a in range(3) if a != axis]
        i, j = draw_slice(ax, sc, axis, value, lo[keep], hi[keep], labels=True)
        handles = list(ax._tacter_role_handles)
        for n, k in enumerate(idx):
            last = n == len(idx) - 1
            (h,) = ax.plot(body[k, :, i] * 1e3, body[k, :, j] * 1e3, "-", color=ROBOT,
                           lw=3.2 if last else 2.0, alpha=1.0 if last else 0.35 + 0.1 * n,
                           solid_capstyle="round", zorder=3)
            ax.annotate(f"t = {tr.t[k]:.1f} s", (body[k, -1, i] * 1e3, body[k, -1, j] * 1e3),
                        fontsize=6, color=ROBOT, xytext=(3, -8), textcoords="offset points")
        h.set_label(f"robot body at {len(idx)} times (projected)")
        handles.append(h)
        (h,) = ax.plot(tr.tip[:, i] * 1e3, tr.tip[:, j] * 1e3, "-", color=PLANNED_TIP, lw=1.2,
                       label="planned tip", zorder=4)
        handles.append(h)
        if execution is not None:
            ta = np.asarray(execution.tip_actual) * 1e3
            (h,) = ax.plot(ta[:, i], ta[:, j], "--", color=EXECUTED_TIP, lw=1.2,
                           label="executed tip", zorder=4)
            handles.append(h)
        tp = problem.target_point * 1e3
        (h,) = ax.plot(tp[i], tp[j], "*", color=TARGET, ms=13, mec="k", mew=0.5,
                       label=f"target {problem.target_name}", zorder=6)
        handles.append(h)
        for c in crit:
            a, b = np.asarray(c.body_point) * 1e3, np.asarray(c.surface_point) * 1e3
            (h,) = ax.plot([a[i], b[i]], [a[j], b[j]], ":", color=MARGIN, lw=1.2, zorder=5)
            ax.annotate(f"{c.name} {c.gap * 1e3:.2f} mm", (b[i], b[j]), fontsize=6,
                        color=MARGIN, xytext=(3, 3), textcoords="offset points")
        h.set_label("closest approach (3 nearest critical)")
        handles.append(h)
        ax.set_title(title, fontsize=10)
    axes[0].legend(handles=handles, fontsize=7, loc="lower left", framealpha=0.85)
    fig.suptitle(f"{sc.name}: path to {problem.target_name} (structures filled by role; body "
                 "and paths projected onto each slice)", fontsize=11)
    fig.tight_layout()
    _savefig(fig, path)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------- clearance picture
def _clearance_png(path: Path, tr, ver, problem, calls) -> Path:
    import matplotlib.pyplot as plt

    sc = problem.scenario
    band = problem.field.band
    floor = band - float(np.max(problem.fk.radius))  # grid gaps above this may be saturated
    t = tr.t
    fig, axes = plt.subplots(2, 1, figsize=(9, 7.5), sharex=True)
    result_roles = getattr(ver, "roles", {}) or {}
    ax = axes[0]
    for role, g in ver.gap.items():
        a = result_roles.get(role)
        lab = role.replace("_", " ") + (f": min {a.gap * 1e3:.2f} mm ({a.name}, exact)"
                                        if a is not None else "")
        ax.plot(t, np.where(g >= floor - 1e-9, np.nan, g) * 1e3, "-", color=role_color(role),
                lw=1.6, label=lab)
        for m in {s.margin for s in sc.with_role(role)}:
            ax.axhline(m * 1e3, color=role_color(role), ls="--", lw=0.9)
    ax.axhline(0, color="k", lw=0.6)
    ax.set_ylabel("surface clearance d - r (mm)")
    ax.set_title("clearance of the whole body per role over time (dashed: each role's margin; "
                 "free space: to the lumen wall)", fontsize=9)
    _off_scale(ax, floor, band)
    ax.legend(fontsize=7, loc="lower left")
    ax = axes[1]
    crit = sc.with_role("critical")
    cmap = plt.get_cmap("tab10")
    for n, s in enumerate(crit):
        g = ver.structure_gap.get(s.name)
        if g is None:
            continue
        gg = np.where(g >= floor - 1e-9, np.nan, g) * 1e3
        c = calls.get(s.name)
        lab = s.name + (f": min {c.gap * 1e3:.2f} mm at t = {c.t:.1f} s" if c else "")
        ax.plot(t, gg, "-", color=cmap(n % 10), lw=1.4, label=lab)
        if c is not None and c.gap < floor:
            ax.plot(c.t, c.gap * 1e3, "o", color=cmap(n % 10), ms=5)
    for m in {s.margin for s in crit}:
        ax.axhline(m * 1e3, color=MARGIN, ls="--", lw=1.0, label=f"critical margin {m * 1e3:g} mm")
    ax.axhline(0, color="k", lw=0.6)
    _off_scale(ax, floor, band)
    ax.set_ylabel("surface clearance d - r (mm)")
    ax.set_xlabel("time (s)")
    ax.set_title("clearance to each critical structure over time (legend: exact minimum over "
                 "the path, where and when)", fontsize=9)
    ax.legend(fontsize=6.5, loc="lower left", ncol=2)
    fig.tight_layout()
    _savefig(fig, path)
    plt.close(fig)
    return path


def _off_scale(ax, floor: float, band: float) -> None:
    """Shade the clearances the distance grid cannot resolve (>= band - radius)."""
    ax.set_ylim(-0.2, floor * 1e3 + 0.6)
    ax.axhspan(floor * 1e3, floor * 1e3 + 0.6, color="#bbbbbb", alpha=0.35, lw=0)
    ax.text(0.99, (floor * 1e3 + 0.3), f"off scale: farther than {floor * 1e3:.2f} mm (the "
            f"distance grid's {band * 1e3:g} mm band); see the exact minima in the legend",
            transform=ax.get_yaxis_transform(), fontsize=6.5, ha="right", va="center")


# ---------------------------------------------------------------------- actuator picture
def _actuators_png(path: Path, tr) -> Path:
    import matplotlib.pyplot as plt

    t = tr.t
    fig, axes = plt.subplots(4, 1, figsize=(9, 9.5), sharex=True)
    smax = float(np.abs(tr.strokes).max()) if tr.strokes.size else 0.0
    s_scale, s_unit = (1e6, "\u00b5m") if smax < 0.1e-3 else (1e3, "mm")
    for j, n in enumerate(tr.tendon_names):
        axes[0].plot(t, tr.strokes[:, j] * s_scale, label=f"{n}")
    axes[0].set_ylabel(f"tendon stroke ({s_unit})")
    tmax = float(np.abs(tr.tensions).max()) if tr.tensions.size else 0.0
    scale, unit = (1e3, "mN") if tmax < 1.0 else (1.0, "N")
    for j, n in enumerate(tr.tendon_names):
        axes[1].plot(t, tr.tensions[:, j] * scale, label=f"{n}")
    axes[1].set_ylabel(f"tension ({unit})")
    axes[2].plot(t, tr.column("base_insertion") * 1e3, label="base insertion")
    axes[2].plot(t, tr.column("inner_translation") * 1e3, label="inner translation")
    axes[2].set_ylabel("position (mm)")
    axes[3].plot(t, np.degrees(tr.column("base_roll")), color="#444444", label="base roll")
    axes[3].set_ylabel("base roll (deg)")
    axes[3].set_xlabel("time (s)")
    for a in axes:
        a.legend(fontsize=7, loc="best")
        a.grid(alpha=0.3)
    fig.suptitle("actuators along the plan", fontsize=11)
    fig.tight_layout()
    _savefig(fig, path)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------- 3D HTML view
def _body_mesh(nodes_mm: np.ndarray, radius_mm: np.ndarray):
    from tacter_ctrl.anatomy.view3d import tube_mesh

    keep = np.concatenate([[True], np.linalg.norm(np.diff(nodes_mm, axis=0), axis=1) > 1e-6])
    return tube_mesh(nodes_mm[keep], radius_mm[keep], sections=10)


def _shaft(problem, q0: float, back: float = 25e-3) -> np.ndarray:
    """Shaft centreline (2, 3) mm behind the base at insertion q0 (m)."""
    e = problem.scenario.entry
    return np.stack([e.point + (q0 - back) * e.direction, e.point + q0 * e.direction]) * 1e3


def _robot_with_shaft(problem, nodes_m, radius_m, insertion):
    sh = _shaft(problem, insertion)
    pts = np.concatenate([sh[:1], nodes_m * 1e3])
    r = np.concatenate([[radius_m[0] * 1e3], radius_m * 1e3])
    return _body_mesh(pts, r)


def _html(path: Path, tr, ver, problem, calls, execution, idx) -> Path:
    import plotly.graph_objects as go

    from tacter_ctrl.anatomy.view3d import (
        line_trace,
        marker_trace,
        mesh_trace,
        scene_figure,
        write_html,
    )

    sc = problem.scenario
    radius = np.asarray(problem.fk.radius, float)
    title = (f"tacter run: {sc.name} to {problem.target_name} — robot at key times, animated "
             "(press play); exact closest approach per critical structure")
    fig = scene_figure(sc, title)
    body = ver.nodes
    ins = tr.column("base_insertion")
    for n, k in enumerate(idx[:-1]):
        v, f = _robot_with_shaft(problem, body[k], radius, ins[k])
        fig.add_trace(mesh_trace(v, f, ROBOT, "robot at key times", 0.25, legendgroup="keys",
                                 showlegend=n == 0, hover=f"robot at t = {tr.t[k]:.1f} s"))
    fig.add_trace(line_trace(tr.tip * 1e3, PLANNED_TIP, "planned tip", width=5))
    if execution is not None:
        fig.add_trace(line_trace(np.asarray(execution.tip_actual) * 1e3, EXECUTED_TIP,
                                 "executed tip", width=5, dash="dash"))
    fig.add_trace(marker_trace(problem.target_point * 1e3, TARGET,
                               f"target {problem.target_name}", text=[problem.target_name],
                               size=7, symbol="diamond"))
    for n, c in enumerate(_critical_calls(calls)):
        a, b = np.asarray(c.body_point) * 1e3, np.asarray(c.surface_point) * 1e3
        fig.add_trace(go.Scatter3d(
            x=[a[0], b[0]], y=[a[1], b[1]], z=[a[2], b[2]], mode="lines+markers+text",
            text=["", f"{c.name} {c.gap * 1e3:.2f} mm" if n < 3 else ""],
            textposition="top center",
            textfont={"size": 10, "color": MARGIN}, line={"color": MARGIN, "width": 4},
            marker={"size": 3, "color": MARGIN}, legendgroup="closest",
            name="closest approach (critical)", showlegend=n == 0,
            hovertemplate=_call_text(c) + "<extra></extra>"))
    # animated robot and tips (the last traces: frames update them)
    k_end = idx[-1]
    v, f = _robot_with_shaft(problem, body[k_end], radius, ins[k_end])
    fig.add_trace(mesh_trace(v, f, ROBOT, "robot (animated)", 1.0,
                             hover="robot"))
    i_body = len(fig.data) - 1
    fig.add_trace(marker_trace(tr.tip[k_end] * 1e3, PLANNED_TIP, "planned tip now", size=4))
    i_tip = len(fig.data) - 1
    traces = [i_body, i_tip]
    ta = None
    if execution is not None:
        ta = np.asarray(execution.tip_actual) * 1e3
        fig.add_trace(marker_trace(ta[k_end], EXECUTED_TIP, "executed tip now", size=4))
        traces.append(len(fig.data) - 1)
    frames, steps = [], []
    for k in np.unique(np.linspace(0, tr.n - 1, FRAMES).round().astype(int)):
        v, f = _robot_with_shaft(problem, body[k], radius, ins[k])
        data = [mesh_trace(v, f, ROBOT, "robot (animated)", 1.0, hover="robot"),
                marker_trace(tr.tip[k] * 1e3, PLANNED_TIP, "planned tip now", size=4)]
        if ta is not None:
            data.append(marker_trace(ta[k], EXECUTED_TIP, "executed tip now", size=4))
        name = f"{tr.t[k]:.1f}"
        frames.append(go.Frame(data=data, traces=traces, name=name))
        steps.append({"method": "animate", "label": name,
                      "args": [[name], {"mode": "immediate", "frame": {"duration": 0,
                                                                         "redraw": True},
                                        "transition": {"duration": 0}}]})
    fig.frames = frames
    fig.update_layout(
        updatemenus=[{"type": "buttons", "x": 0.02, "y": 0.02, "xanchor": "left",
                      "yanchor": "bottom", "direction": "left", "buttons": [
                          {"label": "play", "method": "animate",
                           "args": [None, {"frame": {"duration": 120, "redraw": True},
                                           "fromcurrent": True,
                                           "transition": {"duration": 0}}]},
                          {"label": "pause", "method": "animate",
                           "args": [[None], {"mode": "immediate",
                                             "frame": {"duration": 0, "redraw": False}}]}]}],
        sliders=[{"active": len(steps) - 1, "x": 0.15, "len": 0.83, "y": 0.02,
                  "yanchor": "bottom", "currentvalue": {"prefix": "t (s) = "},
                  "steps": steps}])
    cam = _path_camera(sc, tr)
    fig.update_layout(scene_camera=cam)
    return write_html(fig, path)


def _path_camera(sc, tr) -> dict:
    """Camera from the patient's right, slightly above, looking at the middle of the path."""
    b = np.asarray(sc.bounds, float)
    mid, span = 0.5 * (b[0] + b[1]), float(np.max(b[1] - b[0]))
    c = (np.asarray(tr.tip).mean(axis=0) - mid) / span * 2.0
    return {"eye": {"x": float(c[0] + 1.7), "y": float(c[1] + 0.5), "z": float(c[2] + 0.6)},
            "center": {"x": float(c[0]), "y": float(c[1]), "z": float(c[2])},
            "up": {"x": 0.0, "y": 0.0, "z": 1.0}}


# ------------------------------------------------------------------------------ GLB scene
def _colored(vertices, faces, rgba):
    """A trimesh mesh with one face colour (RGBA 0-255)."""
    import trimesh

    faces = np.asarray(faces)
    return trimesh.Trimesh(vertices, faces, process=False,
                           face_colors=np.tile(np.asarray(rgba, np.uint8), (len(faces), 1)))


def _scene(path: Path, tr, ver, problem, idx) -> Path:
    import trimesh

    scene = trimesh.Scene()
    for s in problem.scenario.structures:
        alpha = 60 if s.role == "free_space" else 200
        scene.add_geometry(_colored(s.vertices * 1e3, s.faces,
                                    [*hex_rgb(role_color(s.role)), alpha]), geom_name=s.name)
    radius = np.asarray(problem.fk.radius, float)
    rob = hex_rgb(ROBOT)
    for k in idx:
        v, f = _body_mesh(ver.nodes[k] * 1e3, radius * 1e3)
        scene.add_geometry(_colored(v, f, [*rob, 255 if k == idx[-1] else 120]),
                           geom_name=f"robot_{k}")
    tip = tr.tip[:: max(1, tr.n // 200)] * 1e3
    if len(tip) >= 2:
        v, f = _body_mesh(tip, np.full(len(tip), 0.2))
        scene.add_geometry(_colored(v, f, [0, 0, 0, 255]), geom_name="tip_path")
    atomic_write(path, scene.export(file_type="glb"))
    return path

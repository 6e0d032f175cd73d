"""Study report: ``DIR/report.html`` with PNGs in ``DIR/figures/`` (matplotlib, Agg).

* per scenario, a reachability map: the targets over sagittal (through the entry point) and
  axial (through the mean target height) sections of the anatomy, one row per robot variant;
  planned targets coloured by minimum clearance to a critical structure, failures marked by
  outcome;
* summary tables per robot variant (and per scenario x variant): counts per outcome, planned
  and reachable fractions, planning time, clearance, tip error, follow-the-leader deviation;
* the closest calls (smallest clearance to a critical structure among planned queries) of each
  scenario rendered in 3D: the robot body at its closest configuration (tube radius drawn
  to scale along the backbone), the shaft, the tip path and the structures near it;
* every query in a table (the full list is ``results.csv``).
"""

from __future__ import annotations

import html
import math
import os
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from planners.feasibility.query import OUTCOMES, QueryResult
from planners.feasibility.store import ResultStore
from tacter_ctrl.anatomy.palette import role_color

OUTCOME_COLORS = {"planned": "#2ca25f", "no_plan": "#fdae6b", "unverified": "#e6550d",
                  "blocked": "#de2d26", "unreachable": "#756bb1", "start_collides": "#a50f15",
                  "invalid_target": "#969696", "error": "#000000", "timeout": "#636363",
                  "crashed": "#252525"}
OUTCOME_MARKERS = {"planned": "o", "no_plan": "s", "unverified": "D", "blocked": "X",
                   "unreachable": "v", "start_collides": "P", "invalid_target": "*",
                   "error": "x", "timeout": "x", "crashed": "x"}
#: Clearance colour scale of the reachability map, mm.
CLEARANCE_RANGE_MM = (0.0, 10.0)
#: Rows of the all-queries table in the HTML (the CSV has all).
MAX_TABLE_ROWS = 400
#: Structures within this distance (mm) of the closest point are drawn in a closest call.
NEARBY_MM = 12.0


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _esc(x) -> str:
    return html.escape(str(x))


def _f(v, nd=2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:.{nd}f}"


def _section(ax, scenario, axis: int, value: float, keep) -> None:
    import trimesh
    from matplotlib.collections import LineCollection


    normal = np.zeros(3)
    normal[axis] = 1.0
    origin = np.zeros(3)
    origin[axis] = value
    for s in scenario.structures:
        segs = trimesh.intersections.mesh_plane(s.mesh, normal, origin)
        if len(segs) == 0:
            continue
        ax.add_collection(LineCollection(
            segs[:, :, keep] * 1e3, colors=[role_color(s.role)], alpha=0.8,
            linewidths=1.4 if s.role == "critical" else 0.8,
            linestyles="--" if s.role == "free_space" else "-"))


def reachability_png(scenario, results: list[QueryResult], robots: list[str],
                     path: Path) -> Path:
    """Reachability map of one scenario (rows: robot variants; sagittal and axial)."""
    plt = _plt()
    from matplotlib import cm, colors

    norm = colors.Normalize(*CLEARANCE_RANGE_MM)
    cmap = plt.get_cmap("RdYlGn")
    n = max(1, len(robots))
    fig, axes = plt.subplots(n, 2, figsize=(12, 5.2 * n), dpi=100, squeeze=False)
    pts_all = np.array([r.target_point_mm for r in results]) if results else np.zeros((0, 3))
    e = scenario.entry
    z_axial = float(pts_all[:, 2].mean()) * 1e-3 if len(pts_all) else float(e.point[2])
    views = [(0, float(e.point[0]), [1, 2], "sagittal x = {:.1f} mm", "y (mm)", "z (mm)"),
             (2, z_axial, [0, 1], "axial z = {:.1f} mm", "x (mm)", "y (mm)")]
    for row, robot in enumerate(robots or [""]):
        rs = [r for r in results if r.robot == robot]
        for col, (axis, value, keep, title, xl, yl) in enumerate(views):
            ax = axes[row, col]
            _section(ax, scenario, axis, value, keep)
            p = e.point[keep] * 1e3
            ax.plot(*p, "k^", ms=7)
            seen = set()
            for r in rs:
                x = np.array(r.target_point_mm)[keep]
                if r.outcome == "planned":
                    c = cmap(norm(r.min_clearance_mm)) if math.isfinite(r.min_clearance_mm) \
                        else "#2ca25f"
                    ax.scatter(*x, s=46, c=[c], marker="o", edgecolors="k", linewidths=0.6,
                               zorder=5)
                else:
                    lab = None if r.outcome in seen else r.outcome
                    seen.add(r.outcome)
                    ax.scatter(*x, s=52, c=OUTCOME_COLORS.get(r.outcome, "k"),
                               marker=OUTCOME_MARKERS.get(r.outcome, "x"), label=lab, zorder=6)
            ax.set_title(f"{scenario.name} / {robot}: " + title.format(value * 1e3), fontsize=10)
            ax.set_xlabel(xl)
            ax.set_ylabel(yl)
            ax.set_aspect("equal", adjustable="datalim")
            ax.autoscale_view()
            ax.grid(alpha=0.2)
            if seen and col == 0:
                ax.legend(fontsize=7, loc="best", title="not planned", title_fontsize=7)
    sm = cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=axes.ravel().tolist(), shrink=0.6,
                 label="planned: min clearance to a critical structure (mm)")
    fig.savefig(path)
    plt.close(fig)
    return path


def closest_call_png(scenario, r: QueryResult, path: Path) -> Path | None:
    """3D render of a planned query at its closest configuration (mm)."""
    c = (r.detail or {}).get("closest")
    if not c:
        return None
    plt = _plt()
    import trimesh


    nodes = np.asarray(c["nodes_mm"], float)
    radius = np.asarray(c["radius_mm"], float)
    cp = np.asarray(c["point_mm"], float)
    tip_path = np.asarray(r.detail.get("tip_path_mm", []), float).reshape(-1, 3)
    fig = plt.figure(figsize=(8, 7), dpi=100)
    ax = fig.add_subplot(projection="3d")
    e = scenario.entry
    base = (e.point + c["q"]["base_insertion_mm"] * 1e-3 * e.direction) * 1e3
    shaft = np.array([base - 40.0 * e.direction, base])
    ax.plot(*shaft.T, color="0.35", lw=6, solid_capstyle="round", label="shaft")
    # the body: one segment per node pair, line width ~ its radius (points at ~100 dpi)
    for i in range(len(nodes) - 1):
        ax.plot(*nodes[i:i + 2].T, color="#3182bd", lw=max(1.0, 3.0 * radius[i]),
                solid_capstyle="round", label="robot" if i == 0 else None)
    if len(tip_path):
        ax.plot(*tip_path.T, color="#6baed6", lw=1, ls="--", label="tip path")
    ax.scatter(*r.target_point_mm, color="#2ca25f", s=50, marker="*", label="target")
    ax.scatter(*cp, color=role_color("critical"), s=30, label="closest point")
    drawn = 0
    for s in scenario.structures:
        if s.role not in ("critical", "wall"):
            continue
        m = s.mesh
        q, d, _ = trimesh.proximity.closest_point(m, (cp * 1e-3)[None])
        if d[0] * 1e3 > NEARBY_MM and s.name != c["structure"]:
            continue
        v = m.vertices * 1e3
        ax.plot_trisurf(v[:, 0], v[:, 1], v[:, 2], triangles=m.faces, color=role_color(s.role),
                        alpha=0.25 if s.role == "critical" else 0.12, linewidth=0)
        if s.name == c["structure"]:
            seg = np.array([cp, q[0] * 1e3])
            ax.plot(*seg.T, color=role_color("critical"), lw=1.5)
            ax.text(*(q[0] * 1e3), f" {s.name}", fontsize=8, color="#a50f15")
        drawn += 1
    lo = np.minimum(nodes.min(0), cp - NEARBY_MM)
    hi = np.maximum(nodes.max(0), cp + NEARBY_MM)
    ctr, half = 0.5 * (lo + hi), 0.5 * float((hi - lo).max())
    ax.set_xlim(ctr[0] - half, ctr[0] + half)
    ax.set_ylim(ctr[1] - half, ctr[1] + half)
    ax.set_zlim(ctr[2] - half, ctr[2] + half)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.view_init(elev=18, azim=-35)
    ax.set_title(f"{r.scenario} / {r.target} / {r.robot}\nclearance {r.min_clearance_mm:.2f} mm "
                 f"to {c['structure']} (sample {c['sample']}/{c['samples']})", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    fig.savefig(path)
    plt.close(fig)
    return path


def summary_rows(results: list[QueryResult], key) -> list[dict]:
    """Summary statistics grouped by ``key(result)``."""
    groups: dict = defaultdict(list)
    for r in results:
        groups[key(r)].append(r)
    rows = []
    for k in sorted(groups, key=str):
        rs = groups[k]
        pl = [r for r in rs if r.planned]

        def med(vals):
            v = [x for x in vals if x is not None and math.isfinite(x)]
            return float(np.median(v)) if v else math.nan

        clear = [r.min_clearance_mm for r in pl]
        rows.append({
            "group": k, "n": len(rs), "planned": len(pl),
            "reachable": sum(r.reachable for r in rs),
            "outcomes": Counter(r.outcome for r in rs),
            "planning_time_s": med([r.planning_time_s for r in pl]),
            "min_clearance_mm": min((x for x in clear if math.isfinite(x)), default=math.nan),
            "median_clearance_mm": med(clear),
            "tip_error_mm": med([r.tip_error_mm for r in pl]),
            "ftl_mm": med([r.ftl_deviation_mm for r in pl]),
            "wall_s": med([r.wall_time_s for r in rs]),
        })
    return rows


def _summary_table(rows: list[dict], label: str) -> str:
    cols = [o for o in OUTCOMES if any(r["outcomes"].get(o) for r in rows)]
    h = [f"<table><tr><th>{_esc(label)}</th><th>queries</th><th>planned</th>"
         "<th>reachable (IK)</th>"]
    h += [f"<th>{_esc(o)}</th>" for o in cols]
    h.append("<th>median planning time (s)</th><th>min clearance (mm)</th>"
             "<th>median clearance (mm)</th><th>median tip error (mm)</th>"
             "<th>median FTL deviation (mm)</th><th>median wall time (s)</th></tr>")
    for r in rows:
        g = " / ".join(r["group"]) if isinstance(r["group"], tuple) else r["group"]
        n = max(1, r["n"])
        h.append(f"<tr><td>{_esc(g)}</td><td>{r['n']}</td>"
                 f"<td>{r['planned']} ({100 * r['planned'] / n:.0f} %)</td>"
                 f"<td>{r['reachable']} ({100 * r['reachable'] / n:.0f} %)</td>")
        h += [f"<td>{r['outcomes'].get(o, 0)}</td>" for o in cols]
        h.append(f"<td>{_f(r['planning_time_s'], 3)}</td><td>{_f(r['min_clearance_mm'])}</td>"
                 f"<td>{_f(r['median_clearance_mm'])}</td><td>{_f(r['tip_error_mm'], 3)}</td>"
                 f"<td>{_f(r['ftl_mm'], 3)}</td><td>{_f(r['wall_s'], 2)}</td></tr>")
    h.append("</table>")
    return "\n".join(h)


_CSS = """body{font-family:sans-serif;margin:2em;max-width:1300px}table{border-collapse:collapse;
margin:1em 0;font-size:13px}td,th{border:1px solid #ccc;padding:3px 7px;text-align:right}
th{background:#eee}td:first-child{text-align:left}img{max-width:100%;border:1px solid #ddd}
.fail{color:#a50f15}"""


def write_report(out_dir: str | Path, queries=None, closest: int = 3) -> Path:
    """Write ``report.html`` and ``figures/*.png`` from ``out_dir/results.sqlite``.

    Parameters
    ----------
    out_dir : study folder;  queries : list of QuerySpec or None (None: every stored query)
    closest : closest calls rendered per scenario.

    Returns the HTML path.
    """
    from tacter_ctrl.anatomy import load_scenario

    out = Path(out_dir)
    figs = out / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    with ResultStore(out, readonly=True) as store:
        specs = store.query_specs()
        ids = None if queries is None else [q.query_id for q in queries]
        results = store.results(ids)
        attempts = store.attempts()
        runs = store.runs()
    paths: dict[str, str] = {}
    robots: list[str] = []
    for r in results:
        sp = specs.get(r.query_id)
        if sp:
            paths.setdefault(r.scenario, sp["scenario_path"])
        if r.robot not in robots:
            robots.append(r.robot)
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>TACTER feasibility "
             f"study</title><style>{_CSS}</style></head><body>",
             "<h1>TACTER feasibility study</h1>",
             f"<p>{len(results)} queries; {sum(r.planned for r in results)} planned; "
             f"{sum(not r.ok for r in results)} failed to run (error, timeout, crashed); "
             f"{len(attempts)} retried attempts; {len(runs)} run(s). Clearances are surface "
             "gaps (distance minus body radius, margins not subtracted) of the flexible body to "
             "critical structures along the re-verified plan. Results: <code>results.csv"
             "</code>, <code>results.sqlite</code>.</p>",
             "<h2>Summary per robot variant</h2>",
             _summary_table(summary_rows(results, lambda r: r.robot), "robot"),
             "<h2>Summary per scenario and robot variant</h2>",
             _summary_table(summary_rows(results, lambda r: (r.scenario, r.robot)),
                            "scenario / robot")]
    for name, sp in paths.items():
        sc = load_scenario(sp)
        rs = [r for r in results if r.scenario == name]
        parts.append(f"<h2>Scenario {_esc(name)}</h2>")
        png = reachability_png(sc, rs, [rb for rb in robots if any(r.robot == rb for r in rs)],
                               figs / f"reachability_{name}.png")
        parts.append(f"<h3>Reachability map</h3><img src='figures/{png.name}' "
                     f"alt='reachability map {_esc(name)}'>")
        calls = sorted((r for r in rs if r.planned and math.isfinite(r.min_clearance_mm)),
                       key=lambda r: r.min_clearance_mm)[:max(0, closest)]
        if calls:
            parts.append("<h3>Closest calls</h3>")
        for i, r in enumerate(calls):
            p = closest_call_png(sc, r, figs / f"closest_{name}_{i + 1}.png")
            if p is not None:
                c = r.detail["closest"]["q"]
                parts.append(f"<p>{i + 1}. <b>{_esc(r.target)}</b> with {_esc(r.robot)}: "
                             f"{r.min_clearance_mm:.2f} mm to {_esc(r.closest_structure)}; "
                             f"configuration {_esc(c)}</p><img src='figures/{p.name}'>")
    parts.append("<h2>All queries</h2><table><tr><th>scenario</th><th>target</th><th>robot</th>"
                 "<th>target (mm)</th><th>outcome</th><th>planning time (s)</th>"
                 "<th>min clearance (mm)</th><th>closest structure</th><th>tip error (mm)</th>"
                 "<th>FTL deviation (mm)</th><th>attempts</th><th>reason</th></tr>")
    for r in results[:MAX_TABLE_ROWS]:
        cls = "" if r.ok and r.planned else " class='fail'"
        parts.append(
            f"<tr{cls}><td>{_esc(r.scenario)}</td><td>{_esc(r.target)}</td>"
            f"<td>{_esc(r.robot)}</td><td>{_esc(list(r.target_point_mm))}</td>"
            f"<td>{_esc(r.outcome)}</td><td>{_f(r.planning_time_s, 3)}</td>"
            f"<td>{_f(r.min_clearance_mm)}</td><td>{_esc(r.closest_structure or '–')}</td>"
            f"<td>{_f(r.tip_error_mm, 3)}</td><td>{_f(r.ftl_deviation_mm, 3)}</td>"
            f"<td>{r.attempts}</td><td style='text-align:left'>{_esc(r.reason)}</td></tr>")
    parts.append("</table>")
    if len(results) > MAX_TABLE_ROWS:
        parts.append(f"<p>{len(results) - MAX_TABLE_ROWS} more rows in results.csv.</p>")
    parts.append("</body></html>")
    path = out / "report.html"
    tmp = out / f".report.{os.getpid()}.tmp"
    tmp.write_text("\n".join(parts))
    os.replace(tmp, path)
    return path

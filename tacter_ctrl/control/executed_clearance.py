"""Clearance of the *executed* body per structure over time (issue 18 item 8).

A run records its body at up to 60 plan samples (:attr:`ExecutionResult.bodies`): on the
simulated rig the true robot's backbone (the perturbed model the rig pulls on), on a bench
the measured actuator state (tension sensors, encoders), which the nominal model turns into
a backbone here ("the model at the measured state"). Each body -- the flexible backbone plus
the rigid shaft behind it -- is placed in the anatomy by the scenario's entry and scored:

* every wall and critical structure: exact mesh distance (libigl; pseudonormal sign on the
  closed meshes, winding number otherwise: :func:`tacter_ctrl.anatomy.sdf.
  exact_signed_distance`) minus the body radius at each node, the minimum per sample (gap)
  and less the margin (slack); one query per structure over every recorded body;
* free space: the margin slack to the union of the lumens (the clearance field's union
  distance: grid, exact near the surface).

:func:`executed_clearance` returns an :class:`ExecutedClearance` (series and minima, where and
when); the run report draws it (``executed_clearance.png``) and lists its numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Shaft length scored behind the flexible section, m (the planner's shaft check covers the
#: same 25 mm in front of the entry).
SHAFT_SCORED = 25e-3


@dataclass(frozen=True, eq=False)
class ExecutedClearance:
    """Executed body clearance over time (SI).

    Attributes
    ----------
    source : str — ``"true robot (simulation)"`` or ``"model at the measured state"``.
    t : (m,) s — run time of each recorded body.
    gap : dict structure -> (m,) m — minimum surface gap ``d - r`` over the body per sample.
    slack : dict structure -> (m,) m — ``gap - margin``.
    role_slack : dict role -> (m,) m — minimum margin slack per role.
    worst : dict structure -> (gap m, t s, arc m, body point (3,) m) at its minimum gap; arc
        along the body from the base of the flexible section (negative: on the shaft).
    roles : dict structure -> role.
    """

    source: str
    t: np.ndarray
    gap: dict
    slack: dict
    role_slack: dict
    worst: dict
    roles: dict

    @property
    def ok(self) -> bool:
        """Every margin kept at every recorded sample."""
        return all(float(np.min(v)) >= 0.0 for v in self.role_slack.values())

    def summary(self) -> dict:
        """JSON-ready numbers (mm, s)."""
        return {"source": self.source, "samples": int(len(self.t)), "ok": self.ok,
                "min_slack_mm": {r: round(float(np.min(v)) * 1e3, 4)
                                 for r, v in self.role_slack.items()},
                "structures": {n: {"role": self.roles[n],
                                   "min_clearance_mm": round(w[0] * 1e3, 4),
                                   "min_slack_mm": round(float(np.min(self.slack[n])) * 1e3, 4),
                                   "t_s": round(w[1], 3), "s_mm": round(w[2] * 1e3, 2),
                                   "body_point_mm": [round(float(x) * 1e3, 3) for x in w[3]]}
                               for n, w in self.worst.items()}}


def executed_bodies(execution, model, entry) -> tuple[str, np.ndarray, list]:
    """(source, t (m,), [(nodes (k, 3) m anatomy, radii (k,) m, arc (k,) m)]) of a run's
    recorded bodies, the shaft included (``SHAFT_SCORED`` behind the flexible section).

    Raises
    ------
    ValueError
        The execution recorded no bodies (a result from before they were recorded).
    """
    rec = getattr(execution, "bodies", None)
    if not rec:
        raise ValueError("the execution recorded no bodies: re-run it with this version")
    T0 = entry.base_pose(0.0, 0.0)
    R, p = T0[:3, :3], T0[:3, 3]
    out, kinds = [], set()
    for kind, *data in rec["records"]:
        kinds.add(kind)
        if kind == "nodes":
            nodes, radii = data
        else:
            st = data[0]
            ins, roll = st["base"]
            # sensor noise around a slack tendon reads slightly negative (-0.008 N on the
            # emulator's bench); tendons cannot push
            ten = {k: max(0.0, float(v)) for k, v in st["tensions"].items()}
            act = model.actuation(tensions=ten or None,
                                  translations=st["translations"],
                                  base_insertion=ins, base_roll=roll)
            res = model.solve(act, nodes=True)
            nodes, radii = np.asarray(res.backbone), np.asarray(res.radius, float)
        nodes = np.asarray(nodes, float)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(nodes, axis=0), axis=1))])
        # the rigid shaft: straight behind the first node along the body's first direction
        d0 = nodes[min(1, len(nodes) - 1)] - nodes[0]
        d0 = d0 / max(np.linalg.norm(d0), 1e-12)
        s = np.linspace(-SHAFT_SCORED, 0.0, 26)[:-1]
        shaft = nodes[0] + s[:, None] * d0
        pts = np.vstack([shaft, nodes]) @ R.T + p
        r = np.concatenate([np.full(len(s), radii[0]), radii])
        out.append((pts, r, np.concatenate([s, arc])))
    source = ("true robot (simulation)" if kinds == {"nodes"}
              else "model at the measured state")
    return source, np.asarray(rec["t"], float), out


def executed_clearance(execution, scenario, field, model) -> ExecutedClearance:
    """Clearance of the executed body per structure over time (see the module docstring).

    Parameters
    ----------
    execution : ExecutionResult — with ``bodies`` recorded.
    scenario : Scenario;  field : ClearanceField of it;  model : TactModel (nominal; used
        only for bodies recorded as measured states).
    """
    from tacter_ctrl.anatomy.sdf import exact_signed_distance

    source, t, bodies = executed_bodies(execution, model, scenario.entry)
    pts = np.vstack([b[0] for b in bodies])
    r = np.concatenate([b[1] for b in bodies])
    arc = np.concatenate([b[2] for b in bodies])
    starts = np.cumsum([0] + [len(b[0]) for b in bodies])[:-1]
    owner = np.repeat(np.arange(len(bodies)), [len(b[0]) for b in bodies])
    structs = [s for s in scenario.structures if s.role in ("wall", "critical")]
    gap, worst = {}, {}
    for s in structs:  # one exact query per structure over every body point
        g = exact_signed_distance(s.vertices, s.faces, pts) - r
        gap[s.name] = np.minimum.reduceat(g, starts)
        j = int(np.argmin(g))
        worst[s.name] = (float(g[j]), float(t[owner[j]]), float(arc[j]), pts[j].copy())
    slack = {s.name: gap[s.name] - s.margin for s in structs}
    role_slack = {}
    for role in ("wall", "critical"):
        names = [s.name for s in structs if s.role == role]
        if names:
            role_slack[role] = np.min(np.stack([slack[n] for n in names]), axis=0)
    lumens = scenario.with_role("free_space")
    if lumens:
        d, _ = field.role_distance("free_space", pts)
        role_slack["free_space"] = (np.minimum.reduceat(d - r, starts)
                                    - min(x.margin for x in lumens))
    return ExecutedClearance(source, t, gap, slack, role_slack, worst,
                             {s.name: s.role for s in structs})


def clearance_png(path, ec: ExecutedClearance, title: str = "") -> None:
    """Margin slack of the executed body over time: per role, and per critical structure
    (surface gap, its margin dashed); written atomically."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from tacter_ctrl.anatomy.palette import MARGIN, role_color
    from tacter_ctrl.fileio import atomic_output

    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6.5), dpi=110, sharex=True)
    for role, v in ec.role_slack.items():
        a.plot(ec.t, v * 1e3, color=role_color(role), label=role.replace("_", " "))
    a.axhline(0.0, color=MARGIN, ls="--", lw=1, label="margin")
    lo = min(-0.5, min(float(np.min(v)) * 1e3 for v in ec.role_slack.values()) - 0.3)
    a.set_ylim(lo, 5.0)  # what matters is near the margin; larger slacks run off the top
    a.set_ylabel("margin slack (mm, 5 mm and above off scale)")
    a.legend(fontsize=7, loc="upper right")
    a.set_title(title or f"executed body clearance: {ec.source}", fontsize=10)
    crit = [n for n, r in ec.roles.items() if r == "critical"]
    cmap = plt.get_cmap("tab10")
    for k, n in enumerate(sorted(crit, key=lambda n: ec.worst[n][0])[:6]):
        b.plot(ec.t, ec.gap[n] * 1e3, color=cmap(k % 10), label=n.replace("_", " "))
        b.plot(ec.worst[n][1], ec.worst[n][0] * 1e3, "o", color=cmap(k % 10), ms=4)
    if crit:
        m = float(ec.gap[crit[0]][0] - ec.slack[crit[0]][0])
        b.axhline(m * 1e3, color=MARGIN, ls="--", lw=1, label=f"critical margin {m * 1e3:g} mm")
    b.set_ylabel("surface gap (mm)")
    b.set_xlabel("run time (s)")
    b.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


__all__ = ["ExecutedClearance", "clearance_png", "executed_bodies", "executed_clearance"]

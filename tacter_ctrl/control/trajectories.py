"""Trajectories built from model configurations (tests, benchmarks, the paper's experiments).

:class:`SimplePlan` / :class:`SimpleTrajectory` carry the fields :func:`execute_plan` reads
from a planner's plan (``t, q, tensions, strokes, tip, tip_base, min_clearance``; q columns
:data:`Q_NAMES`), so a trajectory can be run without the planner.

:func:`paper_configurations` rebuilds the paper's model-validation experiments (Experiments
section): outer straight / bent (OS / OB), inner sheathed / half / fully translated
(IN / IH / IF: 0 / 15.90 / 30.22 mm for OS, 0 / 15.28 / 30.36 mm for OB), left / right inner
tendon loaded in 30 poses up to the maximum inner stroke (4 mm less 0.2 mm kept for the drive
train's stretch, so the carriage stays inside its travel). Changes, stated: the inner
stroke stops where the nominal tension reaches ``tension_cap`` (sheathed, 4 mm would need far
more than the 7.7 N sensor range of our stiffer model), and "bent" is an outer tension of
``outer_bent_tension`` (our outer is stiff: the paper's 7 mm stroke is out of the sensor range).
IF is capped at the robot file's 30 mm translation travel.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Q_NAMES", "SimplePlan", "SimpleTrajectory", "paper_configurations",
           "trajectory_from_strokes"]

Q_NAMES = ("base_insertion", "base_roll", "outer_tension", "signed_inner_tension",
           "inner_translation")


@dataclass(frozen=True, eq=False)
class SimpleTrajectory:
    """Timed samples (SI). t (n,) s; q (n, 5) per :data:`Q_NAMES`; tensions, strokes
    (n, n_t) N, m; tip, tip_base (n, 3) m (anatomy frame = base frame here);
    min_clearance (n,) m (inf: no anatomy)."""

    t: np.ndarray
    q: np.ndarray
    tensions: np.ndarray
    strokes: np.ndarray
    tip: np.ndarray
    tip_base: np.ndarray
    min_clearance: np.ndarray
    q_names: tuple = Q_NAMES
    tendon_names: tuple = ("outer", "inner_left", "inner_right")


@dataclass(frozen=True, eq=False)
class SimplePlan:
    """A trajectory with a name and optionally a scenario path."""

    trajectory: SimpleTrajectory
    name: str = "trajectory"
    scenario: str | None = None
    extra: dict = field(default_factory=dict)


def trajectory_from_strokes(model, t, strokes, translation, base_insertion=None,
                            base_roll=None) -> SimpleTrajectory:
    """Trajectory of commanded strokes through the nominal model (unloaded).

    t : (n,) s; strokes : (n, n_t) m at the robot (tendons beyond slack get tension 0);
    translation : (n,) m of the inner tube; base_insertion, base_roll : (n,) m / rad or None.
    Tensions, tips and the q columns follow from :meth:`TactModel.solve_strokes`.
    """
    t = np.asarray(t, dtype=float)
    n = len(t)
    strokes = np.asarray(strokes, dtype=float)
    translation = np.asarray(translation, dtype=float)
    ins = np.zeros(n) if base_insertion is None else np.asarray(base_insertion, float)
    roll = np.zeros(n) if base_roll is None else np.asarray(base_roll, float)
    names = model.robot.tendon_names
    inner = model.robot.tubes[-1].name
    T = np.zeros((n, model.n_t))
    S = np.zeros((n, model.n_t))
    tip = np.zeros((n, 3))
    for k in range(n):
        act = model.actuation(translations={inner: float(translation[k])},
                              base_insertion=float(ins[k]), base_roll=float(roll[k]))
        T[k], fk = model.solve_strokes(strokes[k], act)
        S[k] = fk.tendon_strokes
        tip[k] = fk.tip_position
    il, ir = names.index("inner_left"), names.index("inner_right")
    q = np.column_stack([ins, roll, T[:, names.index("outer")], T[:, il] - T[:, ir],
                         translation])
    return SimpleTrajectory(t, q, T, S, tip.copy(), tip, np.full(n, np.inf),
                            tendon_names=tuple(names))


def paper_configurations(model, n_poses: int = 30, duration: float = 6.0,
                         tension_cap: float = 5.0, outer_bent_tension: float = 4.0,
                         max_inner_stroke: float = 3.8e-3, min_stroke: float = -3.9e-3,
                         only: Collection[str] | None = None) -> dict[str, SimplePlan]:
    """The paper's twelve TACTER configurations (``"OS-IN-L"`` ... ``"OB-IF-R"``), or only
    those named in ``only``.

    Each loads one inner tendon in ``n_poses`` samples over ``duration`` s up to its maximum
    stroke or ``tension_cap`` N (whichever comes first), the outer tendon held at 0 or
    ``outer_bent_tension`` N. The opposite inner tendon pays out along its free path but not
    below ``min_stroke`` (the rig's carriages stop at -4 mm): beyond it, it goes taut and
    the nominal model includes that antagonism.
    """
    names = model.robot.tendon_names
    inner = model.robot.tubes[-1].name
    out = {}
    hi = model.robot.tubes[-1].translation[1]      # the robot file's 30 mm travel caps IF
    translations = {"OS": (0.0, 15.90e-3, min(30.22e-3, hi)),
                    "OB": (0.0, 15.28e-3, min(30.36e-3, hi))}
    for o, trs in translations.items():
        t_outer = 0.0 if o == "OS" else outer_bent_tension
        for label, tr in zip(("IN", "IH", "IF"), trs, strict=True):
            for side, tendon, other in (("L", "inner_left", "inner_right"),
                                        ("R", "inner_right", "inner_left")):
                name = f"{o}-{label}-{side}"
                if only is not None and name not in only:
                    continue
                j, jo = names.index(tendon), names.index(other)
                rows = []
                for T in np.linspace(0.0, tension_cap, 4 * n_poses):
                    act = model.actuation(tensions={"outer": t_outer, tendon: float(T)},
                                          translations={inner: tr})
                    s = np.array(model.solve(act, nodes=False).tendon_strokes, dtype=float)
                    s[jo] = max(s[jo], min_stroke)
                    Ts, _ = model.solve_strokes(s, model.actuation(translations={inner: tr}))
                    if s[j] > max_inner_stroke or np.max(Ts) > tension_cap:
                        break
                    rows.append(s)
                S = np.array(rows)
                u = np.linspace(0.0, 1.0, n_poses) * (len(S) - 1)
                S = np.array([np.interp(u, np.arange(len(S)), S[:, c])
                              for c in range(S.shape[1])]).T
                t = np.linspace(0.0, duration, n_poses)
                traj = trajectory_from_strokes(model, t, S, np.full(n_poses, tr))
                out[name] = SimplePlan(traj, name=name)
    return out

"""The paper's model-validation experiments as trajectories the run engine can execute.

:func:`paper_configurations` rebuilds the paper's model-validation experiments (Experiments
section): outer straight / bent (OS / OB), inner sheathed / half / fully translated
(IN / IH / IF: :data:`~tacter_ctrl.experiments.protocol.PAPER_TRANSLATIONS`), left / right inner
tendon loaded in 30 poses up to the maximum inner stroke (4 mm less 0.2 mm kept for the drive
train's stretch, so the carriage stays inside its travel). Changes, stated: the inner
stroke stops where the nominal tension reaches ``tension_cap`` (sheathed, 4 mm would need far
more than the 7.7 N sensor range of our stiffer model), and "bent" is an outer tension of
``outer_bent_tension`` (our outer is stiff: the paper's 7 mm stroke is out of the sensor range).
IF is capped at the robot file's 30 mm translation travel.
"""

from __future__ import annotations

from collections.abc import Collection

import numpy as np

from tacter_ctrl.experiments.protocol import PAPER_TRANSLATIONS
from tacter_ctrl.plans.build import trajectory_from_strokes
from tacter_ctrl.plans.types import NamedTrajectory

__all__ = ["paper_configurations"]


def paper_configurations(model, n_poses: int = 30, duration: float = 6.0,
                         tension_cap: float = 5.0, outer_bent_tension: float = 4.0,
                         max_inner_stroke: float = 3.8e-3, min_stroke: float = -3.9e-3,
                         only: Collection[str] | None = None) -> dict[str, NamedTrajectory]:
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
    for o, paper in PAPER_TRANSLATIONS.items():
        trs = tuple(min(x, hi) for x in paper)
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
                out[name] = NamedTrajectory(traj, name=name)
    return out

"""A trajectory from commanded strokes through the nominal model (no planner)."""

from __future__ import annotations

import numpy as np

from tacter_ctrl.plans.coordinates import CoordinateMap
from tacter_ctrl.plans.types import Trajectory

__all__ = ["trajectory_from_strokes"]


def trajectory_from_strokes(model, t, strokes, translation, base_insertion=None,
                            base_roll=None) -> Trajectory:
    """Trajectory of commanded strokes through the nominal model (unloaded).

    Parameters
    ----------
    model : TactModel
    t : (n,) float, s
    strokes : (n, n_t) float, m at the robot (tendons beyond slack get tension 0).
    translation : (n,) float, m of the innermost tube.
    base_insertion, base_roll : (n,) float, m / rad, or None (zeros).

    Returns
    -------
    Trajectory without encoder counts (``axis_names`` empty); tensions, tips and the q
    columns (the robot's :attr:`CoordinateMap.q_names`) follow from
    :meth:`TactModel.solve_strokes`; tip = tip_base (anatomy frame = base frame);
    min_clearance inf (no anatomy).
    """
    t = np.asarray(t, dtype=float)
    n = len(t)
    strokes = np.asarray(strokes, dtype=float)
    translation = np.asarray(translation, dtype=float)
    ins = np.zeros(n) if base_insertion is None else np.asarray(base_insertion, float)
    roll = np.zeros(n) if base_roll is None else np.asarray(base_roll, float)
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
    cmap = CoordinateMap(model.robot)
    q = cmap.from_tensions(T, {inner: translation}, ins, roll)
    return Trajectory(t=t, q=q, tensions=T, strokes=S, counts={}, tip=tip.copy(), tip_base=tip,
                      min_clearance=np.full(n, np.inf), q_names=cmap.q_names,
                      tendon_names=tuple(model.robot.tendon_names), axis_names=())

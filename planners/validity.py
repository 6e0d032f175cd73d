"""State and motion validity: the whole body (shaft, outer, inner) against the anatomy.

Rule (documented in the plan report): a configuration is valid when

* every tendon stroke is within ``[.., max_stroke]`` of the robot file and every tension
  within ``[0, max_tension]`` (the bounds of the space);
* every backbone node of the flexible body (outer and exposed inner robot, nodes <= 1 mm
  apart) keeps ``d - r - margin >= inflate`` for every wall and critical structure and stays
  inside the free space (union of the lumens) by its margin;
* the straight rigid shaft behind the base keeps the same clearance over the part of it that
  is inside the patient or within :data:`SHAFT_OUTSIDE` (25 mm) in front of the entry point
  (the nostril), and inside the scenario's clearance region. Farther out the shaft is outside
  the patient, beyond the modelled approach corridor (``external_approach`` ends there), and
  is not checked.

Fast path for the planner: the per-structure grids of :class:`ClearanceField` are combined
once into one *slack grid* ``G(p) = min(max_lumens(d - margin), min_solids(d - margin))``
(:class:`tacter_ctrl.anatomy.slack_grid.SlackGrid`, 0.5 mm spacing, trilinear; the
closed-loop controller's virtual fixture uses it too) so that a body is valid iff
``min_i G(p_i) - r_i >= inflate``;
``inflate`` (default 0.1 mm) covers the resampling error. The shaft lies on the entry line
whatever the roll, so its check is a lookup in a precomputed cumulative minimum along that line
(from the exact field). Final paths are re-verified with the exact :class:`ClearanceField`
(see :mod:`planners.postprocess`).
"""

from __future__ import annotations

import numpy as np

from planners.space import BatchFK
from tacter_ctrl.anatomy.slack_grid import SLACK_SPACING, SlackGrid

__all__ = ["DEFAULT_INFLATE", "MOTION_RESOLUTION", "SHAFT_OUTSIDE", "SHAFT_STEP",
           "SLACK_SPACING", "BodyChecker", "ShaftProfile", "SlackGrid"]

#: Extra clearance the planner keeps over the margins, m (covers grid resampling).
DEFAULT_INFLATE = 0.1e-3
#: Largest body (tip or any node) displacement between two checks along a motion, m.
MOTION_RESOLUTION = 0.5e-3
#: Length of the shaft checked in front of the entry point (outside the nostril), m.
SHAFT_OUTSIDE = 25e-3
#: Shaft sampling along the entry line, m.
SHAFT_STEP = 0.25e-3


class ShaftProfile:
    """Shaft clearance along the entry line, from the exact field.

    ``slack(ins)`` = smallest ``d - r_shaft - margin`` over the shaft points inside the
    clearance region when the base is at insertion ``ins`` (m).
    """

    def __init__(self, field, entry, shaft_radius: float, shaft_length: float,
                 insertion_range, step: float = SHAFT_STEP):
        region = np.asarray(field.scenario.clearance_region, float)
        lo = insertion_range[0] - shaft_length
        hi = insertion_range[1]
        self.x = np.arange(lo, hi + step / 2, step)
        pts = entry.point + self.x[:, None] * entry.direction
        inside = np.all((pts >= region[0]) & (pts <= region[1]), axis=1) & \
            (self.x >= -SHAFT_OUTSIDE)
        slack = np.full(len(self.x), np.inf)
        if inside.any():
            pcs = field.point_clearance(pts[inside], shaft_radius)
            slack[inside] = np.min([pc.slack for pc in pcs.values()], axis=0)
        self.point_slack = slack
        self.cummin = np.minimum.accumulate(slack)  # min over shaft positions <= x
        self.step = step

    def slack(self, insertion: np.ndarray) -> np.ndarray:
        """(k,) shaft slack, m, for base insertions (k,) m."""
        idx = np.clip(np.floor((np.asarray(insertion) - self.x[0]) / self.step + 1e-9)
                      .astype(int), 0, len(self.x) - 1)
        return self.cummin[idx]


class BodyChecker:
    """Validity of configurations and motions (numpy, batched).

    Parameters
    ----------
    fk : BatchFK
    grid : SlackGrid
    shaft : ShaftProfile
    inflate : float, m — clearance kept beyond every margin.
    resolution : float, m — largest node displacement between checks along a motion.
    """

    def __init__(self, fk: BatchFK, grid: SlackGrid, shaft: ShaftProfile,
                 inflate: float = DEFAULT_INFLATE, resolution: float = MOTION_RESOLUTION):
        self.fk, self.grid, self.shaft = fk, grid, shaft
        self.inflate, self.resolution = float(inflate), float(resolution)
        self.state_checks = 0
        self.motion_checks = 0

    def evaluate(self, q: np.ndarray):
        """Slack and geometry of configurations (k, 5).

        Returns
        -------
        slack : (k,) float, m — min over body and shaft of ``G(p) - r`` (stroke violation:
            -inf).
        tip : (k, 3) anatomy m;  nodes : (k, n, 3) anatomy m;  strokes : (k, n_t) m
        """
        q = np.atleast_2d(q)
        tip_b, strokes, nodes_b = self.fk.evaluate(q)
        nodes = self.fk.to_anatomy(nodes_b)
        k, n, _ = nodes.shape
        g = self.grid(nodes.reshape(-1, 3)).reshape(k, n) - self.fk.radius[None, :]
        slack = np.minimum(g.min(axis=1), self.shaft.slack(q[:, 0]))
        over = np.any(strokes > self.fk.max_stroke[None, :] + 1e-9, axis=1)
        slack = np.where(over, -np.inf, slack)
        self.state_checks += k
        return slack, self.fk.to_anatomy(tip_b), nodes, strokes

    def valid(self, q: np.ndarray) -> np.ndarray:
        """(k,) bool."""
        return self.evaluate(q)[0] >= self.inflate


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


def _running_argmin(a: np.ndarray) -> np.ndarray:
    """(n,) index of the minimum of ``a[:i + 1]`` for every i."""
    out = np.empty(len(a), int)
    best = 0
    for i in range(len(a)):
        if a[i] < a[best]:
            best = i
        out[i] = best
    return out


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
        self.argmin = _running_argmin(slack)        # where that minimum is
        self.points = pts
        self.step = step

    def _index(self, insertion) -> np.ndarray:
        return np.clip(np.floor((np.asarray(insertion) - self.x[0]) / self.step + 1e-9)
                       .astype(int), 0, len(self.x) - 1)

    def slack(self, insertion: np.ndarray) -> np.ndarray:
        """(k,) shaft slack, m, for base insertions (k,) m."""
        return self.cummin[self._index(insertion)]

    def binding_point(self, insertion: float) -> np.ndarray:
        """(3,) anatomy point (m) of the shaft's smallest slack at base insertion (m)."""
        return self.points[self.argmin[int(self._index(insertion))]]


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

    def describe(self, q: np.ndarray, field) -> str:
        """Where configuration ``q`` (5,) is tightest, in words: the body part (shaft, outer,
        inner, tip), the structure and the point in mm, e.g. ``"shaft at [10.0, -1.2, 10.0]
        mm: free space 'vestibule' slack -1.47 mm"``.

        Parameters
        ----------
        q : (5,) float, planner coordinates
        field : ClearanceField — names the structure (per-structure distances).
        """
        q = np.asarray(q, float).reshape(1, -1)
        tip_b, strokes, nodes_b = self.fk.evaluate(q)
        nodes = self.fk.to_anatomy(nodes_b)[0]
        g = self.grid(nodes) - self.fk.radius
        i = int(np.argmin(g))
        shaft = float(self.shaft.slack(q[:, 0])[0])
        if shaft < g[i]:
            part, point, radius = "shaft", self.shaft.binding_point(q[0, 0]), self.fk.radius[0]
        else:
            part = ("tip" if i == len(g) - 1 else
                    "inner" if self.fk.radius[i] < self.fk.radius[0] - 1e-9 else "outer")
            point, radius = nodes[i], self.fk.radius[i]
        pcs = field.point_clearance(np.asarray(point, float)[None], float(radius))
        role, pc = min(pcs.items(), key=lambda kv: kv[1].slack[0])
        words = {"free_space": "free space", "wall": "wall", "critical": "critical"}[role]
        name = pc.names[int(pc.structure[0])]
        where = np.round(np.asarray(point) * 1e3, 1).tolist()
        how = ("outside" if role == "free_space" else "inside") if pc.gap[0] < 0 else \
            "within the margin of"
        return (f"{part} at {where} mm {how} {words} {name!r} (slack "
                f"{pc.slack[0] * 1e3:.2f} mm)")

    def valid(self, q: np.ndarray) -> np.ndarray:
        """(k,) bool."""
        return self.evaluate(q)[0] >= self.inflate


"""Typed results of the model's solves."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tacter_ctrl.model.actuation import Actuation


@dataclass(frozen=True)
class FKResult:
    """Forward kinematics of one actuation. Base frame (at zero insertion and roll), SI.

    Attributes
    ----------
    tip_position : (3,) float, m
    tip_rotation : (3, 3) float — columns are the tip's material directors d1, d2, d3.
    backbone : (n, 3) float, m — centerline nodes from the base (s = 0) to the tip,
        at most ``step`` apart (default 1 mm).
    frames : (n, 3, 3) float — material frame at each node.
    arc_length : (n,) float, m — reference arc length of each node.
    radius : (n,) float, m — body radius at each node (the outermost tube present).
    region_boundaries : (k,) float, m — arc lengths where regions end (tube tips, tendon ends).
    internal_force : (n, 3) float, N — backbone internal force n(s) (tendons excluded).
    internal_moment : (n, 3) float, N m — backbone internal moment m(s).
    tendon_lengths : (n_t,) float, m — tendon path length along the flexible body.
    tendon_strokes : (n_t,) float, m — actuator stroke that produces this state (path
        shortening plus the wire's elastic stretch), in ``robot.tendon_names`` order.
    tensions : (n_t,) float, N
    shaft : (2, 3) float, m — proximal end and distal end (the base) of the rigid shaft.
    converged, iterations, residual, solve_time (s), method ('closed_form' | 'shooting').
    shooting_state : (3,) float — scaled base moment, for warm starts.
    """

    actuation: Actuation
    tip_position: np.ndarray
    tip_rotation: np.ndarray
    backbone: np.ndarray
    frames: np.ndarray
    arc_length: np.ndarray
    radius: np.ndarray
    region_boundaries: np.ndarray
    internal_force: np.ndarray
    internal_moment: np.ndarray
    tendon_lengths: np.ndarray
    tendon_strokes: np.ndarray
    tensions: np.ndarray
    shaft: np.ndarray
    converged: bool
    iterations: int
    residual: float
    solve_time: float
    method: str
    shooting_state: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        # A result with non-finite numbers is never reported as converged (e.g. a modulus
        # that overflows the stiffness matrices gives NaN shapes with a zero residual). A sum
        # is finite exactly when its terms are (values near 1e308 aside): one pass, few us.
        if self.converged and not math.isfinite(
                float(self.residual) + float(np.asarray(self.tip_position).sum())
                + float(np.asarray(self.tip_rotation).sum())
                + float(np.asarray(self.backbone).sum()) + float(np.asarray(self.tensions).sum())
                + float(np.asarray(self.tendon_strokes).sum())):
            object.__setattr__(self, "converged", False)


@dataclass(frozen=True)
class TipJacobian:
    """Derivatives of the tip pose and strokes with respect to every input.

    ``position`` (3, n_q), m per input unit; ``orientation`` (3, n_q), rad per input unit
    (spatial angular velocity: dR R^T = [w]); ``strokes`` (n_t, n_q), m per input unit.
    Columns follow ``input_names`` (see :func:`tacter_ctrl.model.actuation.input_names`).
    """

    position: np.ndarray
    orientation: np.ndarray
    strokes: np.ndarray
    input_names: tuple[str, ...]
    fk: FKResult

    @property
    def matrix(self) -> np.ndarray:
        """(6, n_q): position rows then orientation rows."""
        return np.vstack([self.position, self.orientation])

    def columns(self, names) -> np.ndarray:
        """(6, k) sub-matrix for the named inputs."""
        idx = [self.input_names.index(n) for n in names]
        return self.matrix[:, idx]

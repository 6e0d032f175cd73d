"""Typed result of an IK solve (like robotics-toolbox's ``IKSolution``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tacter_ctrl.model.actuation import Actuation


@dataclass(frozen=True)
class IKResult:
    """Outcome of :meth:`tacter_ctrl.ik.IKSolver.solve`. Base frame, SI.

    Attributes
    ----------
    actuation : Actuation — the inputs found (loads as in the problem). For an unreachable
        target, the inputs of the closest reachable tip.
    coordinates : dict name -> float — the solver's coordinates (signed pair tensions N,
        translations m, rotations rad, base insertion m, base roll rad).
    tip_position : (3,) float, m — forward kinematics of ``actuation`` (not the NLP's value).
    tip_rotation : (3, 3) float — tip frame; column 2 is the tip tangent.
    target : (3,) float, m
    tip_error : float, m — ``|tip_position - target|``.
    direction_error : float or None, rad — angle between the tip tangent and the requested
        direction.
    success : bool — tip within ``IKOptions.tol`` of the target and every limit (tension,
        translation, rotation, base ranges, stroke, clearance) satisfied.
    reason : str — why (e.g. ``"converged"``, ``"unreachable: ..."``).
    iterations : int — IPOPT iterations summed over every start.
    starts : int — number of solver starts.
    solve_time : float, s — wall time of the whole call.
    strokes : (n_t,) float, m — tendon strokes at the solution.
    cost : float — redundancy cost (see :mod:`tacter_ctrl.ik.solver`) at the solution.
    min_clearance : float or None, m — smallest (distance - required) over the sampled
        points, when a clearance constraint is active (>= 0 means the margin is kept).
    """

    actuation: Actuation
    coordinates: dict
    tip_position: np.ndarray
    tip_rotation: np.ndarray
    target: np.ndarray
    tip_error: float
    direction_error: float | None
    success: bool
    reason: str
    iterations: int
    starts: int
    solve_time: float
    strokes: np.ndarray
    cost: float
    min_clearance: float | None = None

    @property
    def reachable(self) -> bool:
        """Alias of :attr:`success` (the CLI's JSON key)."""
        return self.success

"""Inverse kinematics of TACT robots on IPOPT (CasADi), over the model's Cosserat equations.

``IKProblem`` says what to reach and what may move, ``IKSolver`` solves it, ``IKResult`` is
the typed answer. See :mod:`tacter_ctrl.ik.solver` for the formulation and the redundancy
cost, :mod:`tacter_ctrl.ik.problem` for the coordinates (signed pair tensions) and
:mod:`tacter_ctrl.ik.clearance_field` for distance-field clearance constraints.
"""

from tacter_ctrl.ik.clearance_field import distance_field, field_from_grid, sphere_grid
from tacter_ctrl.ik.problem import ClearanceSpec, IKProblem, coordinates, tendon_pairs
from tacter_ctrl.ik.result import IKResult
from tacter_ctrl.ik.solver import IKOptions, IKSolver

__all__ = ["ClearanceSpec", "IKOptions", "IKProblem", "IKResult", "IKSolver", "coordinates",
           "distance_field", "field_from_grid", "sphere_grid", "tendon_pairs"]

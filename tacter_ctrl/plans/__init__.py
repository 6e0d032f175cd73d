"""Plans, trajectories and coordinates: the layer planners, control and experiments share.

* :mod:`tacter_ctrl.plans.types` -- :class:`Plan`, :class:`Trajectory`, :class:`PlanStats`,
  :class:`NamedTrajectory` (SI inside).
* :mod:`tacter_ctrl.plans.files` -- the plan file (JSON in mm / deg / N), the one reader and
  writer.
* :mod:`tacter_ctrl.plans.coordinates` -- one name per degree of freedom and the
  :class:`CoordinateMap` between planner configuration, IK variables, packed model inputs and
  rig axes.
* :mod:`tacter_ctrl.plans.build` -- a trajectory from commanded strokes through the model.

Below the IK, planners, control and experiments; above the model (it imports only
``tacter_ctrl.robot``, ``.model``, ``.errors`` and ``.fileio``).
"""

from tacter_ctrl.plans.coordinates import Coordinate, CoordinateMap, coordinates, tendon_pairs
from tacter_ctrl.plans.files import load_plan, plan_from_dict, plan_to_dict, save_plan
from tacter_ctrl.plans.types import (
    BASE_AXES,
    PLAN_SCHEMA_VERSION,
    Q_NAMES,
    NamedTrajectory,
    Plan,
    PlanStats,
    Trajectory,
)

__all__ = ["BASE_AXES", "PLAN_SCHEMA_VERSION", "Q_NAMES", "Coordinate", "CoordinateMap",
           "NamedTrajectory", "Plan", "PlanStats", "Trajectory", "coordinates", "load_plan",
           "plan_from_dict", "plan_to_dict", "save_plan", "tendon_pairs"]

"""Re-export of the plan types and plan-file IO, which live in :mod:`tacter_ctrl.plans`
(below the planners, so control and experiments read plans without importing planners).
Kept so earlier ``from planners.plan_file import ...`` lines still work; new code imports
:mod:`tacter_ctrl.plans`."""

from tacter_ctrl.errors import PlanFileError
from tacter_ctrl.plans.files import PLAN_SCHEMA, load_plan, plan_from_dict, plan_to_dict, save_plan
from tacter_ctrl.plans.types import (
    BASE_AXES,
    PLAN_SCHEMA_VERSION,
    Q_NAMES,
    Plan,
    PlanStats,
    Trajectory,
)

__all__ = ["BASE_AXES", "PLAN_SCHEMA", "PLAN_SCHEMA_VERSION", "Q_NAMES", "Plan", "PlanFileError",
           "PlanStats", "Trajectory", "load_plan", "plan_from_dict", "plan_to_dict", "save_plan"]

"""Exceptions of the planners package (all :class:`tacter_ctrl.errors.TacterError`).

:class:`PlanFileError` lives in :mod:`tacter_ctrl.errors` (plan files are read below the
planners, by :mod:`tacter_ctrl.plans`); it is re-exported here.
"""

from __future__ import annotations

from tacter_ctrl.errors import InputError, PlanFileError, TacterError

__all__ = ["PlanFileError", "PlanTargetError", "PlanningError"]


class PlanningError(TacterError):
    """A planning request that cannot be served (unreachable target, no plan in time)."""


class PlanTargetError(InputError):
    """A target that is unknown, outside the planning bounds or not usable."""

"""Exceptions of the planners package (all :class:`tacter_ctrl.errors.TacterError`)."""

from __future__ import annotations

from tacter_ctrl.errors import InputError, TacterError


class PlanningError(TacterError):
    """A planning request that cannot be served (unreachable target, no plan in time)."""


class PlanFileError(InputError):
    """A plan file that is missing, malformed or of another schema version.

    Parameters
    ----------
    source : str, file path;  problem : str, what is wrong and how to fix it.
    """

    def __init__(self, source: str, problem: str):
        self.source, self.problem = source, problem
        super().__init__(f"{source}: {problem}")


class PlanTargetError(InputError):
    """A target that is unknown, outside the planning bounds or not usable."""

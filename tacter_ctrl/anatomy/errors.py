"""Errors raised for anatomy scenarios (bad files, bad geometry, bad requests)."""

from __future__ import annotations

from tacter_ctrl.errors import TacterError


class ScenarioError(TacterError):
    """A scenario, mesh or label map that is missing, malformed or inconsistent.

    Parameters
    ----------
    source : str
        File path (or ``"<dict>"`` for in-memory scenarios).
    field : str
        Dotted path of the offending key, e.g. ``"structures[2].mesh"``; may be empty.
    problem : str
        What is wrong and how to fix it.
    """

    def __init__(self, source: str, field: str, problem: str):
        self.source, self.field, self.problem = str(source), field, problem
        where = f"{source}: {field}" if field else str(source)
        super().__init__(f"{where}: {problem}")

"""Exceptions a user can act on.

Every error raised for bad input derives from :class:`TacterError`. The CLI prints its message
(no traceback) and exits with status 2. Messages name the file or field and say how to fix it.
"""

from __future__ import annotations


class TacterError(Exception):
    """A problem the user can fix (bad file, bad flag, unreachable request)."""


class RobotFileError(TacterError):
    """A robot file that is missing, malformed or physically inconsistent.

    Parameters
    ----------
    source : str
        File path (or ``"<dict>"`` for in-memory descriptions).
    field : str
        Dotted path of the offending key, e.g. ``"tubes[1].section.rod_radius_mm"``.
    problem : str
        What is wrong and how to fix it.
    """

    def __init__(self, source: str, field: str, problem: str):
        self.source, self.field, self.problem = source, field, problem
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {problem}")


class InputError(TacterError):
    """An actuation, target or command-line value that cannot be used."""


class SolverError(TacterError):
    """A numerical solve that did not converge after every fallback."""


class PlanFileError(InputError):
    """A plan file that is missing, malformed or of another schema version.

    Parameters
    ----------
    source : str, file path;  problem : str, what is wrong and how to fix it.
    """

    def __init__(self, source: str, problem: str):
        self.source, self.problem = source, problem
        super().__init__(f"{source}: {problem}")

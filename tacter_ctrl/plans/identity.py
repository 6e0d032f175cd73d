"""Which robot file and scenario a plan was made for: content hashes, and the check at execute.

A plan stores the SHA-256 of its robot file (the file's bytes) and of its scenario (the
scenario file's bytes and every structure's mesh content hash, so an edited mesh counts as
another scenario). :func:`check_plan_matches` compares them with the robot file and scenario
an execution would use: a mismatch is refused with a one-line :class:`PlanMismatchError`
naming both, unless forced (then it is a warning). Plans written before the hashes existed
carry none; they load and run with a warning that nothing could be checked.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path

from tacter_ctrl.errors import InputError

__all__ = ["PlanMismatchError", "check_plan_matches", "robot_sha256", "scenario_sha256"]


class PlanMismatchError(InputError):
    """A plan made for another robot file or another scenario than the one at hand."""


def robot_sha256(path: str | Path | None) -> str | None:
    """SHA-256 (hex) of the robot file's bytes; None when there is no such file."""
    if path is None:
        return None
    p = Path(path)
    if not p.is_file():
        return None
    return hashlib.sha256(p.read_bytes()).hexdigest()


def scenario_sha256(scenario) -> str:
    """SHA-256 (hex) of a loaded scenario: its file's bytes (``scenario.source``, when a file)
    and every structure's name and mesh content hash (``structure.content_hash``)."""
    h = hashlib.sha256()
    src = getattr(scenario, "source", None)
    if src is not None and Path(src).is_file():
        h.update(Path(src).read_bytes())
    for s in sorted(scenario.structures, key=lambda s: s.name):
        h.update(f"\0{s.name}\0{s.content_hash}".encode())
    return h.hexdigest()


def check_plan_matches(plan, *, robot_path: str | Path | None = None, scenario=None,
                       force: bool = False,
                       warn: Callable[[str], None] | None = None) -> list[str]:
    """Refuse ``plan`` for a robot file or scenario other than the one it was made for.

    Parameters
    ----------
    plan : Plan (``robot_sha256``, ``scenario_sha256`` None for an older plan file).
    robot_path : the robot file the execution uses (None: not checked).
    scenario : the loaded scenario the execution uses (None: not checked).
    force : run anyway: each mismatch becomes a warning.
    warn : callable(str) for warnings (default: none given, they are only returned).

    Returns
    -------
    list of str — the warnings (mismatches overridden by ``force``, hashes missing).

    Raises
    ------
    PlanMismatchError
        A stored hash differs and ``force`` is False.
    """
    checks = []
    if robot_path is not None:
        checks.append(("robot file", str(robot_path), plan.robot_file, plan.robot_sha256,
                       robot_sha256(robot_path)))
    if scenario is not None:
        checks.append(("scenario", str(getattr(scenario, "source", scenario)), plan.scenario,
                       plan.scenario_sha256, scenario_sha256(scenario)))
    out = []
    for what, now, then, stored, actual in checks:
        if stored is None:
            out.append(f"the plan stores no {what} hash (written by an older tacter): "
                       f"not checked against {now}")
            continue
        if actual == stored:
            continue
        msg = (f"the plan was made for another {what} (plan: {then}, sha256 {stored[:12]}; "
               f"now: {now}, sha256 {str(actual)[:12]})")
        if not force:
            raise PlanMismatchError(f"{msg}; re-plan with 'tacter plan', or pass --force to "
                                    "run it anyway")
        out.append(f"{msg}; running it anyway (--force)")
    if warn is not None:
        for w in out:
            warn(w)
    return out

"""Anatomy scenarios: structures with roles, entry, targets, distance fields and clearance.

Public API (SI units inside, metres, anatomy frame):

- :func:`load_scenario` -> :class:`Scenario` (``structures``, ``entry``, ``targets``)
- :func:`shipped_scenario`, :func:`list_shipped_scenarios`: phantoms shipped in ``scenarios/``
- :class:`~tacter_ctrl.anatomy.clearance.ClearanceField`: signed distances per structure and
  role from cached grids, body clearance of a robot shape
- :class:`~tacter_ctrl.anatomy.sdf.DistanceGrid`: the grid arrays (origin, spacing, values)

Heavy dependencies (trimesh, libigl, scikit-image, matplotlib) load on first use.
"""

from __future__ import annotations

from pathlib import Path

from tacter_ctrl.anatomy.errors import ScenarioError
from tacter_ctrl.anatomy.scenario import (
    CONSTRAINT_ROLES,
    ROLES,
    Entry,
    Scenario,
    Structure,
    Target,
    load_scenario,
)

DEFAULT_SCENARIO = "typical"

__all__ = [
    "CONSTRAINT_ROLES", "DEFAULT_SCENARIO", "ROLES", "ClearanceField", "DistanceGrid", "Entry",
    "Scenario", "ScenarioError", "Structure", "Target", "list_shipped_scenarios",
    "load_scenario", "shipped_scenario",
]


def _phantom_root() -> Path:
    import importlib.resources

    return Path(str(importlib.resources.files("scenarios"))) / "phantoms"


def list_shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped under ``scenarios/phantoms`` (sorted)."""
    root = _phantom_root()
    return sorted(p.parent.name for p in root.glob("*/scenario.yaml"))


def shipped_scenario(name: str = DEFAULT_SCENARIO) -> Path:
    """Path of the shipped scenario file ``scenarios/phantoms/<name>/scenario.yaml``."""
    path = _phantom_root() / name / "scenario.yaml"
    if not path.is_file():
        raise ScenarioError(str(path), "", f"no shipped scenario {name!r}; shipped: "
                            f"{', '.join(list_shipped_scenarios()) or 'none'}")
    return path


def __getattr__(name: str):
    if name == "ClearanceField":
        from tacter_ctrl.anatomy.clearance import ClearanceField

        return ClearanceField
    if name == "DistanceGrid":
        from tacter_ctrl.anatomy.sdf import DistanceGrid

        return DistanceGrid
    raise AttributeError(name)

"""Shared fixtures and helpers for the anatomy tests (import the fixtures into a test module)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from tacter_ctrl.anatomy import ClearanceField, list_shipped_scenarios, load_scenario
from tacter_ctrl.anatomy import shipped_scenario as _shipped
from tacter_ctrl.anatomy.io_mesh import write_mesh

SHIPPED = ("typical", "narrow", "deviated")


# Fixtures imported into several test modules are registered once per module; the memo
# makes the session's grids and cache folder shared between them.
_MEMO: dict = {}


@pytest.fixture(scope="session")
def sdf_cache(tmp_path_factory) -> Path:
    """A per-session grid cache (tests never touch ~/.cache)."""
    if "cache" not in _MEMO:
        _MEMO["cache"] = tmp_path_factory.mktemp("sdf_cache")
    return _MEMO["cache"]


@pytest.fixture(scope="session")
def shipped_fields(sdf_cache):
    """name -> ClearanceField for every shipped scenario (built once per session)."""
    if "fields" not in _MEMO:
        assert set(SHIPPED) <= set(list_shipped_scenarios())
        _MEMO["fields"] = {n: ClearanceField.build(load_scenario(_shipped(n)), cache=sdf_cache)
                           for n in SHIPPED}
    return _MEMO["fields"]


def box_mesh(lo, hi):
    """Vertices (mm) and faces of an axis-aligned box."""
    import trimesh

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    m = trimesh.creation.box(extents=hi - lo)
    return m.vertices + (lo + hi) / 2, m.faces


def sphere_mesh(center, radius, subdivisions=3):
    """Vertices (mm) and faces of an icosphere."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return m.vertices + np.asarray(center, float), m.faces


def write_scene(folder: Path, *, cavity=((0, -60, 0), (20, 0, 40)), sphere=((10, -30, 20), 4),
                targets=None, units="mm", extra_structures=(), scale=1.0) -> Path:
    """Write a minimal scenario: a free-space box, a critical sphere; returns the YAML path."""
    folder.mkdir(parents=True, exist_ok=True)
    v, f = box_mesh(*cavity)
    write_mesh(folder / "cavity.stl", v * scale, f)
    v, f = sphere_mesh(*sphere)
    write_mesh(folder / "ball.stl", v * scale, f)
    doc = {
        "name": "test", "units": units, "coordinates": "RAS",
        "structures": [
            {"name": "cavity", "role": "free_space", "mesh": "cavity.stl"},
            {"name": "ball", "role": "critical", "mesh": "ball.stl"},
            *extra_structures,
        ],
        "entry": {"point_mm": [10, -2, 10], "direction": [0, -1, 0],
                  "roll_reference": [0, 0, 1], "insertion_mm": [0, 40]},
        "targets": targets if targets is not None else [
            {"name": "goal", "point_mm": [10, -50, 20]}],
    }
    path = folder / "scenario.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path

"""Helpers for the anatomy tests: small synthetic meshes and scenes (the shared fixtures,
``shipped_fields`` and ``sdf_cache`` among them, live in ``conftest.py``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from tacter_ctrl.anatomy.io_mesh import write_mesh

SHIPPED = ("typical", "narrow", "deviated")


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

"""One colour palette for every picture tacter draws (PNG plots, the 3D HTML views, GLB
scenes, the feasibility report, the phantoms' scenario files).

Roles (see :mod:`tacter_ctrl.anatomy.scenario`): free space light blue, walls tan (bone and
mucosa: septum, turbinates), critical structures red, target regions green. The robot is
purple, the planned tip path black, the executed tip path orange, targets magenta.
"""

from __future__ import annotations

#: Hex colour per structure role.
ROLE_COLORS = {"free_space": "#9ecae1", "wall": "#d9b38c", "critical": "#e34a33",
               "target_region": "#31a354"}
#: Colour of a role not listed above.
OTHER = "#999999"
ROBOT = "#6a3d9a"
PLANNED_TIP = "#000000"
EXECUTED_TIP = "#ff7f00"
TARGET = "#d4009b"
ENTRY = "#000000"
#: Margin lines in clearance plots.
MARGIN = "#e34a33"
#: Tissue and bone outside the airway in slices (everything not inside a free-space lumen).
BONE = "#f3e6cf"
#: Regions changed by virtual surgery (scenario edits), outlines and 3D meshes.
EDIT = "#009e9e"


def role_color(role: str) -> str:
    """Hex colour of a structure role."""
    return ROLE_COLORS.get(role, OTHER)


def hex_rgb(color: str) -> tuple[int, int, int]:
    """'#rrggbb' -> (r, g, b), 0..255."""
    c = color.lstrip("#")
    return int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16)


def role_rgb(role: str) -> tuple[float, float, float]:
    """Role colour as (r, g, b) in 0..1 (matplotlib)."""
    return tuple(x / 255.0 for x in hex_rgb(role_color(role)))


__all__ = ["BONE", "EDIT", "ENTRY", "EXECUTED_TIP", "MARGIN", "OTHER", "PLANNED_TIP", "ROBOT",
           "ROLE_COLORS", "TARGET", "hex_rgb", "role_color", "role_rgb"]

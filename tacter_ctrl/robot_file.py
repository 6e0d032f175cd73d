"""Robot files (YAML, mm / degrees / GPa) <-> :class:`tacter_ctrl.robot.Robot` (SI).

Schema (keys other programs rely on; unknown keys are refused so typos surface)::

    name: tacter
    assumptions: [free text, ...]            # optional: values not from the paper
    rig: {...}                               # optional: actuation/sensing, parsed by hardware
    tubes:                                   # outermost first
      - name: outer
        length_mm: 30                        # flexible length
        rigid_length_mm: 150                 # optional straight shaft behind it
        section: {type: notched_tube, outer_radius_mm, inner_radius_mm, notch_depth_mm,
                  notch_spacing_mm, notch_width_mm}
                 | {type: spine_rods, rod_radius_mm, rod_count, outer_radius_mm,
                    inner_radius_mm, rod_offset_mm?}
                 | {type: tube, outer_radius_mm, inner_radius_mm}
                 | {type: solid_rod, radius_mm}
                 | {type: custom, area_mm2, second_moment_mm4, polar_moment_mm4,
                    second_moment_2_mm4?, outer_radius_mm?}
                 # every type also takes disk_radius_mm?: spacer disks on the backbone
                 # (disk-routed tendon robots); tendons may then lie anywhere within the disk;
                 # and second_moment_mm4? / second_moment_2_mm4? (bending toward +-x / +-y):
                 # measured values replacing the computed ones (anisotropic bending)
        youngs_modulus_gpa: 84
        shear_modulus_gpa: 28.8
        translation_mm: [0, 30]              # inner tubes: exposed length beyond the next tip
        rotation_deg: [-180, 180]            # optional: rotation range for planners
        linear_density_kg_per_m: 0.01        # optional, for gravity
        tendons:
          - {name, offset_mm? (default from section), angle_deg: 0, end_mm? (default tip),
             tendon_radius_mm?, youngs_modulus_gpa?, free_length_mm?, max_tension_n?,
             max_stroke_mm?}
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from contextlib import contextmanager
from importlib import resources
from pathlib import Path
from typing import Any

from tacter_ctrl.errors import RobotFileError
from tacter_ctrl.robot import Robot, Tendon, Tube
from tacter_ctrl.sections import (
    CustomSection,
    NotchedTube,
    Section,
    SolidRod,
    SpineRods,
    TubeSection,
)
from tacter_ctrl.yaml_io import Fields, load_yaml_file

MM = 1e-3
GPA = 1e9

#: Defaults for tendon keys the paper does not give (documented as assumptions).
TENDON_DEFAULTS = {
    "tendon_radius_mm": 0.0635,  # 0.127 mm OD nitinol wire (paper, inner robot)
    "youngs_modulus_gpa": 75.0,  # nitinol wire, austenite (assumption)
    "max_tension_n": 7.7,  # 15 N FSS-SMT sensor through the pulley unit: 0.515 * 15 N
}

#: Stiffest material there is (diamond, about 1.05-1.2 TPa): any modulus above is a typo (a
#: value in Pa or MPa written as GPa) and would overflow the stiffness matrices.
MAX_MODULUS_GPA = 1200.0
_MODULUS = {"positive": True, "hi": MAX_MODULUS_GPA, "unit": "GPa",
            "why": "no material is stiffer than diamond; nitinol is 40-84 GPa, steel 200 GPa"}

_SECTION_KEYS = {
    "notched_tube": ({"outer_radius_mm", "inner_radius_mm", "notch_depth_mm"},
                     {"notch_spacing_mm", "notch_width_mm"}),
    "spine_rods": ({"rod_radius_mm", "rod_count", "outer_radius_mm"},
                   {"inner_radius_mm", "rod_offset_mm"}),
    "tube": ({"outer_radius_mm", "inner_radius_mm"}, set()),
    "solid_rod": ({"radius_mm"}, set()),
    "custom": ({"area_mm2", "second_moment_mm4", "polar_moment_mm4"},
               {"second_moment_2_mm4", "outer_radius_mm"}),
}
_TUBE_KEYS = ({"name", "length_mm", "section", "youngs_modulus_gpa", "shear_modulus_gpa",
               "tendons"},
              {"rigid_length_mm", "translation_mm", "rotation_deg", "linear_density_kg_per_m"})
_TENDON_KEYS = ({"name"}, {"offset_mm", "angle_deg", "end_mm", "tendon_radius_mm",
                           "youngs_modulus_gpa", "free_length_mm", "max_tension_n",
                           "max_stroke_mm"})
_ROBOT_KEYS = ({"name", "tubes"}, {"assumptions", "rig", "description"})


def default_robot_path() -> Path:
    """Path of the shipped TACTER robot file ``scenarios/robots/tacter.yaml``."""
    return Path(str(resources.files("scenarios") / "robots" / "tacter.yaml"))


def load_robot(path: str | Path | None = None) -> Robot:
    """Load and validate a robot file (default: the shipped TACTER).

    The file is read by the safe reader (:func:`tacter_ctrl.yaml_io.load_yaml_file`: text
    only, no aliases, bounded nesting); a ``rig:`` block is checked by the rig checks in force
    (:func:`rig_checks`; the CLI installs the hardware layer's parser).

    Raises
    ------
    RobotFileError
        Missing file, YAML syntax error, or any invalid field (the message names it).
    """
    path = default_robot_path() if path is None else Path(path)
    if not path.is_file():
        raise RobotFileError(str(path), "", "file not found; pass --robot with an existing file")
    data = load_yaml_file(path, RobotFileError, what="robot file")
    return robot_from_dict(data, source=str(path))


#: Checks run on every robot built from a file or dict that has a ``rig:`` block. This layer
#: cannot parse the block (the hardware layer does); an upper layer installs its parser with
#: :func:`rig_checks` so a bad rig value is refused when the file is loaded.
_RIG_CHECKS: list[Callable[[Robot], None]] = []


@contextmanager
def rig_checks(*checks: Callable[[Robot], None]):
    """Run ``checks`` on every robot with a ``rig:`` block loaded inside the ``with`` block.

    Each check raises a :class:`~tacter_ctrl.errors.TacterError` naming the key (e.g.
    ``hardware.rig_config.rig_config``). Used by the CLI so that every command refuses a bad
    rig block at load, also commands that never drive a rig.
    """
    _RIG_CHECKS.extend(checks)
    try:
        yield
    finally:
        for c in checks:
            _RIG_CHECKS.remove(c)


class _Checker(Fields):
    """Field-aware reader of one mapping, raising RobotFileError with the dotted path."""

    def __init__(self, source: str, where: str, data: Any, keys: tuple[set, set]):
        super().__init__(source, where, data, keys[0], keys[1], error=RobotFileError)


def _section(source: str, where: str, data: Any) -> Section:
    if not isinstance(data, Mapping) or "type" not in data:
        raise RobotFileError(source, where, "expected a mapping with a 'type' key")
    kind = data["type"]
    if not isinstance(kind, str) or kind not in _SECTION_KEYS:
        known = ", ".join(_SECTION_KEYS)
        raise RobotFileError(source, f"{where}.type", f"unknown section type {kind!r}; "
                             f"use one of: {known}")
    req, opt = _SECTION_KEYS[kind]
    c = _Checker(source, where, data, (req | {"type"},
                                       opt | {"disk_radius_mm", "second_moment_mm4",
                                              "second_moment_2_mm4"}))
    if kind == "notched_tube":
        ro = c.number("outer_radius_mm", positive=True) * MM
        ri = c.number("inner_radius_mm", positive=True) * MM
        depth = c.number("notch_depth_mm", positive=True) * MM
        if ri >= ro:
            c.fail("inner_radius_mm", f"must be smaller than outer_radius_mm ({ro / MM:g})")
        if depth >= 2 * ro:
            c.fail("notch_depth_mm", f"notch {depth / MM:g} mm is deeper than the tube "
                   f"(diameter {2 * ro / MM:g} mm); it would cut the tube in two")
        if depth <= ro - ri:
            c.fail("notch_depth_mm", f"notch {depth / MM:g} mm does not reach the bore "
                   f"(wall {(ro - ri) / MM:g} mm); it would not form a bending section")
        return NotchedTube(ro, ri, depth, c.number("notch_spacing_mm", 1.0, positive=True) * MM,
                           c.number("notch_width_mm", 1.0, positive=True) * MM)
    if kind == "spine_rods":
        count = data["rod_count"]
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            c.fail("rod_count", f"expected a whole number >= 1, got {count!r}")
        ro = c.number("outer_radius_mm", positive=True) * MM
        ri = c.number("inner_radius_mm", 0.0, nonnegative=True) * MM
        if ri >= ro:
            c.fail("inner_radius_mm", f"must be smaller than outer_radius_mm ({ro / MM:g})")
        off = data.get("rod_offset_mm")
        return SpineRods(c.number("rod_radius_mm", positive=True) * MM, count, ro, ri,
                         None if off is None else c.number("rod_offset_mm", positive=True) * MM)
    if kind == "tube":
        ro = c.number("outer_radius_mm", positive=True) * MM
        ri = c.number("inner_radius_mm", nonnegative=True) * MM
        if ri >= ro:
            c.fail("inner_radius_mm", f"must be smaller than outer_radius_mm ({ro / MM:g})")
        return TubeSection(ro, ri)
    if kind == "solid_rod":
        return SolidRod(c.number("radius_mm", positive=True) * MM)
    i2 = data.get("second_moment_2_mm4")
    return CustomSection(
        c.number("area_mm2", positive=True) * MM**2,
        c.number("second_moment_mm4", positive=True) * MM**4,
        c.number("polar_moment_mm4", positive=True) * MM**4,
        None if i2 is None else c.number("second_moment_2_mm4", positive=True) * MM**4,
        c.number("outer_radius_mm", 1.0, positive=True) * MM,
    )


def _with_disk(source: str, where: str, data: Mapping, section: Section) -> Section:
    """``section`` with the optional ``disk_radius_mm`` (spacer disks) and, for computed
    sections, measured second moments applied."""
    if not isinstance(section, CustomSection):
        given = {}
        for key, attr in (("second_moment_mm4", "second_moment_y"),
                          ("second_moment_2_mm4", "second_moment_x")):
            if data.get(key) is not None:
                given[attr] = _Checker(source, where, {key: data[key]}, (set(), {key})).number(
                    key, positive=True) * MM**4
        section = dataclasses.replace(section, **given) if given else section
    if data.get("disk_radius_mm") is None:
        return section
    c = _Checker(source, where, {"disk_radius_mm": data["disk_radius_mm"]},
                 (set(), {"disk_radius_mm"}))
    disk = c.number("disk_radius_mm", positive=True) * MM
    if disk < section.body_radius * (1 - 1e-9):
        c.fail("disk_radius_mm", f"disk {disk / MM:g} mm is smaller than the section's outer "
               f"radius {section.body_radius / MM:g} mm; give the spacer disks' radius")
    return dataclasses.replace(section, disk_radius=disk)


def _tendon(source: str, where: str, data: Any, tube_length: float, section: Section,
            default_free_length: float) -> Tendon:
    c = _Checker(source, where, data, _TENDON_KEYS)
    name = c.string("name")
    radius = c.number("tendon_radius_mm", TENDON_DEFAULTS["tendon_radius_mm"],
                      positive=True) * MM
    if "offset_mm" in data:
        offset = c.number("offset_mm", nonnegative=True) * MM
    else:
        offset = section.default_tendon_offset(radius)
        if offset is None:
            c.fail("offset_mm", f"required for section type {type(section).__name__}")
    angle = math.radians(c.number("angle_deg", 0.0))
    # Tendon position relative to the geometric centre must lie inside the body.
    cx, cy = section.centroid_offset
    px, py = cx + offset * math.cos(angle), cy + offset * math.sin(angle)
    if math.hypot(px, py) + radius > section.routing_radius * (1 + 1e-9):
        where_to = ("disk" if section.disk_radius is not None else "section")
        c.fail("offset_mm", f"tendon at {math.hypot(px, py) / MM:.3f} mm from the centre lies "
               f"outside the {where_to} (radius {section.routing_radius / MM:g} mm); for "
               "tendons on spacer disks give the section a larger disk_radius_mm")
    end = c.number("end_mm", tube_length / MM, positive=True) * MM
    if end > tube_length * (1 + 1e-12):
        c.fail("end_mm", f"termination {end / MM:g} mm is beyond the tube's flexible length "
               f"{tube_length / MM:g} mm")
    return Tendon(
        name=name, offset=offset, angle=angle, end=end, radius=radius,
        youngs_modulus=c.number("youngs_modulus_gpa", TENDON_DEFAULTS["youngs_modulus_gpa"],
                                **_MODULUS) * GPA,
        free_length=c.number("free_length_mm", default_free_length / MM, nonnegative=True) * MM,
        max_tension=c.number("max_tension_n", TENDON_DEFAULTS["max_tension_n"], positive=True),
        max_stroke=c.number("max_stroke_mm", 10.0, positive=True) * MM,
    )


def robot_from_dict(data: Any, source: str = "<dict>") -> Robot:
    """Validate a parsed robot file and build the :class:`Robot` (SI)."""
    c = _Checker(source, "", data, _ROBOT_KEYS)
    name = c.string("name")
    tubes_raw = data["tubes"]
    if not isinstance(tubes_raw, list) or not tubes_raw:
        c.fail("tubes", "expected a non-empty list of tubes, outermost first")
    outer_rigid = 0.0
    tubes: list[Tube] = []
    reach = 0.0
    names: set[str] = set()
    tendon_names: set[str] = set()
    for k, raw in enumerate(tubes_raw):
        where = f"tubes[{k}]"
        tc = _Checker(source, where, raw, _TUBE_KEYS)
        tname = tc.string("name")
        if tname in names:
            tc.fail("name", f"duplicate tube name {tname!r}")
        names.add(tname)
        length = tc.number("length_mm", positive=True) * MM
        rigid = tc.number("rigid_length_mm", 0.0, nonnegative=True) * MM
        if k == 0:
            outer_rigid = rigid
        section = _with_disk(source, f"{where}.section", raw["section"],
                             _section(source, f"{where}.section", raw["section"]))
        lo, hi = tc.pair("translation_mm", (0.0, 0.0))
        if k == 0 and (lo, hi) != (0.0, 0.0):
            tc.fail("translation_mm", "the outermost tube does not translate (its advance is "
                    "the base insertion); remove the key")
        if lo < 0:
            tc.fail("translation_mm", "translation is the exposed length beyond the next-outer "
                    "tip and must be >= 0")
        reach = length if k == 0 else reach + hi * MM
        if k > 0 and length < reach * (1 - 1e-12):
            tc.fail("length_mm", f"flexible length {length / MM:g} mm is shorter than the tube's "
                    f"maximum reach {reach / MM:g} mm from the base, so its rigid part would "
                    "enter the bending region: lengthen length_mm or reduce translation_mm")
        rot = tc.pair("rotation_deg", (0.0, 0.0))
        density = raw.get("linear_density_kg_per_m")
        if density is not None:
            density = tc.number("linear_density_kg_per_m", positive=True)
        tendons_raw = raw["tendons"]
        if not isinstance(tendons_raw, list):
            tc.fail("tendons", "expected a list of tendons (may be empty: [])")
        tendons = []
        for j, traw in enumerate(tendons_raw):
            td = _tendon(source, f"{where}.tendons[{j}]", traw, length, section, outer_rigid)
            if td.name in tendon_names:
                raise RobotFileError(source, f"{where}.tendons[{j}].name",
                                     f"duplicate tendon name {td.name!r}")
            tendon_names.add(td.name)
            tendons.append(td)
        tubes.append(Tube(
            name=tname, length=length, section=section,
            youngs_modulus=tc.number("youngs_modulus_gpa", **_MODULUS) * GPA,
            shear_modulus=tc.number("shear_modulus_gpa", **_MODULUS) * GPA,
            tendons=tuple(tendons), rigid_length=rigid,
            translation=(lo * MM, hi * MM),
            rotation=(math.radians(rot[0]), math.radians(rot[1])),
            linear_density=density,
        ))
    return _finish(c, name, tubes, source)


def _finish(c: _Checker, name: str, tubes: list[Tube], source: str) -> Robot:
    """The robot from its tubes and the top-level free keys; rig checks in force run on it."""
    assumptions = c.sequence("assumptions")
    for k, a in enumerate(assumptions):
        if not isinstance(a, str | int | float) or isinstance(a, bool):
            c.fail(f"assumptions[{k}]", "expected one line of text per assumption")
    c.text("description")
    rig = c.mapping("rig")
    robot = Robot(name=name, tubes=tuple(tubes), source=source, rig=dict(rig),
                  assumptions=tuple(str(a) for a in assumptions))
    if robot.rig:
        for check in tuple(_RIG_CHECKS):
            check(robot)
    return robot

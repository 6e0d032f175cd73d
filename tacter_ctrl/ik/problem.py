"""The IK problem: what the tip must reach, which inputs may move, within which bounds.

Kept apart from the solver (rockit style: problem, then method/solver). An :class:`IKProblem`
is robot-independent data checked for shape and finiteness when built; :func:`resolve`
checks it against a robot (free-variable names, bounds from the robot file) and lays out the
decision variables the solver works with.

Decision variables ("coordinates", :mod:`tacter_ctrl.plans.coordinates`: one name per degree
of freedom, shared with the planner, the plan file and the rig)
----------------------------------
* ``<tendon>_tension`` : one per tendon, N, in [0, max_tension] -- except
* ``signed_<tube>_tension`` : one **signed** variable per antagonistic pair (two tendons of
  the same tube at opposite angles and equal offsets): value > 0 loads the first in the robot
  file, value < 0 the second with tension ``-value``; at most one tendon of a pair is ever
  loaded. TACTER: ``signed_inner_tension`` (> 0 -> inner_left, < 0 -> inner_right).
* ``<tube>_translation`` (m) for every tube but the outermost, ``<tube>_rotation`` (rad),
  ``base_insertion`` (m), ``base_roll`` (rad).

Free-variable names accepted in :attr:`IKProblem.free`: the groups ``tensions``,
``translations``, ``rotations``, ``base_insertion``, ``base_roll``, or single coordinates by
their names above or their aliases (the earlier ``tension:outer``,
``tension:inner_left/inner_right``, a pair by either tendon, ``tension:inner_left``,
``translation:inner``, ``rotation:inner``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from tacter_ctrl.errors import InputError
from tacter_ctrl.model.actuation import Actuation, make_actuation_arrays
from tacter_ctrl.plans.coordinates import (  # noqa: F401 (re-exported)
    DEFAULT_INSERTION_RANGE,
    DEFAULT_ROLL_RANGE,
    Coordinate,
    coordinates,
    tendon_pairs,
)
from tacter_ctrl.robot import Robot

#: Groups of coordinates accepted in ``free``.
GROUPS = ("tensions", "translations", "rotations", "base_insertion", "base_roll")

#: Default free inputs: everything TACTER's rig can move plus the hand-held roll.
DEFAULT_FREE = ("tensions", "translations", "rotations", "base_roll")



def _vec3(name: str, value, allow_none: bool = False) -> np.ndarray | None:
    if value is None:
        if allow_none:
            return None
        return np.zeros(3)
    arr = np.array(value, dtype=float)
    if arr.shape != (3,):
        raise InputError(f"{name}: expected 3 values (x, y, z), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: values must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _pose(value) -> np.ndarray:
    if value is None:
        out = np.eye(4)
    else:
        out = np.array(value, dtype=float)
        if out.shape != (4, 4):
            raise InputError(f"base_pose: expected a 4x4 homogeneous transform, got shape "
                             f"{out.shape}")
        if not np.all(np.isfinite(out)):
            raise InputError("base_pose: values must be finite")
        rot = out[:3, :3]
        if (np.max(np.abs(rot.T @ rot - np.eye(3))) > 1e-6 or abs(np.linalg.det(rot) - 1) > 1e-6
                or np.any(out[3] != [0, 0, 0, 1])):
            raise InputError("base_pose: the upper 3x3 block must be a rotation and the last "
                             "row (0, 0, 0, 1)")
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class ClearanceSpec:
    """Keep sampled body points ``margin`` away from obstacles (see :mod:`.clearance_field`).

    Attributes
    ----------
    field : casadi.Function
        ``d(p) -> (1,)`` signed distance in m at an anatomy-frame point p (3,) in m, positive
        in free space; build it with :func:`tacter_ctrl.ik.clearance_field.distance_field`.
    margin : float, m
        Required distance of every sampled point (centerline, plus the body radius when
        ``body_radius``).
    body_radius : bool
        Add the local body radius to the margin (surface clearance instead of centerline).
    stride : int
        Use every ``stride``-th backbone node (nodes are <= 1 mm apart); the tip is always used.
    skip_proximal : float, m
        Ignore nodes closer than this to the base along the backbone (where the robot leaves
        the entry port and the obstacle field may legitimately be tight).
    """

    field: Any  # casadi.Function
    margin: float = 0.0
    body_radius: bool = False
    stride: int = 3
    skip_proximal: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise InputError(f"clearance.margin: must be a finite distance >= 0 m, got "
                             f"{self.margin}")
        if int(self.stride) != self.stride or self.stride < 1:
            raise InputError(f"clearance.stride: must be an integer >= 1, got {self.stride}")
        if not (math.isfinite(self.skip_proximal) and self.skip_proximal >= 0):
            raise InputError(f"clearance.skip_proximal: must be >= 0 m, got "
                             f"{self.skip_proximal}")
        if not hasattr(self.field, "n_in") or self.field.n_in() != 1:
            raise InputError("clearance.field: expected a casadi.Function d(p) of one (3,) "
                             "input; build it with clearance_field.distance_field(...)")


@dataclass(frozen=True)
class IKProblem:
    """Put the tip at ``target`` (base frame), optionally along ``direction``.

    Attributes
    ----------
    target : (3,) float, m, base frame (at zero insertion and roll). Use
        :meth:`in_anatomy` for anatomy-frame targets.
    direction : (3,) float or None — desired tip tangent (d3), base frame; normalised.
    direction_weight : float — weight of ``1 - cos(angle)`` against the redundancy cost
        (soft: the position is exact, the direction is traded off).
    free : tuple of str — free inputs (see the module docstring); the others keep their
        values from ``fixed``.
    fixed : Actuation or None — values of the inputs that are not free (default all zero;
        its loads are ignored: use the load fields).
    bounds : mapping coordinate name -> (lo, hi) in SI — narrows the robot file's ranges, and
        gives the base insertion / roll ranges (defaults ``DEFAULT_INSERTION_RANGE``,
        ``DEFAULT_ROLL_RANGE``).
    tip_force : (3,) N, tip_moment : (3,) N m, gravity : (3,) m/s^2 — external load, base
        frame. Any of them non-zero switches to the Cosserat shooting equations.
    clearance : ClearanceSpec or None
    base_pose : (4, 4) float — anatomy_T_base, pose of the base frame (zero insertion/roll)
        in the anatomy frame of the clearance field. Identity by default.
    tension_weight, centre_weight : float — redundancy cost weights (see
        :mod:`tacter_ctrl.ik.solver`).
    """

    target: np.ndarray
    direction: np.ndarray | None = None
    direction_weight: float = 1.0
    free: tuple[str, ...] = DEFAULT_FREE
    fixed: Actuation | None = None
    bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    tip_force: np.ndarray | None = None
    tip_moment: np.ndarray | None = None
    gravity: np.ndarray | None = None
    clearance: ClearanceSpec | None = None
    base_pose: np.ndarray | None = None
    tension_weight: float = 1.0
    centre_weight: float = 0.1

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "target", _vec3("target", self.target))
        if self.direction is not None:
            d = _vec3("direction", self.direction)
            n = float(np.linalg.norm(d))
            if n < 1e-12:
                raise InputError("direction: must be a non-zero vector")
            d = d / n
            d.setflags(write=False)
            set_(self, "direction", d)
        for name in ("direction_weight", "tension_weight", "centre_weight"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InputError(f"{name}: must be a finite number >= 0, got {v!r}")
        if isinstance(self.free, str):
            set_(self, "free", tuple(s.strip() for s in self.free.split(",") if s.strip()))
        set_(self, "free", tuple(self.free))
        if not self.free:
            raise InputError("free: name at least one free input (e.g. tensions)")
        for name in ("tip_force", "tip_moment", "gravity"):
            set_(self, name, _vec3(name, getattr(self, name)))
        set_(self, "base_pose", _pose(self.base_pose))
        clean = {}
        for k, v in dict(self.bounds).items():
            try:
                lo, hi = (float(x) for x in v)
            except (TypeError, ValueError):
                raise InputError(f"bounds[{k!r}]: expected (lo, hi), got {v!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise InputError(f"bounds[{k!r}]: must be finite, got ({lo}, {hi})")
            if lo > hi:
                raise InputError(f"bounds[{k!r}]: contradictory, lower {lo:g} > upper {hi:g}")
            clean[str(k)] = (lo, hi)
        set_(self, "bounds", clean)
        if self.fixed is not None and not isinstance(self.fixed, Actuation):
            raise InputError("fixed: expected an Actuation (TactModel.actuation(...))")

    @property
    def has_load(self) -> bool:
        return bool(np.any(self.tip_force) or np.any(self.tip_moment) or np.any(self.gravity))

    @classmethod
    def in_anatomy(cls, target, base_pose, direction=None, **kw) -> IKProblem:
        """Problem from an anatomy-frame target (and direction) and the base pose.

        ``base_pose`` (4, 4): anatomy_T_base (the entry frame at zero insertion and roll).
        """
        pose = _pose(base_pose)
        t = _vec3("target", target)
        rot, off = pose[:3, :3], pose[:3, 3]
        d = None if direction is None else rot.T @ _vec3("direction", direction)
        return cls(target=rot.T @ (t - off), direction=d, base_pose=pose, **kw)


@dataclass(frozen=True)
class Layout:
    """The problem resolved against a robot: every coordinate, which are free, the fixed q."""

    coordinates: tuple[Coordinate, ...]
    free: tuple[int, ...]  # indices into coordinates
    q_fixed: np.ndarray  # (n_q,) packed, loads included

    @property
    def free_coordinates(self) -> tuple[Coordinate, ...]:
        return tuple(self.coordinates[i] for i in self.free)

    @property
    def pairs(self) -> tuple[int, ...]:
        """Indices (into free) of free signed pair coordinates."""
        return tuple(k for k, i in enumerate(self.free) if self.coordinates[i].kind == "pair")

    def coordinate_values(self, q: np.ndarray) -> np.ndarray:
        """(n_coords,) coordinate values of a packed q (pairs: first minus second tension)."""
        out = []
        for c in self.coordinates:
            if c.kind == "pair":
                out.append(q[c.indices[0]] - q[c.indices[1]])
            else:
                out.append(q[c.indices[0]])
        return np.array(out)

    def q_from_free(self, z: np.ndarray) -> np.ndarray:
        """Packed q with the free coordinates set to ``z`` (SI, (n_free,))."""
        q = self.q_fixed.copy()
        for v, i in zip(z, self.free, strict=True):
            c = self.coordinates[i]
            if c.kind == "pair":
                q[c.indices[0]] = max(v, 0.0)
                q[c.indices[1]] = max(-v, 0.0)
            else:
                q[c.indices[0]] = v
        return q


def _select(robot: Robot, coords: tuple[Coordinate, ...], names: tuple[str, ...]) -> set[int]:
    group_kinds = {"tensions": ("tension", "pair"), "translations": ("translation",),
                   "rotations": ("rotation",), "base_insertion": ("base_insertion",),
                   "base_roll": ("base_roll",)}
    chosen: set[int] = set()
    for name in names:
        if name in group_kinds:
            chosen |= {i for i, c in enumerate(coords) if c.kind in group_kinds[name]}
            continue
        hit = [i for i, c in enumerate(coords) if c.answers_to(name)]
        if not hit:
            known = list(dict.fromkeys(list(GROUPS) + [c.name for c in coords]))
            raise InputError(f"free: unknown input {name!r}; known: {', '.join(known)}")
        chosen |= set(hit)
    return chosen


def resolve(robot: Robot, problem: IKProblem) -> Layout:
    """Check ``problem`` against ``robot`` and lay out its coordinates.

    Raises
    ------
    InputError
        Unknown free-variable or bound name, bounds outside the robot file's range or
        contradictory (lower > upper), fixed values outside their bounds.
    """
    coords = list(coordinates(robot))
    chosen = _select(robot, tuple(coords), problem.free)
    for key, (lo, hi) in problem.bounds.items():
        idx = next((i for i, c in enumerate(coords) if c.answers_to(key)), None)
        if idx is None:
            raise InputError(f"bounds: unknown input {key!r}; known: "
                             f"{', '.join(c.name for c in coords)}")
        c = coords[idx]
        if c.kind in ("base_insertion", "base_roll"):
            new_lo, new_hi = lo, hi
        else:
            new_lo, new_hi = max(lo, c.lo), min(hi, c.hi)
            if new_lo > new_hi + 1e-15:
                raise InputError(f"bounds[{key!r}]: ({lo:g}, {hi:g}) does not overlap the "
                                 f"robot file's range ({c.lo:g}, {c.hi:g}) in {robot.source}")
        scale = c.scale if c.kind != "base_insertion" else max(new_hi - new_lo, 1e-3)
        coords[idx] = replace(c, lo=new_lo, hi=new_hi, scale=scale)
    n_t, n_tubes = len(robot.tendons), len(robot.tubes)
    fixed = problem.fixed
    if fixed is None:
        fixed = make_actuation_arrays(np.zeros(n_t), np.zeros(n_tubes), np.zeros(n_tubes))
    if fixed.tensions.shape != (n_t,) or fixed.translations.shape != (n_tubes,):
        raise InputError(f"fixed: actuation does not fit robot {robot.name!r} ({n_t} tendons, "
                         f"{n_tubes} tubes)")
    q = np.concatenate([fixed.tensions, fixed.translations, fixed.rotations,
                        [fixed.base_insertion, fixed.base_roll], problem.tip_force,
                        problem.tip_moment, problem.gravity])
    for pa, pb in tendon_pairs(robot):
        if q[pa] > 0 and q[pb] > 0:
            raise InputError(f"fixed: tendons {robot.tendons[pa].name!r} and "
                             f"{robot.tendons[pb].name!r} form an antagonistic pair; load at "
                             "most one of them")
    free = tuple(sorted(chosen))
    return Layout(tuple(coords), free, q)

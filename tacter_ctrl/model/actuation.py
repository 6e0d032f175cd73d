"""Model inputs: the actuation of a robot and its packing into one input vector ``q`` (SI).

Frames: everything is in the *base frame* at zero base insertion and zero base roll (origin at
the proximal end of the outer robot's flexible section, z along the shaft, x toward the outer
tendon). Base insertion moves the robot along that z, base roll turns it about that z. Tip
loads and gravity are given in the same frame.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from tacter_ctrl.errors import InputError
from tacter_ctrl.robot import Robot


@dataclass(frozen=True)
class Actuation:
    """One set of model inputs.

    Attributes
    ----------
    tensions : (n_t,) float, N — per tendon, ``robot.tendon_names`` order, >= 0.
    translations : (n_tubes,) float, m — exposed length beyond the next-outer tip
        (entry 0, the outer tube, is always 0).
    rotations : (n_tubes,) float, rad — tube rotation about the common axis.
    base_insertion : float, m
    base_roll : float, rad
    tip_force : (3,) float, N, base frame
    tip_moment : (3,) float, N m, base frame
    gravity : (3,) float, m/s^2, base frame (zeros: gravity off)
    """

    tensions: np.ndarray
    translations: np.ndarray
    rotations: np.ndarray
    base_insertion: float = 0.0
    base_roll: float = 0.0
    tip_force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    tip_moment: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gravity: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        loaded = bool(self.tip_force.any() or self.tip_moment.any() or self.gravity.any())
        object.__setattr__(self, "_has_load", loaded)

    @property
    def has_load(self) -> bool:
        """True when external loads (tip wrench or gravity) make the closed form inexact."""
        return bool(self.__dict__["_has_load"])

    def replace(self, **changes) -> Actuation:
        """Copy with some fields changed (arrays are copied)."""
        fields = {k: getattr(self, k) for k in self.__dataclass_fields__}
        fields.update(changes)
        return make_actuation_arrays(**fields)


def make_actuation_arrays(tensions, translations, rotations, base_insertion=0.0, base_roll=0.0,
                          tip_force=None, tip_moment=None, gravity=None) -> Actuation:
    """Build an :class:`Actuation` from array-likes, checking shapes and finiteness."""

    def vec(name, value, n):
        arr = np.zeros(n) if value is None else np.array(value, dtype=float)
        if arr.shape != (n,):
            raise InputError(f"{name}: expected shape ({n},), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{name}: values must be finite, got {arr.tolist()}")
        arr.setflags(write=False)
        return arr

    tensions = np.array(tensions, dtype=float)
    n_t = tensions.shape[0] if tensions.ndim == 1 else -1
    translations = np.array(translations, dtype=float)
    n_tubes = translations.shape[0] if translations.ndim == 1 else -1
    if n_t < 0 or n_tubes < 1:
        raise InputError("tensions and translations must be 1-D arrays")
    ten = vec("tensions", tensions, n_t)
    if np.any(ten < 0):
        raise InputError(f"tensions: tendons cannot push; got {ten.tolist()} N (use >= 0)")
    for name, value in (("base_insertion", base_insertion), ("base_roll", base_roll)):
        if not math.isfinite(float(value)):
            raise InputError(f"{name}: must be finite, got {value}")
    return Actuation(
        tensions=ten, translations=vec("translations", translations, n_tubes),
        rotations=vec("rotations", rotations, n_tubes), base_insertion=float(base_insertion),
        base_roll=float(base_roll), tip_force=vec("tip_force", tip_force, 3),
        tip_moment=vec("tip_moment", tip_moment, 3), gravity=vec("gravity", gravity, 3))


def actuation_from_names(robot: Robot, tensions: Mapping[str, float] | None = None,
                         translations: Mapping[str, float] | None = None,
                         rotations: Mapping[str, float] | None = None,
                         base_insertion: float = 0.0, base_roll: float = 0.0,
                         tip_force=None, tip_moment=None, gravity=None) -> Actuation:
    """Build an :class:`Actuation` from name -> value mappings (SI; missing names are 0).

    Raises
    ------
    InputError
        Unknown tendon or tube name (the message lists the known ones), or an outer-tube
        translation.
    """
    ten = np.zeros(len(robot.tendon_names))
    for name, value in (tensions or {}).items():
        try:
            ten[robot.tendon_index(name)] = value
        except KeyError as exc:
            raise InputError(exc.args[0]) from None
    tr = np.zeros(len(robot.tubes))
    for name, value in (translations or {}).items():
        try:
            k = robot.tube_index(name)
        except KeyError as exc:
            raise InputError(exc.args[0]) from None
        if k == 0 and value != 0:
            raise InputError(f"translation of {name!r}: the outermost tube does not translate; "
                             "use the base insertion")
        tr[k] = value
    rot = np.zeros(len(robot.tubes))
    for name, value in (rotations or {}).items():
        try:
            rot[robot.tube_index(name)] = value
        except KeyError as exc:
            raise InputError(exc.args[0]) from None
    return make_actuation_arrays(ten, tr, rot, base_insertion, base_roll, tip_force, tip_moment,
                                 gravity)


def input_names(robot: Robot) -> tuple[str, ...]:
    """Names of the entries of the packed input vector ``q`` (see :func:`pack`)."""
    names = [f"tension:{n}" for n in robot.tendon_names]
    names += [f"translation:{t}" for t in robot.tube_names]
    names += [f"rotation:{t}" for t in robot.tube_names]
    names += ["base_insertion", "base_roll"]
    names += [f"tip_force:{a}" for a in "xyz"] + [f"tip_moment:{a}" for a in "xyz"]
    names += [f"gravity:{a}" for a in "xyz"]
    return tuple(names)


def pack(act: Actuation) -> np.ndarray:
    """(n_q,) float: [tensions, translations, rotations, insertion, roll, F, M, g]."""
    return np.concatenate([act.tensions, act.translations, act.rotations,
                           [act.base_insertion, act.base_roll], act.tip_force, act.tip_moment,
                           act.gravity])


def unpack_slices(n_t: int, n_tubes: int) -> dict[str, slice]:
    """Slices of ``q`` per field."""
    i = 0
    out = {}
    for name, size in (("tensions", n_t), ("translations", n_tubes), ("rotations", n_tubes),
                       ("base", 2), ("tip_force", 3), ("tip_moment", 3), ("gravity", 3)):
        out[name] = slice(i, i + size)
        i += size
    return out

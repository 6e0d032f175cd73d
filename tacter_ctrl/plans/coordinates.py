"""One name per degree of freedom, and the one map between the spaces that use them.

The same inputs appear in four spaces:

* **planner configuration** ``q`` (:data:`tacter_ctrl.plans.types.Q_NAMES` for TACTER),
* **IK variables** (the IK solver's coordinates, :mod:`tacter_ctrl.ik.problem`),
* **packed model inputs** (:func:`tacter_ctrl.model.pack`: one tension per tendon, one
  translation and rotation per tube, base insertion and roll, loads),
* **rig axes** (``rig.axes`` of the robot file: one stroke per tendon, tube translations, the
  base stage).

Every degree of freedom has one name in all of them, made by the rules below from the robot
file's tube and tendon names (SI values: N, m, rad)::

    <tendon>_tension          tension of a tendon that is not in an antagonistic pair, N
    signed_<tube>_tension     an antagonistic pair of <tube> (two tendons at opposite angles,
                              equal offsets) as one signed tension, N: > 0 loads the pair's
                              first tendon in the robot file, < 0 the second with -value
                              (signed_<first tendon>_tension if the tube has several pairs)
    <tube>_translation        translation of every tube but the outermost, m
    <tube>_rotation           rotation of a tube, rad
    base_insertion, base_roll the base stage, m / rad

TACTER: ``outer_tension``, ``signed_inner_tension``, ``inner_translation``, ``outer_rotation``,
``inner_rotation``, ``base_insertion``, ``base_roll``. The IK's earlier names
(``tension:outer``, ``tension:inner_left/inner_right``, ``tension:inner_left``,
``translation:inner``, ``rotation:inner``) are accepted as aliases wherever a name is read
(IK free variables and bounds, the CLI's ``--free``), so old commands keep working.

A rig axis moves the degree of freedom :meth:`CoordinateMap.axis_coordinate` names: a tendon
axis its tendon's tension (or its pair's), a translation axis the tube's translation.
Plan files store each column under :func:`file_key` (the name with a unit suffix).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from tacter_ctrl.errors import InputError
from tacter_ctrl.robot import Robot

__all__ = ["BASE_INSERTION", "BASE_ROLL", "DEFAULT_INSERTION_RANGE", "DEFAULT_ROLL_RANGE",
           "Coordinate", "CoordinateMap", "coordinates", "file_key", "tendon_pairs"]

BASE_INSERTION = "base_insertion"
BASE_ROLL = "base_roll"

#: Default base-roll range, rad.
DEFAULT_ROLL_RANGE = (-math.pi, math.pi)

#: Default base-insertion range, m: fixed unless the problem (scenario) gives bounds.
DEFAULT_INSERTION_RANGE = (0.0, 0.0)


@dataclass(frozen=True)
class Coordinate:
    """One scalar degree of freedom.

    Attributes
    ----------
    name : str — the one name (module docstring).
    kind : str — ``tension``, ``pair``, ``translation``, ``rotation``, ``base_insertion`` or
        ``base_roll``.
    indices : tuple of int — into the packed model inputs (:func:`tacter_ctrl.model.pack`);
        a pair has two (first, second tendon).
    lo, hi : float — robot-file bounds, SI (a pair: ``lo = -max(second)``, ``hi = max(first)``).
    scale : float — the nominal magnitude a solver divides by.
    parts : tuple of str — the tendon names (tension, pair) or the tube name (translation,
        rotation) it acts on; empty for the base.
    aliases : tuple of str — other names accepted for it (the IK's earlier names).
    """

    name: str
    kind: str
    indices: tuple[int, ...]
    lo: float
    hi: float
    scale: float
    parts: tuple[str, ...] = ()
    aliases: tuple[str, ...] = ()

    def answers_to(self, name: str) -> bool:
        """True when ``name`` is this coordinate's name or one of its aliases."""
        return name == self.name or name in self.aliases


def file_key(name: str) -> tuple[str, float]:
    """Plan-file key of coordinate ``name`` and its SI -> file factor.

    Tensions in N (``_n``), translations and insertion in mm (``_mm``), rotations and roll in
    degrees (``_deg``). Raises ``ValueError`` for a name no rule makes.
    """
    if name.endswith("_tension"):
        return f"{name}_n", 1.0
    if name.endswith("_translation") or name == BASE_INSERTION:
        return f"{name}_mm", 1e3
    if name.endswith("_rotation") or name == BASE_ROLL:
        return f"{name}_deg", 180.0 / math.pi
    raise ValueError(f"{name!r} is not a coordinate name")


def tendon_pairs(robot: Robot, tol: float = 1e-9) -> list[tuple[int, int]]:
    """Antagonistic pairs: tendons of one tube at opposite angles with equal offsets.

    Returns (first, second) global tendon indices, first in robot-file order; each tendon is in
    at most one pair (greedy, file order).
    """
    tt = robot.tendon_tube
    tds = robot.tendons
    used: set[int] = set()
    out = []
    for a in range(len(tds)):
        if a in used:
            continue
        for b in range(a + 1, len(tds)):
            if b in used or tt[a] != tt[b]:
                continue
            pa, pb = tds[a].position, tds[b].position
            if np.linalg.norm(pa + pb) <= tol * max(1.0, float(np.linalg.norm(pa))) and \
                    np.linalg.norm(pa) > 0:
                out.append((a, b))
                used |= {a, b}
                break
    return out


def coordinates(robot: Robot) -> tuple[Coordinate, ...]:
    """Every degree of freedom of ``robot`` with its robot-file bounds (roll/insertion:
    defaults), in packed-input order (tendons, translations, rotations, base)."""
    n_t = len(robot.tendons)
    n_tubes = len(robot.tubes)
    tds = robot.tendons
    pairs = tendon_pairs(robot)
    paired = {j for p in pairs for j in p}
    first = {a: b for a, b in pairs}
    pairs_per_tube: dict[int, int] = {}
    for a, _ in pairs:
        pairs_per_tube[robot.tendon_tube[a]] = pairs_per_tube.get(robot.tendon_tube[a], 0) + 1
    out = []
    for j, td in enumerate(tds):
        if j in first:
            b = first[j]
            k = robot.tendon_tube[j]
            owner = robot.tubes[k].name if pairs_per_tube[k] == 1 else td.name
            out.append(Coordinate(
                f"signed_{owner}_tension", "pair", (j, b), -tds[b].max_tension, td.max_tension,
                max(td.max_tension, tds[b].max_tension), (td.name, tds[b].name),
                (f"tension:{td.name}/{tds[b].name}", f"tension:{td.name}",
                 f"tension:{tds[b].name}")))
        elif j not in paired:
            out.append(Coordinate(f"{td.name}_tension", "tension", (j,), 0.0, td.max_tension,
                                  td.max_tension, (td.name,), (f"tension:{td.name}",)))
    for k, tube in enumerate(robot.tubes):
        if k == 0:
            continue
        lo, hi = tube.translation
        out.append(Coordinate(f"{tube.name}_translation", "translation", (n_t + k,), lo, hi,
                              max(hi - lo, 1e-3), (tube.name,), (f"translation:{tube.name}",)))
    for k, tube in enumerate(robot.tubes):
        lo, hi = tube.rotation
        out.append(Coordinate(f"{tube.name}_rotation", "rotation", (n_t + n_tubes + k,), lo, hi,
                              max(hi - lo, 1.0), (tube.name,), (f"rotation:{tube.name}",)))
    base = n_t + 2 * n_tubes
    out.append(Coordinate(BASE_INSERTION, "base_insertion", (base,),
                          *DEFAULT_INSERTION_RANGE, 1e-2))
    out.append(Coordinate(BASE_ROLL, "base_roll", (base + 1,), *DEFAULT_ROLL_RANGE, math.pi))
    return tuple(out)


class CoordinateMap:
    """Planner configuration <-> IK variables <-> packed model inputs <-> rig axes, by name.

    Parameters
    ----------
    robot : Robot

    Attributes
    ----------
    coordinates : tuple of Coordinate — every degree of freedom (:func:`coordinates`).
    q_names : tuple of str — the planner's configuration: base insertion and roll, then every
        tension (signed per pair) and translation, and the rotations the robot file lets move
        (TACTER: :data:`tacter_ctrl.plans.types.Q_NAMES`).
    n_q : int — length of the packed model input vector (loads included).
    """

    def __init__(self, robot: Robot):
        self.robot = robot
        self.coordinates = coordinates(robot)
        self._index: dict[str, int] = {}
        for i, c in enumerate(self.coordinates):
            for nm in (c.name, *c.aliases):
                self._index.setdefault(nm, i)
        n_t, n_tubes = len(robot.tendons), len(robot.tubes)
        self.n_q = n_t + 2 * n_tubes + 11
        order = {"base_insertion": 0, "base_roll": 1, "tension": 2, "pair": 2, "translation": 3,
                 "rotation": 4}
        moving = [c for c in self.coordinates if c.kind != "rotation" or c.hi - c.lo > 1e-12]
        self.q_names = tuple(c.name for c in sorted(
            moving, key=lambda c: (order[c.kind], self.coordinates.index(c))))

    @property
    def names(self) -> tuple[str, ...]:
        """Every coordinate's name, packed-input order."""
        return tuple(c.name for c in self.coordinates)

    def coordinate(self, name: str) -> Coordinate:
        """The coordinate called ``name`` (or one of its aliases); :class:`InputError` if none."""
        i = self._index.get(name)
        if i is None:
            raise InputError(f"unknown input {name!r}; known: {', '.join(self.names)}")
        return self.coordinates[i]

    def canonical(self, name: str) -> str:
        """The one name of ``name`` (an alias or the name itself)."""
        return self.coordinate(name).name

    # -- planner configuration / IK variables <-> packed model inputs ------------------------
    def pack(self, values: np.ndarray, names: Sequence[str] | None = None,
             template: np.ndarray | None = None) -> np.ndarray:
        """Packed model inputs of coordinate values.

        Parameters
        ----------
        values : (k, m) or (m,) float, SI — one row per configuration, columns ``names``.
        names : m names (default :attr:`q_names`).
        template : (n_q,) float — the packed inputs the coordinates do not set (loads,
            fixed inputs); default zeros.

        Returns
        -------
        (n_q, k) float, or (n_q,) for a 1-D ``values``. A pair sets its first tendon to
        ``max(v, 0)`` and its second to ``max(-v, 0)``.
        """
        v = np.asarray(values, float)
        one = v.ndim == 1
        V = np.atleast_2d(v)
        names = self.q_names if names is None else tuple(names)
        if V.shape[1] != len(names):
            raise InputError(f"values: expected {len(names)} columns ({', '.join(names)}), got "
                             f"shape {v.shape}")
        base = np.zeros(self.n_q) if template is None else np.asarray(template, float)
        if base.shape != (self.n_q,):
            raise InputError(f"template: expected shape ({self.n_q},), got {base.shape}")
        P = np.repeat(base[:, None], len(V), axis=1)
        for j, nm in enumerate(names):
            c = self.coordinate(nm)
            if c.kind == "pair":
                P[c.indices[0]] = np.maximum(V[:, j], 0.0)
                P[c.indices[1]] = np.maximum(-V[:, j], 0.0)
            else:
                P[c.indices[0]] = V[:, j]
        return P[:, 0] if one else P

    def values(self, packed: np.ndarray, names: Sequence[str] | None = None) -> np.ndarray:
        """Coordinate values of packed model inputs (inverse of :meth:`pack`).

        ``packed`` (n_q, k) or (n_q,) -> (k, m) or (m,) in ``names`` order (default
        :attr:`q_names`); a pair is its first tendon's tension minus its second's. Also takes
        the leading rows only (tensions ... base roll, without the loads).
        """
        P = np.asarray(packed, float)
        one = P.ndim == 1
        P = P[:, None] if one else P
        names = self.q_names if names is None else tuple(names)
        out = np.empty((P.shape[1], len(names)))
        for j, nm in enumerate(names):
            c = self.coordinate(nm)
            out[:, j] = P[c.indices[0]] - P[c.indices[1]] if c.kind == "pair" else P[c.indices[0]]
        return out[0] if one else out

    def vector(self, named: Mapping[str, float], names: Sequence[str] | None = None
               ) -> np.ndarray:
        """(m,) values of ``named`` (name or alias -> value, e.g. an IK result's coordinates)
        in ``names`` order (default :attr:`q_names`); :class:`InputError` for a missing one."""
        by = {self.canonical(k): float(v) for k, v in named.items()}
        names = self.q_names if names is None else tuple(names)
        missing = [n for n in names if self.canonical(n) not in by]
        if missing:
            raise InputError(f"values for {', '.join(missing)} are missing")
        return np.array([by[self.canonical(n)] for n in names])

    def from_tensions(self, tensions: np.ndarray, translations: Mapping[str, np.ndarray],
                      base_insertion=0.0, base_roll=0.0,
                      names: Sequence[str] | None = None) -> np.ndarray:
        """(n, m) configuration from per-tendon tensions ``(n, n_t)`` N, tube translations
        (tube name -> (n,) m) and the base stage (m, rad; scalars or (n,))."""
        T = np.atleast_2d(np.asarray(tensions, float))
        n, n_t = len(T), len(self.robot.tendons)
        P = np.zeros((self.n_q, n))
        P[:n_t] = T.T
        for tube, x in translations.items():
            P[n_t + self.robot.tube_index(tube)] = x
        base = n_t + 2 * len(self.robot.tubes)
        P[base] = base_insertion
        P[base + 1] = base_roll
        return self.values(P, names).reshape(n, -1)

    # -- rig axes -----------------------------------------------------------------------------
    def axis_coordinate(self, kind: str, target: str | None) -> str:
        """The coordinate a rig axis moves: ``kind`` ``tendon`` (``target`` a tendon name),
        ``translation`` (a tube name), ``base_insertion`` or ``base_roll``."""
        if kind in (BASE_INSERTION, BASE_ROLL):
            return kind
        want = {"tendon": ("tension", "pair"), "translation": ("translation",),
                "rotation": ("rotation",)}.get(kind)
        if want is None:
            raise InputError(f"rig axis kind {kind!r} is unknown (tendon, translation, "
                             "base_insertion, base_roll)")
        for c in self.coordinates:
            if c.kind in want and target in c.parts:
                return c.name
        raise InputError(f"rig axis ({kind}, {target!r}) moves nothing of robot "
                         f"{self.robot.name!r}")


def axis_coordinate_name(kind: str, target: str | None) -> str:
    """The coordinate name a non-tendon rig axis moves, without a robot (translation: the
    tube's ``<tube>_translation``; base axes: their kind)."""
    if kind in (BASE_INSERTION, BASE_ROLL):
        return kind
    if kind in ("translation", "rotation"):
        return f"{target}_{kind}"
    raise InputError(f"rig axis kind {kind!r} has no robot-independent coordinate name")

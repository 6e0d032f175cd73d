"""Configuration space of the planner and the batched forward kinematics over it.

Configuration ``q`` (SI, :data:`tacter_ctrl.plans.types.Q_NAMES`, the names of
:mod:`tacter_ctrl.plans.coordinates`): base insertion (m), base roll
(rad), outer tension (N), signed inner tension (N; > 0 loads ``inner_left``, < 0 loads
``inner_right``), inner translation (m). Inner rotation would be a sixth coordinate when the
robot file lets the inner tube rotate; TACTER's file fixes it (``rotation_deg: [0, 0]``) and
:func:`make_space` refuses a robot whose inner tube rotates (not implemented).

OMPL works on *scaled* coordinates ``u = q * lever`` in mm: ``lever[i]`` is the largest body
displacement (mm) per unit of ``q[i]`` found over random configurations (finite differences),
so a unit of OMPL distance is about a millimetre of body motion whatever the coordinate.
The inner (signed) tension is also *warped*: ``u = lever * span * cbrt(q / span)``, so that
OMPL's uniform samples fall more often at low tension, where nearly all collision-free
configurations are (the bent inner robot only fits once inside the sinus); every tension keeps
a positive sampling density. Motion checks do not rely on the metric (they measure node
displacements, :mod:`planners.validity`). Scaling is not units: outside OMPL all is SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planners.errors import PlanningError
from tacter_ctrl.model import TactModel, pack
from tacter_ctrl.plans.coordinates import CoordinateMap, tendon_pairs

#: Warp exponent of the signed inner tension (1: linear).
INNER_TENSION_WARP = 3.0
#: Map chunk sizes of the batched closed form (inputs are padded to the next size).
_CHUNKS = (1, 8, 32, 128)


class BatchFK:
    """Closed-form forward kinematics of many configurations at once (CasADi ``map``).

    Exact without external load (the planner plans the unloaded robot). One CasADi function
    serves every configuration because TACTER's region topology does not change over the
    translation range (checked at build).

    Parameters
    ----------
    model : TactModel
    base_pose : (4, 4) float — anatomy_T_base at insertion 0 and roll 0 (entry frame).
    """

    def __init__(self, model: TactModel, base_pose: np.ndarray):
        self.model = model
        self.robot = model.robot
        robot = self.robot
        names = robot.tendon_names
        if len(robot.tubes) != 2 or len(names) != 3:
            raise PlanningError(f"robot {robot.name!r}: the planner handles TACTER-like robots "
                                "(2 tubes: an outer tendon and an inner antagonistic pair)")
        inner = robot.tubes[1]
        if inner.rotation[1] - inner.rotation[0] > 1e-12:
            raise PlanningError(f"robot {robot.name!r}: inner-tube rotation is free in the "
                                "robot file; planning over inner rotation is not implemented")
        pairs = tendon_pairs(robot)
        if len(pairs) != 1:
            raise PlanningError(f"robot {robot.name!r}: expected one antagonistic tendon pair "
                                f"on the inner tube, found {len(pairs)}")
        self.i_left, self.i_right = pairs[0]
        #: the one coordinate map (planner q <-> packed model inputs)
        self.coords = CoordinateMap(robot)
        #: the configuration's names (TACTER: :data:`Q_NAMES`), planner column order
        self.q_names = self.coords.q_names
        kinds = tuple(self.coords.coordinate(n).kind for n in self.q_names)
        if kinds != ("base_insertion", "base_roll", "tension", "pair", "translation"):
            raise PlanningError(f"robot {robot.name!r}: configuration {self.q_names} is not "
                                "(base insertion, base roll, outer tension, signed inner "
                                "tension, inner translation)")
        self.i_outer = next(j for j in range(3) if j not in pairs[0])
        lo, hi = inner.translation
        acts = [model.actuation(translations={inner.name: t}) for t in (lo, 0.5 * (lo + hi), hi)]
        keys = {model.topology(a).key for a in acts}
        if len(keys) != 1:
            raise PlanningError("the model's region topology changes over the inner translation "
                                "range; the batched planner needs one topology")
        self.topology = model.topology(acts[1])
        self.function = model.closed_form_function(self.topology, nodes=True)
        self._maps = {n: (self.function if n == 1 else self.function.map(n)) for n in _CHUNKS}
        fk = model.solve(acts[1])
        self.radius = np.asarray(fk.radius, float)  # (n_nodes,), m
        self.n_nodes = len(self.radius)
        self.q_template = pack(acts[1])
        self.base_pose = np.asarray(base_pose, float)
        self.max_stroke = np.array([td.max_stroke for td in robot.tendons])
        self.evaluations = 0

    def packed(self, q: np.ndarray) -> np.ndarray:
        """(n_q, k) packed model inputs of configurations ``q`` (k, 5)."""
        return self.coords.pack(np.atleast_2d(q), self.q_names, self.q_template)

    def evaluate(self, q: np.ndarray):
        """Forward kinematics of configurations ``q`` (k, 5), SI.

        Returns
        -------
        tip_base : (k, 3) float, m, base frame (insertion 0, roll 0)
        strokes : (k, n_t) float, m
        nodes_base : (k, n_nodes, 3) float, m, base frame
        """
        q = np.atleast_2d(np.asarray(q, float))
        k = len(q)
        P = self.packed(q)
        tips, strokes, nodes = [], [], []
        i = 0
        while i < k:
            left = k - i
            n = next((c for c in _CHUNKS if c >= left), _CHUNKS[-1])
            take = min(n, left)
            chunk = P[:, i:i + take]
            if take < n:
                chunk = np.concatenate([chunk, np.repeat(chunk[:, -1:], n - take, 1)], 1)
            out = self._maps[n](chunk)
            tips.append(np.array(out[0]).reshape(3, n).T[:take])
            strokes.append(np.array(out[2]).reshape(-1, n).T[:take])
            nodes.append(np.array(out[3]).reshape(3, n, self.n_nodes).transpose(1, 2, 0)[:take])
            i += take
        self.evaluations += k
        return np.concatenate(tips), np.concatenate(strokes), np.concatenate(nodes)

    def to_anatomy(self, pts_base: np.ndarray) -> np.ndarray:
        """(..., 3) base-frame points -> anatomy frame (m)."""
        R, o = self.base_pose[:3, :3], self.base_pose[:3, 3]
        return pts_base @ R.T + o


@dataclass(frozen=True)
class PlanningSpace:
    """Bounds and scales of the configuration (SI; ``lever`` in mm per SI unit).

    Attributes
    ----------
    names : tuple of str — the configuration's names (TACTER: :data:`Q_NAMES`).
    lo, hi : (5,) float — bounds, SI.
    lever : (5,) float — mm of largest body motion per SI unit of each coordinate.
    """

    names: tuple
    lo: np.ndarray
    hi: np.ndarray
    lever: np.ndarray
    power: np.ndarray
    span: np.ndarray

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def u_lo(self) -> np.ndarray:
        return self.to_u(self.lo)

    @property
    def u_hi(self) -> np.ndarray:
        return self.to_u(self.hi)

    def to_u(self, q: np.ndarray) -> np.ndarray:
        """SI configuration(s) -> OMPL coordinates (mm-scaled, tensions warped)."""
        x = np.asarray(q, float) / self.span
        return np.sign(x) * np.abs(x) ** (1.0 / self.power) * self.span * self.lever

    def to_q(self, u: np.ndarray) -> np.ndarray:
        """OMPL coordinates -> SI configuration(s)."""
        x = np.asarray(u, float) / (self.span * self.lever)
        return np.sign(x) * np.abs(x) ** self.power * self.span

    def contains(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        q = np.asarray(q, float)
        return bool(np.all(q >= self.lo - tol) and np.all(q <= self.hi + tol))


def make_space(fk: BatchFK, insertion_range, roll_range=(-math.pi, math.pi), n_samples: int = 200,
               seed: int = 0) -> PlanningSpace:
    """Bounds from robot and scenario, levers by finite differences over random samples.

    Parameters
    ----------
    fk : BatchFK
    insertion_range : (2,) float, m — the scenario entry's insertion range.
    roll_range : (2,) float, rad
    n_samples : int — random configurations for the lever estimate (deterministic seed).
    """
    robot = fk.robot
    t_out = robot.tendons[fk.i_outer].max_tension
    t_l = robot.tendons[fk.i_left].max_tension
    t_r = robot.tendons[fk.i_right].max_tension
    tr_lo, tr_hi = robot.tubes[1].translation
    lo = np.array([insertion_range[0], roll_range[0], 0.0, -t_r, tr_lo], float)
    hi = np.array([insertion_range[1], roll_range[1], t_out, t_l, tr_hi], float)
    if np.any(hi < lo):
        raise PlanningError(f"empty planning bounds: low {lo} > high {hi}")
    rng = np.random.default_rng(seed)
    Q = lo + (hi - lo) * rng.random((n_samples, 5))
    _, _, base_nodes = fk.evaluate(Q)
    lever = np.zeros(5)
    for i in range(5):
        h = 1e-6 * max(hi[i] - lo[i], 1e-6)
        Qh = Q.copy()
        Qh[:, i] += h
        _, _, nodes = fk.evaluate(Qh)
        disp = np.linalg.norm(nodes - base_nodes, axis=2).max(axis=1) / h  # m per unit
        lever[i] = max(1.2 * disp.max() * 1e3, 1e-3)  # mm per unit, 20 % safety
    span = np.maximum(np.abs(lo), np.abs(hi))
    span = np.where(span > 0, span, 1.0)
    power = np.array([1.0, 1.0, 1.0, INNER_TENSION_WARP, 1.0])
    return PlanningSpace(tuple(fk.q_names), lo, hi, lever, power, span)

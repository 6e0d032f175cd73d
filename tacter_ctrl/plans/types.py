"""Plan and trajectory types (SI inside), shared by planners, control and experiments.

A :class:`Plan` is what ``tacter plan`` makes and ``tacter execute`` runs; a
:class:`Trajectory` is its timed actuation sequence. Code that builds a trajectory without
the planner (tests, the paper's experiments) uses the same :class:`Trajectory`, without
encoder counts, wrapped in a :class:`NamedTrajectory`. Files: :mod:`tacter_ctrl.plans.files`.

Configuration vector ``q`` (one row per trajectory sample), :data:`Q_NAMES` order (the names
are :mod:`tacter_ctrl.plans.coordinates`' one name per degree of freedom)::

    q[:, 0] base_insertion        m    along the entry direction
    q[:, 1] base_roll             rad  about the entry direction
    q[:, 2] outer_tension         N    outer tendon
    q[:, 3] signed_inner_tension  N    > 0: inner_left pulls, < 0: inner_right pulls
    q[:, 4] inner_translation     m    inner robot exposed beyond the outer tip
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tacter_ctrl.errors import PlanFileError

__all__ = ["BASE_AXES", "PLAN_SCHEMA_VERSION", "Q_NAMES", "NamedTrajectory", "Plan",
           "PlanStats", "Trajectory"]

PLAN_SCHEMA_VERSION = 1

#: Names of the configuration coordinates (columns of ``Trajectory.q``) of a TACTER-like robot.
Q_NAMES = ("base_insertion", "base_roll", "outer_tension", "signed_inner_tension",
           "inner_translation")
#: Rig axes every plan carries counts for (beyond the robot file's ``rig.axes``).
BASE_AXES = ("base_insertion", "base_roll")


def _ro(a, dtype=float) -> np.ndarray:
    arr = np.array(a, dtype=dtype)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A timed actuation sequence, one row per sample (SI units).

    Attributes
    ----------
    t : (n,) float, s — sample times from 0, increasing.
    q : (n, k) float — configuration per :data:`Q_NAMES` (``q_names``; k = 5 for TACTER).
    tensions : (n, n_t) float, N — per tendon in ``tendon_names`` order.
    strokes : (n, n_t) float, m — tendon actuator strokes from the model.
    counts : dict[str, (n,) int] — motor encoder counts per rig axis (``axis_names``: the
        robot's rig axes then ``base_insertion``, ``base_roll``), from zero stroke /
        translation / insertion / roll. Empty (with ``axis_names`` empty) for a trajectory
        built without a rig (:func:`tacter_ctrl.plans.build.trajectory_from_strokes`).
    tip : (n, 3) float, m, anatomy frame.
    tip_base : (n, 3) float, m, base frame at insertion 0 and roll 0 (the model's frame).
    min_clearance : (n,) float, m — smallest margin slack (d - r - margin) over the body and
        all roles at each sample (>= 0: clear).
    q_names, tendon_names, axis_names : tuple of str
    """

    t: np.ndarray
    q: np.ndarray
    tensions: np.ndarray
    strokes: np.ndarray
    counts: dict
    tip: np.ndarray
    tip_base: np.ndarray
    min_clearance: np.ndarray
    q_names: tuple = Q_NAMES
    tendon_names: tuple = ("outer", "inner_left", "inner_right")
    axis_names: tuple = ("outer", "inner_left", "inner_right", "inner_translation",
                         "base_insertion", "base_roll")

    def __post_init__(self):
        n = len(np.asarray(self.t))
        shapes = {"q": (n, len(self.q_names)), "tensions": (n, len(self.tendon_names)),
                  "strokes": (n, len(self.tendon_names)), "tip": (n, 3), "tip_base": (n, 3),
                  "min_clearance": (n,)}
        for name, shape in shapes.items():
            a = np.asarray(getattr(self, name), float)
            if a.shape != shape:
                raise PlanFileError("<trajectory>", f"{name} must have shape {shape}, got "
                                    f"{a.shape}")
            object.__setattr__(self, name, _ro(a))
        object.__setattr__(self, "t", _ro(np.asarray(self.t, float)))
        if n and np.any(np.diff(self.t) < 0):
            raise PlanFileError("<trajectory>", "t must be non-decreasing")
        counts = {}
        for ax in self.axis_names:
            if ax not in self.counts:
                raise PlanFileError("<trajectory>", f"counts: missing axis {ax!r}")
            c = np.asarray(self.counts[ax])
            if c.shape != (n,):
                raise PlanFileError("<trajectory>", f"counts[{ax!r}] must have shape ({n},)")
            counts[ax] = _ro(np.rint(c).astype(np.int64), np.int64)
        object.__setattr__(self, "counts", counts)
        for k in ("q_names", "tendon_names", "axis_names"):
            object.__setattr__(self, k, tuple(getattr(self, k)))

    @property
    def n(self) -> int:
        """Number of samples."""
        return len(self.t)

    @property
    def duration(self) -> float:
        """Total time, s."""
        return float(self.t[-1]) if self.n else 0.0

    def column(self, name: str) -> np.ndarray:
        """(n,) configuration coordinate ``name`` (one of ``q_names``)."""
        return self.q[:, self.q_names.index(name)]


@dataclass(frozen=True)
class PlanStats:
    """Numbers reported for a plan (SI).

    planning_time : s, OMPL solve wall time;  total_time : s, whole request (IK goals,
    planning, post-processing);  path_length_tip : m, tip path length;  path_length_q :
    configuration-space length (the planner's metric);  min_clearance : dict role -> m,
    smallest surface gap d - r over the path;  min_slack : m, smallest margin slack;
    follow_leader_deviation : m, largest distance of a body point from the tip's swept path;
    validity_checks : int;  waypoints : int, after shortcutting;  verified : bool, dense
    re-verification (every 0.1 mm of tip motion) passed;  goal_error : m, tip to target at
    the end;  duration : s, trajectory time.
    """

    planning_time: float = 0.0
    total_time: float = 0.0
    path_length_tip: float = 0.0
    path_length_q: float = 0.0
    min_clearance: dict = field(default_factory=dict)
    min_slack: float = math.nan
    follow_leader_deviation: float = math.nan
    validity_checks: int = 0
    waypoints: int = 0
    verified: bool = False
    goal_error: float = math.nan
    duration: float = 0.0


@dataclass(frozen=True, eq=False)
class Plan:
    """A planned actuation sequence to a target (SI inside).

    Attributes
    ----------
    scenario : str — scenario file path.
    target_name : str — scenario target name, or ``"point"`` for an X,Y,Z target.
    target_point : (3,) float, m, anatomy frame.
    robot_file : str — robot file path.
    planner : str — OMPL planner name (``RRTConnect``, ``BITstar``, ...).
    seed : int — OMPL RNG seed.
    success : bool
    stats : PlanStats
    trajectory : Trajectory or None — None when ``success`` is False.
    reason : str or None — why planning failed (or a note).
    schema_version : int
    robot_sha256, scenario_sha256 : str or None — content hashes of the robot file and the
        scenario the plan was made for (:mod:`tacter_ctrl.plans.identity`); None in plan
        files written before they existed.
    """

    scenario: str
    target_name: str
    target_point: np.ndarray
    robot_file: str
    planner: str
    seed: int
    success: bool
    stats: PlanStats
    trajectory: Trajectory | None = None
    reason: str | None = None
    schema_version: int = PLAN_SCHEMA_VERSION
    robot_sha256: str | None = None
    scenario_sha256: str | None = None

    def __post_init__(self):
        p = np.asarray(self.target_point, float)
        if p.shape != (3,):
            raise PlanFileError("<plan>", f"target_point must have shape (3,), got {p.shape}")
        object.__setattr__(self, "target_point", _ro(p))




@dataclass(frozen=True, eq=False)
class NamedTrajectory:
    """A trajectory run without a planner (tests, benchmarks, the paper's experiments).

    Attributes
    ----------
    trajectory : Trajectory
    name : str
    scenario : str or None — scenario file path, when the run has an anatomy.
    extra : dict — free-form notes.
    """

    trajectory: Trajectory
    name: str = "trajectory"
    scenario: str | None = None
    extra: dict = field(default_factory=dict)

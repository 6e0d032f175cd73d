"""Region layout of a tube stack along the arc length s.

Boundaries (tube tips, tendon terminations) are affine in the tube translations. A *topology*
is the order of those boundaries; within one topology the region lengths are smooth functions
of the translations, so one CasADi function per topology gives exact derivatives. At a change
of topology the changing region has zero length, so the shape is continuous across it.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from tacter_ctrl.robot import Robot


@dataclass(frozen=True)
class Event:
    """A boundary at ``s = offset + coeffs . t`` (t: translations, m) with what ends there."""

    offset: float
    coeffs: tuple[float, ...]
    tubes_ending: tuple[int, ...]
    tendons_ending: tuple[int, ...]

    def position(self, translations: np.ndarray) -> float:
        return self.offset + float(np.dot(self.coeffs, translations))


@dataclass(frozen=True)
class Region:
    """One region between two events: which tubes and tendons are present (indices)."""

    start: int  # event index (-1: the base, s = 0)
    end: int
    tubes: tuple[int, ...]
    tendons: tuple[int, ...]
    steps: int


@dataclass(frozen=True)
class Topology:
    """Ordered regions from the base to the tip for one ordering of the events."""

    key: tuple[int, ...]
    events: tuple[Event, ...]
    regions: tuple[Region, ...]


def stack_events(robot: Robot) -> tuple[Event, ...]:
    """All boundaries of ``robot``, identical affine positions merged."""
    n = len(robot.tubes)
    raw: dict[tuple, tuple[list[int], list[int]]] = {}
    l0 = robot.tubes[0].length
    tendon_tube = robot.tendon_tube
    for i in range(n):
        coeffs = tuple(1.0 if 1 <= k <= i else 0.0 for k in range(n))
        key = (round(l0, 12), coeffs)
        raw.setdefault(key, ([], []))[0].append(i)
    for j, td in enumerate(robot.tendons):
        i = tendon_tube[j]
        coeffs = tuple(1.0 if 1 <= k <= i else 0.0 for k in range(n))
        off = l0 - robot.tubes[i].length + td.end
        key = (round(off, 12), coeffs)
        raw.setdefault(key, ([], []))[1].append(j)
    return tuple(Event(k[0], k[1], tuple(v[0]), tuple(v[1])) for k, v in raw.items())


def _max_length(robot: Robot, a: Event | None, b: Event) -> float:
    """Largest possible length between two events over the translation box, m."""
    boxes = [tube.translation for tube in robot.tubes]
    best = 0.0
    for corner in itertools.product(*boxes):
        t = np.array(corner)
        pa = 0.0 if a is None else max(0.0, a.position(t))
        best = max(best, b.position(t) - pa)
    return best


def topology_for(robot: Robot, events: tuple[Event, ...], translations: np.ndarray,
                 step: float) -> Topology:
    """Topology (ordered regions) for the given translations.

    ``step`` is the largest integration step, m: a region gets ``ceil(max length / step)``
    steps, fixed per topology, so that nodes are at most ``step`` apart.
    """
    pos = [e.position(translations) for e in events]
    # Ties between different affine events are broken by a fixed rule (index).
    order = sorted(range(len(events)), key=lambda i: (round(pos[i], 12), i))
    order = [i for i in order if pos[i] > 0.0 or events[i].tubes_ending]
    regions = []
    tubes_alive = set(range(len(robot.tubes)))
    tendons_alive = {j for j in range(len(robot.tendons))}
    for i in order:
        if pos[i] <= 0.0:
            tendons_alive -= set(events[i].tendons_ending)
    prev = -1
    key = []
    for i in order:
        if not tubes_alive:
            break
        if pos[i] <= 0.0 and not events[i].tubes_ending:
            continue
        ev = events[i]
        a = None if prev < 0 else events[prev]
        steps = max(1, math.ceil(_max_length(robot, a, ev) / step - 1e-9))
        regions.append(Region(prev, i, tuple(sorted(tubes_alive)),
                              tuple(sorted(tendons_alive)), steps))
        key.append(i)
        tubes_alive -= set(ev.tubes_ending)
        tendons_alive -= set(ev.tendons_ending)
        prev = i
    return Topology(tuple(key), events, tuple(regions))

"""Frozen description of a stack of N concentric tendon robots (SI units throughout).

Tubes are listed outermost first. Tube 0's flexible section starts at the base frame origin
(arc length s = 0); its rigid shaft lies behind it (s < 0). Tube k > 0 is translated by
``t_k`` beyond tube k-1's tip, so its tip sits at ``s = L_0 + t_1 + ... + t_k`` and its flexible
base at ``tip_k - L_k <= 0`` (inside the shaft; enforced by the loader). Derived quantities
(stiffness, moment arms) are computed, not stored.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tacter_ctrl.sections import Section


@dataclass(frozen=True)
class Tendon:
    """One tendon, straight along its tube (constant body-frame offset).

    Attributes
    ----------
    name : str
    offset : float, m — distance from the tube's neutral axis.
    angle : float, rad — direction of the offset about z, from the section x axis.
    end : float, m — termination arc length from the tube's flexible base.
    radius : float, m — wire radius (elastic stretch).
    youngs_modulus : float, Pa — wire modulus (elastic stretch).
    free_length : float, m — wire length from the actuator to the tube's flexible base.
    max_tension : float, N
    max_stroke : float, m
    """

    name: str
    offset: float
    angle: float
    end: float
    radius: float
    youngs_modulus: float
    free_length: float
    max_tension: float
    max_stroke: float

    @property
    def position(self) -> np.ndarray:
        """(2,) float, m: tendon (x, y) in the tube's section frame, from the neutral axis."""
        return np.array([self.offset * math.cos(self.angle), self.offset * math.sin(self.angle)])

    @property
    def wire_area(self) -> float:
        """m^2."""
        return math.pi * self.radius**2


@dataclass(frozen=True)
class Tube:
    """One tendon robot of the stack.

    ``translation`` is the (min, max) exposed length beyond the next-outer tube's tip, m
    ((0, 0) for the outermost tube, whose advance is the base insertion). ``rotation`` is the
    (min, max) rotation about the common axis allowed to planners, rad (FK accepts any value).
    """

    name: str
    length: float
    section: Section
    youngs_modulus: float
    shear_modulus: float
    tendons: tuple[Tendon, ...]
    rigid_length: float = 0.0
    translation: tuple[float, float] = (0.0, 0.0)
    rotation: tuple[float, float] = (0.0, 0.0)
    linear_density: float | None = None

    @property
    def kbt(self) -> np.ndarray:
        """(3, 3) bending/torsion stiffness diag(E Ixx, E Iyy, G J), N m^2."""
        s = self.section
        ix, iy = s.bending_moments
        return np.diag([self.youngs_modulus * ix, self.youngs_modulus * iy,
                        self.shear_modulus * s.j])

    @property
    def kse(self) -> np.ndarray:
        """(3, 3) shear/extension stiffness diag(G A, G A, E A), N."""
        a = self.section.area
        return np.diag([self.shear_modulus * a, self.shear_modulus * a, self.youngs_modulus * a])


@dataclass(frozen=True)
class Robot:
    """A stack of concentric tendon robots, outermost first.

    ``source`` is the file it came from (for messages); ``rig`` the raw ``rig:`` block of the
    robot file (parsed by :mod:`hardware`), ``assumptions`` notes on values not from the paper.
    """

    name: str
    tubes: tuple[Tube, ...]
    source: str = "<dict>"
    rig: Mapping[str, Any] = field(default_factory=dict)
    assumptions: tuple[str, ...] = ()

    @property
    def tube_names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.tubes)

    @property
    def tendons(self) -> tuple[Tendon, ...]:
        """Every tendon, in stack order (outer tube's first)."""
        return tuple(td for t in self.tubes for td in t.tendons)

    @property
    def tendon_names(self) -> tuple[str, ...]:
        return tuple(td.name for td in self.tendons)

    @property
    def tendon_tube(self) -> tuple[int, ...]:
        """Index of the tube each tendon belongs to."""
        return tuple(i for i, t in enumerate(self.tubes) for _ in t.tendons)

    def tube_index(self, name: str) -> int:
        """Index of the tube called ``name``; KeyError lists the known names."""
        try:
            return self.tube_names.index(name)
        except ValueError:
            raise KeyError(f"unknown tube {name!r}; known: {', '.join(self.tube_names)}") from None

    def tendon_index(self, name: str) -> int:
        """Index of the tendon called ``name``; KeyError lists the known names."""
        try:
            return self.tendon_names.index(name)
        except ValueError:
            known = ", ".join(self.tendon_names)
            raise KeyError(f"unknown tendon {name!r}; known: {known}") from None

    @property
    def max_length(self) -> float:
        """Flexible length from the base to the tip at full translation, m."""
        return self.tubes[0].length + sum(t.translation[1] for t in self.tubes[1:])

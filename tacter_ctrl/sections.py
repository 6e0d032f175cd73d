"""Cross-section mechanics of the tubes (pure functions and frozen dataclasses, SI units).

Section frame: z along the backbone, x toward the section's bending side (for the notched tube:
toward the notches, where its tendon runs), y completing the right-handed frame. The rod model's
centerline is the section's neutral axis (its area centroid), so tendon offsets are measured from
the centroid.

The notched tube (unidirectional asymmetric notch, UAN) follows the paper's Constitutive Model
section. The paper marks its d_na and I_na formulas "needs fixing"; the derivation used here:

* The notch removes everything with x > -c from the tube, where c = d - r_o is the distance of
  the cut chord from the tube centre (d: notch depth measured from the outer surface on the
  notch side). What remains is the outer circular segment beyond the chord minus the inner
  (bore) segment beyond the same chord, both with their chord at distance c from the centre.
* A circular segment of radius r and central angle phi = 2 acos(c / r) has
  area A = r^2 / 2 (phi - sin phi), centroid distance ybar = 4 r sin^3(phi/2) / (3 (phi - sin phi)),
  second moment about the centre line parallel to the chord I_c = r^4 / 16 (2 phi - sin 2 phi),
  and about its symmetry axis I_s = r^4 / 48 (6 phi - 8 sin phi + sin 2 phi).
  (The paper's I_na expression equals I_c: it is the moment about the tube centre, not about the
  neutral axis.)
* The neutral axis lies at d_na = (A_o ybar_o - A_i ybar_i) / (A_o - A_i) from the centre, on
  the side away from the notches, and the bending stiffness about it is
  I_na = I_c,o - I_c,i - A d_na^2 (parallel-axis theorem applied the right way round).
* The tendon runs along the bore wall on the notch side, so its moment arm about the neutral
  axis is d_na + r_i - r_tendon (paper: 3.06 mm; this derivation gives 3.03 mm, within 1.1 %).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class SegmentProperties:
    """Properties of a circular segment cut off by a chord.

    Attributes are in the units of the radius given (m -> m^2, m^4).
    ``centroid`` is the distance of the segment's centroid from the circle centre, on the
    segment's side; ``i_chord`` the second moment about the centre line parallel to the chord;
    ``i_sym`` about the symmetry axis (perpendicular to the chord, through the centre).
    """

    area: float
    centroid: float
    i_chord: float
    i_sym: float


def circular_segment(radius: float, chord_offset: float) -> SegmentProperties:
    """Circular segment ``{(x, y) in disc(radius) : y >= chord_offset}``.

    Parameters
    ----------
    radius : float, > 0
    chord_offset : float
        Signed distance of the chord from the centre (negative: the segment is more than half).
    """
    if chord_offset >= radius:
        return SegmentProperties(0.0, 0.0, 0.0, 0.0)
    if chord_offset <= -radius:
        i_full = math.pi * radius**4 / 4.0
        return SegmentProperties(math.pi * radius**2, 0.0, i_full, i_full)
    phi = 2.0 * math.acos(chord_offset / radius)
    area = radius**2 / 2.0 * (phi - math.sin(phi))
    centroid = 4.0 * radius * math.sin(phi / 2.0) ** 3 / (3.0 * (phi - math.sin(phi)))
    i_chord = radius**4 / 16.0 * (2.0 * phi - math.sin(2.0 * phi))
    i_sym = radius**4 / 48.0 * (6.0 * phi - 8.0 * math.sin(phi) + math.sin(2.0 * phi))
    return SegmentProperties(area, centroid, i_chord, i_sym)


@dataclass(frozen=True)
class Section:
    """Base class: every section gives area, principal second moments and polar moment (SI).

    ``i_xx``: second moment about the section x axis (resists bending toward +-y);
    ``i_yy``: about the y axis (resists bending toward +-x, the tendon side);
    ``j``: torsion constant. ``body_radius``: radius of the bending member's outline.
    ``centroid_offset``: (x, y) of the neutral axis relative to the geometric centre, m.

    ``disk_radius`` (m, optional, keyword): radius of spacer disks threaded on the backbone
    (disk-routed tendon robots). Tendons may then sit anywhere within the disk
    (:attr:`routing_radius`), and the disks are the body's envelope for clearance
    (:attr:`envelope_radius`). The disks carry no load along the backbone: stiffness, area and
    the neutral axis stay those of the bending member.

    Bending is anisotropic wherever ``i_xx != i_yy`` (notched tube: the spine side against
    across; spine rods with ``rod_offset``: in the rods' plane against across); the model
    rotates each tube's ``diag(E I_x, E I_y, G J)`` by the tube's rotation.
    """

    disk_radius: float | None = field(default=None, kw_only=True)
    #: Measured or calibrated second moments replacing the computed ones (m^4, optional):
    #: ``second_moment_y`` for bending toward +-x (about y; the notched tube's spine bending,
    #: the spine rods' in-plane bending), ``second_moment_x`` toward +-y (about x; across).
    second_moment_y: float | None = field(default=None, kw_only=True)
    second_moment_x: float | None = field(default=None, kw_only=True)

    @property
    def bending_moments(self) -> tuple[float, float]:
        """(I about x, I about y), m^4: the computed values unless the file overrides them."""
        ix = self.i_xx if self.second_moment_x is None else self.second_moment_x
        iy = self.i_yy if self.second_moment_y is None else self.second_moment_y
        return ix, iy

    @property
    def routing_radius(self) -> float:
        """m: tendons must lie within this distance of the geometric centre."""
        return self.body_radius if self.disk_radius is None else self.disk_radius

    @property
    def envelope_radius(self) -> float:
        """m: radius of the robot's outline at this section (clearance checks)."""
        return max(self.body_radius, self.disk_radius or 0.0)

    @property
    def area(self) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def i_xx(self) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def i_yy(self) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def j(self) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def body_radius(self) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def centroid_offset(self) -> tuple[float, float]:
        return (0.0, 0.0)

    def default_tendon_offset(self, tendon_radius: float) -> float | None:
        """Moment arm for a tendon of this radius when the file gives no offset (None: required)."""
        return None


@dataclass(frozen=True)
class NotchedTube(Section):
    """Unidirectional asymmetric notch tube. Lengths in m. Notches cut from the +x side."""

    outer_radius: float
    inner_radius: float
    notch_depth: float
    notch_spacing: float
    notch_width: float

    @property
    def chord_offset(self) -> float:
        """Distance of the notch's cut plane from the tube centre toward -x, m."""
        return self.notch_depth - self.outer_radius

    def _segments(self) -> tuple[SegmentProperties, SegmentProperties]:
        c = self.chord_offset
        return circular_segment(self.outer_radius, c), circular_segment(self.inner_radius, c)

    @property
    def area(self) -> float:
        o, i = self._segments()
        return o.area - i.area

    @property
    def neutral_axis_offset(self) -> float:
        """d_na: distance from the tube centre to the neutral axis (away from the notch), m."""
        o, i = self._segments()
        return (o.area * o.centroid - i.area * i.centroid) / (o.area - i.area)

    @property
    def i_yy(self) -> float:
        o, i = self._segments()
        return o.i_chord - i.i_chord - self.area * self.neutral_axis_offset**2

    @property
    def i_xx(self) -> float:
        o, i = self._segments()
        return o.i_sym - i.i_sym

    @property
    def j(self) -> float:
        # Polar moment about the centroid; an upper bound for this open section, noted in DESIGN.
        return self.i_xx + self.i_yy

    @property
    def body_radius(self) -> float:
        return self.outer_radius

    @property
    def centroid_offset(self) -> tuple[float, float]:
        return (-self.neutral_axis_offset, 0.0)

    def default_tendon_offset(self, tendon_radius: float) -> float | None:
        return self.neutral_axis_offset + self.inner_radius - tendon_radius


@dataclass(frozen=True)
class SpineRods(Section):
    """Printed segments on ``rod_count`` nitinol spine rods on the y axis (paper's inner robot).

    Only the rods bend (paper: A = n pi r^2, I = n pi r^4 / 4 about the rods' line). Without
    ``rod_offset`` (rod distance from the centre) bending is taken isotropic, as in the paper;
    with it, bending toward +-y adds the parallel-axis term.
    """

    rod_radius: float
    rod_count: int
    outer_radius: float
    inner_radius: float
    rod_offset: float | None = None

    @property
    def area(self) -> float:
        return self.rod_count * math.pi * self.rod_radius**2

    @property
    def i_yy(self) -> float:
        return self.rod_count * math.pi * self.rod_radius**4 / 4.0

    @property
    def i_xx(self) -> float:
        if self.rod_offset is None:
            return self.i_yy
        return self.i_yy + self.area * self.rod_offset**2

    @property
    def j(self) -> float:
        a = 0.0 if self.rod_offset is None else self.rod_offset
        return self.rod_count * math.pi * self.rod_radius**4 / 2.0 + self.area * a**2

    @property
    def body_radius(self) -> float:
        return self.outer_radius


class _RoundSection(Section):
    """Axisymmetric sections: isotropic bending, J = 2 I (circular section, no warping)."""

    @property
    def i_xx(self) -> float:
        return self.i_yy

    @property
    def j(self) -> float:
        return 2.0 * self.i_yy


@dataclass(frozen=True)
class TubeSection(_RoundSection):
    """Plain round tube."""

    outer_radius: float
    inner_radius: float

    @property
    def area(self) -> float:
        return math.pi * (self.outer_radius**2 - self.inner_radius**2)

    @property
    def i_yy(self) -> float:
        return math.pi * (self.outer_radius**4 - self.inner_radius**4) / 4.0

    @property
    def body_radius(self) -> float:
        return self.outer_radius


@dataclass(frozen=True)
class SolidRod(_RoundSection):
    """Solid round rod."""

    radius: float

    @property
    def area(self) -> float:
        return math.pi * self.radius**2

    @property
    def i_yy(self) -> float:
        return math.pi * self.radius**4 / 4.0

    @property
    def body_radius(self) -> float:
        return self.radius


@dataclass(frozen=True)
class CustomSection(Section):
    """Section given by its properties. ``second_moment_2`` (about x) defaults to isotropic."""

    area_value: float
    second_moment: float
    polar_moment: float
    second_moment_2: float | None = None
    radius: float = 1e-3

    @property
    def area(self) -> float:
        return self.area_value

    @property
    def i_yy(self) -> float:
        return self.second_moment

    @property
    def i_xx(self) -> float:
        return self.second_moment if self.second_moment_2 is None else self.second_moment_2

    @property
    def j(self) -> float:
        return self.polar_moment

    @property
    def body_radius(self) -> float:
        return self.radius

"""One combined margin-slack grid over a scenario's clearance region.

``G(p) = min(union_lumens(d - margin), min_solids(d - margin))`` resampled from the per-structure
grids of :class:`~tacter_ctrl.anatomy.clearance.ClearanceField` onto one regular grid
(default 0.5 mm, trilinear), so that a body of node radii ``r_i`` keeps every margin iff
``min_i G(p_i) - r_i >= 0``, to the resampling error (~0.1 mm at 0.5 mm spacing; the planner
keeps that much extra, the controller's virtual fixture only scales its steps by it). One
lookup per node instead of one per node and structure: the planner's validity checker and
the closed-loop controller both use it.
"""

from __future__ import annotations

import numpy as np

from tacter_ctrl.anatomy.sdf import RegularGrid

__all__ = ["SLACK_SPACING", "SlackGrid"]

#: Combined-grid spacing, m.
SLACK_SPACING = 0.5e-3


class SlackGrid(RegularGrid):
    """Combined margin slack (without the body radius) on one regular grid.

    Parameters
    ----------
    field : ClearanceField
    spacing : float, m
    """

    def __init__(self, field, spacing: float = SLACK_SPACING):
        sc = field.scenario
        region = np.asarray(sc.clearance_region, float)
        self.origin = region[0]
        self.spacing = float(spacing)
        shape = np.floor((region[1] - region[0]) / spacing).astype(int) + 1
        dims = tuple(int(n) for n in shape)
        axes = [self.origin[a] + spacing * np.arange(shape[a]) for a in range(3)]
        band = field.band
        free = np.full(dims, -np.inf, np.float32)
        solid = np.full(dims, np.inf, np.float32)
        have_free = False
        for s in sc.structures:
            if s.role not in ("free_space", "wall", "critical"):
                continue
            g = field.grids.get(s.name)
            sat = (-band if s.positive_inside else band) - s.margin
            vals = np.full(dims, sat, np.float32)
            if g is not None:
                sl, d = self._resample(g, dims)
                if d is not None:
                    vals[sl] = d - s.margin
            if s.role == "free_space":
                have_free = True
                np.maximum(free, vals, out=free)
            else:
                np.minimum(solid, vals, out=solid)
        if not have_free:
            free[:] = np.inf
        else:
            self._lift_union(field, free, axes, dims)
        self.values = np.minimum(free, solid).astype(np.float32)
        self.outside = -float(band)

    def _lift_union(self, field, free: np.ndarray, axes, dims) -> None:
        """Raise the free-space slack to the union of lumens' (a lower bound) where lumens
        overlap, less the largest free-space margin."""
        lifts = getattr(field, "lifts", ())
        if not lifts:
            return
        margin = max(s.margin for s in field.scenario.with_role("free_space"))
        for g in lifts:
            sl, lv = self._resample(g, dims)
            if lv is not None:
                view = free[sl]
                np.maximum(view, lv - np.float32(margin), out=view)

    def _resample(self, g, dims) -> tuple[tuple, np.ndarray | None]:
        """This grid's nodes inside grid ``g``'s box (a slice tuple) and ``g``'s trilinear
        values there (float32; ``scipy.ndimage.affine_transform``: both lattices are axis
        aligned, so no coordinate arrays), or None when none is inside."""
        from scipy import ndimage

        sl = []
        for a in range(3):
            i0 = int(np.ceil((g.origin[a] - self.origin[a]) / self.spacing - 1e-9))
            i1 = int(np.floor((g.upper[a] - self.origin[a]) / self.spacing + 1e-9))
            sl.append(slice(max(i0, 0), min(i1, dims[a] - 1) + 1))
        out_shape = tuple(max(x.stop - x.start, 0) for x in sl)
        if min(out_shape) <= 0:
            return tuple(sl), None
        first = self.origin + self.spacing * np.array([x.start for x in sl])
        vals = ndimage.affine_transform(
            np.asarray(g.values), np.full(3, self.spacing / g.spacing),
            offset=(first - g.origin) / g.spacing, output_shape=out_shape, output=np.float32,
            order=1, mode="nearest", prefilter=False)
        return tuple(sl), vals

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """(n,) slack (m, radius not subtracted) at anatomy points (n, 3); outside: -band."""
        return self.interpolate(points, outside=self.outside)

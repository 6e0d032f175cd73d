"""Clearance queries: signed distance per structure and per role, body clearance of a robot.

Sign convention (see :mod:`tacter_ctrl.anatomy.scenario`): every distance returned here is the
"safe" signed distance, positive where the robot may be: inside the free space (the union of
the ``free_space`` structures) and outside each ``wall`` / ``critical`` solid.

For a robot body sampled as backbone points with radii, per point and structure:

- ``gap = d - r``: surface-to-surface clearance (< 0: the body touches or penetrates a solid,
  or pokes out of the free space);
- ``slack = d - r - margin``: what is left of the structure's clearance margin (< 0: the
  margin is violated). A configuration is acceptable when every slack is >= 0.

Per role, solids combine with ``min`` over structures. Free space is the *union* of the
lumens (issue 18): outside every lumen its distance is the max of the lumens' distances
(exact), inside it can be larger where one lumen's wall lies inside another (an overlap is not
a narrowing). Where lumens' boxes overlap, :func:`union_lifts` computes the union's own
distance on the grid lattice (a Euclidean transform of the union's inside nodes, less half a
cell diagonal: a lower bound of the true distance) and the free-space distance is the larger
of the two. Grid values saturate at +-band (default 5 mm): larger magnitudes mean "at least".
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from tacter_ctrl.anatomy.scenario import CONSTRAINT_ROLES, Scenario, Structure
from tacter_ctrl.anatomy.sdf import (
    DEFAULT_BAND,
    DEFAULT_SPACING,
    DistanceGrid,
    cached_grid,
    inside_mesh,
)
from tacter_ctrl.errors import InputError

#: Radii from DESIGN.md (the robot file is authoritative): rigid shaft and outer robot 1.97 mm,
#: inner robot 1.51 mm.
SHAFT_RADIUS = 1.97e-3
OUTER_RADIUS = 1.97e-3
INNER_RADIUS = 1.51e-3
#: Grid padding outside a free-space lumen, m (points farther out are failing anyway).
FREE_SPACE_PAD = 2e-3


@dataclass(frozen=True, eq=False)
class PointClearance:
    """Per-point clearance for one role.

    Attributes
    ----------
    role : str
    gap : (n,) float, m
        ``d - r`` for the binding structure of each point.
    slack : (n,) float, m
        ``d - r - margin`` (min over solids; max over free-space lumens).
    structure : (n,) int
        Index into ``names`` of the structure that sets ``slack``.
    names : tuple of str
    """

    role: str
    gap: np.ndarray
    slack: np.ndarray
    structure: np.ndarray
    names: tuple


@dataclass(frozen=True)
class RoleClearance:
    """Worst clearance of a body for one role.

    Attributes
    ----------
    role : str
    clearance : float, m
        Minimum surface gap ``d - r`` over the body points.
    clearance_structure : str
    clearance_point : int
        Index of the body point where the minimum gap occurs.
    slack : float, m
        Minimum margin slack ``d - r - margin`` (< 0: margin violated).
    slack_structure : str
    slack_point : int
    """

    role: str
    clearance: float
    clearance_structure: str
    clearance_point: int
    slack: float
    slack_structure: str
    slack_point: int

    @property
    def ok(self) -> bool:
        """True when the margin is respected everywhere."""
        return self.slack >= 0.0


@dataclass(frozen=True)
class BodyClearance:
    """Clearance of a robot body per role (``free_space``, ``wall``, ``critical``)."""

    roles: dict

    def __getitem__(self, role: str) -> RoleClearance:
        return self.roles[role]

    @property
    def ok(self) -> bool:
        """True when no role's margin is violated."""
        return all(r.ok for r in self.roles.values())

    @property
    def binding(self) -> RoleClearance:
        """The role clearance with the smallest slack."""
        return min(self.roles.values(), key=lambda r: r.slack)


class ClearanceField:
    """Signed distances of a scenario's structures from cached grids, with exact fallback.

    Build with :meth:`build`. Queries are vectorised: points (n, 3) in metres in the anatomy
    frame. Inside a structure's grid the value is trilinear; outside it, a point whose distance
    to the structure's bounding box is at least ``band`` gets the saturated value, otherwise
    the exact mesh distance (libigl; trimesh with gradients). ``exact=True`` queries use
    trimesh, independent of the libigl code that builds the grids.

    Attributes
    ----------
    scenario : Scenario
    grids : dict[str, DistanceGrid or None]
        None for structures with no grid (entirely outside the clearance region).
    band, spacing : float, m
    build_seconds : dict[str, float]
        Grid build (or cache load) time per structure.
    cache_hits : dict[str, bool]
    """

    def __init__(self, scenario: Scenario, grids: dict, band: float, spacing: float,
                 build_seconds: dict | None = None, cache_hits: dict | None = None,
                 lifts: tuple = ()):
        self.scenario = scenario
        self.grids = grids
        #: union-of-lumens lower bounds where lumens overlap (:func:`union_lifts`)
        self.lifts = tuple(lifts)
        #: time spent building (or loading) the lifts, s
        self.union_seconds = 0.0
        self.band = band
        self.spacing = spacing
        self.build_seconds = build_seconds or {}
        self.cache_hits = cache_hits or {}
        self._by_name = {s.name: s for s in scenario.structures}

    @classmethod
    def build(cls, scenario: Scenario, *, spacing: float = DEFAULT_SPACING,
              band: float = DEFAULT_BAND, cache=None, roles=None) -> ClearanceField:
        """Build (or load from the cache) the grid of every structure.

        Parameters
        ----------
        scenario : Scenario
        spacing : float, m
            Grid spacing (<= 0.25 mm recommended where the robot travels).
        band : float, m
            Saturation magnitude; must exceed radius + margin (1.97 + 1.5 mm) with room for
            gradients.
        cache : Path, str, None or False
            Cache folder (None: ``$TACTER_CACHE_DIR`` or ``~/.cache/tacter/sdf``; False: off).
        roles : iterable of str or None
            Only build grids for these roles (others use the exact fallback).
        """
        grids, secs, hits = {}, {}, {}
        boxes = cls.grid_boxes(scenario, spacing=spacing, band=band, roles=roles)
        for s in scenario.structures:
            box = boxes[s.name]
            if box is None:
                grids[s.name] = None
                continue
            lo, hi = box
            t0 = time.perf_counter()
            grid, hit = structure_grid(s, lo, hi, spacing=spacing, band=band, cache=cache)
            secs[s.name] = time.perf_counter() - t0
            hits[s.name] = hit
            grids[s.name] = grid
        t0 = time.perf_counter()
        lifts = union_lifts(scenario, grids, spacing=spacing, band=band, cache=cache)
        out = cls(scenario, grids, band, spacing, secs, hits, lifts)
        out.union_seconds = time.perf_counter() - t0
        return out

    @staticmethod
    def grid_boxes(scenario: Scenario, *, spacing: float = DEFAULT_SPACING,
                   band: float = DEFAULT_BAND, roles=None) -> dict:
        """name -> (lo (3,), hi (3,)) m, the box each structure's grid covers, or None for a
        structure without a grid (role not wanted, or outside the clearance region): the
        jobs :meth:`build` runs, for callers that build them in parallel into the cache."""
        region = scenario.clearance_region
        out: dict = {}
        for s in scenario.structures:
            if roles is not None and s.role not in roles:
                out[s.name] = None
                continue
            # a label map's lumen gets the full band: outside its grid it has no mesh to ask
            pad = FREE_SPACE_PAD if s.positive_inside and not s.is_volume else band
            lo = np.maximum(s.bounds[0] - pad, region[0])
            hi = np.minimum(s.bounds[1] + pad, region[1])
            out[s.name] = None if np.any(hi - lo < 2 * spacing) else (lo, hi)
        return out

    # ---------------------------------------------------------------------- per structure
    def grid(self, name: str) -> DistanceGrid | None:
        """The distance grid of structure ``name`` (None when it has none)."""
        self.scenario.structure(name)
        return self.grids.get(name)

    def distance(self, name: str, points: np.ndarray, *, gradient: bool = False,
                 exact: bool = False):
        """Safe signed distance to one structure (positive on the allowed side), m.

        Parameters
        ----------
        name : str
        points : (n, 3) float, m, anatomy frame
        gradient : bool
            Also return d(distance)/d(point), (n, 3).
        exact : bool
            Skip the grid: exact mesh distance everywhere, not saturated.
        """
        p = _points(points)
        s = self.scenario.structure(name)
        if exact:
            return _exact(s, p, gradient, None)
        grid = self.grids.get(name)
        d = np.empty(len(p))
        g = np.zeros((len(p), 3)) if gradient else None
        inside = grid.contains(p) if grid is not None else np.zeros(len(p), bool)
        if inside.any():
            if gradient:
                d[inside], g[inside] = grid.interpolate(p[inside], gradient=True)
            else:
                d[inside] = grid.interpolate(p[inside])
        out = ~inside
        if out.any():
            po = p[out]
            lo, hi = s.bounds
            box_d = np.linalg.norm(po - np.clip(po, lo, hi), axis=1)
            far = box_d >= self.band
            sat = -self.band if s.positive_inside else self.band
            do = np.full(len(po), sat)
            go = np.zeros((len(po), 3))
            if (~far).any():
                if gradient:
                    do[~far], go[~far] = _exact(s, po[~far], gradient, self.band)
                elif s.is_volume:  # beyond the grid: the voxel staircase
                    sd = s.volume.staircase_distance(po[~far])[0]
                    do[~far] = np.clip(-sd if s.positive_inside else sd, -self.band, self.band)
                else:  # libigl's AABB tree: ~5x faster than trimesh for the same value
                    do[~far] = np.clip(exact_signed_distance(s, po[~far])[0], -self.band,
                                       self.band)
            d[out] = do
            if gradient:
                g[out] = go
        return (d, g) if gradient else d

    # --------------------------------------------------------------------------- per role
    def role_distance(self, role: str, points: np.ndarray, *, gradient: bool = False):
        """Safe signed distance for a role: max over free-space lumens (union), min over
        solids.

        Returns
        -------
        d : (n,) float, m
        which : (n,) int
            Index into ``scenario.with_role(role)`` of the structure that sets ``d``.
        grad : (n, 3) float, only when ``gradient``
        """
        p = _points(points)
        structs = self._role_structures(role)
        res = [self.distance(s.name, p, gradient=gradient) for s in structs]
        ds = np.stack([r[0] if gradient else r for r in res])
        which = np.argmax(ds, 0) if role == "free_space" else np.argmin(ds, 0)
        d = ds[which, np.arange(len(p))]
        gs = np.stack([r[1] for r in res]) if gradient else None
        g = gs[which, np.arange(len(p))] if gradient else None
        if role == "free_space":
            for lift in self.lifts:
                inside = lift.contains(p)
                if not inside.any():
                    continue
                if gradient:
                    lv, lg = lift.interpolate(p[inside], gradient=True)
                else:
                    lv = lift.interpolate(p[inside])
                up = lv > d[inside]
                idx = np.flatnonzero(inside)[up]
                d[idx] = lv[up]
                if gradient:
                    g[idx] = lg[up]
        return (d, which, g) if gradient else (d, which)

    def union_lift(self, points: np.ndarray) -> np.ndarray:
        """(n,) lower bound of the free-space union's safe distance (m) from the overlap
        lifts; -inf where no lift covers a point."""
        p = _points(points)
        out = np.full(len(p), -np.inf)
        for lift in self.lifts:
            inside = lift.contains(p)
            if inside.any():
                out[inside] = np.maximum(out[inside], lift.interpolate(p[inside]))
        return out

    def point_clearance(self, points: np.ndarray, radii) -> dict[str, PointClearance]:
        """Per-point gap and margin slack for every constraint role present.

        Parameters
        ----------
        points : (n, 3) float, m, anatomy frame
            Backbone points of the robot.
        radii : (n,) float or float, m
            Body radius at each point (shaft and outer 1.97 mm, inner 1.51 mm).
        """
        p = _points(points)
        r = np.broadcast_to(np.asarray(radii, float), (len(p),)) if np.ndim(radii) == 0 \
            else np.asarray(radii, float)
        if r.shape != (len(p),):
            raise InputError(f"radii must have shape ({len(p)},) or be a scalar, got "
                             f"{r.shape}")
        out = {}
        for role in CONSTRAINT_ROLES:
            structs = self.scenario.with_role(role)
            if not structs:
                continue
            gaps = np.stack([self.distance(s.name, p) - r for s in structs])
            margins = np.array([s.margin for s in structs])
            slacks = gaps - margins[:, None]
            pick = np.argmax(slacks, 0) if role == "free_space" else np.argmin(slacks, 0)
            cols = np.arange(len(p))
            gap, slack = gaps[pick, cols], slacks[pick, cols]
            if role == "free_space" and self.lifts:
                gap, slack = lift_union(gap, slack, self.union_lift(p) - r, margins[pick])
            out[role] = PointClearance(role, gap, slack, pick,
                                       tuple(s.name for s in structs))
        return out

    def body_clearance(self, points: np.ndarray, radii) -> BodyClearance:
        """Worst clearance of a robot body per role and where it occurs.

        Parameters
        ----------
        points : (n, 3) float, m, anatomy frame;  radii : (n,) float or float, m

        Returns
        -------
        BodyClearance
            ``roles[role]`` gives the minimum gap and minimum margin slack, the structure
            and the point index of each.
        """
        pcs = self.point_clearance(points, radii)
        roles = {}
        for role, pc in pcs.items():
            ig = int(np.argmin(pc.gap))
            isl = int(np.argmin(pc.slack))
            roles[role] = RoleClearance(role, float(pc.gap[ig]), pc.names[pc.structure[ig]], ig,
                                        float(pc.slack[isl]), pc.names[pc.structure[isl]], isl)
        return BodyClearance(roles)

    def _role_structures(self, role: str) -> tuple[Structure, ...]:
        structs = self.scenario.with_role(role)
        if not structs:
            raise InputError(f"scenario {self.scenario.name!r} has no {role!r} structure")
        return structs


def lift_union(gap: np.ndarray, slack: np.ndarray, lift_gap: np.ndarray,
               margin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Free-space gap and slack (n,) raised to the union's lower bound ``lift_gap`` (its
    ``d - r``) where that is larger; ``margin`` (n,) of the lumen each point is charged to."""
    up = lift_gap > gap
    return np.where(up, lift_gap, gap), np.where(up, lift_gap - margin, slack)


#: Lower-bound offset of the union's lattice transform, in grid spacings: the nearest node
#: marked outside is no farther than the boundary plus half a cell diagonal.
UNION_LIFT_SPACINGS = 0.8660254037844386
#: A lattice node counts as inside the union only when some lumen's resampled distance
#: exceeds this (grid spacings): twice half a cell diagonal, one for the trilinear error of
#: the resampled value and one for the distance to the nearest node. Every point outside the
#: union (however thin the tissue there) then has a node marked outside within half a cell
#: diagonal, so the lift stays a lower bound of the union's distance.
UNION_INSIDE_SPACINGS = 2 * UNION_LIFT_SPACINGS
UNION_VERSION = 2


def union_lifts(scenario: Scenario, grids: dict, *, spacing: float, band: float,
                cache=None) -> tuple[DistanceGrid, ...]:
    """Lower bounds of the free-space union's distance where lumens overlap.

    For every pair of lumens whose grid boxes overlap, over that overlap plus the band: the
    union's inside nodes (some lumen's grid value > :data:`UNION_INSIDE_SPACINGS` spacings) on
    the grid lattice, their Euclidean distance transform to the nearest other node (nodes
    beyond the context box count as outside: conservative), less
    :data:`UNION_LIFT_SPACINGS` spacings, clipped at the band. That never exceeds the union's
    true distance (also across tissue thinner than a cell: see UNION_INSIDE_SPACINGS), and
    exceeds the max of the lumens' distances where one lumen's wall is inside another. Cached like
    the structure grids (key: the lumens' content hashes and the box).

    Returns
    -------
    tuple of DistanceGrid (name ``"free_space union"``, ``positive_inside`` True)
    """
    from tacter_ctrl.anatomy.sdf import cached_build

    lumens = [s for s in scenario.with_role("free_space") if grids.get(s.name) is not None]
    if len(lumens) < 2:
        return ()
    region = np.asarray(scenario.clearance_region, float)
    out = []
    for a in range(len(lumens)):
        for b in range(a + 1, len(lumens)):
            ga, gb = grids[lumens[a].name], grids[lumens[b].name]
            lo = np.maximum(ga.origin, gb.origin)
            hi = np.minimum(ga.upper, gb.upper)
            if np.any(hi - lo < 2 * spacing):
                continue
            core_lo = np.maximum(lo - band, region[0])
            core_hi = np.minimum(hi + band, region[1])
            key = ":".join([s.content_hash for s in lumens] + [f"union{UNION_VERSION}"])

            def build(core_lo=core_lo, core_hi=core_hi):
                return _union_lift(lumens, grids, core_lo, core_hi, region, spacing, band)

            g, _ = cached_build("free_space union", key, core_lo, core_hi, build,
                                positive_inside=True, spacing=spacing, band=band, cache=cache)
            out.append(g)
    return tuple(out)


def _union_lift(lumens, grids, core_lo, core_hi, region, spacing, band) -> DistanceGrid:
    from scipy import ndimage

    from tacter_ctrl.anatomy.sdf import grid_box
    from tacter_ctrl.anatomy.voxel_sdf import _edt

    origin, shape = grid_box(core_lo, core_hi, spacing)
    pad = int(np.ceil(band / spacing)) + 1
    c_origin = np.maximum(origin - pad * spacing, region[0])
    c_origin = origin - np.round((origin - c_origin) / spacing) * spacing  # on the lattice
    off = np.round((origin - c_origin) / spacing).astype(int)
    c_upper = np.minimum(origin + spacing * (np.array(shape) - 1) + pad * spacing, region[1])
    c_shape = (np.floor((c_upper - c_origin) / spacing + 1e-9).astype(int) + 1)
    c_shape = np.maximum(c_shape, off + np.array(shape))
    dims = tuple(int(n) for n in c_shape)
    inside = np.zeros(dims, bool)
    for s in lumens:            # same spacing: each lumen's grid is a shift of this lattice
        g = grids[s.name]
        if np.any(g.upper < c_origin) or np.any(g.origin > c_origin + spacing * (c_shape - 1)):
            continue
        vals = ndimage.affine_transform(g.values, np.ones(3), offset=(c_origin - g.origin)
                                        / spacing, output_shape=dims, output=np.float32,
                                        order=1, mode="constant", cval=-band, prefilter=False)
        inside |= vals > UNION_INSIDE_SPACINGS * spacing
    e = _edt(np.pad(inside, 1), np.full(3, spacing))[1:-1, 1:-1, 1:-1]
    core = e[off[0]:off[0] + shape[0], off[1]:off[1] + shape[1], off[2]:off[2] + shape[2]]
    vals = np.where(core > 0, core - UNION_LIFT_SPACINGS * spacing, -band)
    return DistanceGrid("free_space union", origin, float(spacing),
                        np.clip(vals, -band, band).astype(np.float32), float(band), True)


def _points(points) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points must have shape (n, 3) in metres, got {p.shape}")
    return p


def structure_grid(s: Structure, lo: np.ndarray, hi: np.ndarray, *, spacing: float,
                   band: float, cache=None) -> tuple[DistanceGrid, bool]:
    """The cached distance grid of one structure over [lo, hi] (m): from its voxels for a
    label map (:mod:`~tacter_ctrl.anatomy.voxel_sdf`), from its mesh otherwise. Returns
    (grid, cache hit)."""
    if s.is_volume:
        from tacter_ctrl.anatomy.voxel_sdf import cached_voxel_grid

        return cached_voxel_grid(s.name, s.volume, lo, hi, positive_inside=s.positive_inside,
                                 spacing=spacing, band=band, cache=cache)
    return cached_grid(s.name, s.vertices, s.faces, s.content_hash, lo, hi,
                       positive_inside=s.positive_inside, spacing=spacing, band=band,
                       cache=cache)


def _exact(s: Structure, p: np.ndarray, gradient: bool, band: float | None):
    """Exact safe signed distance (and gradient) of points to structure ``s`` via trimesh
    (independent of the libigl code that builds the grids); a label map's via its voxel
    staircase (no finer truth exists than its voxels)."""
    sign = -1.0 if s.positive_inside else 1.0
    if s.is_volume:
        sd, closest = s.volume.staircase_distance(p)
        dist = np.abs(sd)
        outside_sign = np.sign(sd) + (sd == 0)
    else:
        import trimesh

        closest, dist, _ = trimesh.proximity.closest_point(s.mesh, p)
        outside_sign = np.where(inside_mesh(s.vertices, s.faces, p), -1.0, 1.0)
    d = sign * outside_sign * dist
    if band is not None:
        d = np.clip(d, -band, band)
    if not gradient:
        return d
    diff = p - closest
    n = np.linalg.norm(diff, axis=1, keepdims=True)
    g = np.where(n > 1e-12, diff / np.maximum(n, 1e-12), 0.0) * (sign * outside_sign)[:, None]
    if band is not None:
        g[np.abs(d) >= band] = 0.0
    return d, g


# ------------------------------------------------------------------ exact closest approaches
#: Largest error of a trilinear grid value against the exact distance, in grid spacings: the
#: distance is 1-Lipschitz, so a convex combination of the 8 corner values is within the
#: weighted corner distance of the point, at most half the cell diagonal (sqrt(3) / 2).
GRID_ERROR_SPACINGS = 0.8660254037844386 + 0.05
#: First batch of exact evaluations per structure (doubles every round).
_EXACT_BATCH = 256


@dataclass(frozen=True, eq=False)
class Approach:
    """Closest approach of a set of body points (a whole path) to one structure or role.

    Attributes
    ----------
    name : str
        Structure name (or the role's binding structure for a role entry).
    role : str
    gap : float, m
        Exact mesh distance ``d - r`` at the closest point: the minimum over *every* point
        given (all other points are proven farther by a lower bound), not a grid value.
    slack : float, m
        ``gap - margin`` of that structure.
    index : int
        Index of the closest point in the flat point array.
    body_point : (3,) float, m, anatomy frame
    surface_point : (3,) float, m, anatomy frame — closest point on the structure's mesh
        (for a free-space role: on the binding lumen's wall).
    exact_evaluations : int
        Points whose exact mesh distance was computed (the rest were pruned by bounds).
    lower_bound : bool
        False: ``gap`` is exact. True would mean only a bound is known (not produced here;
        kept so every consumer handles the flag).
    """

    name: str
    role: str
    gap: float
    slack: float
    index: int
    body_point: np.ndarray
    surface_point: np.ndarray
    exact_evaluations: int
    lower_bound: bool = False


def exact_signed_distance(structure: Structure, points: np.ndarray):
    """Exact safe signed distance (positive on the allowed side) of points to one structure's
    mesh, with the closest surface points (libigl AABB tree, winding-number sign).

    Parameters
    ----------
    structure : Structure
    points : (n, 3) float, m, anatomy frame

    Returns
    -------
    d : (n,) float, m;  closest : (n, 3) float, m
    """
    p = np.ascontiguousarray(_points(points))
    if not len(p):
        return np.zeros(0), np.zeros((0, 3))
    if structure.is_volume:
        sd, c = structure.volume.staircase_distance(p)
        return (-sd if structure.positive_inside else sd), c
    import igl

    v = np.ascontiguousarray(structure.vertices, dtype=float)
    f = np.ascontiguousarray(structure.faces, dtype=np.int64)
    s, _, c, _ = igl.signed_distance(p, v, f, igl.SIGNED_DISTANCE_TYPE_WINDING_NUMBER)
    sign = -1.0 if structure.positive_inside else 1.0
    return sign * np.asarray(s, float), np.asarray(c, float)


def _lower_bounds(field: ClearanceField, s: Structure, p: np.ndarray,
                  grid_d: np.ndarray | None) -> np.ndarray:
    """Lower bound of the exact safe distance of each point to ``s`` (m)."""
    d = field.distance(s.name, p) if grid_d is None else grid_d
    lb = d - GRID_ERROR_SPACINGS * field.spacing
    # saturated on the forbidden side (deep inside a solid, far outside a lumen): no bound
    lb = np.where(d <= -field.band + 1e-12, -np.inf, lb)
    if not s.positive_inside:  # outside its bounding box, a solid is no nearer than the box
        lo, hi = s.bounds
        box = np.linalg.norm(p - np.clip(p, lo, hi), axis=1)
        lb = np.where(box > 0.0, np.maximum(lb, box), lb)
    return lb


def _branch_and_bound(lb: np.ndarray, exact) -> tuple[float, int, int]:
    """Minimum of ``exact(idx)`` over all points, evaluating in increasing order of the lower
    bound ``lb`` until the next bound exceeds the best value. Returns (min, index, evals)."""
    order = np.argsort(lb, kind="stable")
    best, best_i, done, batch = np.inf, -1, 0, _EXACT_BATCH
    while done < len(order) and lb[order[done]] < best:
        idx = order[done:done + batch]
        vals = exact(idx)
        j = int(np.argmin(vals))
        if vals[j] < best:
            best, best_i = float(vals[j]), int(idx[j])
        done += len(idx)
        batch *= 2
    return best, best_i, done


def structure_approaches(field: ClearanceField, points: np.ndarray, radii: np.ndarray,
                         grid_distances: dict | None = None, roles=("wall", "critical"),
                         names=None) -> dict[str, Approach]:
    """Exact closest approach of a body path to every solid structure of ``roles``.

    The grid (plus a bound on its error) and the structure's bounding box give a lower bound
    of each point's distance; exact mesh distances are computed in increasing order of that
    bound until no remaining point can be closer. The result is the exact minimum over all
    points, whether or not the grid saturates there (the 5 mm band).

    Parameters
    ----------
    field : ClearanceField
    points : (m, 3) float, m, anatomy frame — every body point of every sample.
    radii : (m,) float, m — body radius at each point.
    grid_distances : dict name -> (m,) float or None — ``field.distance`` of the points if
        already computed.
    roles : iterable of str
    names : iterable of str or None — only these structures.

    Returns
    -------
    dict name -> Approach
    """
    p = _points(points)
    r = np.asarray(radii, float)
    if r.shape != (len(p),):
        raise InputError(f"radii must have shape ({len(p)},), got {r.shape}")
    out = {}
    if not len(p):
        return out
    for role in roles:
        for s in field.scenario.with_role(role):
            if s.positive_inside or (names is not None and s.name not in names):
                continue
            gd = None if grid_distances is None else grid_distances.get(s.name)
            lb = _lower_bounds(field, s, p, gd) - r
            cache: dict = {}

            def exact(idx, s=s, cache=cache):
                d, c = exact_signed_distance(s, p[idx])
                for i, ci in zip(idx, c, strict=True):
                    cache[int(i)] = ci
                return d - r[idx]

            gap, i, n = _branch_and_bound(lb, exact)
            out[s.name] = Approach(s.name, role, gap, gap - s.margin, i, p[i].copy(),
                                   cache[i], n)
    return out


def free_space_approach(field: ClearanceField, points: np.ndarray, radii: np.ndarray,
                        grid_distances: dict | None = None) -> Approach | None:
    """Exact smallest free-space slack of a body path: per point the best lumen
    (``max_l d_l - r - margin_l``, as :meth:`ClearanceField.point_clearance`), minimum over
    the points by the same bound-and-prune as :func:`structure_approaches`. ``gap`` is that
    point's ``d - r`` to its binding lumen. None without free-space structures."""
    p = _points(points)
    r = np.asarray(radii, float)
    lumens = field.scenario.with_role("free_space")
    if not lumens or not len(p):
        return None
    lbs = []
    for s in lumens:
        gd = None if grid_distances is None else grid_distances.get(s.name)
        lbs.append(_lower_bounds(field, s, p, gd) - s.margin)
    lb = np.max(lbs, axis=0) - r
    info: dict = {}

    margins = np.array([s.margin for s in lumens])

    def exact(idx):
        ds, cs = zip(*(exact_signed_distance(s, p[idx]) for s in lumens), strict=True)
        sl = np.stack(ds) - margins[:, None]
        pick = np.argmax(sl, 0)
        cols = np.arange(len(idx))
        d = np.stack(ds)[pick, cols]
        best = sl[pick, cols]
        if field.lifts:  # the union's own distance where lumens overlap (a lower bound)
            lift = field.union_lift(p[idx])
            up = lift - margins[pick] > best
            d = np.where(up, lift, d)
            best = np.where(up, lift - margins[pick], best)
        for j, i in enumerate(idx):
            info[int(i)] = (int(pick[j]), cs[pick[j]][j], d[j])
        return best - r[idx]

    slack, i, n = _branch_and_bound(lb, exact)
    k, c, d = info[i]
    return Approach(lumens[k].name, "free_space", float(d - r[i]), slack, i, p[i].copy(), c, n)


def role_minima(approaches: dict[str, Approach], free: Approach | None) -> dict[str, Approach]:
    """Per role, the structure approach with the smallest gap (free space: ``free``)."""
    out: dict = {}
    if free is not None:
        out["free_space"] = free
    for a in approaches.values():
        if a.role not in out or a.gap < out[a.role].gap:
            out[a.role] = a
    return out


# ------------------------------------------------------------------ parallel cache warm-up
_WARM_SCENARIOS: dict = {}


def _warm_one(job: tuple[str, str, float, float]) -> tuple[str, str, float, bool]:
    """Build one structure's grid into the cache (a pool worker's task)."""
    from tacter_ctrl.anatomy.scenario import load_scenario

    path, name, spacing, band = job
    sc = _WARM_SCENARIOS.get(path)
    if sc is None:
        sc = _WARM_SCENARIOS[path] = load_scenario(path)
    s = sc.structure(name)
    lo, hi = ClearanceField.grid_boxes(sc, spacing=spacing, band=band)[name]
    t0 = time.perf_counter()
    _, hit = structure_grid(s, lo, hi, spacing=spacing, band=band)
    return path, name, time.perf_counter() - t0, hit


def warm_cache(scenario_paths, *, workers: int = 2, spacing: float = DEFAULT_SPACING,
               band: float = DEFAULT_BAND) -> dict:
    """Build every distance grid of the scenarios into the on-disk cache, one structure per
    task on ``workers`` processes, largest first (so that later :meth:`ClearanceField.build`
    calls only load). Returns {(path, structure): seconds}.

    Parameters
    ----------
    scenario_paths : iterable of str or Path
    workers : int — processes (1: in this process).
    """
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    from tacter_ctrl.anatomy.scenario import load_scenario

    jobs = []
    for p in dict.fromkeys(str(x) for x in scenario_paths):
        sc = load_scenario(p)
        for name, box in ClearanceField.grid_boxes(sc, spacing=spacing, band=band).items():
            if box is not None:
                jobs.append((float(np.prod(box[1] - box[0])), (p, name, spacing, band)))
    jobs = [j for _, j in sorted(jobs, key=lambda t: -t[0])]
    if workers <= 1:
        done = [_warm_one(j) for j in jobs]
    else:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as ex:
            done = list(ex.map(_warm_one, jobs))
    return {(p, n): sec for p, n, sec, _ in done}

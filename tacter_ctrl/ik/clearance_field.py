"""Differentiable distance fields for clearance constraints (CasADi interpolants).

The hook takes plain arrays so that it does not depend on the anatomy package's classes:
any object with ``origin`` (3,), ``spacing`` (scalar or (3,)) and ``values`` (nx, ny, nz)
works through :func:`field_from_grid` (e.g. ``tacter_ctrl.anatomy.sdf.DistanceGrid``).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from tacter_ctrl.errors import InputError

METHODS = ("linear", "bspline")


def distance_field(values, origin=None, spacing=None, axes=None, method: str = "linear",
                   name: str = "distance") -> ca.Function:
    """CasADi function ``d(p) -> (1,)`` interpolating a distance grid.

    Parameters
    ----------
    values : (nx, ny, nz) float, m
        Signed distance at the grid nodes, positive in free space (where the robot may be),
        negative inside obstacles. Node (i, j, k) sits at ``origin + spacing * (i, j, k)``
        (or at ``(axes[0][i], axes[1][j], axes[2][k])``).
    origin : (3,) float, m, anatomy frame
    spacing : float or (3,) float, m
    axes : three 1-D increasing arrays, m — instead of ``origin`` / ``spacing``.
    method : {'linear', 'bspline'}
        'linear' (trilinear, exact on the grid, piecewise constant gradient) or 'bspline'
        (cubic, smooth gradient, costlier to build on large grids).

    Returns
    -------
    casadi.Function
        ``d(p)`` with p (3,) m, anatomy frame; differentiable by AD (IPOPT uses it as a
        constraint). Outside the grid CasADi extrapolates: make the grid cover the workspace.

    Raises
    ------
    InputError
        Wrong shapes, non-finite values, non-positive spacing, fewer than 2 nodes per axis,
        unknown method.
    """
    if method not in METHODS:
        raise InputError(f"method: unknown {method!r}; use {' or '.join(METHODS)}")
    vals = np.asarray(values, dtype=float)
    if vals.ndim != 3 or min(vals.shape) < 2:
        raise InputError(f"values: expected a (nx, ny, nz) grid with >= 2 nodes per axis, got "
                         f"shape {vals.shape}")
    if not np.all(np.isfinite(vals)):
        raise InputError("values: distance grid must be finite (saturate far values)")
    if axes is None:
        if origin is None or spacing is None:
            raise InputError("distance_field: give origin and spacing, or axes")
        o = np.asarray(origin, dtype=float)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise InputError(f"origin: expected 3 finite values (m), got {np.shape(origin)}")
        h = np.broadcast_to(np.asarray(spacing, dtype=float), (3,))
        if not np.all(np.isfinite(h)) or np.any(h <= 0):
            raise InputError(f"spacing: must be > 0 m, got {np.asarray(spacing).tolist()}")
        axes = [o[a] + h[a] * np.arange(vals.shape[a]) for a in range(3)]
    else:
        if origin is not None or spacing is not None:
            raise InputError("distance_field: give either axes or origin/spacing, not both")
        if len(axes) != 3:
            raise InputError(f"axes: expected three 1-D arrays, got {len(axes)}")
        axes = [np.asarray(a, dtype=float) for a in axes]
        for a, ax in enumerate(axes):
            if ax.ndim != 1 or len(ax) != vals.shape[a] or np.any(np.diff(ax) <= 0):
                raise InputError(f"axes[{a}]: expected {vals.shape[a]} increasing values")
    grid = [list(map(float, ax)) for ax in axes]
    interp = ca.interpolant(name, method, grid, vals.ravel(order="F").tolist())
    p = ca.MX.sym("p", 3)
    return ca.Function(name + "_field", [p], [interp(p)], ["p"], ["d"])


def field_from_grid(grid, method: str = "linear") -> ca.Function:
    """:func:`distance_field` of any object with ``origin``, ``spacing`` and ``values``."""
    for attr in ("origin", "spacing", "values"):
        if not hasattr(grid, attr):
            raise InputError(f"grid: missing attribute {attr!r} (need origin, spacing, values)")
    return distance_field(grid.values, grid.origin, grid.spacing, method=method,
                          name=str(getattr(grid, "name", "distance")).replace(" ", "_") or "d")


def sphere_grid(centre, radius: float, lo, hi, spacing: float):
    """Synthetic obstacle: the signed distance to a sphere on a box grid (tests, examples).

    Returns ``(origin (3,), spacing, values (nx, ny, nz))``, positive outside the sphere.
    """
    lo, hi, c = (np.asarray(v, dtype=float) for v in (lo, hi, centre))
    n = np.maximum(np.ceil((hi - lo) / spacing).astype(int) + 1, 2)
    ax = [lo[a] + spacing * np.arange(n[a]) for a in range(3)]
    X, Y, Z = np.meshgrid(*ax, indexing="ij")
    values = np.sqrt((X - c[0]) ** 2 + (Y - c[1]) ** 2 + (Z - c[2]) ** 2) - radius
    return lo, float(spacing), values

"""Anatomy clearance benchmark: grid vs exact (trimesh) query throughput, grid build times,
and the exact distance's sign: pseudonormal (used on watertight meshes) vs winding number.

Run: ``python benchmarks/bench_anatomy.py [scenario]`` (default ``typical``). Builds grids
into a temporary cache (cold build), then prints medians of repeated queries.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time

import numpy as np

from tacter_ctrl.anatomy import ClearanceField, load_scenario, shipped_scenario
from tacter_ctrl.anatomy.clearance import OUTER_RADIUS


def _median_rate(fn, n, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return n / statistics.median(times)


def main(name: str = "typical") -> None:
    sc = load_scenario(shipped_scenario(name))
    with tempfile.TemporaryDirectory() as cache:
        field = ClearanceField.build(sc, cache=cache)
        print(f"scenario {name}: grid build time per structure (cold, 0.25 mm, band 5 mm)")
        for s, sec in field.build_seconds.items():
            g = field.grids[s]
            print(f"  {s:22s} {g.shape!s:18s} {g.values.size / 1e6:5.1f} M nodes {sec:6.2f} s")
        builds = list(field.build_seconds.values())
        print(f"  median {statistics.median(builds):.2f} s, total {sum(builds):.1f} s")
        t = time.perf_counter()
        ClearanceField.build(sc, cache=cache)
        print(f"  reload all from cache: {time.perf_counter() - t:.2f} s")

        rng = np.random.default_rng(0)
        s = "nasal_cavity"
        grid = field.grids[s]
        pts = rng.uniform(grid.origin, grid.upper, (1_000_000, 3))
        grid_rate = _median_rate(lambda: field.distance(s, pts), len(pts), 5)
        few = pts[:20_000]
        exact_rate = _median_rate(lambda: field.distance(s, few, exact=True), len(few), 3)
        print(f"clearance query, one structure ({s}):")
        print(f"  grid   {grid_rate:12.3e} points/s (median of 5, 1e6 points)")
        print(f"  exact  {exact_rate:12.3e} points/s (median of 3, 2e4 points, trimesh)")
        print(f"  ratio  {grid_rate / exact_rate:12.1f}x")
        sign_types(sc)
        e = sc.entry
        body = e.point + np.linspace(-25e-3, 70e-3, 100)[:, None] * e.direction
        nb = 200
        bodies = np.tile(body, (nb, 1))
        body_rate = _median_rate(lambda: field.body_clearance(bodies, OUTER_RADIUS),
                                 len(bodies), 5)
        print(f"body clearance, all {len(sc.structures)} structures, 3 roles: "
              f"{body_rate:.3e} points/s ({body_rate / len(body):.0f} 100-point bodies/s)")


def sign_types(sc, n: int = 200_000) -> None:
    """Exact signed distance with the pseudonormal sign vs the winding number (baseline)."""
    import igl

    s = max(sc.structures, key=lambda st: len(st.faces))
    v = np.ascontiguousarray(s.vertices, float)
    f = np.ascontiguousarray(s.faces, np.int64)
    pts = np.random.default_rng(1).uniform(s.bounds[0] - 5e-3, s.bounds[1] + 5e-3, (n, 3))
    rates = {}
    for name, kind in (("winding number", igl.SIGNED_DISTANCE_TYPE_WINDING_NUMBER),
                       ("pseudonormal", igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)):
        rates[name] = _median_rate(lambda kind=kind: igl.signed_distance(pts, v, f,
                                                                         sign_type=kind), n, 3)
    print(f"exact signed distance, {s.name} ({len(f)} faces, median of 3, {n:.0e} points):")
    for name, r in rates.items():
        print(f"  {name:15s} {r:12.3e} points/s")
    print(f"  ratio          {rates['pseudonormal'] / rates['winding number']:12.2f}x")


if __name__ == "__main__":
    main(*sys.argv[1:])

"""Anatomy clearance benchmark: grid vs exact (trimesh) query throughput, grid build times,
and the exact distance's sign: pseudonormal (used on watertight meshes) vs winding number.

Run: ``python benchmarks/bench_anatomy.py [scenario]`` (default ``typical``). Builds grids
into a temporary cache (cold build), then prints medians of repeated queries.

``python benchmarks/bench_anatomy.py --label-map N [M]`` (issue 18): a synthetic NIfTI label
map of N^3 voxels (0.3 mm) with a convoluted airway (a helical tube with side branches) and a
bone wall: cold load + distance grids through the voxel-native path; cached reloads (load +
grids from the cache) with the label memo (no voxels read) against the baseline that reads the
voxels (memo cleared before each run), medians of 5 and their ratio, in this process and in
fresh processes (as ``tacter plan`` starts); then the same scene on an M^3 map (default 160;
0 skips it, the mesh path takes minutes) through both the voxel path and the old mesh path
(marching cubes + mesh grid), medians of 3 and their ratio, in this process.

``python benchmarks/bench_anatomy.py --mesh-faces F`` (issue 18's mesh target, "a 450k-face
airway ready in <= 60 s"): the same convoluted airway as a watertight mesh of about F faces
(marching cubes of the label map at the resolution that gives them), a mesh scenario: cold
load + grids (pseudonormal sign on the closed mesh), then cached reloads, median of 5, against
the cold build in the same process.
"""

from __future__ import annotations

import os
import shutil
import statistics
import subprocess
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


def convoluted_label_map(n: int, voxel_mm: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """(n, n, n) int16 labels (1 airway, 2 bone) and the voxel -> mm affine: a helical tube
    of 4 mm radius winding three times along z, with two side lumens, inside a bone shell."""
    ax = (np.arange(n, dtype=np.float32) - n / 2) * voxel_mm
    x, y, z = np.meshgrid(ax, ax, ax, indexing="ij", sparse=True)
    half = n * voxel_mm / 2
    t = z / half * 3 * np.pi
    rad = 0.35 * half
    tube = (x - rad * np.cos(t)) ** 2 + (y - rad * np.sin(t)) ** 2 < 16.0
    side = ((x - rad) ** 2 + z ** 2 < 9.0) & (np.abs(y) < 0.6 * half)
    side |= (y ** 2 + (z - 0.4 * half) ** 2 < 6.0) & (np.abs(x) < 0.6 * half)
    air = tube | side
    lab = np.zeros((n, n, n), np.int16)
    shell = (x ** 2 + y ** 2 < (0.8 * half) ** 2) & (np.abs(z) < 0.95 * half)
    lab[shell & ~air] = 2
    lab[air] = 1
    aff = np.diag([voxel_mm, voxel_mm, voxel_mm, 1.0])
    aff[:3, 3] = -half
    return lab, aff


def _label_scenario(folder, n: int):
    import nibabel as nib
    import yaml

    lab, aff = convoluted_label_map(n)
    nib.save(nib.Nifti1Image(lab, aff), str(folder / "map.nii"))
    half = n * 0.3 / 2
    rad = 0.35 * half
    doc = {"name": f"labelmap{n}", "units": "mm", "label_maps": {"m": {"file": "map.nii"}},
           "structures": [{"name": "airway", "role": "free_space", "label_map": "m",
                           "label": 1},
                          {"name": "bone", "role": "wall", "label_map": "m", "label": 2}],
           "entry": {"point_mm": [rad, 0.0, 0.0], "direction": [0, 0, 1],
                     "roll_reference": [1, 0, 0]},
           "targets": [{"name": "goal", "point_mm": [rad, 0.0, 1.0]}]}
    (folder / "scenario.yaml").write_text(yaml.safe_dump(doc))
    return folder / "scenario.yaml"


def _mesh_path_field(sc, cache):
    """The pre-issue-18 path: marching cubes of each label, mesh grids."""
    import dataclasses

    from tacter_ctrl.anatomy.scenario import Structure

    structs = []
    for s in sc.structures:
        v, f = s.volume.surface(cache=False)
        structs.append(Structure(s.name, s.role, s.margin, v, f, s.source))
    return ClearanceField.build(dataclasses.replace(sc, structures=tuple(structs)), cache=cache)


#: A fresh process's cached reload: load + grids, seconds (interpreter start-up not counted).
_CHILD = """
import sys, time
t0 = time.perf_counter()
from tacter_ctrl.anatomy import ClearanceField, load_scenario
t1 = time.perf_counter()
f = ClearanceField.build(load_scenario(sys.argv[1]), cache=sys.argv[2])
assert all(f.cache_hits.values())
print(time.perf_counter() - t1, t1 - t0)
"""


def cached_reloads(path, cache, memo, repeats: int = 5) -> None:
    """Cached reload (load + grids from the cache) with the label memo against the baseline
    that reads the voxels (the memo folder ``memo`` cleared first), alternating, medians of
    ``repeats``: in this process, then in fresh processes."""
    def reload():
        t = time.perf_counter()
        f = ClearanceField.build(load_scenario(path), cache=cache)
        if not all(f.cache_hits.values()):
            raise RuntimeError("grid cache missed on a reload")
        return time.perf_counter() - t

    def child():
        out = subprocess.run([sys.executable, "-c", _CHILD, str(path), str(cache)],
                             check=True, capture_output=True, text=True).stdout.split()
        return float(out[0]), float(out[1])

    for where, run in (("this process", reload), ("fresh processes", child)):
        base, memo_t, imports = [], [], []
        for _ in range(repeats):
            shutil.rmtree(memo, ignore_errors=True)
            r = run()
            base.append(r[0] if isinstance(r, tuple) else r)
            r = run()
            memo_t.append(r[0] if isinstance(r, tuple) else r)
            if isinstance(r, tuple):
                imports.append(r[1])
        mb, mm = statistics.median(base), statistics.median(memo_t)
        extra = (f" (+ imports {statistics.median(imports):.2f} s)" if imports else "")
        print(f"  cached reload (load + grids), {where}, median of {repeats}: voxels read "
              f"{mb:.2f} s, label memo {mm:.2f} s{extra}, ratio {mb / mm:.1f}x")


def cold_build(path, cache, what: str) -> float:
    """Load the scenario and build its grids into the empty ``cache``; print the times and
    return load + grids, s."""
    t = time.perf_counter()
    sc = load_scenario(path)
    t_load = time.perf_counter() - t
    t = time.perf_counter()
    field = ClearanceField.build(sc, cache=cache)
    t_build = time.perf_counter() - t
    print(f"{what}: load {t_load:.2f} s, grids {t_build:.2f} s (" + ", ".join(
        f"{k} {v:.1f} s {field.grids[k].values.size / 1e6:.0f} M nodes"
        for k, v in field.build_seconds.items()) + f"): ready {t_load + t_build:.1f} s")
    return t_load + t_build


def label_map_bench(n: int = 500, m: int = 160) -> None:
    """Voxel-native distance fields of a label map: cold, cached, and vs the mesh path."""
    import pathlib

    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        # label memos (and any default-cache use) in this run's folder
        os.environ["TACTER_CACHE_DIR"] = str(tmp / "tacter-cache")
        path = _label_scenario(tmp, n)
        cache = tmp / "cache"
        cold_build(path, cache, f"label map {n}^3 (0.3 mm voxels, airway + bone)")
        cached_reloads(path, cache, tmp / "tacter-cache" / "labels")
        if m <= 0:
            return
        small = tmp / "small"
        small.mkdir()
        path = _label_scenario(small, m)
        load_scenario(path)
        vox, mesh = [], []
        for _ in range(3):
            t = time.perf_counter()
            ClearanceField.build(load_scenario(path), cache=False)
            vox.append(time.perf_counter() - t)
            t = time.perf_counter()
            _mesh_path_field(load_scenario(path), cache=False)
            mesh.append(time.perf_counter() - t)
        mv, mm = statistics.median(vox), statistics.median(mesh)
        print(f"label map {m}^3, load + grids, median of 3: voxel-native {mv:.2f} s, mesh path "
              f"{mm:.2f} s, ratio {mm / mv:.1f}x")


#: Side of the mesh airway's box, mm.
BOX_MM = 100.0


def mesh_airway_bench(faces: int = 450_000) -> None:
    """A watertight airway mesh of about ``faces`` faces: cold and cached load + grids."""
    import pathlib

    import trimesh
    import yaml
    from skimage.measure import marching_cubes

    # marching cubes of the airway: faces grow as n^2 (about 1.46 n^2 for this airway); a
    # 100 mm box, about a nasal airway's length (its grids cover that box)
    def airway(n):
        lab, aff = convoluted_label_map(n, voxel_mm=BOX_MM / n)
        v, f, _, _ = marching_cubes(np.pad(lab == 1, 1).astype(np.float32), 0.5)
        return (v - 1.0) * aff[0, 0] + aff[:3, 3], f

    n = int(round((faces / 1.46) ** 0.5))
    v, f = airway(n)
    if abs(len(f) / faces - 1.0) > 0.05:        # one correction: faces grow as n^2
        v, f = airway(int(round(n * (faces / len(f)) ** 0.5)))
    mesh = trimesh.Trimesh(v, f[:, ::-1], process=True)
    if mesh.volume < 0:
        mesh.invert()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        os.environ["TACTER_CACHE_DIR"] = str(tmp / "tacter-cache")
        mesh.export(tmp / "airway.ply")
        half = BOX_MM / 2
        rad = 0.35 * half
        doc = {"name": "mesh_airway", "units": "mm",
               "structures": [{"name": "airway", "role": "free_space", "mesh": "airway.ply"}],
               "entry": {"point_mm": [rad, 0.0, 0.0], "direction": [0, 0, 1],
                         "roll_reference": [1, 0, 0]},
               "targets": [{"name": "goal", "point_mm": [rad, 0.0, 1.0]}]}
        path = tmp / "scenario.yaml"
        path.write_text(yaml.safe_dump(doc))
        cache = tmp / "cache"
        ready = cold_build(path, cache, f"airway mesh {len(mesh.faces)} faces (watertight "
                           f"{mesh.is_watertight}, {half * 2:.0f} mm box)")
        times = []
        for _ in range(5):
            t = time.perf_counter()
            f2 = ClearanceField.build(load_scenario(path), cache=cache)
            times.append(time.perf_counter() - t)
            if not all(f2.cache_hits.values()):
                raise RuntimeError("grid cache missed on a reload")
        mc = statistics.median(times)
        print(f"  cached reload (load + grids), this process, median of 5: {mc:.2f} s; cold "
              f"{ready:.1f} s, ratio {ready / mc:.1f}x")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--mesh-faces"]:
        mesh_airway_bench(*(int(a) for a in sys.argv[2:]))
    elif sys.argv[1:2] == ["--label-map"]:
        label_map_bench(*(int(a) for a in sys.argv[2:]))
    else:
        main(*sys.argv[1:])

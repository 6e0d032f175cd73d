"""Reachable tip set over the actuation range: samples, the paper's in-plane sweep, plots.

Sampling is exact forward kinematics (the closed form, no load) evaluated in one vectorised
CasADi call, and keeps only configurations within every limit (tensions, one tendon per
antagonistic pair, translations, strokes). Matplotlib is imported only to plot.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tacter_ctrl.errors import InputError
from tacter_ctrl.ik.problem import coordinates
from tacter_ctrl.model import TactModel
from tacter_ctrl.model.actuation import make_actuation_arrays, pack, unpack_slices
from tacter_ctrl.plans.coordinates import file_key


@dataclass(frozen=True)
class WorkspaceSamples:
    """Tip positions of sampled configurations.

    Attributes
    ----------
    points : (n, 3) float, m, base frame
    values : (n, k) float — coordinate values (SI: N, m, rad) of each sample.
    names : (k,) str — coordinate names (see :mod:`tacter_ctrl.ik.problem`).
    """

    points: np.ndarray
    values: np.ndarray
    names: tuple[str, ...]


def _inner_coordinates(model: TactModel):
    """Coordinates sampled besides base roll: tensions/pairs, translations, free rotations."""
    out = []
    for c in coordinates(model.robot):
        if c.kind in ("tension", "pair", "translation") or (c.kind == "rotation" and
                                                            c.hi > c.lo):
            out.append(c)
    return out


def evaluate(model: TactModel, coords, values: np.ndarray, roll: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """Tip positions and strokes of many configurations.

    Parameters
    ----------
    coords : sequence of Coordinate; values : (n, len(coords)) SI; roll : (n,) rad or None.

    Returns
    -------
    points : (n, 3) m, base frame; strokes : (n, n_t) m.
    """
    robot = model.robot
    n = len(values)
    n_t, n_tubes = len(robot.tendons), len(robot.tubes)
    base = pack(make_actuation_arrays(np.zeros(n_t), np.zeros(n_tubes), np.zeros(n_tubes)))
    Q = np.repeat(base[:, None], n, axis=1)
    for k, c in enumerate(coords):
        if c.kind == "pair":
            Q[c.indices[0]] = np.maximum(values[:, k], 0.0)
            Q[c.indices[1]] = np.maximum(-values[:, k], 0.0)
        else:
            Q[c.indices[0]] = values[:, k]
    if roll is not None:
        Q[unpack_slices(n_t, n_tubes)["base"].start + 1] = roll
    act = make_actuation_arrays(np.zeros(n_t), Q[n_t:n_t + n_tubes, 0], np.zeros(n_tubes))
    f = model.closed_form_function(model.topology(act)).map(n)
    p, _, s = f(Q)
    return np.asarray(p).T, np.asarray(s).T


def sample_workspace(model: TactModel, n: int = 20000, rolls: int = 0, seed: int = 0
                     ) -> WorkspaceSamples:
    """Uniform random samples of the actuation range within every limit.

    Parameters
    ----------
    n : int — configurations drawn (those over a stroke limit are dropped).
    rolls : int — 0: base roll 0 (the bending plane x-z); > 0: also a uniform base roll in
        [-pi, pi] per sample (the 3D workspace).
    seed : int — generator seed.
    """
    if n < 1:
        raise InputError(f"n: must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    coords = _inner_coordinates(model)
    vals = np.stack([rng.uniform(c.lo, c.hi, n) for c in coords], axis=1)
    roll = rng.uniform(-math.pi, math.pi, n) if rolls else None
    pts, strokes = evaluate(model, coords, vals, roll)
    ok = np.all(strokes <= np.array([td.max_stroke for td in model.robot.tendons]), axis=1)
    names = tuple(c.name for c in coords) + (("base_roll",) if rolls else ())
    if roll is not None:
        vals = np.concatenate([vals, roll[:, None]], axis=1)
    return WorkspaceSamples(pts[ok], vals[ok], names)


def random_configurations(model: TactModel, n: int, seed: int, max_tension: float = 7.7,
                          max_translation: float = 0.03) -> list:
    """``n`` seeded random unloaded configurations within the stroke limits, as
    ``(actuation, FKResult)`` pairs: outer tension and one inner tendon (left or right) each
    uniform in [0, ``max_tension``] N, inner translation uniform in [0, ``max_translation``] m,
    base roll uniform in [-pi, pi]. Samples past a tendon's ``max_stroke`` are redrawn
    (reachable IK targets for tests and benchmarks)."""
    rng = np.random.default_rng(seed)
    max_stroke = np.array([td.max_stroke for td in model.robot.tendons])
    out: list = []
    while len(out) < n:
        side = "inner_left" if rng.random() < 0.5 else "inner_right"
        act = model.actuation(tensions={"outer": rng.uniform(0, max_tension),
                                        side: rng.uniform(0, max_tension)},
                              translations={"inner": rng.uniform(0, max_translation)},
                              base_roll=rng.uniform(-math.pi, math.pi))
        fk = model.solve(act, nodes=False)
        if np.all(fk.tendon_strokes <= max_stroke):
            out.append((act, fk))
    return out


def in_plane_sweep(model: TactModel, steps: int = 40) -> dict[str, np.ndarray]:
    """The paper's Fig. 6(e) sequence in the bending plane (roll 0), as tip paths (m).

    Outer tendon 0 -> max with the inner robot retracted; then the inner robot translated
    over its range; then each inner tendon of the first antagonistic pair 0 -> max (both
    ways). Each stage stops where a stroke limit would be passed. Returns stage name ->
    (k, 3) tip positions.
    """
    coords = _inner_coordinates(model)
    kinds = [c.kind for c in coords]
    max_stroke = np.array([td.max_stroke for td in model.robot.tendons])
    cur = np.array([min(max(0.0, c.lo), c.hi) for c in coords])
    stages = {}

    def run(name, k, stop):
        nonlocal cur
        vals = np.repeat(cur[None, :], steps + 1, axis=0)
        vals[:, k] = np.linspace(cur[k], stop, steps + 1)
        pts, s = evaluate(model, coords, vals)
        ok = np.all(s <= max_stroke, axis=1)
        last = int(np.argmin(ok)) if not ok.all() else steps + 1
        last = max(last, 1)
        stages[name] = pts[:last]
        return vals[last - 1]

    outer = [k for k, kd in enumerate(kinds) if kd == "tension"]
    if outer:
        cur = run("outer bend", outer[0], coords[outer[0]].hi)
    for k in [k for k, kd in enumerate(kinds) if kd == "translation"]:
        cur = run(f"translate {coords[k].parts[0]}", k, coords[k].hi)
    pairs = [k for k, kd in enumerate(kinds) if kd == "pair"]
    if pairs:
        k = pairs[0]
        names = coords[k].parts
        keep = cur.copy()
        run(f"bend {names[0]}", k, coords[k].hi)
        cur = keep
        run(f"bend {names[1]}", k, coords[k].lo)
    return stages


def write_workspace(model: TactModel, out_dir, n: int = 20000, seed: int = 0) -> list[Path]:
    """Write ``workspace_points.csv`` (mm, N, deg), ``workspace_plane.png`` and
    ``workspace_3d.png`` into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plane = sample_workspace(model, n=n, seed=seed)
    space = sample_workspace(model, n=n, rolls=1, seed=seed + 1)
    paths = [out / "workspace_points.csv", out / "workspace_plane.png", out / "workspace_3d.png"]

    def header(names):  # the plan file's column keys (name + unit suffix)
        return [file_key(nm)[0] for nm in names]

    def unit(names):
        return np.array([file_key(nm)[1] for nm in names])

    with open(paths[0], "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["set", "x_mm", "y_mm", "z_mm"] + header(space.names))
        for label, smp in (("plane", plane), ("roll", space)):
            u = unit(smp.names)
            for p, v in zip(smp.points, smp.values, strict=True):
                vals = list(v * u) + ([0.0] if len(v) < len(space.names) else [])
                w.writerow([label] + [f"{x:.6f}" for x in p * 1e3] + [f"{x:.6f}" for x in vals])
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.scatter(plane.points[:, 0] * 1e3, plane.points[:, 2] * 1e3, s=1, c="0.8",
               label="reachable (sampled)")
    for name, pts in in_plane_sweep(model).items():
        ax.plot(pts[:, 0] * 1e3, pts[:, 2] * 1e3, lw=2, label=name)
    ax.set_xlabel("x (mm, toward the outer tendon)")
    ax.set_ylabel("z (mm, along the shaft)")
    ax.set_aspect("equal")
    ax.set_title(f"{model.robot.name}: in-plane workspace (base roll 0)")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(paths[1], dpi=120)
    plt.close(fig)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    p = space.points * 1e3
    ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=1, c=p[:, 2], cmap="viridis")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title(f"{model.robot.name}: workspace with base roll")
    fig.tight_layout()
    fig.savefig(paths[2], dpi=120)
    plt.close(fig)
    return paths

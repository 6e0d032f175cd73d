"""IK benchmark: IPOPT/CasADi solver vs a scipy least_squares baseline, same targets.

Run as ``python benchmarks/bench_ik.py [--targets N] [--seed S]``. Targets are the tips of
seeded random configurations within every limit (tensions 0..max with one inner tendon
loaded, translation 0..30 mm, base roll in [-pi, pi], strokes within max_stroke).

Baseline: ``scipy.optimize.least_squares`` (trust-region reflective, 2-point finite
differences, box bounds) on the tip residual in mm over the same forward model
(``TactModel.solve(..., nodes=False)``), on the same free coordinates (outer tension, signed
inner tension, translation, base roll) and from the same starts as the IK solver's seed table
(up to 4, stopping at the first success). It has no stroke constraint (box bounds only), so
its successes are counted only within the stroke limits. Success for both: FK tip within
1 um of the target and every limit satisfied. Setup (building the NLPs and the seed table)
is done once before timing and reported apart.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scipy.optimize import least_squares

from tacter_ctrl.ik import IKProblem, IKSolver
from tacter_ctrl.ik.problem import resolve
from tacter_ctrl.ik.workspace import random_configurations
from tacter_ctrl.model import TactModel
from tacter_ctrl.robot_file import load_robot

TOL = 1e-6  # m


def targets(model, n, seed):
    return [fk.tip_position for _, fk in random_configurations(model, n, seed)]


def baseline(model, solver, target):
    """least_squares from the IK's seed starts; returns (success, nfev)."""
    robot = model.robot
    prob = IKProblem(target=target, free=("tensions", "translations", "base_roll"))
    layout = resolve(robot, prob)
    coords = layout.free_coordinates
    lo = np.array([c.lo for c in coords])
    hi = np.array([c.hi for c in coords])
    scale = np.array([c.scale for c in coords])
    max_stroke = np.array([td.max_stroke for td in robot.tendons])
    nfev = 0

    def act_of(z):
        q = layout.q_from_free(z * scale)
        return solver._actuation(q, layout, prob)

    def resid(z):
        return (model.solve(act_of(z), nodes=False).tip_position - target) * 1e3

    for seed, _ in solver._seeds(prob, layout, lo, hi)[:4]:
        z0 = np.clip(seed.z, lo, hi) / scale
        sol = least_squares(resid, z0, bounds=(lo / scale, hi / scale), method="trf",
                            x_scale=1.0, xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=400)
        nfev += sol.nfev
        fk = model.solve(act_of(sol.x), nodes=False)
        err = np.linalg.norm(fk.tip_position - target)
        if err <= TOL and np.all(fk.tendon_strokes <= max_stroke * (1 + 1e-7)):
            return True, nfev
    return False, nfev


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=200)
    ap.add_argument("--seed", type=int, default=20240603)
    args = ap.parse_args(argv)
    robot = load_robot()
    model = TactModel(robot)
    solver = IKSolver(model)
    pts = targets(model, args.targets, args.seed)
    t0 = time.perf_counter()
    solver.solve(IKProblem(target=pts[0]))  # builds NLPs and the seed table
    setup = time.perf_counter() - t0
    ik_t, ik_ok, ik_it = [], 0, []
    for p in pts:
        t = time.perf_counter()
        res = solver.solve(IKProblem(target=p, free=("tensions", "translations", "base_roll")))
        ik_t.append(time.perf_counter() - t)
        ik_ok += bool(res.success and np.linalg.norm(
            model.solve(res.actuation, nodes=False).tip_position - p) <= TOL)
        ik_it.append(res.iterations)
    bl_t, bl_ok, bl_ev = [], 0, []
    for p in pts:
        t = time.perf_counter()
        ok, nfev = baseline(model, solver, p)
        bl_t.append(time.perf_counter() - t)
        bl_ok += ok
        bl_ev.append(nfev)
    n = len(pts)
    m_ik, m_bl = float(np.median(ik_t)) * 1e3, float(np.median(bl_t)) * 1e3
    print(f"IK benchmark: {n} seeded reachable targets (seed {args.seed}), robot {robot.name}")
    print(f"  setup (NLP build + seed table, once): {setup * 1e3:.0f} ms")
    print(f"  ipopt/casadi   median {m_ik:7.2f} ms  p90 {np.percentile(ik_t, 90) * 1e3:7.2f} ms  "
          f"success {ik_ok / n * 100:6.2f} %  median iterations {np.median(ik_it):.0f}")
    print(f"  least_squares  median {m_bl:7.2f} ms  p90 {np.percentile(bl_t, 90) * 1e3:7.2f} ms  "
          f"success {bl_ok / n * 100:6.2f} %  median FK evaluations {np.median(bl_ev):.0f}")
    print(f"  speed-up (median baseline / median ipopt): {m_bl / m_ik:.1f}x")
    ok = m_ik <= 30 and ik_ok / n >= 0.99 and m_bl / m_ik >= 5
    print(f"  targets (median <= 30 ms, success >= 99 %, >= 5x): {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

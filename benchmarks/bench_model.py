"""Model benchmark (issue 2): forward solves and Jacobians against a plain scipy baseline.

Run: ``python benchmarks/bench_model.py``. Waits for the compiled model code (about 35 s
the first time, then cached), then reports medians over seeded configurations of the
shipped TACTER with a tip load:

* closed form (tip only, and with the backbone nodes), no load;
* shooting cold (guess from the unloaded shape) and warm (from a nearby configuration);
* the full Jacobian (implicit function theorem through the solve);
* twist on vs off (issue 17): warm loaded solve and full Jacobian of ``TactModel(twist=True)``
  against the locked model, same configurations, same process (``--twist`` runs only this);
* the baseline: the same equations (total-wrench form) integrated by ``solve_ivp`` (RK45)
  region by region and shot with ``scipy.optimize.root``, the way public Python tutorials
  solve Cosserat rods; warm-started the same way. Ratios are baseline / tacter, measured in
  this process.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import root

from tacter_ctrl.model import TactModel
from tacter_ctrl.model.actuation import make_actuation_arrays
from tacter_ctrl.robot_file import load_robot


def median_time(fn, items, repeats=1):
    out = []
    for item in items:
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn(item)
            out.append(time.perf_counter() - t0)
    return statistics.median(out)


def configurations(n, seed=1):
    rng = np.random.default_rng(seed)
    acts = []
    for _ in range(n):
        ten = np.zeros(3)
        ten[0] = rng.uniform(0, 7.7)
        ten[1 + rng.integers(2)] = rng.uniform(0, 5.0)
        force = rng.normal(size=3)
        force *= rng.uniform(0.005, 0.05) / np.linalg.norm(force)
        acts.append(make_actuation_arrays(ten, [0.0, rng.uniform(0, 0.03)], [0.0, 0.0], 0.0,
                                          rng.uniform(-math.pi, math.pi), tip_force=force))
    return acts


class ScipyShooting:
    """Baseline: same physics, numpy right-hand side, solve_ivp + root (hybr)."""

    def __init__(self, robot):
        self.robot = robot
        outer, inner = robot.tubes
        self.kbt = [outer.kbt + inner.kbt, inner.kbt]
        self.kse = [outer.kse + inner.kse, inner.kse]
        self.r = [np.array([*td.position, 0.0]) for td in robot.tendons]
        self.mask = [[1, 1, 1], [0, 1, 1]]

    def _strains(self, R, M, N, k, lam):
        mb, nb = R.T @ M, R.T @ N
        e3 = np.array([0.0, 0.0, 1.0])
        q = [e3] * 3
        for _ in range(5):
            sq = sum(lam[j] * self.mask[k][j] * q[j] for j in range(3))
            srq = sum(lam[j] * self.mask[k][j] * np.cross(self.r[j], q[j]) for j in range(3))
            v = e3 + np.linalg.solve(self.kse[k], nb - sq)
            u = np.linalg.solve(self.kbt[k], mb - srq)
            q = []
            for j in range(3):
                w = np.cross(u, self.r[j]) + v
                q.append(w / np.linalg.norm(w))
        return v, u

    def shoot(self, m0, act):
        rb = np.array([[math.cos(act.base_roll), -math.sin(act.base_roll), 0],
                       [math.sin(act.base_roll), math.cos(act.base_roll), 0], [0, 0, 1]])
        F = rb.T @ act.tip_force
        y = np.concatenate([np.zeros(3), np.eye(3).ravel(), m0])
        l0 = self.robot.tubes[0].length
        for k, (a, b) in enumerate([(0.0, l0), (l0, l0 + act.translations[1])]):
            if b - a <= 0:
                continue

            def rhs(s, y, k=k):
                R = y[3:12].reshape(3, 3)
                v, u = self._strains(R, y[12:15], F, k, act.tensions)
                dR = R @ np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
                return np.concatenate([R @ v, dR.ravel(), -np.cross(R @ v, F)])

            y = solve_ivp(rhs, (a, b), y, rtol=1e-8, atol=1e-10).y[:, -1]
        return y

    def solve(self, act, m0):
        sol = root(lambda m: self.shoot(m, act)[12:15] - act.tip_moment, m0, tol=1e-12)
        return sol.x, self.shoot(sol.x, act)[0:3]


def twist_comparison(robot, acts) -> list[tuple[str, float, float]]:
    """(name, locked ms, twist ms) for the warm loaded solve and the full Jacobian."""
    locked = TactModel(robot)
    free = TactModel(robot, twist=True)
    t0 = time.perf_counter()
    ok = locked.wait_compiled(acts[0]) and free.wait_compiled(acts[0])
    print(f"  compiled (locked + twist): {ok} ({time.perf_counter() - t0:.1f} s)", flush=True)
    out = []
    for name, warm_fn in (("warm loaded solve", lambda m, p: m.solve(p[0], warm_start=p[1],
                                                                        nodes=False)),
                          ("full Jacobian (IFT)", lambda m, p: m.jacobian(p[0],
                                                                        warm_start=p[1]))):
        times = []
        for m in (locked, free):
            refs = [m.solve(a, nodes=False) for a in acts]
            near = [a.replace(tensions=a.tensions * 1.01 + 0.01, tip_force=a.tip_force * 1.02)
                    for a in acts]
            pairs = list(zip(near, refs, strict=True))
            times.append(median_time(lambda p, m=m, f=warm_fn: f(m, p), pairs, 3))
        out.append((name, times[0], times[1]))
    return out


def print_twist(rows) -> None:
    print("\nrelative twist (TactModel(twist=True)) vs locked tubes, medians, same process")
    for name, a, b in rows:
        print(f"  {name:24s} locked {a * 1e3:8.3f} ms   twist {b * 1e3:8.3f} ms   "
              f"ratio {b / a:5.2f}x")


def main() -> None:
    import sys

    robot = load_robot()
    if "--twist" in sys.argv[1:]:
        print_twist(twist_comparison(robot, configurations(60)))
        return
    model = TactModel(robot)
    acts = configurations(60)
    print("compiling the model code (cached after the first run)...", flush=True)
    t0 = time.perf_counter()
    compiled = model.wait_compiled(acts[0])
    print(f"  compiled: {compiled} ({time.perf_counter() - t0:.1f} s)")
    unloaded = [a.replace(tip_force=np.zeros(3)) for a in acts]
    for a in unloaded[:3]:
        model.solve(a)
    cf_tip = median_time(lambda a: model.solve(a, nodes=False), unloaded, 20)
    cf_nodes = median_time(lambda a: model.solve(a), unloaded, 5)
    cold = median_time(lambda a: model.solve(a, nodes=False), acts, 3)
    refs = [model.solve(a, nodes=False) for a in acts]
    near = [a.replace(tensions=a.tensions * 1.01 + 0.01,
                      tip_force=a.tip_force * 1.02) for a in acts]
    pairs = list(zip(near, refs, strict=True))
    warm = median_time(lambda p: model.solve(p[0], warm_start=p[1], nodes=False), pairs, 3)
    warm_nodes = median_time(lambda p: model.solve(p[0], warm_start=p[1]), pairs, 3)
    jac = median_time(lambda p: model.jacobian(p[0], warm_start=p[1]), pairs, 3)
    base = ScipyShooting(robot)
    sub = pairs[:12]
    base_warm = median_time(lambda p: base.solve(p[0], p[1].shooting_state * model.m_scale),
                            sub, 1)
    # Agreement check (so the baseline solves the same problem).
    gaps = []
    for a, ref in sub[:4]:
        _, tip = base.solve(a, ref.shooting_state * model.m_scale)
        rb = np.array([[math.cos(a.base_roll), -math.sin(a.base_roll), 0],
                       [math.sin(a.base_roll), math.cos(a.base_roll), 0], [0, 0, 1]])
        gaps.append(np.linalg.norm(rb @ tip - model.solve(a, nodes=False).tip_position))
    rows = [
        ("closed form, tip only", cf_tip, 50e-6),
        ("closed form, with backbone", cf_nodes, None),
        ("shooting cold", cold, None),
        ("shooting warm", warm, 2e-3),
        ("shooting warm, with backbone", warm_nodes, None),
        ("full Jacobian (6 x 18, IFT)", jac, 5e-3),
        ("baseline scipy warm (solve_ivp + root)", base_warm, None),
    ]
    print(f"\nmodel benchmark, TACTER, {len(acts)} seeded loaded configurations, medians")
    for name, t, target in rows:
        extra = "" if target is None else f"   target <= {target * 1e3:g} ms"
        print(f"  {name:40s} {t * 1e3:9.3f} ms{extra}")
    print(f"  warm shooting vs baseline: {base_warm / warm:.0f}x faster (target >= 50x)")
    print(f"  baseline vs tacter tip gap: max {max(gaps) * 1e6:.3f} um")
    print_twist(twist_comparison(robot, acts))


if __name__ == "__main__":
    main()

"""Planning benchmark: per shipped scenario, planning time (median, p95) and success rate of
RRTConnect and the optimizing planner (BIT*), validity checks per second, and the naive
baseline (IK goal + straight interpolation in configuration space: how often it is
collision-free). One run; prints a table.

    python benchmarks/bench_planning.py [--seeds 20] [--opt-seeds 10] [--opt-time 1.5]

Targets on this machine (issue 5): median <= 2 s per query, success >= 95 %.
Times are OMPL solve times of ``plan_path`` (goals precomputed by IK once per target; IK and
post-processing times are reported separately).

Effort table (``--effort-seeds N``, 0 to skip; ``--effort-only`` for it alone): per scenario and
target, RRTConnect's searched path (OMPL shortcut, as plans had it) against the same path after
the effort refinement (``planners.effort.refine_path``), in the same process: actuator effort
(travel over range, summed over coordinates), roll and tension travel, path length in OMPL
units (about mm of body motion), follow-the-leader deviation of the densely sampled path, and
the time of search and refinement (medians over seeds).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numpy as np

REACHABLE = ("sphenoid_ostium", "sphenoid_sinus_center", "sellar_face")


def _ftl(pb, path) -> float:
    """Follow-the-leader deviation (m) of a waypoint path, densely sampled."""
    from planners.follow_leader import follow_leader_deviation
    from planners.postprocess import dense_samples

    Q = dense_samples(pb, path)
    tip_b, _, nodes_b = pb.fk.evaluate(Q)
    sc = pb.scenario
    return follow_leader_deviation(pb.fk.to_anatomy(tip_b), pb.fk.to_anatomy(nodes_b),
                                   sc.entry.point, sc.entry.direction)[0]


def effort_table(seeds: int) -> None:
    """Searched vs refined paths (see the module docstring)."""
    import math

    from planners.effort import path_effort, refine_path
    from planners.planner import plan_path
    from planners.problem import build_problem
    from tacter_ctrl.anatomy import list_shipped_scenarios, shipped_scenario

    def travel(P, j):
        return float(np.abs(np.diff(P[:, j])).sum())

    print(f"{'scenario':9s} {'target':22s} {'':8s} {'effort':>7s} {'roll deg':>8s} "
          f"{'tens N':>7s} {'len u':>7s} {'FTL mm':>7s} {'time s':>7s}")
    for scn in list_shipped_scenarios():
        for target in REACHABLE:
            pb = build_problem(shipped_scenario(scn), target)
            if pb.goals.empty:
                continue
            rows = {"searched": [], "refined": []}
            for s in range(1, seeds + 1):
                r = plan_path(pb, "RRTConnect", seed=s, time_limit=5.0)
                if not r.success:
                    continue
                ref = refine_path(pb, r.path)
                for key, P, t in (("searched", r.path, r.planning_time + r.simplify_time),
                                  ("refined", ref.path, ref.time)):
                    u = pb.space.to_u(P)
                    rows[key].append((path_effort(pb, P), math.degrees(travel(P, 1)),
                                      travel(P, 2) + travel(P, 3),
                                      float(np.linalg.norm(np.diff(u, axis=0), axis=1).sum()),
                                      _ftl(pb, P) * 1e3, t))
            for key, v in rows.items():
                if not v:
                    continue
                m = np.median(np.array(v), axis=0)
                print(f"{scn:9s} {target:22s} {key:8s} {m[0]:7.3f} {m[1]:8.1f} {m[2]:7.3f} "
                      f"{m[3]:7.1f} {m[4]:7.3f} {m[5]:7.3f}", flush=True)


def main() -> int:
    from planners.pipeline import plan
    from planners.planner import naive_path, plan_path
    from planners.problem import build_problem
    from tacter_ctrl.anatomy import list_shipped_scenarios, shipped_scenario

    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--opt-seeds", type=int, default=10)
    # BIT* is anytime: it refines until its budget ends, so its time is the budget given.
    ap.add_argument("--opt-time", type=float, default=1.5)
    ap.add_argument("--effort-seeds", type=int, default=5)
    ap.add_argument("--effort-only", action="store_true")
    a = ap.parse_args()
    if a.effort_seeds > 0:
        effort_table(a.effort_seeds)
    if a.effort_only:
        return 0
    print(f"{'scenario':9s} {'planner':10s} {'queries':>7s} {'success':>8s} {'median s':>9s} "
          f"{'p95 s':>8s} {'checks/s':>9s} {'naive free':>10s} {'IK s':>6s} {'post s':>7s}")
    for scn in list_shipped_scenarios():
        problems = [build_problem(shipped_scenario(scn), t) for t in REACHABLE]
        naive = [naive_path(pb, i)[0] for pb in problems for i in range(len(pb.goals.q))]
        ik = np.mean([pb.goals.ik_time for pb in problems])
        for planner, seeds, tl in (("RRTConnect", a.seeds, 5.0),
                                   ("BITstar", a.opt_seeds, a.opt_time)):
            times, ok, checks, wall = [], 0, 0, 0.0
            for pb in problems:
                for s in range(1, seeds + 1):
                    t0 = time.perf_counter()
                    r = plan_path(pb, planner, seed=s, time_limit=tl)
                    wall += time.perf_counter() - t0
                    times.append(r.planning_time)
                    ok += r.success
                    checks += r.state_checks
            t = np.array(times)
            post = time.perf_counter()
            plan(problems[1], seed=1)
            post = time.perf_counter() - post
            print(f"{scn:9s} {planner:10s} {len(t):7d} {ok / len(t) * 100:7.1f}% "
                  f"{np.median(t):9.3f} {np.percentile(t, 95):8.3f} {checks / wall:9.0f} "
                  f"{np.mean(naive) * 100:9.0f}% {ik:6.2f} {post:7.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

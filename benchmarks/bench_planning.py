"""Planning benchmark: per shipped scenario, planning time (median, p95) and success rate of
RRTConnect and the optimizing planner (BIT*), validity checks per second, and the naive
baseline (IK goal + straight interpolation in configuration space: how often it is
collision-free). One run; prints a table.

    python benchmarks/bench_planning.py [--seeds 20] [--opt-seeds 10] [--opt-time 1.5]

Targets on this machine (issue 5): median <= 2 s per query, success >= 95 %.
Times are OMPL solve times of ``plan_path`` (goals precomputed by IK once per target; IK and
post-processing times are reported separately).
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
    a = ap.parse_args()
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

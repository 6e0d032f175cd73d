"""``tacter demo``: plan and execute to the sphenoid ostium of the default phantom."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="plan-and-execute to the sphenoid ostium (simulated rig)",
                       description="The main job end to end: the default phantom, target "
                       "sphenoid_ostium, OMPL plan, execution on the simulated rig with the "
                       "simulated EM tracker (closed loop), report folder.")
    p.add_argument("-o", "--output", default="tacter_demo", metavar="DIR",
                   help="report folder (default ./tacter_demo)")
    p.add_argument("--fast", action="store_true",
                   help="short time limit and open loop (for tests and a quick look)")
    p.add_argument("--seed", type=int, default=1, help="OMPL seed (default 1)")
    p.set_defaults(func=run)


def run(args) -> int:
    from planners.planner import DEFAULT_PLANNER, DEFAULT_TIME_LIMIT
    from tacter_ctrl.anatomy import DEFAULT_SCENARIO
    from tacter_ctrl.cli.cmd_run import plan_and_execute

    t0 = time.perf_counter()

    def say(msg):
        print(f"[demo {time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    ns = argparse.Namespace(scenario=DEFAULT_SCENARIO, target="sphenoid_ostium",
                            planner=DEFAULT_PLANNER, seed=args.seed, tolerance=0.5,
                            time_limit=1.0 if args.fast else DEFAULT_TIME_LIMIT)
    say(f"scenario {DEFAULT_SCENARIO}, target sphenoid_ostium")
    rc = plan_and_execute(ns, Path(args.output), say, open_loop=args.fast)
    say(f"done; the report is in {Path(args.output).resolve()}")
    return rc

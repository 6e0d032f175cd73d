"""``tacter demo``: the main job -- plan and execute onto the sellar face of the default
phantom, a target a straight robot cannot reach without hitting the septum: the plan bends
the robot around the anatomy (base roll and outer bend for the angle of attack, the inner
robot advanced follow-the-leader, then bent onto the sellar face)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

#: The demo's target in the default phantom.
DEMO_TARGET = "sellar_face"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="plan-and-execute onto the sellar face (simulated rig)",
                       description="The main job end to end: the default phantom, target "
                       f"{DEMO_TARGET} (a straight insertion would hit the septum, so the plan "
                       "bends the robot around it), plan, execution on the simulated rig with "
                       "the simulated EM tracker (closed loop), report folder with report.html "
                       "(interactive 3D view, offline).")
    p.add_argument("-o", "--output", default="tacter_demo", metavar="DIR",
                   help="report folder (default ./tacter_demo)")
    p.add_argument("--fast", action="store_true",
                   help="short time limit, open loop and a 5 ms simulation step (for tests "
                   "and a quick look)")
    p.add_argument("--seed", type=int, default=1, help="OMPL seed (default 1)")
    p.set_defaults(func=run)


def outer_bend_note() -> str:
    """One line on how far the shipped outer robot bends at its tension ceiling."""
    import math

    import numpy as np

    from tacter_ctrl.model import TactModel
    from tacter_ctrl.robot_file import load_robot

    robot = load_robot()
    model = TactModel(robot)
    outer = next((td for td in robot.tendons if td.name == "outer"), robot.tendons[0])
    fk = model.solve(model.actuation(tensions={outer.name: outer.max_tension}))
    R = np.asarray(fk.tip_rotation)
    deg = math.degrees(math.acos(max(-1.0, min(1.0, float(R[2, 2])))))
    return (f"note: the shipped outer robot bends only {deg:.1f} deg at its "
            f"{outer.max_tension:.1f} N tension ceiling (a stiff notched tube: see "
            "docs/architecture.md), so the angle of attack comes mostly from the base roll and "
            "the inner robot's bend")


def run(args) -> int:
    from planners.planner import DEFAULT_PLANNER, DEFAULT_TIME_LIMIT
    from tacter_ctrl.anatomy import DEFAULT_SCENARIO
    from tacter_ctrl.cli.cmd_run import plan_and_execute

    t0 = time.perf_counter()

    def say(msg):
        print(f"[demo {time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    ns = argparse.Namespace(scenario=DEFAULT_SCENARIO, target=DEMO_TARGET,
                            planner=DEFAULT_PLANNER, seed=args.seed, tolerance=0.5,
                            time_limit=1.0 if args.fast else DEFAULT_TIME_LIMIT)
    say(f"scenario {DEFAULT_SCENARIO}, target {DEMO_TARGET} (behind the septum's edge for a "
        "straight robot: the robot has to bend)")
    print(outer_bend_note())
    rc = plan_and_execute(ns, Path(args.output), say, open_loop=args.fast,
                          sim_dt=5e-3 if args.fast else 1e-3)
    say(f"done; the report is in {Path(args.output).resolve()}")
    return rc

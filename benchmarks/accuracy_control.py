"""Open- vs closed-loop tip error on the paper's twelve configurations and the shipped phantoms.

Run: ``TACTER_CODEGEN=0 python benchmarks/accuracy_control.py [--only NAME ...]``
(about 6 minutes). Not a timing benchmark: an accuracy table for the closing notes and the
docs, on the simulated rig with the perturbed true robot (inner E 30 % low, base tilted and
rolled) and the noisy EM tracker -- the setting of the slow tests in
``tests/test_ctrl_execute.py``. Columns in mm: mean / max error at the plan samples, the max
at any control tick (closed loop), and the run's slow-down (outer-loop re-timing).
"""

from __future__ import annotations

import argparse
import time


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=None, help="configuration / phantom names")
    args = ap.parse_args(argv)

    from hardware.rig_config import rig_config
    from hardware.sim_rig import SimulatedRig
    from hardware.sim_tracker import SimulatedTracker
    from tacter_ctrl.control.executor import execute_plan, plan_axis_targets
    from tacter_ctrl.experiments.trajectories import paper_configurations
    from tacter_ctrl.model import TactModel
    from tacter_ctrl.robot_file import load_robot

    robot = load_robot(None)
    model = TactModel(robot)
    cfg = rig_config(robot)
    cases = dict(paper_configurations(model))
    scen = {}
    from pathlib import Path

    from planners.pipeline import plan as make_plan
    from planners.problem import build_problem
    from tacter_ctrl.anatomy import load_scenario

    root = Path(__file__).resolve().parents[1] / "scenarios" / "phantoms"
    for ph in ("typical", "narrow", "deviated"):
        if args.only and ph not in args.only:
            continue
        r = make_plan(build_problem(root / ph / "scenario.yaml", "sphenoid_ostium"), seed=1,
                      time_limit=10.0)
        if r.success:
            cases[ph] = r.plan
            scen[ph] = load_scenario(r.plan.scenario)
        else:
            print(f"{ph}: planning failed ({r.reason})")
    print(f"{'case':10s} {'open mean':>9s} {'open max':>8s} | {'closed mean':>11s} "
          f"{'max':>6s} {'tick max':>8s} {'slow':>5s} {'wall s':>6s}")
    for name, plan in cases.items():
        if args.only and name not in args.only:
            continue
        start, _ = plan_axis_targets(plan.trajectory, cfg)
        init = dict(zip(cfg.axis_names, start[0], strict=True))
        with SimulatedRig(robot, cfg, seed=0, initial_positions=init) as rig:
            ol = execute_plan(plan, rig, model, scenario=scen.get(name))
        t0 = time.perf_counter()
        with SimulatedRig(robot, cfg, seed=0, initial_positions=init) as rig, \
                SimulatedTracker(rig, seed=1) as tr:
            cl = execute_plan(plan, rig, model, tracker=tr, scenario=scen.get(name))
        wall = time.perf_counter() - t0
        print(f"{name:10s} {ol.mean_error * 1e3:9.3f} {ol.max_error * 1e3:8.3f} | "
              f"{cl.mean_error * 1e3:11.3f} {cl.max_error * 1e3:6.3f} "
              f"{cl.max_tick_error * 1e3:8.3f} {cl.slowdown:5.2f} {wall:6.1f}"
              f"{'' if cl.completed else '  STOPPED'}", flush=True)


if __name__ == "__main__":
    main()

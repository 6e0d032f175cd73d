"""``tacter execute plan.json [--rig sim|serial:PORT] [--tracker SPEC] [--closed-loop]``: run a
plan, report the tip error."""

from __future__ import annotations

import argparse
import json
import sys

from tacter_ctrl.cli.args import add_rig_args, igtl_options
from tacter_ctrl.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("execute", help="run a plan on a rig (simulated by default)",
                       description="Run a plan file's trajectory on the rig, open loop or "
                       "closed on the EM-tracked tip; report final, mean and max tip error "
                       "against the plan (mm).")
    p.add_argument("plan", help="plan file (JSON, from tacter plan)")
    add_rig_args(p, truth=True, device=True)
    p.add_argument("--closed-loop", dest="closed_loop", action="store_true", default=None,
                   help="close the loop on the EM tracker (default when a tracker is present)")
    p.add_argument("--open-loop", dest="closed_loop", action="store_false",
                   help="run the plan's feed-forward only")
    p.add_argument("--no-tracker", action="store_true",
                   help="run without the EM tracker (same as --tracker none)")
    p.add_argument("--robot", help="robot file (default: the plan's)")
    p.add_argument("--force", action="store_true",
                   help="run a plan made for another robot file or scenario (content hashes "
                   "differ), with a warning")
    p.add_argument("--seed", type=int, default=0, help="simulation seed")
    p.add_argument("--log", help="telemetry log (.mcap)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)
    from tacter_ctrl.cli.args import allow_negative_vectors

    allow_negative_vectors(p)       # negative values and vectors as they are (-5, -0.1,0,0)


def _plan_robot_scenario(args):
    """The plan, the robot it runs on and its scenario (or None), checked against the content
    hashes the plan stores (refused unless ``--force``, then warned)."""
    from pathlib import Path

    from tacter_ctrl.plans import load_plan
    from tacter_ctrl.plans.identity import check_plan_matches
    from tacter_ctrl.robot_file import load_robot

    plan = load_plan(args.plan)
    if not plan.success or plan.trajectory is None:
        raise InputError(f"{args.plan}: the plan did not succeed ({plan.reason}); nothing to "
                         "execute")
    robot_path = args.robot or (plan.robot_file if plan.robot_file and
                                Path(plan.robot_file).exists() else None)
    robot = load_robot(robot_path)

    def warn(w):
        print(f"warning: {w}", file=sys.stderr)

    # the robot first (cheap), then the scenario the run uses (its meshes load once, here)
    check_plan_matches(plan, robot_path=robot_path or robot.source, force=args.force, warn=warn)
    scenario = None
    if plan.scenario and Path(plan.scenario).is_file():
        from tacter_ctrl.anatomy import load_scenario

        scenario = load_scenario(plan.scenario)
        check_plan_matches(plan, scenario=scenario, force=args.force, warn=warn)
    return plan, robot, scenario


def run(args) -> int:
    from hardware.factory import (
        check_port,
        check_specs,
        default_tracker_spec,
        make_rig,
        make_tracker,
    )
    from hardware.rig_config import rig_config
    from tacter_ctrl.control.executor import plan_axis_targets
    from tacter_ctrl.model import TactModel

    if args.no_tracker and args.tracker not in (None, "none"):
        raise InputError(f"--no-tracker and --tracker {args.tracker}: choose one")
    # bad specs and a missing port fail before the plan is read or anything connects
    _, tracker_spec = check_specs(args.rig, "none" if args.no_tracker else
                                  (args.tracker or default_tracker_spec(args.rig)))
    check_port(args.rig)
    plan, robot, scenario = _plan_robot_scenario(args)
    if args.registration and tracker_spec.kind != "none" and scenario is not None:
        from tacter_ctrl.cli.cmd_run import warn_registration_mismatch

        warn_registration_mismatch(scenario.source, args.registration)
    model = TactModel(robot)
    cfg = rig_config(robot)
    start, _ = plan_axis_targets(plan.trajectory, cfg)
    if args.closed_loop and tracker_spec.kind == "none":
        raise InputError("--closed-loop needs the tracker; drop --no-tracker / --tracker none")

    from tacter_ctrl.cli.interrupt import Interrupts

    intr = Interrupts()

    def progress(f):
        intr.check()            # a Ctrl-C lost in a finaliser stops the run here
        if sys.stderr.isatty():
            print(f"\rexecuting {f * 100:5.1f} %", end="", file=sys.stderr, flush=True)

    from tacter_ctrl.control.engine import prepare_run, run_prepared

    rig = make_rig(args.rig, robot, cfg, seed=args.seed, log=args.log,
                   initial_positions=dict(zip(cfg.axis_names, start[0], strict=True)))
    tracker = make_tracker(tracker_spec, rig, seed=args.seed + 1, igtl=igtl_options(args),
                           registration=args.registration, robot=robot, truth=args.truth)
    # built before the rig connects: the closed loop's set-up must not run while a serial
    # device's heartbeat watchdog is armed
    prep = prepare_run(plan, rig, model, tracker=tracker, closed_loop=args.closed_loop,
                       scenario=scenario)
    with intr, rig:
        if tracker is not None:
            tracker.connect()
        try:
            res = run_prepared(prep, progress)
        finally:
            if tracker is not None:
                tracker.close()
    if sys.stderr.isatty():
        print(file=sys.stderr)
    from tacter_ctrl.cli.cmd_run import truth_note

    note = truth_note(res, args.truth, args.registration)
    if note:
        res.notes.append(note)
    rep = res.summary()
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        mode = "closed loop" if res.closed_loop else "open loop"
        print(f"{mode}: tip error vs plan ({rep['truth']}): final {rep['final_error_mm']:.3f} mm"
              f", mean {rep['mean_error_mm']:.3f} mm, max {rep['max_error_mm']:.3f} mm over "
              f"{rep['samples']} samples; {'completed' if res.completed else 'STOPPED'}")
        if rep["max_tick_error_mm"] is not None:
            print(f"  max at any control tick {rep['max_tick_error_mm']:.3f} mm; run "
                  f"{rep['duration_s']:.2f} s ({rep['slowdown']:.2f}x the plan's duration)")
        for f in rep["faults"]:
            print(f"  fault: {f}")
        for n in rep["notes"]:
            print(f"  note: {n}")
        if rep["telemetry"]:
            print(f"  telemetry: {rep['telemetry']}")
    return 0 if res.completed else 1

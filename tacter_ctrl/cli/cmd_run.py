"""``tacter run``: plan to a target and execute the plan on a rig, writing a report folder."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tacter_ctrl.cli.args import add_rig_args, igtl_options
from tacter_ctrl.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    from tacter_ctrl.cli.cmd_plan import add_planning_args

    p = sub.add_parser("run", help="plan to a target and execute it (report folder)",
                       description="Plan (as 'tacter plan'), execute on the simulated rig, and "
                       "write a report folder: report.html (interactive 3D view, works "
                       "offline), plan.json, PNG plots (tip path over filled anatomy slices, "
                       "clearance per role and critical structure over time, actuator traces), "
                       "scene.glb and report.json.")
    p.add_argument("--scenario", required=True, help="scenario file or shipped scenario name")
    p.add_argument("--target", required=True, help="target NAME or X,Y,Z (mm, anatomy frame)")
    p.add_argument("-o", "--output", default=None, metavar="DIR",
                   help="report folder (default ./tacter_run_<scenario>_<target>)")
    add_rig_args(p, truth=True, device=True)

    p.add_argument("--open-loop", action="store_true", help="no tracker, open loop")
    p.add_argument("--log", help="telemetry log of the execution (.mcap): frames, commands, "
                   "events")
    add_planning_args(p)
    p.set_defaults(func=run)


def plan_and_execute(args, out_dir: Path, say, open_loop: bool, sim_seed: int = 0,
                     sim_dt: float = 1e-3) -> int:
    """Plan, execute on a simulated rig (device step ``sim_dt``, s), write the report; shared
    with ``tacter demo``."""
    from hardware.factory import default_tracker_spec, make_rig, make_tracker, preflight
    from tacter_ctrl.cli.cmd_plan import plan_from_args, print_summary
    from tacter_ctrl.workflow.report import write_report

    rig_spec = getattr(args, "rig", "sim") or "sim"
    tracker_spec = "none" if open_loop else (getattr(args, "tracker", None)
                                             or default_tracker_spec(rig_spec))
    registration = getattr(args, "registration", None)
    # what can be refused is refused before planning (minutes on a patient): the specs, a
    # missing port, a registration file of another robot or with a non-rigid matrix
    preflight(rig_spec, tracker_spec, registration=registration,
              robot=_scenario_robot(args.scenario) if registration else None)
    if registration and tracker_spec != "none":
        warn_registration_mismatch(args.scenario, registration)
    result, problem = plan_from_args(args, progress=say)
    print_summary(result)
    if not result.success:
        out_dir.mkdir(parents=True, exist_ok=True)
        from tacter_ctrl.plans import save_plan

        save_plan(result.plan, out_dir / "plan.json")
        print(f"no plan: nothing executed (plan file {out_dir / 'plan.json'})")
        return 1
    from tacter_ctrl.control.executor import plan_axis_targets

    model = problem.model
    robot = model.robot
    from hardware.rig_config import rig_config

    cfg = rig_config(robot)
    start, _ = plan_axis_targets(result.plan.trajectory, cfg)
    where = "the simulated rig" if rig_spec == "sim" else f"rig {rig_spec}"
    say(f"executing on {where} ({result.plan.trajectory.duration:.1f} s of rig time, "
        f"{'open' if open_loop else 'closed'} loop)")
    last = [-1]
    from tacter_ctrl.cli.interrupt import Interrupts

    intr = Interrupts()

    def progress(f):
        intr.check()            # a Ctrl-C lost in a finaliser stops the run here
        pct = int(f * 10)
        if pct != last[0]:
            last[0] = pct
            say(f"executing {f * 100:3.0f} %")

    from tacter_ctrl.control.engine import prepare_run, run_prepared

    rig = make_rig(rig_spec, robot, cfg, seed=sim_seed, sim={"dt": sim_dt},
                   log=getattr(args, "log", None),
                   initial_positions=dict(zip(cfg.axis_names, start[0], strict=True)))
    tracker = make_tracker(tracker_spec, rig, seed=sim_seed + 1, igtl=igtl_options(args),
                           registration=registration, robot=robot,
                           truth=getattr(args, "truth", None))
    # built before the rig connects: the closed loop's set-up must not run while a serial
    # device's heartbeat watchdog is armed
    prep = prepare_run(result.plan, rig, model, tracker=tracker, closed_loop=not open_loop,
                       scenario=problem.scenario)
    with intr, rig:
        if tracker is not None:
            tracker.connect()
        try:
            ex = run_prepared(prep, progress)
        finally:
            if tracker is not None:
                tracker.close()
    note = truth_note(ex, getattr(args, "truth", None), getattr(args, "registration", None))
    if note:
        ex.notes.append(note)
    rep = ex.summary()
    print(f"execution ({'closed' if ex.closed_loop else 'open'} loop): tip error final "
          f"{ex.final_error * 1e3:.3f} mm, mean {ex.mean_error * 1e3:.3f} mm, max "
          f"{ex.max_error * 1e3:.3f} mm; {'completed' if ex.completed else 'STOPPED'}")
    if rep["max_tick_error_mm"] is not None:
        print(f"  max at any control tick {rep['max_tick_error_mm']:.3f} mm; run "
              f"{rep['duration_s']:.2f} s ({rep['slowdown']:.2f}x the plan's duration)")
    for f in rep.get("faults", []):
        print(f"  fault: {f}")
    say("writing the report")
    files = write_report(out_dir, result, problem, ex)
    print(f"report: {out_dir}")
    for k, v in files.items():
        print(f"  {k}: {v}")
    return 0 if ex.completed else 1


def warn_registration_mismatch(scenario, registration) -> None:
    """A warning on stderr when the registration file registered an image the scenario is not
    registered with (:func:`tacter_ctrl.anatomy.registered.registration_mismatch`)."""
    from hardware.registration import load_registration
    from tacter_ctrl.anatomy.registered import registration_mismatch
    from tacter_ctrl.cli.cmd_plan import scenario_path

    if not scenario:
        return
    path = scenario_path(scenario)
    note = registration_mismatch(path, load_registration(registration).image, registration)
    if note:
        print(f"warning: {note}", file=sys.stderr)


def _scenario_robot(scenario):
    """The robot a scenario names (its ``robot:`` file, else the shipped TACTER), read without
    loading the scenario's meshes (the planner loads them)."""
    from tacter_ctrl.anatomy import ScenarioError
    from tacter_ctrl.cli.cmd_plan import scenario_path
    from tacter_ctrl.robot_file import load_robot
    from tacter_ctrl.yaml_io import load_yaml_file

    path = scenario_path(scenario)
    doc = load_yaml_file(path, ScenarioError, what="scenario file")
    name = doc.get("robot") if isinstance(doc, dict) else None
    return load_robot((path.parent / str(name)).resolve() if name else None)


def truth_note(ex, truth: str | None, registration) -> str | None:
    """The note that says what a run scored with ``--truth`` was scored against (it goes
    into the report's and ``--json``'s ``notes``), or None without ``--truth``."""
    if not truth or ex.truth != "true tip":
        return None
    from hardware.emulator import TRUTH_NOW_DEVICE

    via = f", through the registration {registration}" if registration else ""
    return (f"truth: the rig emulator's noise-free {TRUTH_NOW_DEVICE} from {truth}{via} "
            "(true errors, the registration's error included)")


def run(args) -> int:
    if args.output is None:
        name = Path(str(args.scenario)).stem if "/" in str(args.scenario) else args.scenario
        args.output = f"tacter_run_{name}_{args.target.replace(',', '_')}"
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise InputError(f"-o {out}: exists and is not a folder")

    def say(msg):
        print(f"[run] {msg}", file=sys.stderr, flush=True)

    return plan_and_execute(args, out, say, open_loop=args.open_loop)

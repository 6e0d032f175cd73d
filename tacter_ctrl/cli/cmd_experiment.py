"""``tacter experiment --protocol paper13 [--rig sim|serial:PORT] -o DIR``: run the paper's
validation protocol, record it, compare with the model, write the table and the plot."""

from __future__ import annotations


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "experiment", help="run a validation protocol on a rig (table + plot + log)",
        description="Run the paper's model-validation protocol on the simulated rig or a "
                    "serial rig with an EM tracker: step each configuration's tendons toward "
                    "their maximum stroke (stopping at the tension ceiling), record strokes, "
                    "tensions and the tracked tip, and compare with the nominal model. Writes "
                    "experiment.mcap (+ _steps.json), validation_table.txt/.csv, "
                    "tip_paths.png and summary.json to DIR.")
    p.add_argument("--protocol", default="paper13", help="protocol name (default paper13)")
    p.add_argument("--rig", default="sim", help="'sim' (default) or 'serial:PORT'")
    p.add_argument("--tracker", default=None,
                   help="sim | ndi[:PORT] | igtl:HOST:PORT (default: sim with --rig sim, ndi "
                        "with a serial rig)")
    from tacter_ctrl.cli.args import add_tracker_device_arg

    add_tracker_device_arg(p)
    p.add_argument("--registration", default=None,
                   help="tracker -> robot base registration from 'tacter register' (REG.json); "
                        "the tracker is read in the base frame (default: identity)")
    p.add_argument("--robot", default=None, help="robot file (default: the shipped TACTER)")
    p.add_argument("--configs", default=None,
                   help="comma-separated configuration names to run (default all)")
    p.add_argument("--steps", type=int, default=None, help="steps to the maximum stroke")
    p.add_argument("--no-unload", action="store_true",
                   help="loading only (as in the paper; calibration then cannot separate "
                        "friction)")
    p.add_argument("--seed", type=int, default=0, help="simulated rig and tracker seed")
    p.add_argument("--sim-dt-ms", type=float, default=2.0,
                   help="simulated rig step, ms (default 2)")
    p.add_argument("--sim-ideal-sensors", action="store_true",
                   help="simulated tension sensors exactly as calibrated in the rig file (no "
                        "gain/offset error): a run whose true parameters are all known")
    p.add_argument("-o", "--out", required=True, help="output folder")
    p.set_defaults(func=run)


def _progress(line: str) -> None:
    import sys

    print(line, file=sys.stderr, flush=True)


def run(args) -> int:
    import json
    from pathlib import Path

    from tacter_ctrl.errors import InputError
    from tacter_ctrl.experiments.plots import plot_tip_paths
    from tacter_ctrl.experiments.protocol import get_protocol
    from tacter_ctrl.experiments.records import write_atomic
    from tacter_ctrl.experiments.runner import run_protocol
    from tacter_ctrl.experiments.table import (
        format_stops,
        format_table,
        table_csv,
        validation_table,
    )
    from tacter_ctrl.robot_file import load_robot

    robot = load_robot(args.robot)
    proto = get_protocol(args.protocol)
    if args.configs:
        proto = proto.only([c.strip() for c in args.configs.split(",") if c.strip()])
    opts = {}
    if args.steps is not None:
        opts["steps"] = args.steps
    if args.no_unload:
        opts["unload"] = False
    if opts:
        proto = proto.with_options(**opts)
    out = Path(args.out)
    log = out / "experiment.mcap"
    reg = None
    if args.registration:
        from hardware.registration import load_registration

        # the file 'tacter register' writes, as execute/run/teleop read it (another robot's
        # file and a non-rigid matrix are refused: one line, exit 2)
        reg = load_registration(args.registration, robot).base_from_tracker
    from hardware.factory import check_specs, default_tracker_spec, make_rig, make_tracker

    rig_spec, tracker_spec = check_specs(args.rig, args.tracker or default_tracker_spec(args.rig))
    sim = None
    if rig_spec.kind == "sim":
        from hardware.sim_device import DEFAULT_SENSOR_ERRORS, SensorErrors

        if not args.sim_dt_ms > 0:
            raise InputError("--sim-dt-ms must be > 0")
        errs = SensorErrors(0.0, 0.0) if args.sim_ideal_sensors else DEFAULT_SENSOR_ERRORS
        sim = {"dt": args.sim_dt_ms * 1e-3, "sensor_errors": errs}
    rig = make_rig(rig_spec, robot, seed=args.seed, log=log, sim=sim)
    with rig:
        from tacter_ctrl.cli.args import igtl_options

        tracker = make_tracker(tracker_spec, rig, seed=args.seed + 1, igtl=igtl_options(args))
        if tracker is None:
            raise InputError("the protocol records the tracked tip: --tracker none cannot run "
                             "it")
        with tracker:
            res = run_protocol(rig, tracker, robot, proto, log, progress=_progress,
                               tracker_to_base=reg)
    table = validation_table(res.steps, proto.configurations)
    text = "\n".join([format_table(table, paper=True), "", format_stops(res.stops), "",
                      "Notes:", *[f"  - {n}" for n in res.notes], ""])
    write_atomic(out / "validation_table.txt", text)
    write_atomic(out / "validation_table.csv", table_csv(table))
    png = plot_tip_paths(res.steps, out / "tip_paths.png")
    summary = {"protocol": proto.name, "robot": robot.name, "log": str(log),
               "steps_file": str(res.steps_file), "rig_time_s": res.sim_time,
               "poses": len(res.steps), "stops": [s.to_json() for s in res.stops],
               "table_mm": {f"{o}-{i}": {"mean": g.mean * 1e3, "max": g.max * 1e3, "poses": g.n}
                            for (o, i), g in table.groups.items()},
               "notes": list(res.notes)}
    write_atomic(out / "summary.json", json.dumps(summary, indent=1))
    print(text)
    print(f"wrote {log}, {res.steps_file}, {out / 'validation_table.txt'}, {png}")
    return 0

"""``tacter calibrate --data LOG [--params NAME,...] -o robot_calibrated.yaml``: fit the
model's parameters to recorded experiments (least squares on the CasADi closed form)."""

from __future__ import annotations


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate", help="fit model parameters to recorded experiment logs",
        description="Fit Young's moduli, tendon offsets, base offset/roll/tilt, tendon series "
                    "compliance and sensor friction to runs recorded by `tacter experiment`, "
                    "with standard errors and a held-out split; print the held-out error "
                    "before and after in the validation-table format; write a calibrated "
                    "robot file (+ .calibration.json sidecar with the base pose).")
    p.add_argument("--data", action="append", required=True,
                   help="experiment log (.mcap, its _steps.json beside it) or its folder; "
                        "repeat for several runs")
    p.add_argument("--robot", default=None,
                   help="robot file the runs were recorded with (default: shipped TACTER)")
    p.add_argument("--params", default=None,
                   help="comma-separated groups or names to fit (default all groups: "
                        "youngs_modulus, tendon_offset, base_offset, base_roll, base_tilt, "
                        "tendon_compliance, friction; names like youngs_modulus.inner)")
    p.add_argument("--holdout", default=None,
                   help="comma-separated configurations held out (default one of each L/R "
                        "pair); 'none' to fit on everything")
    p.add_argument("-o", "--out", required=True, help="calibrated robot file to write (YAML)")
    p.set_defaults(func=run)


def run(args) -> int:
    import sys

    from tacter_ctrl.experiments.calibration import (
        DEFAULT_PARAMS,
        CalibrationOptions,
        calibrate,
        format_parameters,
        nominal_compliance,
        resolve_params,
        write_calibrated_robot,
    )
    from tacter_ctrl.experiments.errors import CalibrationError
    from tacter_ctrl.experiments.paramodel import ParamModel
    from tacter_ctrl.experiments.records import load_recording
    from tacter_ctrl.experiments.table import format_table
    from tacter_ctrl.robot_file import load_robot

    robot = load_robot(args.robot)
    params = DEFAULT_PARAMS if not args.params else tuple(
        s.strip() for s in args.params.split(",") if s.strip())
    if not params:
        raise CalibrationError("--params: give at least one parameter or group")
    resolve_params(ParamModel(robot, nominal_compliance(robot)), params)   # fail before reading
    opts = CalibrationOptions()
    if args.holdout:
        hold = () if args.holdout == "none" else tuple(
            s.strip() for s in args.holdout.split(",") if s.strip())
        opts = CalibrationOptions(holdout=hold)

    def say(s):
        print(s, file=sys.stderr, flush=True)

    recs = []
    for d in args.data:
        say(f"reading {d}")
        recs.append(load_recording(d, robot))
    res = calibrate(recs, robot, params, opts, progress=say)
    print(format_parameters(res))
    print()
    label = "held-out" if res.test else "training"
    before = res.before if res.test else res.before_train
    after = res.after if res.test else res.after_train
    print(format_table(before, f"Before calibration ({label} poses, nominal model)"))
    print()
    print(format_table(after, f"After calibration ({label} poses)"))
    print()
    b, a = before.overall_mean * 1e3, after.overall_mean * 1e3
    print(f"{label} mean tip error {b:.2f} -> {a:.2f} mm ({(1 - a / b) * 100:.0f} % lower); "
          f"held out: {', '.join(res.test) or 'none'}")
    path, side = write_calibrated_robot(robot, res, args.out, [r.log for r in recs])
    print(f"wrote {path} and {side}")
    return 0

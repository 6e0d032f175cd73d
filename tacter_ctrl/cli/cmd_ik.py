"""``tacter ik``: inverse kinematics of a robot file (mm, degrees, N at this edge)."""

from __future__ import annotations

import argparse
import math

from tacter_ctrl.errors import InputError


def _floats(text: str | None, flag: str, n: int):
    if text is None:
        return None
    try:
        vals = tuple(float(p) for p in text.split(","))
    except ValueError:
        raise InputError(f"{flag} {text!r}: expected {n} comma-separated numbers") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise InputError(f"{flag} {text!r}: expected {n} finite comma-separated numbers")
    return vals


def register(subparsers) -> None:
    """Add the ``ik`` command."""
    from tacter_ctrl.cli.args import allow_negative_vectors

    p = subparsers.add_parser(
        "ik", help="inverse kinematics: inputs that put the tip at a target",
        description="Find tensions, translations and base pose that put the tip at the target "
        "(base frame, mm) within the robot's limits, or the closest reachable tip. Exit status "
        "0 when reachable, 1 when not.")
    p.add_argument("--robot", help="robot file (default: the shipped TACTER)")
    p.add_argument("--target", required=True, metavar="X,Y,Z",
                   help="tip target, mm, base frame (negative values as they are: "
                        "--target -5,0,40)")
    p.add_argument("--direction", metavar="DX,DY,DZ", help="desired tip direction (base frame)")
    p.add_argument("--direction-weight", type=float, default=1.0, metavar="W",
                   help="weight of the direction against the redundancy cost (default 1)")
    p.add_argument("--free", metavar="NAME,...",
                   help="free inputs: tensions, translations, rotations, base_insertion, "
                   "base_roll or single names such as inner_translation (default: tensions, "
                   "translations, rotations, base_roll)")
    p.add_argument("--insertion-range", metavar="LO,HI",
                   help="base insertion range, mm (default 0,0: fixed)")
    p.add_argument("--roll-range", metavar="LO,HI", help="base roll range, deg (default -180,180)")
    p.add_argument("--tip-force", metavar="FX,FY,FZ", help="tip force, N, base frame")
    p.add_argument("--json", action="store_true", help="print JSON instead of a summary")
    p.set_defaults(func=run)
    allow_negative_vectors(p)


def _insertion_bounds(robot, ins, free) -> tuple[float, float] | None:
    """Base insertion bounds, m: ``--insertion-range``, else the rig's base-stage travel when
    ``--free`` names base_insertion (a free input with a zero range would not move)."""
    if ins is not None:
        return ins[0] * 1e-3, ins[1] * 1e-3
    if free is None or "base_insertion" not in free:
        return None
    from hardware.rig_config import rig_config

    if robot.rig:
        for ax in rig_config(robot).axes:
            if ax.name == "base_insertion":
                return ax.min, ax.max
    raise InputError("--free base_insertion: give its range with --insertion-range LO,HI (mm); "
                     "the robot file's rig has no base_insertion axis to take it from")


def result_dict(robot, res) -> dict:
    """JSON-ready view of an IKResult (mm, degrees, N; base frame)."""
    act = res.actuation
    out = {
        "reachable": bool(res.success),
        "reason": res.reason,
        "tip_error_mm": res.tip_error * 1e3,
        "tip_position_mm": [float(v) * 1e3 for v in res.tip_position],
        "target_mm": [float(v) * 1e3 for v in res.target],
        "tensions_n": {n: float(t) for n, t in zip(robot.tendon_names, act.tensions,
                                                    strict=True)},
        "translations_mm": {t.name: float(v) * 1e3 for t, v in zip(robot.tubes, act.translations,
                                                                   strict=True)},
        "rotations_deg": {t.name: math.degrees(v) for t, v in zip(robot.tubes, act.rotations,
                                                                  strict=True)},
        "base_insertion_mm": act.base_insertion * 1e3,
        "base_roll_deg": math.degrees(act.base_roll),
        "strokes_mm": {n: float(s) * 1e3 for n, s in zip(robot.tendon_names, res.strokes,
                                                         strict=True)},
        "solve_time_ms": res.solve_time * 1e3,
        "iterations": int(res.iterations),
        "starts": int(res.starts),
    }
    if res.direction_error is not None:
        out["direction_error_deg"] = math.degrees(res.direction_error)
    return out


def run(args: argparse.Namespace) -> int:
    """Solve and print; returns 0 when the target is reachable, 1 otherwise."""
    import json
    import sys

    import numpy as np

    from tacter_ctrl.cli.args import units_hint
    from tacter_ctrl.ik import IKProblem, IKSolver
    from tacter_ctrl.model import TactModel
    from tacter_ctrl.robot_file import load_robot

    robot = load_robot(args.robot)
    target_mm = _floats(args.target, "--target", 3)
    hint = units_hint(target_mm, "--target")
    if hint:
        print(hint, file=sys.stderr)
    target = np.array(target_mm) * 1e-3
    direction = _floats(args.direction, "--direction", 3)
    bounds = {}
    ins = _floats(args.insertion_range, "--insertion-range", 2)
    free = None if args.free is None else tuple(s.strip() for s in args.free.split(","))
    ins_m = _insertion_bounds(robot, ins, free)
    if ins_m is not None:
        bounds["base_insertion"] = ins_m
    roll = _floats(args.roll_range, "--roll-range", 2)
    if roll is not None:
        bounds["base_roll"] = (math.radians(roll[0]), math.radians(roll[1]))
    kw = {}
    if args.free is not None:
        kw["free"] = tuple(s.strip() for s in args.free.split(",") if s.strip())
        if ins is not None and "base_insertion" not in kw["free"]:
            kw["free"] += ("base_insertion",)
    elif ins is not None:
        kw["free"] = ("tensions", "translations", "rotations", "base_roll", "base_insertion")
    force = _floats(args.tip_force, "--tip-force", 3)
    problem = IKProblem(target=target, direction=direction,
                        direction_weight=args.direction_weight, bounds=bounds,
                        tip_force=force, **kw)
    model = TactModel(robot, use_codegen=False)
    res = IKSolver(model).solve(problem)
    d = result_dict(robot, res)
    if args.json:
        print(json.dumps(d, indent=2))
    else:
        state = "reachable" if res.success else "NOT reachable"
        print(f"target {d['target_mm']} mm: {state} ({res.reason})")
        print(f"  tip        {[round(v, 4) for v in d['tip_position_mm']]} mm, error "
              f"{d['tip_error_mm']:.2e} mm")
        print("  tensions   " + ", ".join(f"{k} {v:.3f} N" for k, v in d["tensions_n"].items()))
        print("  translation " + ", ".join(f"{k} {v:.3f} mm"
                                           for k, v in d["translations_mm"].items()))
        print(f"  base       insertion {d['base_insertion_mm']:.3f} mm, roll "
              f"{d['base_roll_deg']:.3f} deg")
        print(f"  solved in  {d['solve_time_ms']:.1f} ms, {d['iterations']} iterations, "
              f"{d['starts']} starts")
    return 0 if res.success else 1

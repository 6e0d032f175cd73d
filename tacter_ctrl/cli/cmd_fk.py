"""``tacter fk``: forward kinematics of a robot file (mm, degrees, N at this edge)."""

from __future__ import annotations

import argparse
import json
import math

from tacter_ctrl.errors import InputError


def _named(values: list[str], flag: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in values or []:
        name, sep, raw = item.partition("=")
        if not sep or not name:
            raise InputError(f"{flag} {item!r}: expected NAME=VALUE")
        try:
            value = float(raw)
        except ValueError:
            raise InputError(f"{flag} {item!r}: {raw!r} is not a number") from None
        if not math.isfinite(value):
            raise InputError(f"{flag} {item!r}: value must be finite")
        out[name] = value
    return out


def parse_vector(text: str | None, flag: str) -> tuple[float, float, float] | None:
    """'X,Y,Z' -> three floats (None passes through); InputError names the flag."""
    if text is None:
        return None
    parts = text.split(",")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise InputError(f"{flag} {text!r}: expected three numbers X,Y,Z") from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise InputError(f"{flag} {text!r}: expected three finite numbers X,Y,Z")
    return vals  # type: ignore[return-value]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fk", help="forward kinematics: tip pose and backbone for an actuation",
                       description="Solve the TACT statics model. Loads in N and N m in the "
                       "base frame; lengths in mm; angles in degrees.")
    p.add_argument("--robot", help="robot file (default: the shipped TACTER)")
    p.add_argument("--tension", action="append", metavar="NAME=N", default=[],
                   help="tendon tension in N (repeatable)")
    p.add_argument("--stroke", action="append", metavar="NAME=MM", default=[],
                   help="commanded tendon stroke in mm; tensions are solved (repeatable)")
    p.add_argument("--translation", action="append", metavar="TUBE=MM", default=[],
                   help="exposed length beyond the next-outer tip, mm (repeatable)")
    p.add_argument("--rotation", action="append", metavar="TUBE=DEG", default=[],
                   help="tube rotation about the common axis, degrees (repeatable)")
    p.add_argument("--base-insertion", type=float, default=0.0, metavar="MM")
    p.add_argument("--base-roll", type=float, default=0.0, metavar="DEG")
    p.add_argument("--tip-force", metavar="FX,FY,FZ", help="tip force, N, base frame")
    p.add_argument("--tip-moment", metavar="MX,MY,MZ", help="tip moment, N m, base frame")
    p.add_argument("--gravity", nargs="?", const="0,-9.81,0", metavar="GX,GY,GZ",
                   help="include gravity (m/s^2, base frame; default direction -y)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a summary")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from tacter_ctrl.model import TactModel
    from tacter_ctrl.robot_file import load_robot

    robot = load_robot(args.robot)
    model = TactModel(robot)
    tensions = _named(args.tension, "--tension")
    strokes = {k: v * 1e-3 for k, v in _named(args.stroke, "--stroke").items()}
    for name in [*tensions, *strokes]:
        if name not in robot.tendon_names:
            raise InputError(f"unknown tendon {name!r}; known: {', '.join(robot.tendon_names)}")
    for name in set(tensions) & set(strokes):
        raise InputError(f"tendon {name!r} has both --tension and --stroke; give one")
    translations = {k: v * 1e-3 for k, v in _named(args.translation, "--translation").items()}
    rotations = {k: math.radians(v) for k, v in _named(args.rotation, "--rotation").items()}
    for flag, names in (("--translation", translations), ("--rotation", rotations)):
        for name in names:
            if name not in robot.tube_names:
                raise InputError(f"{flag}: unknown tube {name!r}; known: "
                                 f"{', '.join(robot.tube_names)}")
    act = model.actuation(tensions, translations, rotations, args.base_insertion * 1e-3,
                          math.radians(args.base_roll), parse_vector(args.tip_force, "--tip-force"),
                          parse_vector(args.tip_moment, "--tip-moment"),
                          parse_vector(args.gravity, "--gravity"))
    if strokes:
        # Stroke-commanded tendons are solved; the others keep their tension (0 if not given).
        cmd = np.array([strokes.get(n, 0.0) for n in robot.tendon_names])
        sel = np.array([n in strokes for n in robot.tendon_names])
        _, fk = model.solve_strokes(cmd, act, commanded=sel)
    else:
        fk = model.solve(act)
    out = {
        "robot": robot.name,
        "tip_position_mm": (fk.tip_position * 1e3).round(6).tolist(),
        "tip_rotation": fk.tip_rotation.round(9).tolist(),
        "backbone_mm": (fk.backbone * 1e3).round(6).tolist(),
        "arc_length_mm": (fk.arc_length * 1e3).round(6).tolist(),
        "tensions_n": {n: round(float(v), 9) for n, v in zip(robot.tendon_names, fk.tensions,
                                                             strict=True)},
        "tendon_strokes_mm": {n: round(float(v) * 1e3, 9)
                              for n, v in zip(robot.tendon_names, fk.tendon_strokes, strict=True)},
        "region_boundaries_mm": (fk.region_boundaries * 1e3).round(6).tolist(),
        "method": fk.method,
        "converged": bool(fk.converged),
        "iterations": int(fk.iterations),
        "residual": float(fk.residual),
        "solve_time_ms": round(fk.solve_time * 1e3, 4),
    }
    if args.json:
        print(json.dumps(out))
        return 0
    x, y, z = out["tip_position_mm"]
    d3 = fk.tip_rotation[:, 2]
    bend = math.degrees(math.acos(max(-1.0, min(1.0, float(d3[2])))))
    print(f"robot {robot.name}: {len(robot.tubes)} tubes, tendons {', '.join(robot.tendon_names)}")
    print(f"tip position  [{x:9.3f} {y:9.3f} {z:9.3f}] mm   (base frame)")
    print(f"tip direction [{d3[0]:9.4f} {d3[1]:9.4f} {d3[2]:9.4f}]      bent {bend:.2f} deg")
    for n in robot.tendon_names:
        print(f"  {n:14s} tension {out['tensions_n'][n]:8.4f} N   stroke "
              f"{out['tendon_strokes_mm'][n]:8.4f} mm")
    print(f"{fk.method}: converged {fk.converged}, {fk.iterations} iterations, residual "
          f"{fk.residual:.1e}, {out['solve_time_ms']:.3f} ms; {len(fk.backbone)} backbone nodes")
    return 0

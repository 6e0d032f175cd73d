"""``tacter scenario``: check, show and generate anatomy scenarios."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    """Add the ``scenario`` command with ``check``, ``show`` and ``generate``."""
    p = subparsers.add_parser("scenario", help="check, view and generate anatomy scenarios",
                              description="Anatomy scenarios (YAML + meshes / label maps).")
    sub = p.add_subparsers(dest="scenario_command", metavar="ACTION")
    c = sub.add_parser("check", help="validate a scenario and print a summary")
    c.add_argument("file", help="scenario YAML, or the name of a shipped scenario")
    c.add_argument("--grids", action="store_true",
                   help="also build (or load) the distance grids and report build times")
    s = sub.add_parser("show", help="write PNG slice views and a 3D view (GLB + HTML)")
    s.add_argument("file", help="scenario YAML, or the name of a shipped scenario")
    s.add_argument("-o", "--output", required=True, help="output folder")
    g = sub.add_parser("generate", help="generate parametric nasal phantoms")
    g.add_argument("variant", nargs="*", help="typical, narrow, deviated (default: all)")
    g.add_argument("-o", "--output", required=True, help="parent folder of the scenarios")
    g.add_argument("--seed", type=int, default=0, help="jitter seed (default 0)")
    p.set_defaults(func=run, _parser=p)


def _resolve(file: str):
    from pathlib import Path

    from tacter_ctrl.anatomy import list_shipped_scenarios, shipped_scenario

    if not Path(file).exists() and file in list_shipped_scenarios():
        return shipped_scenario(file)
    return Path(file)


def run(args: argparse.Namespace) -> int:
    """Run the chosen action; returns the exit status."""
    action = getattr(args, "scenario_command", None)
    if action is None:
        args._parser.print_help()
        return 1
    if action == "generate":
        from tacter_ctrl.anatomy.phantom import VARIANTS, write_phantom
        from tacter_ctrl.errors import InputError

        variants = args.variant or list(VARIANTS)
        for v in variants:
            if v not in VARIANTS:
                raise InputError(f"unknown phantom variant {v!r}: use {', '.join(VARIANTS)}")
            print(write_phantom(args.output, v, seed=args.seed))
        return 0
    from tacter_ctrl.anatomy import load_scenario

    scenario = load_scenario(_resolve(args.file))
    if action == "check":
        from tacter_ctrl.anatomy.report import summary

        print(summary(scenario))
        if args.grids:
            from tacter_ctrl.anatomy.clearance import ClearanceField

            field = ClearanceField.build(scenario)
            print("  distance grids (0.25 mm, band 5 mm):")
            for name, g in field.grids.items():
                if g is None:
                    print(f"    {name:22s} none (outside the clearance region)")
                    continue
                src = "cache" if field.cache_hits.get(name) else "built"
                print(f"    {name:22s} {g.shape} {src} in {field.build_seconds[name]:.2f} s")
        print("OK")
        return 0
    if action == "show":
        from tacter_ctrl.anatomy.views import write_views

        for path in write_views(scenario, args.output):
            print(path)
        return 0
    return 1

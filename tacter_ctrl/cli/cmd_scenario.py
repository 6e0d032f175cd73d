"""``tacter scenario``: check, show and generate anatomy scenarios."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    """Add the ``scenario`` command with ``check``, ``show`` and ``generate``."""
    p = subparsers.add_parser("scenario", help="check, view and generate anatomy scenarios",
                              description="Anatomy scenarios (YAML + meshes / label maps).")
    sub = p.add_subparsers(dest="scenario_command", metavar="ACTION")
    c = sub.add_parser("check", help="validate a scenario and print a summary")
    c.add_argument("file", help="scenario YAML, a folder with scenario.yaml, or the name of a "
                   "shipped scenario")
    c.add_argument("--grids", action="store_true",
                   help="also build (or load) the distance grids and report build times")
    c.add_argument("--json", action="store_true", help="print the summary as JSON (mm)")
    s = sub.add_parser("show", help="write PNG slice views and a 3D view (GLB + HTML)")
    s.add_argument("file", help="scenario YAML, a folder with scenario.yaml, or the name of a "
                   "shipped scenario")
    s.add_argument("-o", "--output", required=True, help="output folder")
    g = sub.add_parser("generate", help="generate parametric nasal phantoms")
    g.add_argument("variant", nargs="*", help="typical, narrow, deviated (default: all)")
    g.add_argument("-o", "--output", required=True, help="parent folder of the scenarios")
    g.add_argument("--seed", type=int, default=0, help="jitter seed (default 0)")
    g.add_argument("--detailed", action="store_true",
                   help="detailed anatomy: turbinate scrolls, cartilaginous and bony septum, "
                   "ethmoid cells, and a closed sphenoid face (no opening unless declared)")
    g.add_argument("--sphenoidotomy", type=float, metavar="MM",
                   help="with --detailed or --cohort: declare a sphenoidotomy of this diameter "
                   "around the ostium (a scenario edit)")
    g.add_argument("--cohort", type=int, metavar="N",
                   help="N literature-sampled phantoms (cohort_00 ...), each with a closed face "
                   "and again with the --sphenoidotomy (default: the standard 12 mm; 0: none)")
    _register_import(sub)
    p.set_defaults(func=run, _parser=p)


def _register_import(sub) -> None:
    """``scenario import``: a segmentation + Slicer markups -> a scenario folder."""
    i = sub.add_parser("import", help="make a scenario folder from a .seg.nrrd or a folder of "
                       "per-structure NIfTI masks (TotalSegmentator) and a .mrk.json")
    i.add_argument("source", nargs="?", help=".seg.nrrd file or folder of .nii.gz masks "
                   "(optional with --ct)")
    i.add_argument("-o", "--output", required=True, help="scenario folder to create")
    i.add_argument("--markups", required=True,
                   help="3D Slicer .mrk.json: the point labelled 'entry' or 'nostril' is the "
                   "entry, the others are targets")
    i.add_argument("--name", help="scenario name (default: the folder's name)")
    i.add_argument("--role", action="append", default=[], metavar="NAME=ROLE",
                   help="role of a segment (wall, critical, free_space, target_region, skip), "
                   "overriding the name / SNOMED mapping; repeatable")
    i.add_argument("--robot", help="robot file to copy in (default: the shipped TACTER)")
    i.add_argument("--force", action="store_true", help="replace an existing output folder")
    i.add_argument("--ct", help="CT volume (NIfTI, HU): its air connected to the entry is the "
                   "airway")
    i.add_argument("--hu", type=float, default=-400.0,
                   help="air threshold of --ct, HU (default -400)")


def _run_import(args) -> int:
    import sys

    from tacter_ctrl.anatomy.importer import import_scenario
    from tacter_ctrl.anatomy.scenario import ROLES
    from tacter_ctrl.errors import InputError

    roles = {}
    for item in args.role:
        name, sep, role = item.partition("=")
        if not sep or role not in (*ROLES, "skip"):
            raise InputError(f"--role {item!r}: expected NAME=ROLE with ROLE one of "
                             f"{', '.join((*ROLES, 'skip'))}")
        roles[name] = role
    res = import_scenario(args.source, args.output, markups=args.markups, name=args.name,
                          roles=roles, robot=args.robot, force=args.force, ct=args.ct,
                          hu=args.hu)
    for w in res.warnings:
        print(f"warning: {w}", file=sys.stderr)
    for name, role in res.structures.items():
        print(f"  {name:32s} {role}")
    ap = res.approach
    if ap.get("source", "default") == "default":
        print("approach region: the default cylinder on the entry line")
    else:
        print(f"approach region: cut from {ap['source']}; the entry line free for "
              f"{ap['clear_length_mm']:.1f} mm in front of the entry, narrowest "
              f"{ap['narrowest_mm']:.2f} mm from it at {ap['narrowest_at_mm']:.1f} mm")
    print(res.path)
    return 0


def _resolve(file: str):
    """The scenario file: the workflow's one rule (a file, a folder with scenario.yaml, or a
    shipped scenario's name), as ``tacter plan`` and feasibility read it."""
    from tacter_ctrl.workflow import scenario_path

    return scenario_path(file)


def _generate(args: argparse.Namespace, variants: list[str]) -> int:
    from tacter_ctrl.anatomy.phantom import (
        STANDARD_SPHENOIDOTOMY_MM,
        detailed_params,
        write_cohort,
        write_phantom,
    )
    from tacter_ctrl.errors import InputError

    dia = args.sphenoidotomy
    if dia is not None and not (dia == 0 or 2.0 <= dia <= 40.0):
        raise InputError(f"--sphenoidotomy {dia:g}: give a diameter in mm (2-40), or 0 for none")
    if args.cohort is not None:
        if not 1 <= args.cohort <= 500:
            raise InputError(f"--cohort {args.cohort}: give 1-500 phantoms")
        dia = STANDARD_SPHENOIDOTOMY_MM if dia is None else dia
        for p in write_cohort(args.output, args.cohort, args.seed,
                              sphenoidotomy_mm=dia or None):
            print(p)
        return 0
    if dia is not None and not args.detailed:
        raise InputError("--sphenoidotomy needs --detailed (the simple phantoms have their "
                         "opening built in) or --cohort")
    for v in variants:
        params = detailed_params(v, sphenoidotomy_mm=dia or None) if args.detailed else None
        print(write_phantom(args.output, v, seed=args.seed, params=params))
    return 0


def run(args: argparse.Namespace) -> int:
    """Run the chosen action; returns the exit status."""
    action = getattr(args, "scenario_command", None)
    if action is None:
        args._parser.print_help()
        return 1
    if action == "import":
        return _run_import(args)
    if action == "generate":
        from tacter_ctrl.anatomy.phantom import VARIANTS
        from tacter_ctrl.errors import InputError

        variants = args.variant or list(VARIANTS)
        for v in variants:
            if v not in VARIANTS:
                raise InputError(f"unknown phantom variant {v!r}: use {', '.join(VARIANTS)}")
        return _generate(args, variants)
    from tacter_ctrl.anatomy import load_scenario

    scenario = load_scenario(_resolve(args.file))
    if action == "check":
        return _check(scenario, args)
    if action == "show":
        from tacter_ctrl.anatomy.views import write_views

        for path in write_views(scenario, args.output):
            print(path)
        return 0
    return 1


def _check(scenario, args) -> int:
    import json
    import sys

    from tacter_ctrl.anatomy.report import summary, summary_data

    if not args.json:
        print(summary(scenario))
    grids = {}
    if args.grids:
        from tacter_ctrl.anatomy.clearance import ClearanceField

        field = ClearanceField.build(scenario)
        if not args.json:
            print("  distance grids (0.25 mm, band 5 mm):")
        for name, g in field.grids.items():
            src = "cache" if field.cache_hits.get(name) else "built"
            grids[name] = None if g is None else {"shape": list(g.shape), "source": src,
                                                  "seconds": field.build_seconds[name]}
            if args.json:
                continue
            if g is None:
                print(f"    {name:22s} none (outside the clearance region)")
            else:
                print(f"    {name:22s} {g.shape} {src} in {field.build_seconds[name]:.2f} s")
    if args.json:
        d = summary_data(scenario)
        if args.grids:
            d["grids"] = grids
        print(json.dumps({**d, "ok": True}, indent=2))
    else:
        print("OK")
    sys.stdout.flush()
    return 0

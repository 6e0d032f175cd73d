"""``tacter workspace``: sample the reachable tip set; CSV points and PNG plots."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    """Add the ``workspace`` command."""
    p = subparsers.add_parser(
        "workspace", help="sample the reachable tip set; write CSV points and PNG plots",
        description="Sample the actuation range within every limit (tensions, one tendon per "
        "antagonistic pair, translations, strokes) and write workspace_points.csv (mm, N, "
        "deg), workspace_plane.png (in-plane workspace with the outer-bend / translation / "
        "inner-bend sweep) and workspace_3d.png (with base roll).")
    p.add_argument("--robot", help="robot file (default: the shipped TACTER)")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--samples", type=int, default=20000,
                   help="configurations per set (default 20000)")
    p.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    p.add_argument("--json", action="store_true",
                   help="print the files and the sampled reach (points, extent in mm) as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Write the files and print their paths."""
    from tacter_ctrl.errors import InputError
    from tacter_ctrl.ik.workspace import write_workspace
    from tacter_ctrl.model import TactModel
    from tacter_ctrl.robot_file import load_robot

    if args.samples < 1:
        raise InputError(f"--samples: must be >= 1, got {args.samples}")
    model = TactModel(load_robot(args.robot), use_codegen=False)
    paths = write_workspace(model, args.output, n=args.samples, seed=args.seed)
    if args.json:
        import json

        print(json.dumps(_reach(model, args, paths), indent=2))
    else:
        for path in paths:
            print(path)
    return 0


def _reach(model, args, paths) -> dict:
    """The JSON of ``--json``: files, and per sample set its point count and extent (mm) read
    back from the CSV just written."""
    import csv

    import numpy as np

    with open(paths[0], newline="") as fh:
        rows = list(csv.DictReader(fh))
    sets: dict = {}
    for name in dict.fromkeys(r["set"] for r in rows):
        p = np.array([[float(r[k]) for k in ("x_mm", "y_mm", "z_mm")] for r in rows
                      if r["set"] == name])
        sets[name] = {"points": len(p), "min_mm": np.round(p.min(0), 3).tolist(),
                      "max_mm": np.round(p.max(0), 3).tolist()}
    return {"robot": model.robot.name, "robot_file": str(model.robot.source),
            "samples": args.samples, "seed": args.seed,
            "files": {"points_csv": str(paths[0]), "plane_png": str(paths[1]),
                      "3d_png": str(paths[2])}, "sets": sets}

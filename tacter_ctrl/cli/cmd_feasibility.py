"""``tacter feasibility``: scenarios x targets x robot variants, planned at scale."""

from __future__ import annotations

import argparse
import os


def register(subparsers) -> None:
    """Add the ``feasibility`` command."""
    p = subparsers.add_parser(
        "feasibility", help="offline feasibility study: scenarios x targets x robot variants",
        description="Plan every (scenario, target, robot variant) query on a local process pool "
        "or a Dask cluster, append the results to DIR/results.sqlite (a re-run skips finished "
        "queries), and write DIR/results.csv and DIR/report.html (+ figures/). Targets: "
        "NAME[,NAME...] or 'all' (the scenario's named targets); grid:STRUCTURE:SPACING_MM "
        "(grid points inside a structure mesh, e.g. grid:sphenoid_ostium:1); "
        "grid:X0,Y0,Z0:X1,Y1,Z1:N or :NX,NY,NZ (a box in the anatomy frame, mm, corners "
        "included).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--scenarios", nargs="+", metavar="GLOB",
                   help="scenario files, folders with scenario.yaml, globs, or shipped names "
                   "(typical narrow deviated)")
    p.add_argument("--targets", action="append", metavar="NAMES|grid:SPEC",
                   help="target spec (repeatable)")
    p.add_argument("--robot", action="append", default=[], metavar="FILE",
                   help="robot variant file (repeatable; default: each scenario's robot)")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: one per CPU; 0: in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler to join, e.g. tcp://10.0.0.5:8786 (default: "
                   "$DASK_SCHEDULER_ADDRESS; needs pip install 'tacter[dask]')")
    p.add_argument("--planner", default="RRTConnect", help="RRTConnect, BITstar or RRTstar")
    p.add_argument("--time-limit", type=float, default=5.0, metavar="S",
                   help="OMPL planning time limit per query, s")
    p.add_argument("--timeout", type=float, default=120.0, metavar="S",
                   help="wall-clock limit per query (build, IK, planning, metrics), s")
    p.add_argument("--goal-tolerance-mm", type=float, default=0.5, metavar="MM",
                   help="tip tolerance of the goal, mm")
    p.add_argument("--seed", type=int, default=1, help="study seed (per-query seeds derive "
                   "from it)")
    p.add_argument("--retries", type=int, default=1,
                   help="retries of a query that raises, hangs or crashes its worker")
    p.add_argument("--retry-failed", action="store_true",
                   help="also rerun queries recorded as failed (error, timeout, crashed)")
    p.add_argument("--closest", type=int, default=3, metavar="K",
                   help="closest calls rendered in 3D per scenario in the report")
    p.add_argument("--no-report", action="store_true", help="skip report.html")
    p.add_argument("--report-only", action="store_true",
                   help="only (re)write the report from every query in DIR/results.sqlite")
    p.add_argument("--rebuild", action="store_true",
                   help="replace a damaged DIR/results.sqlite by one rebuilt from "
                   "DIR/results.csv (the damaged file is kept as results.sqlite.damaged-UTC), "
                   "then go on (finished queries are not rerun)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--cohort", type=int, metavar="N", default=None,
                   help="cohort study instead of --scenarios/--targets: write N generated people "
                   "(closed sphenoid face; again with a --opening sphenoidotomy) into "
                   "DIR/phantoms, plan the three sinus targets in each and write "
                   "DIR/reachability.csv/.md (phantom seed: --seed - 1)")
    p.add_argument("--opening", type=float, default=12.0, metavar="MM",
                   help="with --cohort: diameter of the standard sphenoidotomy")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="study folder")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run or resume the study; print a summary and the output paths."""
    from planners.feasibility import StudySpec, run_study
    from tacter_ctrl.errors import InputError

    if args.workers is not None and args.workers < 0:
        raise InputError(f"--workers must be >= 0, got {args.workers}")
    if args.retries < 0:
        raise InputError(f"--retries must be >= 0, got {args.retries}")
    if args.rebuild:
        from planners.feasibility.store import rebuild_from_csv

        kept, n = rebuild_from_csv(args.output)
        print(f"rebuilt {os.path.join(args.output, 'results.sqlite')} from results.csv: {n} "
              "results" + (f" (damaged store kept as {kept})" if kept else ""))
    if args.report_only:
        from planners.feasibility.report import write_report

        print(write_report(args.output, closest=args.closest))
        return 0
    if args.cohort is not None:
        return _cohort(args)
    if not args.scenarios or not args.targets:
        raise InputError("--scenarios and --targets are required (except with --report-only)")
    spec = StudySpec(scenarios=tuple(args.scenarios), targets=tuple(args.targets),
                     robots=tuple(args.robot), planner=args.planner, seed=args.seed,
                     time_limit=args.time_limit, timeout=args.timeout,
                     goal_tolerance=args.goal_tolerance_mm * 1e-3)
    s = run_study(spec, args.output, workers=args.workers, scheduler=args.scheduler,
                  retries=args.retries, retry_failed=args.retry_failed,
                  progress=not args.quiet, report=not args.no_report, closest=args.closest)
    print(f"{s.total} queries: {s.skipped} already done, {s.ran} run now ({s.planned} "
          f"planned, {s.failed} failed, {s.retried} retried) in {s.elapsed_s:.1f} s on "
          f"{s.executor}")
    print(s.store)
    print(os.path.join(args.output, "results.csv"))
    if not args.no_report:
        print(os.path.join(args.output, "report.html"))
    return 0


def _cohort(args: argparse.Namespace) -> int:
    from planners.feasibility.cohort import run_cohort
    from tacter_ctrl.errors import InputError

    if args.scenarios or args.targets or args.robot:
        raise InputError("--cohort makes its own scenarios and targets: drop --scenarios, "
                         "--targets and --robot")
    if not 1 <= args.cohort <= 500:
        raise InputError(f"--cohort must be 1-500 people, got {args.cohort}")
    if not 2.0 <= args.opening <= 40.0:
        raise InputError(f"--opening must be a diameter of 2-40 mm, got {args.opening:g}")
    workers = 2 if args.workers is None else args.workers
    s = run_cohort(args.output, args.cohort, max(args.seed - 1, 0), opening_mm=args.opening,
                   workers=workers, time_limit=args.time_limit, timeout=args.timeout,
                   progress=not args.quiet, report=not args.no_report)
    for line in s.lines():
        print(line)
    for f in s.files:
        print(f)
    return 0

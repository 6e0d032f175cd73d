"""``tacter plan``: plan an actuation sequence to a scenario target (mm, s at this edge)."""

from __future__ import annotations

import argparse
import json
import sys

from tacter_ctrl.errors import InputError


def add_planning_args(p: argparse.ArgumentParser, target_required: bool = True) -> None:
    """Flags shared by plan / run / demo."""
    from planners.planner import DEFAULT_PLANNER, DEFAULT_TIME_LIMIT, PLANNERS

    p.add_argument("--planner", default=DEFAULT_PLANNER, choices=PLANNERS,
                   help=f"OMPL planner (default {DEFAULT_PLANNER})")
    p.add_argument("--time-limit", type=float, default=DEFAULT_TIME_LIMIT, metavar="S",
                   help=f"planner time limit in s (default {DEFAULT_TIME_LIMIT:g})")
    p.add_argument("--seed", type=int, default=1, help="OMPL seed (default 1)")
    p.add_argument("--tolerance", type=float, default=0.5, metavar="MM",
                   help="tip tolerance of the goal in mm (default 0.5)")


def parse_target(text: str):
    """NAME -> str; 'X,Y,Z' (mm) -> (3,) m."""
    from tacter_ctrl.cli.cmd_fk import parse_vector

    if "," in text:
        v = parse_vector(text, "--target")
        return tuple(x * 1e-3 for x in v)
    return text


def scenario_path(text: str | None):
    """A scenario file path, or the name of a shipped scenario (default: typical)."""
    from tacter_ctrl.workflow import scenario_path as resolve

    try:
        return resolve(text)
    except InputError as exc:
        raise InputError(f"--{exc}") from None

def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="plan a collision-free actuation sequence to a target",
                       description="Plan with OMPL from the retracted, straight robot to a "
                       "scenario target (name, or X,Y,Z in mm in the anatomy frame). The whole "
                       "body must clear every structure by its margin; the path is re-verified "
                       "every 0.1 mm of tip motion and timed under the rig's actuator limits.")
    p.add_argument("--scenario", required=True, help="scenario file or shipped scenario name")
    p.add_argument("--target", required=True, help="target NAME or X,Y,Z (mm, anatomy frame)")
    p.add_argument("-o", "--output", required=True, metavar="PLAN.json", help="plan file")
    add_planning_args(p)
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("--suggest-opening", action="store_true",
                   help="find the smallest standard sphenoidotomy (4-20 mm, 1 mm steps) that "
                   "makes the target reachable (the scenario's declared one re-sized, else one "
                   "in the wall that seals the target, on the entry axis); the plan written is "
                   "the one through that opening")
    p.add_argument("--open-wall", metavar="NAME",
                   help="with --suggest-opening: the wall to open (default: the sealing one)")
    p.set_defaults(func=run)


def plan_from_args(args, progress=None):
    """(PlanResult, PlanningProblem) for parsed plan/run/demo arguments."""
    from planners.pipeline import plan
    from planners.problem import build_problem

    if not args.tolerance > 0:
        raise InputError(f"--tolerance must be > 0 mm, got {args.tolerance}")
    problem = build_problem(scenario_path(args.scenario), parse_target(args.target),
                            goal_tolerance=args.tolerance * 1e-3, progress=progress)
    return plan(problem, args.planner, args.seed, args.time_limit, progress=progress), problem


def format_call(c: dict) -> str:
    """'carotid_right 4.210 mm at s = 38.0 mm, t = 6.20 s' from a summary's clearance entry
    (s along the body from the base of the flexible section; '> x' for a lower bound)."""
    where = "on the shaft, " if c["s_mm"] < 0 else ""
    return (f"{c['structure']} {'> ' if c['clearance_lower_bound'] else ''}"
            f"{c['clearance_mm']:.3f} mm at {where}s = {c['s_mm']:.1f} mm, t = {c['t_s']:.2f} s")


def print_summary(result, out=None) -> None:
    from planners.pipeline import summary

    out = out or sys.stdout
    s = summary(result)
    status = "success" if s["success"] else "FAILED"
    print(f"{status}: {s['reason']}", file=out)
    print(f"  target {s['target']} at {s['target_mm']} mm; planner {s['planner']}, seed "
          f"{s['seed']}", file=out)
    for line in s.get("scenario_edits") or []:
        print(f"  scenario edit: {line}", file=out)
    print(f"  planning time {s['planning_time_s']:.3f} s (total {s['total_time_s']:.3f} s)",
          file=out)
    if s["success"]:
        print(f"  tip path length {s['path_length_tip_mm']:.2f} mm; {s['waypoints']} waypoints, "
              f"{s['samples']} samples, duration {s['duration_s']:.1f} s", file=out)
        bound = s["min_clearance_lower_bound"]
        roles = ", ".join(f"{k} {'> ' if bound.get(k) else ''}{v:.3f} mm"
                          for k, v in s["min_clearance_mm"].items())
        print(f"  min clearance per role (exact mesh distance): {roles}; min margin slack "
              f"{s['min_slack_mm']:.3f} mm", file=out)
        crit = [c for c in s["clearance"]["structures"].values() if c["role"] == "critical"]
        if crit:
            print("  closest approach per critical structure:", file=out)
            for c in sorted(crit, key=lambda c: c["clearance_mm"]):
                print(f"    {format_call(c)}", file=out)
        tv = s["actuator_travel"]
        print(f"  actuator travel: insertion {tv['base_insertion_mm']:.1f} mm, roll "
              f"{tv['base_roll_deg']:.0f} deg, outer tension {tv['outer_tension_n']:.2f} N, "
              f"inner tension {tv['inner_tension_n']:.2f} N, inner translation "
              f"{tv['inner_translation_mm']:.1f} mm; path length in actuator space "
              f"{s['path_length_actuator']:.1f}", file=out)
        for i, ph in enumerate(s["phases"] or [], 1):
            print(f"  phase {i}: {ph}", file=out)
        print(f"  follow-the-leader deviation {s['follow_leader_deviation_mm']:.3f} mm; goal "
              f"error {s['goal_error_mm']:.4f} mm; verified {s['verified']}", file=out)


def run(args) -> int:
    from planners.pipeline import summary
    from tacter_ctrl.plans import save_plan

    def progress(msg):
        if not args.json:
            print(f"[plan] {msg}", file=sys.stderr)

    if args.suggest_opening:
        return _suggest(args, progress)
    if args.open_wall:
        raise InputError("--open-wall needs --suggest-opening")
    result, _ = plan_from_args(args, progress)
    save_plan(result.plan, args.output)
    if args.json:
        print(json.dumps({**summary(result), "plan_file": str(args.output)}))
    else:
        print_summary(result)
        print(f"  plan written to {args.output}")
    return 0 if result.success else 1


def _suggest(args, progress) -> int:
    """``--suggest-opening``: bisect the standard openings, plan through the smallest."""
    from planners.pipeline import plan, summary
    from planners.problem import build_problem
    from planners.surgery import suggest_opening
    from tacter_ctrl.plans import save_plan

    if not args.tolerance > 0:
        raise InputError(f"--tolerance must be > 0 mm, got {args.tolerance}")
    kw = {"planner": args.planner, "seed": args.seed, "time_limit": args.time_limit,
          "goal_tolerance": args.tolerance * 1e-3}
    target = parse_target(args.target)
    sug = suggest_opening(scenario_path(args.scenario), target, wall=args.open_wall,
                          plan_kwargs=kw, progress=progress)
    if args.json:
        doc = {"opening": sug.to_dict()}
    else:
        print(sug.message)
        for t in sug.trials:
            print(f"  tried {t.diameter_mm:g} mm: {'plans' if t.success else 'fails'} "
                  f"({t.seconds:.1f} s)")
    if sug.scenario is None:
        if args.json:
            print(json.dumps(doc))
        return 1
    kw.pop("goal_tolerance")
    problem = build_problem(sug.scenario, target, goal_tolerance=args.tolerance * 1e-3)
    result = plan(problem, **kw)
    save_plan(result.plan, args.output)
    if args.json:
        print(json.dumps({**doc, **summary(result), "plan_file": str(args.output)}))
    else:
        print_summary(result)
        print(f"  plan written to {args.output} (scenario with the opening: {sug.scenario})")
    return 0 if result.success else 1

"""A feasibility study on two phantoms: which targets can the robot reach without touching
a critical structure, and with how much clearance?

A study is scenarios x targets (x robot variants); every query is planned (IK goals, OMPL,
dense re-verification), stored in an append-only SQLite file and summarised as CSV and HTML.
Re-running the same study skips the queries already done. mm in the results.

    python examples/05_feasibility_two_phantoms.py          # three targets, HTML report
    python examples/05_feasibility_two_phantoms.py --fast   # one target, no report
"""

from _common import FAST, out_dir

from planners.feasibility import ResultStore, StudySpec, run_study
from tacter_ctrl.anatomy import shipped_scenario

targets = ("sphenoid_ostium",) if FAST else ("sphenoid_ostium", "sellar_face",
                                              "prepontine_cistern")
spec = StudySpec(scenarios=(str(shipped_scenario("typical")), str(shipped_scenario("narrow"))),
                 targets=(",".join(targets),), time_limit=1.0 if FAST else 5.0)
folder = out_dir("feasibility")
summary = run_study(spec, folder, workers=0, progress=False, report=not FAST)
print(f"{summary.total} queries: {summary.ran} run now, {summary.skipped} already done, "
      f"{summary.planned} planned, in {summary.elapsed_s:.1f} s")

with ResultStore(folder, readonly=True) as store:
    for r in sorted(store.results(), key=lambda r: (r.scenario, r.target)):
        print(f"  {r.scenario:8s} {r.target:20s} {r.outcome:22s} min clearance "
              f"{r.min_clearance_mm:6.2f} mm  ({r.reason})")
print(f"results: {folder / 'results.csv'}" + ("" if FAST else f", {folder / 'report.html'}"))

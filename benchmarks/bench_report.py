"""Report benchmark (issue 14): time to write a run's report (the plotly HTML, the PNGs, the
GLB) and the HTML's size, against the same plan's planning time (OMPL or direct motion) and
post-processing time (dense re-verification with the exact clearances).

    python benchmarks/bench_report.py [--runs 3] [--scenario typical] [--target sellar_face]

Each run plans with a new seed (the problem, its IK goals and grids built once) and writes a
full report folder without execution; medians over the runs and the ratio report / planning
(the baseline measured in the same process).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numpy as np


def main() -> int:
    from planners.pipeline import plan
    from planners.problem import build_problem
    from tacter_ctrl.anatomy import shipped_scenario
    from tacter_ctrl.workflow.report import write_report

    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--scenario", default="typical")
    ap.add_argument("--target", default="sellar_face")
    a = ap.parse_args()
    pb = build_problem(shipped_scenario(a.scenario), a.target)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for s in range(1, a.runs + 1):
            r = plan(pb, seed=s)
            t0 = time.perf_counter()
            write_report(os.path.join(tmp, f"run{s}"), r, pb)
            wall = time.perf_counter() - t0
            rep = json.load(open(os.path.join(tmp, f"run{s}", "report.json")))["report"]
            rows.append((r.planning_time, r.postprocess_time, wall, rep["html_s"], rep["png_s"],
                         rep["glb_s"], rep["html_bytes"]))
    m = np.median(np.array(rows, float), axis=0)
    print(f"{a.scenario} / {a.target}: {a.runs} runs (medians)")
    print(f"  planning time (OMPL / direct)     {m[0]:8.3f} s")
    print(f"  post-processing (exact clearance) {m[1]:8.3f} s")
    print(f"  report total                      {m[2]:8.3f} s   = {m[2] / max(m[0], 1e-9):.1f}x "
          f"the planning time, {m[2] / max(m[0] + m[1], 1e-9):.2f}x planning + post-processing")
    print(f"    HTML (plotly, 3D + animation)   {m[3]:8.3f} s, {m[6] / 1e6:.2f} MB "
          "(plotly.js embedded: ~4.6 MB of it)")
    print(f"    PNGs (slices, clearance, act.)  {m[4]:8.3f} s")
    print(f"    GLB                             {m[5]:8.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

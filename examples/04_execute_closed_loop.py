"""The notebook flow: load a scenario, plan, execute closed loop, report, plot.

The five lines below are all a notebook needs (``import tacter_ctrl as tc``). The simulated
rig has a perturbed true robot and a noisy EM tracker; closed loop, an EKF estimates the tip
and a DLS controller corrects the plan's feed-forward. SI inside; the report is in mm.

    python examples/04_execute_closed_loop.py           # closed loop to the sphenoid ostium
    python examples/04_execute_closed_loop.py --fast    # short plan, open loop (test suite)
"""

import matplotlib

matplotlib.use("Agg")
from _common import FAST, out_dir

import tacter_ctrl as tc

if FAST:
    sc = tc.load_scenario("typical")
    pose = sc.entry.base_pose(0.0, 0.0)
    target = pose[:3, 3] + 36e-3 * pose[:3, 2]      # m: a short plan along the entry axis
else:
    target = "sphenoid_ostium"

sc = tc.load_scenario("typical")
plan = tc.plan_to(sc, target, time_limit=1.0 if FAST else 5.0)
ex = tc.execute(plan, rig="sim", closed_loop=not FAST,
                rig_options={"dt": 5e-3} if FAST else None)     # fast: a coarser rig step
report = tc.report(plan, ex)
fig = report.plot()

s = report.to_json()["execution"]
print(f"{'closed' if ex.closed_loop else 'open'} loop: tip error mean {s['mean_error_mm']:.3f} "
      f"mm, max {s['max_error_mm']:.3f} mm, final {s['final_error_mm']:.3f} mm")
folder = out_dir("execute_closed_loop")
fig.savefig(folder / "execution.png", dpi=90)
files = report.write(folder / "report")
print(f"wrote {folder / 'execution.png'} and the report folder {folder / 'report'} "
      f"({len(files)} files)")
assert ex.completed

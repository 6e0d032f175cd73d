"""Plan to a target in a shipped phantom and look at the plan.

OMPL plans the actuation sequence (base insertion, base roll, tendon tensions, inner
translation) from the retracted straight robot; the whole body keeps every structure's
margin, re-verified densely. We print the plan's numbers and plot the tip path and the
clearance over time. SI inside (m, s, N); mm in prints and plots.

    python examples/03_plan_in_phantom.py           # sphenoid ostium of the typical phantom
    python examples/03_plan_in_phantom.py --fast    # a short plan (the test suite's version)
"""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from _common import FAST, out_dir

import tacter_ctrl as tc

sc = tc.load_scenario("typical")
if FAST:       # 6 mm beyond the straight robot's tip, on the entry axis
    pose = sc.entry.base_pose(0.0, 0.0)
    target = pose[:3, 3] + 36e-3 * pose[:3, 2]
else:
    target = "sphenoid_ostium"
plan = tc.plan_to(sc, target, time_limit=1.0 if FAST else 5.0)
print(f"{'planned' if plan.success else 'no plan'}: {plan.reason or 'solved'}")
assert plan.success

st, tr = plan.stats, plan.trajectory
print(f"  target {plan.target_name} at {np.round(plan.target_point * 1e3, 2)} mm")
print(f"  tip path {st.path_length_tip * 1e3:.1f} mm, {len(tr.t)} samples over "
      f"{st.duration:.1f} s, goal error {st.goal_error * 1e3:.3f} mm")
print("  min clearance: " + ", ".join(f"{role} {g * 1e3:.2f} mm"
                                      for role, g in st.min_clearance.items()))
print(f"  columns {tr.q_names}; final q "
      f"{np.round(tr.q[-1], 4).tolist()} (m, rad, N, N, m)")

fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
ax1.plot(tr.tip[:, 1] * 1e3, tr.tip[:, 2] * 1e3, "k-")
ax1.plot(*(plan.target_point[1:] * 1e3), "r*", ms=10)
ax1.set(xlabel="y (mm)", ylabel="z (mm)", title="planned tip (anatomy frame)")
ax1.set_aspect("equal")
ax2.plot(tr.t, tr.min_clearance * 1e3)
ax2.axhline(0, c="r", lw=0.8)
ax2.set(xlabel="time (s)", ylabel="margin slack (mm)", title="clearance along the plan")
fig.tight_layout()
png = out_dir("plan_in_phantom") / "plan.png"
fig.savefig(png, dpi=90)
tc.save_plan(plan, png.with_name("plan.json"))
print(f"  wrote {png} and {png.with_name('plan.json')}")

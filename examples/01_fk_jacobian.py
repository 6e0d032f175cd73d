"""Forward kinematics and the tip Jacobian of a custom robot file.

We copy the shipped TACTER robot file, make the inner robot's flexible section 10 mm longer,
load it, bend it with the outer and the left inner tendon, and print the tip and three columns of
the position Jacobian (mm per N of tension, mm per mm of translation). SI inside: tensions in N,
lengths in m; mm only when printing.

    python examples/01_fk_jacobian.py
"""

import numpy as np
import yaml
from _common import out_dir

import tacter_ctrl as tc
from tacter_ctrl.robot_file import default_robot_path

# -- a custom robot file: the shipped one with a longer inner robot
doc = yaml.safe_load(default_robot_path().read_text())
inner = doc["tubes"][-1]
inner["length_mm"] = inner["length_mm"] + 10.0
path = out_dir("fk_jacobian") / "tacter_longer_inner.yaml"
path.write_text(yaml.safe_dump(doc, sort_keys=False))

robot = tc.load_robot(path)
model = tc.TactModel(robot)
print(f"robot {robot.name}: tubes {robot.tube_names}, tendons {robot.tendon_names}")

# -- forward kinematics (SI: N, m)
act = model.actuation(tensions={"outer": 3.0, "inner_left": 0.4},
                      translations={"inner": 20e-3})
fk = model.solve(act)
print(f"tip {np.round(fk.tip_position * 1e3, 3)} mm ({fk.method}, {len(fk.backbone)} nodes)")

# -- the tip Jacobian by automatic differentiation through the solve
jac = model.jacobian(act)
names = ["tension:outer", "tension:inner_left", "translation:inner"]
names = [n for n in names if n in jac.input_names]
J = jac.columns(names)[:3]              # (3, 3): m per N, m per m
for n, col in zip(names, J.T, strict=True):
    unit, scale = ("mm per mm", 1.0) if "transl" in n else ("mm per N", 1e3)
    print(f"  d tip / d {n:22s} = {np.round(col * scale, 3)} {unit}")

# -- check one column against a finite difference (an oracle anyone can run)
h = 1e-3
fk2 = model.solve(model.actuation(tensions={"outer": 3.0 + h, "inner_left": 0.4},
                                  translations={"inner": 20e-3}))
fd = (fk2.tip_position - fk.tip_position) / h
print(f"  finite difference, outer tension: {np.round(fd * 1e3, 3)} mm per N")
assert np.allclose(fd, J[:, 0], atol=0.05 * np.abs(J[:, 0]).max())

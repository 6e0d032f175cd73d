"""Inverse kinematics: tendon tensions, translation and base roll that put the tip at a point.

The target is in the robot's base frame (m, at zero insertion and roll). IPOPT solves over
the model's Cosserat equations; the result is typed (success, reason, tip error, iterations).
We check the answer with forward kinematics, an independent evaluation.

    python examples/02_ik_to_point.py
"""

import numpy as np

import tacter_ctrl as tc
from tacter_ctrl.ik import IKProblem, IKSolver

robot = tc.load_robot()
model = tc.TactModel(robot, use_codegen=False)
# a reachable point: where some actuation puts the tip (m, base frame)
known = model.actuation(tensions={"outer": 5.0, "inner_right": 0.5},
                        translations={"inner": 18e-3}, base_roll=np.radians(30.0))
target = model.solve(known).tip_position

problem = IKProblem(target=target,
                    free=("tensions", "translations", "base_roll"))
res = IKSolver(model).solve(problem)
act = res.actuation
print(f"target {np.round(target * 1e3, 3)} mm: {'reachable' if res.success else 'NOT reachable'} "
      f"({res.reason}), tip error {res.tip_error * 1e3:.2e} mm, {res.iterations} iterations")
print("  tensions " + ", ".join(f"{n} {t:.3f} N" for n, t in
                               zip(robot.tendon_names, act.tensions, strict=True)))
print(f"  inner translation {act.translations[-1] * 1e3:.2f} mm, base roll "
      f"{np.degrees(act.base_roll):.1f} deg")

# -- the oracle: forward kinematics of the IK answer lands on the target
tip = model.solve(act).tip_position
print(f"  FK of the answer: {np.round(tip * 1e3, 4)} mm")
assert res.success and np.linalg.norm(tip - target) < 1e-6

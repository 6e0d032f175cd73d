"""Tolerances and sizes of the planning tests (SI)."""

#: Goal tolerance of the tip, m (issue 5 default).
GOAL_TOL = 0.5e-3
#: Largest node motion between motion checks, m.
MOTION_RES = 0.5e-3
#: Largest tip motion between re-verified samples, m (+1 % for the split rounding).
VERIFY_STEP = 0.1e-3 * 1.01
#: Success rate required over seeds.
SUCCESS_RATE = 0.95
#: Seeds per (scenario, target) in the default run; the full 20 run under -m slow.
FAST_SEEDS = 1
FULL_SEEDS = 20
#: Plan-file round trip (mm rounding to 1e-9 mm in the file), m.
ROUNDTRIP = 1e-9
#: Actuator limits: relative slack of the finite-difference speed check.
SPEED_SLACK = 1.02

"""Tolerances of the experiment and calibration tests (SI), with why.

Recovery: data from the simulated rig (paper13 protocol, ideal tension sensors, 0.5 mm RMS EM
tracker, the default :class:`hardware.plants.TruthPerturbation`), calibrated with the default
options. Well-identified parameters get absolute/relative tolerances a few standard errors
wide plus the bias from unmodelled rig effects (8 um backlash, encoder quantisation, the
hysteresis state lagging the first 40 um of a reversal). The outer robot's modulus, tendon
offset and compliance are weakly identified (its stroke stops at the tension ceiling after
two poses per series) and held to the truth within K_SIGMA of their own standard errors.
"""

import math

#: parameterised closed form vs TactModel.solve (same equations), m
PARAM_MODEL_EXACT = 1e-12

#: relative error of inner modulus and inner tendon offsets
INNER_REL = 0.03
#: base offset, m (per axis)
BASE_OFFSET = 0.15e-3
#: base roll and tilt, rad
BASE_ANGLE = math.radians(0.4)
#: inner tendon series compliance, m/N (truth: rig file's 25 um/N)
INNER_COMPLIANCE = 5e-6
#: inner tendon friction (truth 0.06)
FRICTION = 0.012
#: weakly identified parameters: |fit - truth| <= K_SIGMA std errors
K_SIGMA = 3.0
#: held-out mean tip error reduction required (issue 9 acceptance)
MIN_REDUCTION = 0.70
#: the nominal model's held-out error must be substantial for the reduction to mean anything, m
MIN_BEFORE = 1.0e-3

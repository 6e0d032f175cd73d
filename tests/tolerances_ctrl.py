"""Tolerances of the estimation and control tests (SI), with where each comes from."""

#: closed-loop acceptance of issue 7 on a bent configuration (mean, max), m
CLOSED_LOOP_MEAN_M = 0.5e-3
CLOSED_LOOP_MAX_M = 1.5e-3
#: open loop must look like the paper's model error (1-4 mm means, IN..IF)
OPEN_LOOP_MEAN_RANGE_M = (0.5e-3, 4e-3)
#: estimated bias within this of the truth with 10 mm outliers injected (0.5 mm EM noise)
BIAS_WITH_OUTLIERS_M = 0.4e-3
#: true tip deviation from the plan during a 2 s tracker dropout (stated bound in the note)
DROPOUT_DEVIATION_M = 3e-3
#: base-insertion axis: the true tip follows the stage (m)
BASE_FOLLOW_M = 5e-6
#: teleop: commanded 1 mm/s for 1 s -> distance moved (mm), direction cosine to the command
TELEOP_DISTANCE_RANGE = (0.6, 1.5)
TELEOP_DIRECTION_COS = 0.9
#: teleop: tip drift while holding on input timeout (0.65 s window), m
TELEOP_HOLD_DRIFT_M = 0.25e-3
#: teleop: scripted +z 1 mm/s for 1.5 s -> the TRUE tip's displacement (mean over 0.2 s before
#: and 0.3 s at the end of the hold after it) within this of (0, 0, 1.5) mm, at the nominal
#: 200 Hz tick and at a 5x slower one. The loop servoes the *estimated* tip onto the desired
#: tip (which moves 1.5 mm to one tick of the command), so the true displacement is off by
#: the change of the estimator's error (0.5 mm RMS EM noise, model bias) between the two
#: windows: measured 0.14-0.22 mm over seeds 0-4, the two tick rates within 0.03 mm of each
#: other. Integrating over the nominal tick instead moved it 0.3 mm at the 5x slower tick.
TELEOP_DISPLACEMENT_M = 0.3e-3
#: closed-loop target reached through the OpenIGTLink bridge: setpoint equals the sent point
IGTL_POINT_M = 1e-6
#: outer loop re-timing: predicted max error after re-timing OB-IF-R with the rig's bias.
#: The target is RollSchedulerOptions.retime_error (0.35 mm) or the 3x slow-down cap,
#: whichever comes first; at the cap 0.44 mm is predicted (runs then measure 0.35-0.45 mm)
RETIME_PREDICTED_M = 0.6e-3
#: DLS with every tendon slack: model tip error after 3 s of tracking a 1 N bend (5.3 mm of
#: tip motion, m); measured 0 after 1.75 s (the straight robot's singular damping slows the
#: first second)
SLACK_TRACK_M = 0.05e-3
#: controller clearance from the combined 0.5 mm slack grid vs the exact field, where the
#: fixture acts (slack -1..4 mm): trilinear resampling of a min/max of distance fields is
#: off most at their kinks; measured up to 0.23 mm over 600 random configurations
FIXTURE_VS_EXACT_M = 0.3e-3

"""Tolerances of the hardware tests, each with its reason."""

# Conversions are closed-form; only float rounding separates them from a hand calculation.
CONVERSION_REL = 1e-12

# Frame signals travel as float32 on the wire: 24-bit mantissa, relative error <= 6e-8.
FLOAT32_REL = 1e-6

# Frame streaming: the emulator streams at 1 kHz of device time; the acceptance floor is 500 Hz,
# measured over a window of >= 1 s so that scheduler stalls on a loaded 2-core machine average out.
MIN_FRAME_RATE_HZ = 500.0
RATE_WINDOW_S = 1.0

# Watchdogs fire after 200 ms; on a loaded machine a thread may be late by a scheduler tick or
# a GC pause, so a reaction is accepted within 200 ms + 800 ms. (The bound is about the watchdog
# existing and acting, the 200 ms figure itself is tested on the simulated clock, exactly.)
WATCHDOG_S = 0.2
WATCHDOG_SLACK_S = 0.8

# Generous deadline for anything over a pty (process start-up with numpy import ~1-2 s).
PTY_TIMEOUT_S = 20.0

# Crash safety: >= 99 % of frames up to 1 s before SIGKILL must be read back (acceptance).
CRASH_RECOVERY_FRACTION = 0.99

# Position control settles within a couple of encoder counts (quantisation 0.168 um/count,
# proportional loop with a one-count dead band).
POSITION_SETTLE_M = 1.0e-6

# Simulated tracker: sample RMS over 2000 samples of a 0.5 mm RMS noise is within ~3 %.
TRACKER_RMS_REL = 0.1

# Conformance suite: the emulator answers within one 1 ms loop on an idle machine; 1 s covers a
# loaded 2-core machine (a wait ends as soon as the answer is there).
CONFORMANCE_ANSWER_S = 1.0

# Fail-safe acceptance (issue 19): after a thread of the serial rig fails, the device sees STOP
# within 50 ms (bytes on the wire, measured at the emulator).
FAILSAFE_STOP_S = 0.05

# Tension ceiling on the model plant: the true tension never exceeds the ceiling by more than
# 2 % (acceptance), and after a back-off it is below the ceiling.
CEILING_OVERSHOOT_REL = 0.02

# Velocity commands stop at the soft limit: the true carriage may pass it by at most one count
# (encoder quantisation of the position the device holds).
SOFT_LIMIT_COUNTS = 1

# Bench (issue 13). Registration acceptance: the hidden tracker <- robot-base transform is
# recovered within 0.5 mm and 0.5 deg (6 straight poses, 0.5 mm RMS EM noise, 16 samples a
# pose: the expected error is ~0.15 mm / 0.1 deg, so this holds with margin on any seed).
REG_TRANSLATION_M = 0.5e-3
REG_ROTATION_RAD = 0.5 * 3.141592653589793 / 180
# Fitzpatrick's formulas are expectations: averaged over 400 trials the measured RMS FRE and
# TRE agree within 20 % (acceptance; the sampling error of 400 trials is ~3-4 %).
FITZPATRICK_REL = 0.20
# Our Arun fit against scikit-surgerycore's: same method, round-off apart.
ARUN_VS_SKSURGERY = 1e-9
# Bench end to end: the emulator prints its PTY and IGTL lines within 20 s on a loaded 2-core
# machine (it builds the model plant first; ~3 s idle).
BENCH_START_S = 20.0
# Closed loop through the bench (serial rig + OpenIGTLink tracker + registration), scored
# against the emulator's true tip: the acceptance numbers, mean <= 0.5 mm and
# max <= 1.5 mm.
BENCH_CLOSED_LOOP_MEAN_M = 0.5e-3
BENCH_CLOSED_LOOP_MAX_M = 1.5e-3
# The same plan through the bench and in process (both registered into the base as mounted)
# gives mean errors within 0.2 mm (acceptance). Measured 0.03 mm apart on OS-IN-L (0.10 vs
# 0.07 mm): EM noise and the bench's transport lag are what separates them.
BENCH_VS_IN_PROCESS_M = 0.2e-3
# A lost tracker during a closed-loop run (teleop, execute): the acceptance, rig time
# from the tracker server's kill to the rig's TRACKER fault and STOP (the IGTL client sees the
# closed socket at once and the loop reads the tracker every tick: one tick plus the
# emulator's next poll, 5 ms; measured 10-40 ms).
TRACKER_LOSS_HOLD_S = 0.3
# A registered scenario's targets and structures (one registration, 0.5 mm FLE on the markups
# and on the pointer) against the original phantom, in the robot base frame: a single draw of
# an error whose RMS is Fitzpatrick's TRE at that point; 3x the RMS is beyond the 99th
# percentile of the 3-D error's length (Maxwell-like: 99 % below ~2.0x the RMS).
REGISTERED_TRE_FACTOR = 3.0

"""Calibrate the model from a recorded experiment log.

First we record one: the paper's validation protocol on the simulated rig (its true robot is
perturbed from the nominal one, the EM tracker is noisy), through the same rig/tracker
factory the CLI uses. Then we fit the model's parameters to the log and compare the held-out
tip errors of the nominal and the calibrated model (the table is in mm).

    python examples/06_calibrate_from_log.py          # the paper's 12 configurations
    python examples/06_calibrate_from_log.py --fast   # 2 configurations, loading only (tests)
"""

from _common import FAST, out_dir

import tacter_ctrl as tc
from hardware.sim_device import SensorErrors
from tacter_ctrl.experiments.calibration import CalibrationOptions, calibrate, format_parameters
from tacter_ctrl.experiments.protocol import get_protocol
from tacter_ctrl.experiments.records import load_recording
from tacter_ctrl.experiments.runner import run_protocol

robot = tc.load_robot()
proto = get_protocol("paper13")
if FAST:
    proto = proto.only(["OS-IF-L", "OB-IH-R"]).with_options(unload=False)
log = out_dir("calibrate") / "experiment.mcap"

# -- record: the protocol on the simulated rig (10 ms steps, sensors as calibrated)
rig = tc.make_rig("sim", robot, seed=5, log=log,
                  sim={"dt": 10e-3, "sensor_errors": SensorErrors(0.0, 0.0)})
with rig, tc.make_tracker("sim", rig, seed=6) as tracker:
    run = run_protocol(rig, tracker, robot, proto, log)
print(f"recorded {len(run.steps)} poses of {len(proto.configurations)} configurations "
      f"to {log}")

# -- calibrate from the log; hold out one configuration to judge the fit
rec = load_recording(log, robot)
held_out = ("OB-IH-R",) if FAST else ("OS-IN-L", "OS-IH-R", "OS-IF-L", "OB-IN-R", "OB-IH-L",
                                      "OB-IF-R")
res = calibrate([rec], robot, options=CalibrationOptions(holdout=held_out))
print(format_parameters(res))
before, after = res.before.overall_mean * 1e3, res.after.overall_mean * 1e3
print(f"held-out mean tip error: nominal {before:.2f} mm -> calibrated {after:.2f} mm")
assert after < before

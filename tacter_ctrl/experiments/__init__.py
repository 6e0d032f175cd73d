"""Experiments: the paper's validation protocol on a rig, its table and plot, and model
calibration from the recorded runs.

* :func:`~tacter_ctrl.experiments.protocol.paper13` — the thirteen configurations.
* :func:`~tacter_ctrl.experiments.runner.run_protocol` — step, record, compare (rig + tracker).
* :func:`~tacter_ctrl.experiments.table.validation_table` / ``format_table`` — the table.
* :func:`~tacter_ctrl.experiments.plots.plot_tip_paths` — Fig. 6(e)-like tip paths.
* :func:`~tacter_ctrl.experiments.calibration.calibrate` — least squares on the CasADi closed
  form, with uncertainty and a held-out split; ``write_calibrated_robot``.

Imports model, robot and hardware; never planners, control or cli.
"""

from tacter_ctrl.experiments.errors import CalibrationError, ExperimentError
from tacter_ctrl.experiments.protocol import Configuration, Protocol, get_protocol, paper13

__all__ = ["CalibrationError", "Configuration", "ExperimentError", "Protocol",
           "get_protocol", "paper13"]

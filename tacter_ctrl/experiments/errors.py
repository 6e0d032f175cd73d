"""Errors of the experiment and calibration layer (all :class:`~tacter_ctrl.errors.TacterError`)."""

from __future__ import annotations

from tacter_ctrl.errors import TacterError


class ExperimentError(TacterError):
    """A protocol that cannot run (unknown protocol, rig or tracker problem, bad options)."""


class CalibrationError(TacterError):
    """Calibration input that cannot be used (log without tracker data, unknown parameter,
    log of another robot) or a fit that failed."""

"""Our estimator interface: what the executor, controller and teleop see of any filter.

Sensors arrive at their own rates and with their own timestamps; each has its own update::

    est.reset(t0, a0)                       # axis positions (n_axes,) m / rad at rig time t0
    est.predict(t, command)                 # process model up to t (command: axis setpoints)
    est.update_encoders(t, positions)       # (n_axes,) m / rad, 1 kHz
    est.update_tensions(t, tensions)        # (n_sensors,) N, tension sensors
    est.update_tip(t, position)             # (3,) m EM sample measured at t (< now: latency)
    est.mark_tip_missing(t)                 # an explicit tracker gap
    s = est.snapshot()                      # EstimatorState (frozen)

``tip()`` is the estimated true tip ((3,) m, base frame at zero insertion).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from tacter_ctrl.errors import TacterError

__all__ = ["EstimatorError", "EstimatorState", "TipEstimator"]


class EstimatorError(TacterError):
    """Bad estimator input (shape, time going backwards) or a diverged filter."""


@dataclass(frozen=True)
class EstimatorState:
    """A snapshot of a running estimator (SI).

    t : s; positions, rates : (n_axes,) m, m/s (rad, rad/s for base roll); tip : (3,) m;
    tip_cov : (3, 3) m^2; bias : (3,) m, model-error tip offset; tension_bias : (n_sensors,) N;
    stiffness_scale : effective tension scale (true / nominal); em_age : s since the last
    accepted EM sample (inf: none yet); rejected : EM samples gated out so far;
    accepted : EM samples used; dropout : True while the tracker is silent beyond its timeout.
    """

    t: float
    positions: np.ndarray
    rates: np.ndarray
    tip: np.ndarray
    tip_cov: np.ndarray
    bias: np.ndarray
    tension_bias: np.ndarray
    stiffness_scale: float
    em_age: float
    rejected: int
    accepted: int
    dropout: bool


class TipEstimator(abc.ABC):
    """Filter of the rig's axis states and the model error, giving the true tip."""

    @abc.abstractmethod
    def reset(self, t: float, positions) -> None: ...

    @abc.abstractmethod
    def predict(self, t: float, command=None) -> None: ...

    @abc.abstractmethod
    def update_encoders(self, t: float, positions) -> None: ...

    @abc.abstractmethod
    def update_tensions(self, t: float, tensions) -> None: ...

    @abc.abstractmethod
    def update_tip(self, t: float, position) -> bool:
        """Use one EM sample measured at ``t``; False when it was gated out."""

    @abc.abstractmethod
    def mark_tip_missing(self, t: float) -> None: ...

    @abc.abstractmethod
    def tip(self) -> np.ndarray: ...

    @abc.abstractmethod
    def snapshot(self) -> EstimatorState: ...

"""Time parameterisation of a dense configuration path under actuator limits.

Axes (one row of positions per sample): the robot file's rig axes (tendon strokes in m,
``inner_translation`` in m, the base stage ``base_insertion`` in m and ``base_roll`` in rad).
Limits come from the gearmotors and lead screws of the ``rig:`` block
(:func:`hardware.rig_config.rig_config`: per-axis speed, acceleration and encoder counts per
unit). A rig block without a base stage gets one with ASSUMED limits: the carriages' drive for
the insertion and that gearmotor's output shaft for the roll.

Method: the path is piecewise linear between samples; with a path parameter advancing by one
per segment, forward/backward passes bound its rate by every axis' speed and acceleration
(``v_max / |dx|``, ``a_max / |dx|``) and, at a sample where the direction changes, by the
velocity jump each axis can take within :data:`CORNER_TIME`. Starts and ends at rest.

Tip speed: the plan's tip also moves no faster than :data:`TRACKING_TIP_SPEED`, the speed at
which the closed loop tracks it (see the constant). Without it a straight insertion runs at
the base stage's full 5 mm/s, and the model error the estimator follows (it grows with the
axial advance: a tilted base) outruns the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Time over which a direction change at a sample is blended, s.
CORNER_TIME = 0.05

#: Largest tip speed of a plan, m/s: what the closed loop tracks within its accuracy
#: (mean <= 0.5 mm, tests/test_ctrl_execute.py). The estimator follows a model error that
#: changes with the configuration (a tilted base: ~23 um per mm of advance at 1.3 deg)
#: through a 40 Hz tracker with 0.5-0.9 mm noise, so it lags by a time, not a distance: the
#: error grows with the speed. Measured closed loop on the shipped phantoms' straight
#: insertions to the ostium (narrow / deviated / typical, mean mm): tip at the base stage's
#: full 5 mm/s 0.512 / 0.529 / 0.372, at 4 mm/s 0.378 / 0.388 / 0.289, at 3 mm/s
#: 0.260 / 0.272 / 0.235. Surgeons advance an endoscope at a few mm/s.
TRACKING_TIP_SPEED = 3.0e-3


@dataclass(frozen=True)
class AxisLimits:
    """Per-axis limits (SI): names (k,), v_max (k,) m/s or rad/s, a_max (k,), counts_per_unit
    (k,) counts per m or per rad."""

    names: tuple
    v_max: np.ndarray
    a_max: np.ndarray
    counts_per_unit: np.ndarray


def axis_limits(robot) -> AxisLimits:
    """Limits of the rig axes, plus the base stage when the rig block lacks it."""
    from hardware.rig_config import rig_config

    cfg = rig_config(robot)
    names = list(cfg.axis_names)
    v = list(cfg.axis_max_speed)
    a = list(cfg.axis_max_acceleration)
    c = list(cfg.axis_counts_per_unit)
    if "base_insertion" not in names:  # ASSUMPTION: same drive as a carriage
        names.append("base_insertion")
        v.append(cfg.max_speed)
        a.append(cfg.max_acceleration)
        c.append(cfg.counts_per_meter)
    if "base_roll" not in names:  # ASSUMPTION: output shaft of the same gearmotor
        per_rad = 2 * math.pi / cfg.lead
        names.append("base_roll")
        v.append(cfg.max_speed * per_rad)
        a.append(cfg.max_acceleration * per_rad)
        c.append(cfg.counts_per_output_rev / (2 * math.pi))
    return AxisLimits(tuple(names), np.array(v, float), np.array(a, float), np.array(c, float))


def base_ranges(robot) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
    """(insertion (lo, hi) m, roll (lo, hi) rad) of the rig's base stage, None if absent."""
    from hardware.rig_config import rig_config

    if not robot.rig:  # no rig block: no base-stage limits (a bad block raises, named)
        return None, None
    cfg = rig_config(robot)
    out = {}
    for ax in cfg.axes:
        if ax.name in ("base_insertion", "base_roll"):
            out[ax.name] = (ax.min, ax.max)
    return out.get("base_insertion"), out.get("base_roll")


def axis_positions(robot, q: np.ndarray, strokes: np.ndarray, names) -> np.ndarray:
    """(k, n_axes) axis positions of samples: tendon strokes, translations, base insertion and
    roll (SI)."""
    out = np.zeros((len(q), len(names)))
    for j, name in enumerate(names):
        if name in robot.tendon_names:
            out[:, j] = strokes[:, robot.tendon_names.index(name)]
        elif name.endswith("_translation"):
            out[:, j] = q[:, 4]
        elif name == "base_insertion":
            out[:, j] = q[:, 0]
        elif name == "base_roll":
            out[:, j] = q[:, 1]
    return out


def time_parameterize(x: np.ndarray, limits: AxisLimits, tip: np.ndarray | None = None,
                      tip_speed: float | None = None) -> np.ndarray:
    """Sample times (k,) s for axis positions ``x`` (k, n_axes) under ``limits``.

    tip : (k, 3) float, m, or None — the tip at each sample; with ``tip_speed`` (m/s) no
    segment is faster than ``|dtip| / tip_speed``.

    The path parameter sigma advances per segment by the segment's time at full speed of its
    slowest axis (or of the tip), ``dsigma = max(max_j |dx_j| / v_max_j, |dtip| / v_tip)``;
    then the rate ``r = dsigma/dt <= 1``
    keeps every axis within its speed, ``r' <= min_j a_max_j / |dx_j / dsigma|`` within its
    acceleration, and at a sample where the direction ``w = dx / dsigma`` changes,
    ``r <= min_j a_max_j CORNER_TIME / |w_j - w_j,prev|``.
    """
    x = np.asarray(x, float)
    k = len(x)
    if k < 2:
        return np.zeros(k)
    d = np.diff(x, axis=0)  # (k-1, n)
    ds = np.max(np.abs(d) / limits.v_max, axis=1)  # s at full speed
    if tip is not None and tip_speed is not None:
        tip = np.asarray(tip, float)
        if tip.shape != (k, 3):
            raise ValueError(f"tip: expected shape ({k}, 3), got {tip.shape}")
        if not tip_speed > 0:
            raise ValueError(f"tip_speed: must be > 0 m/s, got {tip_speed}")
        ds = np.maximum(ds, np.linalg.norm(np.diff(tip, axis=0), axis=1) / tip_speed)
    moving = ds > 1e-12
    w = np.where(moving[:, None], d / np.where(moving, ds, 1.0)[:, None], 0.0)  # |w_j|<=v_j
    tiny = 1e-15
    aw = np.abs(w)
    b = np.min(np.where(aw > tiny, limits.a_max / np.maximum(aw, tiny), np.inf), axis=1)
    b = np.where(np.isfinite(b), b, 1e6)
    rmax = np.ones(k)
    jump = np.abs(w[1:] - w[:-1])
    corner = np.min(np.where(jump > tiny, limits.a_max * CORNER_TIME / np.maximum(jump, tiny),
                             np.inf), axis=1)
    rmax[1:-1] = np.minimum(rmax[1:-1], corner)
    rmax[0] = rmax[-1] = 0.0
    r = rmax.copy()
    for i in range(k - 1):  # forward: accelerate from rest
        r[i + 1] = min(r[i + 1], math.sqrt(r[i] ** 2 + 2 * b[i] * ds[i]))
    for i in range(k - 2, -1, -1):  # backward: brake to rest
        r[i] = min(r[i], math.sqrt(r[i + 1] ** 2 + 2 * b[i] * ds[i]))
    dt = np.zeros(k - 1)
    for i in range(k - 1):
        if ds[i] <= 1e-12:
            continue
        s = r[i] + r[i + 1]
        dt[i] = 2.0 * ds[i] / s if s > 0 else 2.0 * math.sqrt(ds[i] / b[i])
    return np.concatenate([[0.0], np.cumsum(dt)])

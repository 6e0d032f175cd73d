"""Closed-loop tip control: resolved rate with damped least squares on the model Jacobian.

Tracking (plan execution): the command is the plan's feed-forward plus a correction ``delta``
in axis space that drives the *estimated true tip* (the nominal model at the command, plus the
estimator's model-error bias) onto the reference::

    e      = p_ref - (p_model(a_ff + delta) + b_hat)
    delta += gain * W J^T (J W J^T + lambda^2 I)^-1 e        (J = dp/da at the command)

Velocity (teleop): ``a += dt * W J^T (J W J^T + lambda^2 I)^-1 v_tip``.

Every step honours the axes' travel and speed limits, keeps the model tension below
``tension_fraction`` of each tendon's ceiling, slows near singular configurations (singular
values of the weighted Jacobian below ``singular_sigma`` get growing damping, so only the
ill-conditioned directions slow) and near anatomy: with a
clearance function, the step is scaled by ``(slack - stop) / (slow - stop)`` of the body's margin
slack and refused when it would reduce a slack already under ``stop`` (a virtual fixture).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["ControlStep", "ControllerOptions", "TipController"]

_KIND_SCALE = {"tendon": 0.5e-3, "translation": 1e-3, "base_insertion": 2e-3,
               "base_roll": math.radians(4.0)}
_KIND_LIMIT = {"tendon": 1.0e-3, "translation": 3e-3, "base_insertion": 3e-3,
               "base_roll": math.radians(6.0)}


@dataclass(frozen=True)
class ControllerOptions:
    """Gains and limits (SI).

    gain : fraction of the tip error removed per step; damping : m (DLS lambda);
    scale : dict axis kind -> axis units per unit of weight (bigger: the axis moves more);
    max_correction : dict axis kind -> largest |delta| (tracking);
    speed_fraction : of each axis' speed limit a correction may use;
    tension_fraction : of the tension ceiling the model may reach;
    singular_sigma : m per weighted unit; below it the damping of that singular direction
    grows to ``singular_damping`` (m) so motion along it slows and stops (0 off);
    slow_clearance, stop_clearance : m of margin slack where motion slows / stops;
    clearance_every : ticks between clearance evaluations while the slack exceeds
    ``slow_clearance + clearance_skip`` (m); every tick closer than that.
    """

    gain: float = 0.25
    damping: float = 0.3e-3
    scale: tuple = tuple(_KIND_SCALE.items())
    max_correction: tuple = tuple(_KIND_LIMIT.items())
    speed_fraction: float = 0.5
    tension_fraction: float = 0.8
    singular_sigma: float = 0.2e-3
    singular_damping: float = 2e-3
    slow_clearance: float = 2e-3
    stop_clearance: float = 0.0
    clearance_every: int = 10
    clearance_skip: float = 1.5e-3


@dataclass(frozen=True)
class ControlStep:
    """What one step did: command (n_axes,), scale in [0, 1] applied to the step and why,
    sigma_min (m per weighted unit), clearance slack (m, inf without anatomy), tip error (m)."""

    command: np.ndarray
    scale: float
    reason: str
    sigma_min: float
    clearance: float
    error: float


class TipController:
    """Resolved-rate tip controller on :class:`tacter_ctrl.model.rig_space.TipKinematics`.

    Parameters
    ----------
    kin : TipKinematics (nominal model, rig axes).
    cfg : RigConfig (limits, speeds, tension ceilings).
    options : ControllerOptions.
    clearance : callable(a (n_axes,)) -> margin slack m, or None (no anatomy).
    """

    def __init__(self, kin, cfg, options: ControllerOptions | None = None,
                 clearance: Callable[[np.ndarray], float] | None = None):
        self.kin = kin
        self.cfg = cfg
        self.o = options or ControllerOptions()
        self.clearance = clearance
        kinds = [a.kind for a in cfg.axes]
        sc, lim = dict(self.o.scale), dict(self.o.max_correction)
        self.w = np.array([sc[k] for k in kinds]) ** 2
        self.max_delta = np.array([lim[k] for k in kinds])
        self.lo = np.array([a.min for a in cfg.axes])
        self.hi = np.array([a.max for a in cfg.axes])
        self.vmax = cfg.axis_max_speed
        self.ceiling = np.full(kin.n_t, np.inf)
        names = list(kin.robot.tendon_names)
        for a in cfg.axes:
            if a.kind == "tendon":
                self.ceiling[names.index(a.target)] = cfg.tension_ceiling(a.name)
        self.delta = np.zeros(len(kinds))
        self.last: ControlStep | None = None
        self._c_last = -math.inf
        self._c_skip = 0
        #: (n_t,) N measured tensions (set by the closed loop each tick), or None
        self.measured: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the accumulated correction."""
        self.delta[:] = 0.0

    def _dls(self, J, e, slack=None):
        """Damped least squares with damping that grows near singularities (Maciejewski /
        Nakamura): the singular directions slow down, the others keep their speed.

        slack : (n_axes,) bool, tendon axes whose tendon is slack; ``J`` then holds their
        pulling columns (:meth:`TipKinematics.evaluate` with ``pull``). A slack tendon may be
        pulled (the step takes up the slack first, the loop keeps integrating the error) but
        paying it out further moves nothing: where the step would, its column is dropped and
        the step solved again. Without this, a controller that slackened every tendon has a
        zero Jacobian and stays there."""
        step, sig = self._dls_w(J, e, self.w)
        if slack is not None and np.any(slack):
            out = slack & (step < 0)
            if np.any(out):
                W = self.w.copy()
                W[out] = 0.0
                step, sig = self._dls_w(J, e, W)
        return step, sig

    def _dls_w(self, J, e, W):
        Js = J * np.sqrt(W)
        U, S, Vt = np.linalg.svd(Js, full_matrices=False)
        lam = np.full(S.shape, self.o.damping)
        thr = self.o.singular_sigma
        if thr > 0:
            near = S < thr
            lam[near] = self.o.damping + self.o.singular_damping * (1 - S[near] / thr) ** 2
        gain = S / (S ** 2 + lam ** 2)
        step = np.sqrt(W) * (Vt.T @ (gain * (U.T @ e)))
        return step, float(S[-1])

    def _slack(self, ev) -> np.ndarray:
        """(n_axes,) bool: tendon axes whose tendon is slack in ``ev``."""
        out = np.zeros(len(self.w), dtype=bool)
        for i, k in self.kin.tendon_axes:
            out[i] = not bool(ev.taut[k])
        return out

    def _singular_scale(self, sig: float) -> float:
        """Reported slow-down near a singularity (1: none); the DLS damping applies it."""
        thr = self.o.singular_sigma
        return 1.0 if thr <= 0 or sig >= thr else max(0.0, sig / thr)

    def _limits(self, a_old, a_new, dt):
        """Travel, speed, tension: returns the admissible command and the scale used."""
        a_new = np.clip(a_new, self.lo, self.hi)
        d = a_new - a_old
        cap = self.o.speed_fraction * self.vmax * dt
        over = np.max(np.abs(d) / np.maximum(cap, 1e-15))
        s = 1.0 if over <= 1.0 else 1.0 / over
        a_new = a_old + s * d
        lim = self.o.tension_fraction * self.ceiling
        if self.measured is not None:
            # the tension sensors: a tendon measured above the limit may only be released
            # (the true robot is not the model: its tension can exceed the model's)
            a_prev = self.last.command if self.last is not None else a_old
            for i, k in self.kin.tendon_axes:
                if self.measured[k] > lim[k] and a_new[i] > a_prev[i]:
                    a_new[i] = a_prev[i]       # the feed-forward may not pull it either
        T = self.kin.tensions(a_new)[0]
        if np.any(T > lim):
            # freeze the tendon axes that would pull an over-limit tendon further, keep the
            # rest of the step (the other axes still correct); refuse only if still over
            T_old = self.kin.tensions(a_old)[0]
            if np.all(T <= T_old + 1e-9):      # releasing is always allowed
                return a_new, s, "tension"
            d = a_new - a_old
            for i, k in self.kin.tendon_axes:
                if T[k] > lim[k] and d[i] > 0:
                    d[i] = 0.0
            a_try = a_old + d
            T2 = self.kin.tensions(a_try)[0]
            if np.all((T2 <= lim) | (T2 <= T_old + 1e-9)):
                return a_try, s, "tension"
            return a_old, 0.0, "tension"
        return a_new, s, "speed" if s < 1.0 else "ok"

    def _clear(self, a, bias):
        if bias is not None and getattr(self.clearance, "accepts_bias", False):
            return float(self.clearance(a, bias))
        return float(self.clearance(a))

    def _fixture(self, a_old, a_new, bias=None):
        """Scale a step by the anatomy clearance (virtual fixture) of the estimated true body
        (model plus ``bias`` when the clearance function takes it)."""
        if self.clearance is None:
            return a_new, 1.0, math.inf
        o = self.o
        # far from every margin the clearance is re-evaluated every ``clearance_every`` ticks
        # only (the body moves < 0.1 mm per tick; ``clearance_skip`` m of slack to spare)
        if self._c_skip > 0 and self._c_last >= o.slow_clearance + o.clearance_skip:
            self._c_skip -= 1
            return a_new, 1.0, self._c_last
        c_new = self._clear(a_new, bias)
        self._c_last = c_new
        self._c_skip = o.clearance_every - 1
        if c_new >= o.slow_clearance:
            return a_new, 1.0, c_new
        c_old = self._clear(a_old, bias)
        if c_new >= c_old:                    # moving away from the structure: allowed
            return a_new, 1.0, c_new
        s = max(0.0, min(1.0, (c_new - o.stop_clearance) /
                         max(o.slow_clearance - o.stop_clearance, 1e-9)))
        return a_old + s * (a_new - a_old), s, c_new

    def track(self, a_ff, p_ref, bias, dt: float) -> ControlStep:
        """One tracking step: command (n_axes,) for feed-forward ``a_ff`` and tip reference
        ``p_ref`` (3,) m (base frame), with the estimator's bias (3,) m; ``dt`` s."""
        a_ff = np.asarray(a_ff, dtype=float)
        a_old = np.clip(a_ff + self.delta, self.lo, self.hi)
        ev = self.kin.evaluate(a_old, pull=True)
        e = np.asarray(p_ref) - (ev.p + np.asarray(bias))
        step, sig = self._dls(ev.J, e, self._slack(ev))
        sing = self._singular_scale(sig)
        delta = self.delta + self.o.gain * step
        delta = np.clip(delta, -self.max_delta, self.max_delta)
        a_new = np.clip(a_ff + delta, self.lo, self.hi)
        a_lim, s1, why = self._limits(a_old, a_new, dt)
        a_fix, s2, c = self._fixture(a_old, a_lim, bias)
        self.delta = a_fix - a_ff
        scale = sing * s1 * s2
        reason = "clearance" if s2 < 1.0 else ("singular" if sing < 1.0 else why)
        self.last = ControlStep(a_fix, scale, reason, sig, c, float(np.linalg.norm(e)))
        return self.last

    def velocity(self, a_now, v_tip, dt: float, bias=None) -> ControlStep:
        """One teleop step: command for a tip velocity ``v_tip`` (3,) m/s, base frame;
        ``bias`` (3,) m, the estimator's, for the clearance of the estimated true body."""
        a_now = np.asarray(a_now, dtype=float)
        ev = self.kin.evaluate(a_now, pull=True)
        step, sig = self._dls(ev.J, np.asarray(v_tip, dtype=float) * dt, self._slack(ev))
        sing = self._singular_scale(sig)
        a_new = a_now + step
        a_lim, s1, why = self._limits(a_now, a_new, dt)
        a_fix, s2, c = self._fixture(a_now, a_lim, bias)
        scale = sing * s1 * s2
        reason = "clearance" if s2 < 1.0 else ("singular" if sing < 1.0 else why)
        self.last = ControlStep(a_fix, scale, reason, sig, c, 0.0)
        return self.last

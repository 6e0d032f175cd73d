"""Outer correction loop: re-plan the base roll so the bending plane contains the corrected tip.

Why: TACTER bends in one plane only (the outer tendon and both inner tendons lie in the x-z
plane of the rolled base), so its tip is always on the half-plane at the base roll ``phi``:
tip_xy = m (cos phi, sin phi), m the signed in-plane deflection. A model error that puts the
true tip off that plane (the simulated true base is tilted 1.3 deg: ~0.9 mm in y at 30-60 mm)
cannot be removed by a small actuator motion when the robot is straight (the roll has no lever
arm) -- the local DLS Jacobian is rank-deficient there. Only a roll + bend reconfiguration
reaches it, and the roll is slow (20 deg/s stage), so it must be planned ahead.

:class:`RollScheduler` plans, at a low rate (``replan_period``, default 0.2 s = 5 Hz), the
roll over the rest of the trajectory for the bias-corrected targets ``p*_k = p_ref_k - b``
(``b`` the estimator's model-error bias, predicted along the trajectory with the registered
gradient :meth:`RollScheduler.bias_gradient` of a base misalignment)
by dynamic programming on a roll grid::

    minimise  sum_k  e_k^2 + w_over max(0, e_k - e_cap)^2
                     + w_rate (phi_k - phi_{k-1})^2 + w_plan (phi_k - phi_plan_k)^2
    s.t.      |phi_k - phi_{k-1}| <= omega (t_k - t_{k-1}),   phi_k in the roll travel
    e_k(phi)^2 = perp^2 + (along - clip(along, m_min_k, m_max_k))^2
    perp  = -sin(phi) x*_k + cos(phi) y*_k ,  along = cos(phi) x*_k + sin(phi) y*_k

with ``[m_min_k, m_max_k]`` the in-plane deflection the tendons can reach at sample k's
translation (nominal model at ``tension_fraction`` of each tendon's ceiling). Plans during the
start hold choose any start roll; plans while running start from the roll commanded now
(the executor plans during the hold only by default: ``ExecutionOptions.replan_running``).
The fast DLS loop (:class:`~tacter_ctrl.control.controller.TipController`) then corrects the
in-plane deflection and the residual roll locally, where its Jacobian is well conditioned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["RollScheduler", "RollSchedulerOptions"]


@dataclass(frozen=True)
class RollSchedulerOptions:
    """Outer-loop settings (SI).

    grid_step : rad of the roll grid; speed_fraction : of the stage's roll speed the schedule
    may use (the rest is left to the servo lag and the DLS); replan_period : s between re-plans;
    rate_weight : m^2 per rad^2 of roll change (smoothness); plan_weight : m^2 per rad^2 of
    deviation from the plan's roll (tie-break where the roll does not matter);
    tension_fraction : of each ceiling used for the reach; margin : rad kept from the travel;
    error_cap : m, predicted errors beyond it cost ``over_weight`` times more (keeps the max
    error down, e.g. at the start of a trajectory that bends away from the error).
    retime_error : m, :meth:`RollScheduler.retime` slows the trajectory where the predicted
    error exceeds it (and the unconstrained roll would do ``retime_slack`` m better);
    retime_factor : stretch of the intervals within ``retime_window`` samples of such a sample,
    per iteration (at most ``retime_iterations``); max_slowdown : the re-timed duration is at
    most this times the plan's; anchor_weight : m^2 per rad^2 of a free start roll away from
    the roll the stage is at (180 deg ~ (0.3 mm)^2: of two equal schedules, e.g. bent
    one way at phi or the other at phi + 180 deg, the nearer start wins and re-plans do
    not flip between them); knot_steps : the dynamic programme decides the roll at samples
    at least this many grid steps of roll apart at the stage's speed (linear in between).
    """

    grid_step: float = math.radians(1.0)
    speed_fraction: float = 0.7
    replan_period: float = 0.2
    rate_weight: float = 1e-6
    plan_weight: float = 1e-9
    tension_fraction: float = 0.75
    margin: float = math.radians(2.0)
    error_cap: float = 0.5e-3
    over_weight: float = 0.0
    retime_error: float = 0.35e-3
    retime_slack: float = 0.1e-3
    retime_factor: float = 1.3
    retime_window: int = 2
    max_slowdown: float = 3.0
    retime_iterations: int = 30
    anchor_weight: float = 1e-8
    knot_steps: int = 2


class RollScheduler:
    """Roll schedule for a trajectory, re-planned from the estimator's bias.

    Parameters
    ----------
    kin : TipKinematics (nominal model, rig axes; must have a ``base_roll`` axis).
    cfg : RigConfig (roll travel and speed, tension ceilings).
    t_plan : (n,) s; targets : (n, n_axes) plan axis positions; tip_ref : (n, 3) m, base frame.
    options : RollSchedulerOptions.
    """

    def __init__(self, kin, cfg, t_plan, targets, tip_ref,
                 options: RollSchedulerOptions | None = None,
                 max_delta: np.ndarray | None = None):
        self.o = options or RollSchedulerOptions()
        self.kin = kin
        self.t = np.asarray(t_plan, dtype=float)
        #: (n,) s, the plan's own sample times (:attr:`t` is the re-timed run, see retime)
        self.t_plan = self.t.copy()
        self.targets = np.asarray(targets, dtype=float)
        self.tip_ref = np.asarray(tip_ref, dtype=float)
        n = len(self.t)
        if self.targets.shape[0] != n or self.tip_ref.shape != (n, 3):
            raise ValueError("t_plan (n,), targets (n, n_axes) and tip_ref (n, 3) disagree")
        self.i_roll = kin.base_axes["base_roll"]
        ax = cfg.axes[self.i_roll]
        self.lo = ax.min + self.o.margin
        self.hi = ax.max - self.o.margin
        self.omega = self.o.speed_fraction * float(cfg.axis_max_speed[self.i_roll])
        self.grid = np.arange(self.lo, self.hi + 1e-12, self.o.grid_step)
        self.reach = self._reach(cfg)
        if max_delta is not None:
            self.reach = self._local_reach(np.asarray(max_delta, dtype=float))
        self.roll = self.targets[:, self.i_roll].copy()
        self.replans = 0
        #: m, the largest predicted error at the plan's own pace (set by :meth:`retime`)
        self.plan_pace_error = math.nan
        self._last = -math.inf
        self._hist: list = []
        self.gradient = np.zeros(3)
        ax = [i for i, _ in kin.trans_axes] + [kin.base_axes[k] for k in ("base_insertion",)
                                                if k in kin.base_axes]
        self.axial_axes = ax
        self.axial = self.targets[:, ax].sum(axis=1) if ax else np.zeros(len(self.t))

    # -- reach -------------------------------------------------------------------------------
    def _reach(self, cfg) -> np.ndarray:
        """(n, 2) m: in-plane deflection range [m_min, m_max] at each sample's translation."""
        kin = self.kin
        names = list(kin.robot.tendon_names)
        ceil = np.zeros(kin.n_t)
        for a in cfg.axes:
            if a.kind == "tendon":
                ceil[names.index(a.target)] = cfg.tension_ceiling(a.name)
        ceil *= self.o.tension_fraction
        tubes = kin.robot.tubes
        # per tube: the tendons pulling toward +x (angle ~0) and toward -x (angle ~pi)
        plus = np.zeros(kin.n_t)
        minus = np.zeros(kin.n_t)
        for k, td in enumerate(kin.robot.tendons):
            c = math.cos(float(getattr(td, "angle", 0.0)))
            (plus if c >= 0 else minus)[k] = ceil[k]
        cache: dict = {}
        out = np.zeros((len(self.t), 2))
        levels = np.linspace(0.0, 1.0, 7)[1:]
        ir = self.i_roll
        for k, row in enumerate(self.targets):
            trans = {tubes[j].name: float(row[i]) for i, j in kin.trans_axes}
            key = tuple(round(v, 4) for v in trans.values())
            if key not in cache:
                # the tip's x over a tension sweep toward +x and toward -x (a strongly bent
                # robot curls: x is not monotone in the tension)
                xs = [0.0]
                for T in (plus, minus):
                    for f in levels:
                        xs.append(float(kin.tip(kin.axis_positions(f * T, trans))[0]))
                cache[key] = (min(xs), max(xs))
            lo, hi = cache[key]
            # the plan's own tip is reachable: its in-plane deflection at the plan's roll
            phi = row[ir]
            m = math.cos(phi) * self.tip_ref[k, 0] + math.sin(phi) * self.tip_ref[k, 1]
            out[k] = (min(lo, m), max(hi, m))
        return out

    def _local_reach(self, max_delta: np.ndarray, n_eval: int = 40) -> np.ndarray:
        """(n, 2) m: :attr:`reach` cut to the in-plane deflection that the plan's axis
        positions with one tendon axis moved by -+ ``max_delta`` reach (at most ``n_eval``
        samples evaluated, linear in between)."""
        kin = self.kin
        n = len(self.t)
        ks = np.unique(np.linspace(0, n - 1, min(n, n_eval)).round().astype(int))
        lo_k, hi_k = np.zeros(len(ks)), np.zeros(len(ks))
        ir = self.i_roll
        for j, k in enumerate(ks):
            a = self.targets[k]
            c, s = math.cos(a[ir]), math.sin(a[ir])
            m = [c * self.tip_ref[k, 0] + s * self.tip_ref[k, 1]]
            for i, _ in kin.tendon_axes:
                for sign in (-1.0, 1.0):
                    b = a.copy()
                    b[i] += sign * max_delta[i]
                    p = kin.tip(b)
                    m.append(c * p[0] + s * p[1])
            lo_k[j], hi_k[j] = min(m), max(m)
        lo = np.interp(np.arange(n), ks, lo_k)
        hi = np.interp(np.arange(n), ks, hi_k)
        out = self.reach.copy()
        out[:, 0] = np.maximum(out[:, 0], np.minimum(lo, out[:, 1]))
        out[:, 1] = np.minimum(out[:, 1], np.maximum(hi, out[:, 0]))
        return out

    # -- planning ----------------------------------------------------------------------------
    def errors(self, bias, roll: np.ndarray | None = None) -> np.ndarray:
        """(n,) m: predicted off-plane + out-of-reach error of a roll schedule (default: the
        present one) for the corrected targets ``tip_ref - bias``."""
        roll = self.roll if roll is None else np.asarray(roll, dtype=float)
        p = self.tip_ref - np.asarray(bias, dtype=float)
        return np.sqrt(self._cost(p[:, 0:1], p[:, 1:2], self.reach, roll[:, None]))[:, 0]

    @staticmethod
    def _cost(x, y, reach, phi):
        c, s = np.cos(phi), np.sin(phi)
        perp = -s * x + c * y
        along = c * x + s * y
        out = along - np.clip(along, reach[:, 0:1], reach[:, 1:2])
        return perp ** 2 + out ** 2

    def reset_clock(self) -> None:
        """Make the next :meth:`due` true (a new time base, e.g. the run after the hold)."""
        self._last = -math.inf

    def due(self, t: float) -> bool:
        """True when a re-plan is due at plan time ``t``."""
        return t - self._last >= self.o.replan_period - 1e-9

    def bias_gradient(self) -> np.ndarray:
        """(3,) bias change per m of axial advance (base insertion + tube translations),
        ridge fit over the history.

        Registration of a base misalignment: a tilted true base or insertion axis makes the
        model error grow with the advance (e.g. 1 deg -> 17 um per mm). Shrunk toward 0 until
        the history spans more than ``~3 mm``; capped at tan(3 deg)."""
        if len(self._hist) < 3:
            return np.zeros(3)
        H = np.array(self._hist)
        z, B = H[:, 0], H[:, 1:]
        dz = z - z.mean()
        G = (dz @ (B - B.mean(axis=0))) / (dz @ dz + len(z) * (3e-3) ** 2)
        return np.clip(G, -0.0524, 0.0524)

    def plan(self, t_now: float, bias, roll_now: float | None = None,
             stamp: float | None = None, z_now: float | None = None,
             anchor: float | None = None) -> np.ndarray:
        """Re-plan the roll of every sample after ``t_now`` (plan time, s).

        bias : (3,) m, the estimator's model-error tip offset (base frame);
        roll_now : rad, the roll commanded now (None: the start is free -- the start hold
        will reach it); stamp : s, the time :meth:`due` counts from (default ``t_now``);
        z_now : m, the axial advance commanded now (:meth:`axial_of`): recorded with the
        bias for :meth:`bias_gradient`; the bias of sample k is predicted as
        ``bias + G (axial_k - z_now)``; anchor : rad, the roll the stage is at, for a free
        start (``anchor_weight``).
        Returns the schedule (n,) rad (also kept in :attr:`roll`).
        """
        self._last = t_now if stamp is None else stamp
        self.replans += 1
        k0 = int(np.searchsorted(self.t, t_now, side="right")) if roll_now is not None else 0
        if k0 >= len(self.t):
            return self.roll
        bias = np.asarray(bias, dtype=float)
        if z_now is not None:
            self._hist.append((float(z_now), *bias))
            G = self.bias_gradient()
            self.gradient = G
            p = self.tip_ref[k0:] - bias - np.outer(self.axial[k0:] - z_now, G)
        else:
            p = self.tip_ref[k0:] - bias
        self.roll[k0:] = self._dp(k0, p, roll_now, t_now, anchor)
        return self.roll

    def _dp(self, k0: int, p: np.ndarray, roll_now: float | None, t_now: float,
            anchor: float | None = None) -> np.ndarray:
        """Dynamic programme over the roll grid for samples ``k0..`` with corrected targets
        ``p`` (n - k0, 3); returns their rolls (rad)."""
        o = self.o
        g = self.grid
        cost = self._cost(p[:, 0:1], p[:, 1:2], self.reach[k0:], g[None, :])
        over = np.maximum(np.sqrt(cost) - o.error_cap, 0.0)
        cost = cost + o.over_weight * over ** 2
        # the plan's roll up to a half turn: phi and phi + pi (bent the other way) are alike
        d_plan = g[None, :] - self.targets[k0:, self.i_roll:self.i_roll + 1]
        d_plan = (d_plan + math.pi / 2) % math.pi - math.pi / 2
        cost += o.plan_weight * d_plan ** 2
        # DP knots: samples at least ``knot_steps`` grid steps of roll apart at the stage's
        # speed (a dense plan, e.g. 400 samples in 8 s, moves the roll < 1 grid step per
        # sample: a per-sample DP could not turn it at all); every sample's cost goes to its
        # nearest knot, and the rolls in between are linear in time (within the speed)
        t = self.t[k0:]
        knots = [0]
        for k in range(1, len(t)):
            if self.omega * (t[k] - t[knots[-1]]) >= o.knot_steps * o.grid_step:
                knots.append(k)
        if knots[-1] != len(t) - 1:
            if len(knots) > 1:
                knots[-1] = len(t) - 1           # the short tail joins the last knot
            else:
                knots.append(len(t) - 1)
        kn = np.array(knots)
        tk = t[kn]
        owner = np.searchsorted(0.5 * (tk[1:] + tk[:-1]), t, side="right") if len(kn) > 1 \
            else np.zeros(len(t), dtype=int)
        kcost = np.zeros((len(kn), cost.shape[1]))
        np.add.at(kcost, owner, cost)
        n, G = kcost.shape
        back = np.zeros((n, G), dtype=np.int32)
        idx = np.arange(G)
        if roll_now is None:
            acc = kcost[0].copy()
            if anchor is not None:
                acc += o.anchor_weight * (g - anchor) ** 2
        else:
            dt0 = max(tk[0] - t_now, 0.0)
            ok = np.abs(g - roll_now) <= self.omega * dt0 + o.grid_step
            if not ok.any():
                ok[np.argmin(np.abs(g - roll_now))] = True
            acc = np.where(ok, kcost[0] + o.rate_weight * (g - roll_now) ** 2, np.inf)
        for k in range(1, n):
            w = int(math.floor(self.omega * (tk[k] - tk[k - 1]) / o.grid_step + 1e-9))
            best = np.full(G, np.inf)
            arg = idx.copy()
            for d in range(-w, w + 1):
                src = idx + d
                valid = (src >= 0) & (src < G)
                cand = np.full(G, np.inf)
                cand[valid] = acc[src[valid]] + o.rate_weight * (d * o.grid_step) ** 2
                better = cand < best
                best[better] = cand[better]
                arg[better] = src[better]
            back[k] = arg
            acc = best + kcost[k]
        j = int(np.argmin(acc))
        path = np.zeros(n, dtype=int)
        for k in range(n - 1, -1, -1):
            path[k] = j
            j = back[k, j]
        return np.interp(t, tk, g[path]) if n > 1 else np.full(len(t), g[path[0]])

    def retime(self, t_now: float, bias, roll_now: float | None = None,
               stamp: float | None = None, z_now: float | None = None,
               anchor: float | None = None) -> np.ndarray:
        """Plan the roll (as :meth:`plan`, no bias history) on a re-timed trajectory: slow the
        samples where the roll stage cannot turn the bending plane fast enough.

        Why: TACTER bends in one plane, so where the corrected target passes close to the base
        axis (an off-plane model error while the robot is nearly straight) the plane must
        sweep up to 90 deg within a few samples; at the plan's pace the 20 deg/s stage lags
        and the tip error grows to 1.5-2 mm (the DLS Jacobian is singular along that
        direction: no small actuator motion helps). Time scaling is the remedy the controller
        itself cannot apply. Starting from the plan's timing, the intervals within
        ``retime_window`` samples of every sample whose predicted error exceeds
        ``retime_error`` (and that a free roll would reach ``retime_slack`` better) are
        stretched by ``retime_factor``, and the schedule is re-planned, until no such sample is
        left, ``retime_iterations`` pass, or the duration reaches ``max_slowdown`` times the
        plan's. Only the timing changes: the samples (path) and their order are the plan's.

        Returns the run's sample times (n,) s (also kept in :attr:`t`; :attr:`roll` holds the
        schedule). Before the run only (``roll_now`` None or the roll at the first sample).
        ``z_now`` is recorded with the bias for :meth:`bias_gradient`, and ``anchor`` weighs a
        free start, as in :meth:`plan`.
        """
        o = self.o
        bias = np.asarray(bias, dtype=float)
        if z_now is not None:
            self._hist.append((float(z_now), *bias))
        t0 = self.t_plan
        dt = np.diff(t0)
        n = len(t0)
        p = self.tip_ref - bias
        # the best each sample could do with a roll free of the speed limit
        ideal = np.sqrt(np.min(self._cost(p[:, 0:1], p[:, 1:2], self.reach,
                                          self.grid[None, :]), axis=1))
        span = max(t0[-1] - t0[0], 1e-9)
        self._last = t_now if stamp is None else stamp
        self.replans += 1
        for it in range(max(o.retime_iterations, 1)):
            self.t = np.concatenate([[t0[0]], t0[0] + np.cumsum(dt)])
            self.roll[:] = self._dp(0, p, roll_now, t_now, anchor)
            e = self.errors(bias)
            if it == 0:
                self.plan_pace_error = float(np.max(e))
            bad = np.flatnonzero((e > o.retime_error) & (e > ideal + o.retime_slack))
            if bad.size == 0 or n < 2 or self.t[-1] - t0[0] >= o.max_slowdown * span - 1e-9:
                break
            grow = np.zeros(n - 1, dtype=bool)
            for k in bad:
                grow[max(k - o.retime_window, 0):min(k + o.retime_window, n - 1)] = True
            dt_new = np.where(grow, dt * o.retime_factor, dt)
            cap = o.max_slowdown * span
            if dt_new.sum() > cap:                    # the last stretch up to the cap only
                extra = dt_new.sum() - dt.sum()
                dt_new = dt + (dt_new - dt) * max(cap - dt.sum(), 0.0) / max(extra, 1e-12)
            dt = dt_new
        return self.t

    @property
    def slowdown(self) -> float:
        """Re-timed duration / the plan's (1: not re-timed)."""
        span = self.t_plan[-1] - self.t_plan[0]
        return 1.0 if span <= 0 else float((self.t[-1] - self.t[0]) / span)

    def axial_of(self, a) -> float:
        """m: axial advance (base insertion + tube translations) of axis positions ``a``."""
        return float(np.sum(np.asarray(a, dtype=float)[self.axial_axes]))

    def roll_at(self, t: float) -> float:
        """Scheduled roll (rad) at plan time ``t`` (linear between samples)."""
        return float(np.interp(t, self.t, self.roll))

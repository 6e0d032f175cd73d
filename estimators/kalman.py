"""EKF (and UKF) of TACTER's axis states and model error, on filterpy >= 2.0.

State ``x`` (n = 2 n_axes + 3 + n_sensors + 1)::

    a    (n_axes,)     axis positions, m (rad for base roll)     -- encoders
    v    (n_axes,)     axis rates, m/s                            -- process model from commands
    b    (3,)          tip offset bias, m, base frame             -- model error seen by EM
    tb   (n_sensors,)  tension-sensor biases, N
    k    ()            effective stiffness scale (true / nominal tension at a stroke)

Process: ``a += v dt``; ``v`` relaxes (time constant ``rate_tau``) to the rig's position loop
``kp (a_cmd - a)`` (capped at each axis' speed), or keeps its value without a command; the bias
walks randomly, faster while the tip moves (``bias_motion`` of the model's tip speed), and faster
still during a tracker dropout. Measurements, one update each with its own h, H and R:

* encoders: ``z = a`` (1 kHz frames; the quantisation and backlash as noise);
* tension sensors: ``z = k T(a) + tb``, ``T(a)`` the nominal model's tensions at these strokes
  (``tacter_ctrl.model.rig_space``), R grows with T (friction hysteresis);
* EM tip: ``z = p(a(t_s)) + b`` at the sample time ``t_s`` (latency compensation: the axis
  positions at ``t_s`` come from the estimator's own history; the correction is applied now,
  the axis error being the same then and now since the encoders track the motion exactly),
  ``H_a = dp/da`` from the closed form's CasADi Jacobian. Samples whose squared Mahalanobis
  distance exceeds ``gate`` (chi^2, 3 dof) are rejected; after ``reacquire_after`` rejections
  in a row the bias covariance is reopened (a real jump, not an outlier).

Tracker dropouts: the filter runs on encoders and the model; beyond ``dropout_timeout`` the bias
random walk is inflated by ``dropout_inflation`` so the first sample afterwards is trusted.
"""

from __future__ import annotations

import bisect
import collections
import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

from estimators.base import EstimatorError, EstimatorState, TipEstimator
from tacter_ctrl.model.rig_space import TipKinematics

__all__ = ["EKFTipEstimator", "EstimatorOptions", "UKFTipEstimator", "make_estimator"]


@dataclass(frozen=True)
class EstimatorOptions:
    """Noise levels and thresholds (SI).

    encoder_sigma : m per axis; tension_sigma : N, plus ``tension_rel`` of T;
    em_sigma : m per axis (0.5 mm 3-D RMS / sqrt 3); use_quality : take R from the tracker's
    quality (m RMS) when larger; gate : chi^2 threshold (3 dof, 99.9 %: 16.27);
    reacquire_after : rejections in a row before reopening the bias;
    bias_walk : m / sqrt(s) at rest; bias_motion : bias random walk per m/s of model tip
    speed (model error grows with motion); bias_prior : m (initial bias std);
    rate_tau : s; position_gain : 1/s (rig position loop); accel_sigma : m/s^2 process noise;
    tension_bias_walk : N / sqrt(s); stiffness_walk : 1 / sqrt(s);
    dropout_timeout : s; dropout_inflation : factor on the bias walk during a dropout;
    history : s of axis-state history kept for latency compensation.
    """

    encoder_sigma: float = 1e-6
    tension_sigma: float = 0.05
    tension_rel: float = 0.08
    em_sigma: float = 0.5e-3 / math.sqrt(3.0)
    use_quality: bool = True
    gate: float = 16.27
    reacquire_after: int = 10
    bias_walk: float = 0.3e-3
    bias_motion: float = 0.3
    bias_prior: float = 5e-3
    rate_tau: float = 0.02
    position_gain: float = 25.0
    accel_sigma: float = 0.05
    tension_bias_walk: float = 0.01
    stiffness_walk: float = 0.02
    dropout_timeout: float = 0.25
    dropout_inflation: float = 3.0
    history: float = 1.0


class _Core(TipEstimator):
    """Shared bookkeeping of the EKF and UKF (state layout, histories, snapshots)."""

    def __init__(self, kin: TipKinematics, max_speed, sensor_tendons,
                 options: EstimatorOptions | None = None):
        self.kin = kin
        self.o = options or EstimatorOptions()
        self.na = kin.n_axes
        self.ns = len(sensor_tendons)
        self.sensor_tendons = np.asarray(sensor_tendons, dtype=int)   # model tendon index
        self.vmax = np.asarray(max_speed, dtype=float)
        if self.vmax.shape != (self.na,):
            raise EstimatorError(f"max_speed must have shape ({self.na},)")
        na, ns = self.na, self.ns
        self.ia = slice(0, na)
        self.iv = slice(na, 2 * na)
        self.ib = slice(2 * na, 2 * na + 3)
        self.itb = slice(2 * na + 3, 2 * na + 3 + ns)
        self.ik = 2 * na + 3 + ns
        self.n = self.ik + 1
        self.t = None
        self.rejected = 0
        self.accepted = 0
        self._reject_run = 0
        self._last_em = -math.inf
        self._hist_t: collections.deque = collections.deque()
        self._hist_a: collections.deque = collections.deque()
        self._cmd = None
        self._eval = None

    @classmethod
    def for_rig(cls, model, cfg, options: EstimatorOptions | None = None):
        """Estimator for a rig configuration (axes, speeds, sensors) and the nominal model."""
        kin = TipKinematics.from_rig_config(model, cfg)
        names = list(model.robot.tendon_names)
        sensors = [names.index(cfg.axes[i].target) for i in cfg.sensor_axes]
        return cls(kin, cfg.axis_max_speed, sensors, options)

    # -- setup ---------------------------------------------------------------------------
    def _start(self, f, x, P, t: float) -> None:
        """Install filter ``f`` (filterpy) at state ``x`` / covariance ``P`` and time ``t`` s;
        forget the linearisation and the axis history (one reset for EKF and UKF)."""
        f.x = x
        f.P = P
        self.f = f
        self.t = float(t)
        self._last_em = float(t)
        self._eval = None
        self._hist_t.clear()
        self._hist_a.clear()
        self._remember()

    def _initial(self, positions):
        a = self._vec(positions, self.na, "positions")
        x = np.zeros(self.n)
        x[self.ia] = a
        x[self.ik] = 1.0
        P = np.zeros(self.n)
        P[self.ia] = (10 * self.o.encoder_sigma) ** 2
        P[self.iv] = 1e-8
        P[self.ib] = self.o.bias_prior ** 2
        P[self.itb] = 0.05 ** 2
        P[self.ik] = 0.3 ** 2
        return x, np.diag(P)

    @staticmethod
    def _vec(v, n, what):
        v = np.asarray(v, dtype=float)
        if v.shape != (n,):
            raise EstimatorError(f"{what} must have shape ({n},), got {v.shape}")
        return v

    def _check_time(self, t):
        if self.t is None:
            raise EstimatorError("call reset(t0, positions) first")
        if t < self.t - 1e-9:
            raise EstimatorError(f"time went backwards ({t:.6f} s < {self.t:.6f} s)")

    # -- process model -------------------------------------------------------------------
    def _fx(self, x, dt, cmd):
        o = self.o
        y = x.copy()
        a, v = x[self.ia], x[self.iv]
        alpha = min(1.0, dt / o.rate_tau)
        if cmd is None:
            v_des = v
        else:
            v_des = np.clip(o.position_gain * (cmd - a), -self.vmax, self.vmax)
        y[self.ia] = a + v * dt
        y[self.iv] = v + alpha * (v_des - v)
        return y

    def _F(self, x, dt, cmd):
        o = self.o
        na = self.na
        F = np.eye(self.n)
        F[self.ia, self.iv] = dt * np.eye(na)
        alpha = min(1.0, dt / o.rate_tau)
        F[self.iv, self.iv] = (1.0 - alpha) * np.eye(na) if cmd is not None else np.eye(na)
        if cmd is not None:
            unclipped = np.abs(o.position_gain * (cmd - x[self.ia])) < self.vmax
            F[self.iv, self.ia] = np.diag(-alpha * o.position_gain * unclipped)
        return F

    def _Q(self, x, dt):
        o = self.o
        q = np.zeros(self.n)
        q[self.ia] = (1e-6) ** 2 * dt
        q[self.iv] = (o.accel_sigma) ** 2 * dt
        ev = self._eval
        tip_speed = float(np.linalg.norm(ev.J @ x[self.iv])) if ev is not None else 0.0
        walk = o.bias_walk ** 2 + (o.bias_motion * tip_speed) ** 2
        if self.dropout:
            walk *= o.dropout_inflation ** 2
        q[self.ib] = walk * dt
        q[self.itb] = o.tension_bias_walk ** 2 * dt
        q[self.ik] = o.stiffness_walk ** 2 * dt
        return np.diag(q)

    @property
    def dropout(self) -> bool:
        return self.t is not None and self.t - self._last_em > self.o.dropout_timeout

    def _remember(self):
        self._hist_t.append(self.t)
        self._hist_a.append(self.x[self.ia].copy())
        while self._hist_t and self.t - self._hist_t[0] > self.o.history:
            self._hist_t.popleft()
            self._hist_a.popleft()

    def positions_at(self, t: float) -> np.ndarray:
        """(n_axes,) estimated axis positions at a past time (history, linear interpolation)."""
        ts = self._hist_t
        if not ts or t >= ts[-1]:
            return self.x[self.ia].copy()
        k = bisect.bisect_right(ts, t)
        if k == 0:
            return self._hist_a[0].copy()
        t0, t1 = ts[k - 1], ts[k]
        w = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
        return (1 - w) * self._hist_a[k - 1] + w * self._hist_a[k]

    # -- outputs ---------------------------------------------------------------------------
    def _kin(self):
        if self._eval is None:
            self._eval = self.kin.evaluate(self.x[self.ia])
        return self._eval

    def tip(self) -> np.ndarray:
        """(3,) m estimated true tip, base frame at zero insertion."""
        return self._kin().p + self.x[self.ib]

    def tip_cov(self) -> np.ndarray:
        J = self._kin().J
        H = np.zeros((3, self.n))
        H[:, self.ia] = J
        H[:, self.ib] = np.eye(3)
        return H @ self.P @ H.T

    @property
    def bias(self) -> np.ndarray:
        return self.x[self.ib].copy()

    def snapshot(self) -> EstimatorState:
        x = self.x
        return EstimatorState(
            t=float(self.t), positions=x[self.ia].copy(), rates=x[self.iv].copy(),
            tip=self.tip(), tip_cov=self.tip_cov(), bias=x[self.ib].copy(),
            tension_bias=x[self.itb].copy(), stiffness_scale=float(x[self.ik]),
            em_age=float(self.t - self._last_em), rejected=self.rejected,
            accepted=self.accepted, dropout=self.dropout)

    def mark_tip_missing(self, t: float) -> None:
        """An explicit tracker gap: nothing to update (the dropout clock keeps running)."""
        self._check_time(t)

    # -- measurement models ---------------------------------------------------------------
    def _h_tension(self, x):
        ev = self.kin.evaluate(x[self.ia]) if not np.array_equal(
            x[self.ia], self.x[self.ia]) else self._kin()
        return x[self.ik] * ev.tensions[self.sensor_tendons] + x[self.itb]

    def _H_tension(self, x):
        ev = self._kin()
        H = np.zeros((self.ns, self.n))
        H[:, self.ia] = x[self.ik] * ev.JT[self.sensor_tendons]
        H[:, self.itb] = np.eye(self.ns)
        H[:, self.ik] = ev.tensions[self.sensor_tendons]
        return H

    def _R_tension(self, z):
        o = self.o
        return np.diag((o.tension_sigma + o.tension_rel * np.abs(z)) ** 2)

    def _R_em(self, quality):
        s2 = self.o.em_sigma ** 2
        if self.o.use_quality and quality is not None and math.isfinite(quality):
            s2 = max(s2, quality ** 2 / 3.0)
        return np.eye(3) * s2


class EKFTipEstimator(_Core):
    """Extended Kalman filter (filterpy ``ExtendedKalmanFilter``), CasADi Jacobians.

    Parameters
    ----------
    kin : TipKinematics; max_speed : (n_axes,) axis speed limits; sensor_tendons : model
    tendon index of each tension sensor; options : EstimatorOptions.
    Build it with :meth:`for_rig`.
    """

    def reset(self, t: float, positions) -> None:
        x, P = self._initial(positions)
        self._start(ExtendedKalmanFilter(dim_x=self.n, dim_z=3), x, P, t)

    @property
    def x(self):
        return self.f.x

    @property
    def P(self):
        return self.f.P

    def predict(self, t: float, command=None) -> None:
        """Propagate to rig time ``t`` with the axis setpoints ``command`` (n_axes,) or None."""
        self._check_time(t)
        dt = t - self.t
        if dt <= 0:
            return
        cmd = None if command is None else self._vec(command, self.na, "command")
        f = self.f
        f.Q = self._Q(f.x, dt)
        f.F = self._F(f.x, dt, cmd)
        x_new = self._fx(f.x, dt, cmd)        # the clipped (nonlinear) process model
        f.predict()                           # P = F P F' + Q (and x = F x, replaced next)
        f.x = x_new
        self.t = float(t)
        self._eval = None

    def _update(self, z, H, hx, R):
        """filterpy's EKF update (Joseph form) with this sensor's H, h(x) and R."""
        self.f.update(z, HJacobian=lambda _x: H, Hx=lambda _x: hx, R=R)
        self._eval = None

    def update_encoders(self, t: float, positions) -> None:
        """Encoder positions (n_axes,) m / rad measured at ``t`` (linear update)."""
        self.predict(t, self._cmd)
        z = self._vec(positions, self.na, "positions")
        H = np.zeros((self.na, self.n))
        H[:, self.ia] = np.eye(self.na)
        self._update(z, H, self.f.x[self.ia], np.eye(self.na) * self.o.encoder_sigma ** 2)
        self._remember()

    def update_tensions(self, t: float, tensions) -> None:
        """Tension-sensor readings (n_sensors,) N at ``t``."""
        self.predict(t, self._cmd)
        z = self._vec(tensions, self.ns, "tensions")
        x = self.f.x
        self._update(z, self._H_tension(x), self._h_tension(x), self._R_tension(z))

    def _gate(self, y: np.ndarray, S: np.ndarray) -> bool:
        """Mahalanobis gate of an EM innovation y (3,) with covariance S (3, 3).

        False rejects the sample; after ``reacquire_after`` rejections in a row the model
        error has jumped, so the tip-bias covariance is reopened to take the next ones.
        """
        d2 = float(y @ np.linalg.solve(S, y))
        self.last_mahalanobis2 = d2
        if d2 > self.o.gate:
            self.rejected += 1
            self._reject_run += 1
            if self._reject_run >= self.o.reacquire_after:
                self.f.P[self.ib, self.ib] += np.eye(3) * (2e-3) ** 2
                self._reject_run = 0
            return False
        self._reject_run = 0
        return True

    def update_tip(self, t: float, position, quality: float | None = None) -> bool:
        """EM tip sample (3,) m measured at ``t`` (<= now). Returns False if gated out."""
        if self.t is None:
            raise EstimatorError("call reset(t0, positions) first")
        z = self._vec(position, 3, "tip position")
        if not np.all(np.isfinite(z)):
            return False
        a_then = self.positions_at(t)
        ev = self.kin.evaluate(a_then)
        f = self.f
        H = np.zeros((3, self.n))
        H[:, self.ia] = ev.J
        H[:, self.ib] = np.eye(3)
        hx = ev.p + f.x[self.ib]
        R = self._R_em(quality)
        y = z - hx
        S = H @ f.P @ H.T + R
        if not self._gate(y, S):
            return False
        self._update(z, H, hx, R)
        self.accepted += 1
        self._last_em = max(self._last_em, float(t))
        return True

    def set_command(self, command) -> None:
        """Axis setpoints (n_axes,) used by the process model from now on."""
        self._cmd = None if command is None else self._vec(command, self.na, "command")


class UKFTipEstimator(EKFTipEstimator):
    """Unscented variant (filterpy ``UnscentedKalmanFilter``, Merwe sigma points): the same
    models, sigma points through the closed form instead of its Jacobian; sigma points are
    recomputed before every sequential update (filterpy keeps those of the prior)."""

    def reset(self, t: float, positions) -> None:
        x, P = self._initial(positions)
        pts = MerweScaledSigmaPoints(n=self.n, alpha=1e-3, beta=2.0, kappa=0.0)
        f = UnscentedKalmanFilter(dim_x=self.n, dim_z=3, dt=1e-3, fx=self._ufx,
                                  hx=lambda x: x[:3], points=pts)
        self._ucmd = None
        self._start(f, x, P, t)

    def _ufx(self, x, dt):
        return self._fx(x, dt, self._ucmd)

    def predict(self, t: float, command=None) -> None:
        self._check_time(t)
        dt = t - self.t
        if dt <= 0:
            return
        self._ucmd = None if command is None else self._vec(command, self.na, "command")
        self.f.Q = self._Q(self.f.x, dt)
        self.f.predict(dt=dt)
        self.t = float(t)
        self._eval = None

    def _uupdate(self, z, hx, R):
        f = self.f
        f.sigmas_f = f.points_fn.sigma_points(f.x, f.P)
        f.update(z, R=R, hx=hx)
        self._eval = None

    def update_encoders(self, t: float, positions) -> None:
        self.predict(t, self._cmd)
        z = self._vec(positions, self.na, "positions")
        ia = self.ia
        self._uupdate(z, lambda x: x[ia], np.eye(self.na) * self.o.encoder_sigma ** 2)
        self._remember()

    def update_tensions(self, t: float, tensions) -> None:
        self.predict(t, self._cmd)
        z = self._vec(tensions, self.ns, "tensions")
        st = self.sensor_tendons

        def hx(x):
            return x[self.ik] * self.kin.tensions(x[self.ia])[0][st] + x[self.itb]

        self._uupdate(z, hx, self._R_tension(z))

    def update_tip(self, t: float, position, quality: float | None = None) -> bool:
        z = self._vec(position, 3, "tip position")
        if not np.all(np.isfinite(z)):
            return False
        a_then = self.positions_at(t)
        f = self.f
        offset = a_then - f.x[self.ia]

        def hx(x):
            return self.kin.tip(x[self.ia] + offset) + x[self.ib]

        R = self._R_em(quality)
        f.sigmas_f = f.points_fn.sigma_points(f.x, f.P)
        zs = np.array([hx(s) for s in f.sigmas_f])
        zm = f.Wm @ zs
        dz = zs - zm
        S = dz.T @ np.diag(f.Wc) @ dz + R
        y = z - zm
        if not self._gate(y, S):
            return False
        f.update(z, R=R, hx=hx)
        self._eval = None
        self.accepted += 1
        self._last_em = max(self._last_em, float(t))
        return True


def make_estimator(model, cfg, method: str = "ekf", options: EstimatorOptions | None = None):
    """``"ekf"`` (default) or ``"ukf"`` estimator for a rig configuration."""
    if method == "ekf":
        return EKFTipEstimator.for_rig(model, cfg, options)
    if method == "ukf":
        return UKFTipEstimator.for_rig(model, cfg, options)
    raise EstimatorError(f"unknown estimator {method!r}: 'ekf' or 'ukf'")

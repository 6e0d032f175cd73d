"""One control tick: sensors into the estimator, the controller's command out.

:class:`ClosedLoop` is shared by plan execution and teleop. Per tick (rig time ``t``)::

    frame = rig.read()                      -> estimator.update_encoders / update_tensions
    tracker.read() (every sample since)     -> estimator.update_tip (sample time, gated)
                                               or mark_tip_missing (explicit gaps)
    controller.track(...) / velocity(...)   -> command (n_axes,)
"""

from __future__ import annotations

import math

import numpy as np

from estimators.kalman import make_estimator
from tacter_ctrl.control.controller import ControllerOptions, TipController
from tacter_ctrl.model.rig_space import TipKinematics

__all__ = ["AnatomyClearance", "ClosedLoop", "MAX_AHEAD_S", "clearance_function"]

#: Longest a tracker sample may be stamped after the rig's newest frame and still wait for a
#: later tick, s. Samples are normally older (the EM tracker's 25-ms-class latency); newer
#: ones mean the rig's frames reached this host late (a loaded machine). Far beyond, the two
#: clocks disagree and the sample's time cannot be trusted.
MAX_AHEAD_S = 0.25


class AnatomyClearance:
    """Margin slack of the robot body in a scenario: the controller's virtual fixture
    (``clearance(a, bias=None) -> m``, fast) and the per-role view of the teleop UI
    (:meth:`roles`, exact).

    The body: backbone nodes of the closed form at axis positions ``a`` (n_axes,), mapped to
    the anatomy frame by the scenario's entry; with ``bias`` (3,) m it is the estimated true
    body (the model's, shifted by the tip bias times the fraction of arc length); node
    radii: the outer tube's over the outer robot's length, the inner tube's beyond.

    ``__call__`` looks the nodes up in the combined :class:`SlackGrid` (one trilinear lookup
    per node, ~0.1 mm resampling error: the fixture only scales steps by it); nodes outside
    the grid's region fall back to the exact field. It used to query every structure's grid
    per node, ~2.5 ms a call, twice a tick near a margin: the loop fell below 200 Hz there.
    """

    accepts_bias = True

    def __init__(self, kin, scenario, field=None, spacing: float | None = None):
        from tacter_ctrl.anatomy import ClearanceField
        from tacter_ctrl.anatomy.slack_grid import SLACK_SPACING, SlackGrid

        self.kin = kin
        self.field = field if field is not None else ClearanceField.build(scenario)
        self.grid = SlackGrid(self.field, SLACK_SPACING if spacing is None else spacing)
        pose = scenario.entry.base_pose(0.0, 0.0)
        self.R, self.p0 = pose[:3, :3], pose[:3, 3]
        tubes = kin.robot.tubes
        self.r_out = float(getattr(tubes[0].section, "outer_radius", 2e-3))
        self.r_in = float(getattr(tubes[-1].section, "outer_radius", self.r_out))
        self.l_out = float(tubes[0].length)

    def body(self, a, bias=None) -> tuple[np.ndarray, np.ndarray]:
        """(nodes (n, 3) m in the anatomy frame, radii (n,) m) of the (estimated true) body."""
        P = self.kin.backbone(np.asarray(a, dtype=float))
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
        if bias is not None:
            P = P + np.outer(s / max(s[-1], 1e-9), np.asarray(bias, dtype=float))
        radii = np.where(s <= self.l_out + 1e-9, self.r_out, self.r_in)
        return P @ self.R.T + self.p0, radii

    def __call__(self, a, bias=None) -> float:
        """Smallest margin slack (m) of the body over every constraint role."""
        pts, radii = self.body(a, bias)
        inside = self.grid.contains(pts)
        slack = np.empty(len(pts))
        slack[inside] = self.grid(pts[inside]) - radii[inside]
        if not inside.all():
            out = ~inside
            body = self.field.body_clearance(pts[out], radii[out])
            slack[out] = body.binding.slack
        return float(np.min(slack))

    def roles(self, a, bias=None) -> dict:
        """role -> (margin slack m, structure name, beyond) of the body, from the exact field;
        ``beyond``: the field saturates there (the structure is farther than its distance
        band), so the slack is a lower bound."""
        pts, radii = self.body(a, bias)
        body = self.field.body_clearance(pts, radii)
        out = {}
        for r, c in body.roles.items():
            margin = self.field.scenario.structure(c.slack_structure).margin
            sat = self.field.band - float(radii[c.slack_point]) - margin
            out[r] = (c.slack, c.slack_structure, r != "free_space" and c.slack >= sat - 1e-9)
        return out


def clearance_function(kin, scenario, field=None) -> AnatomyClearance:
    """The body's margin slack in ``scenario`` as a callable (:class:`AnatomyClearance`)."""
    return AnatomyClearance(kin, scenario, field)


class ClosedLoop:
    """Estimator + controller on a rig and tracker.

    Parameters
    ----------
    rig, model, tracker : connected rig, nominal TactModel, connected tracker.
    scenario : Scenario or None (anatomy clearance for the controller).
    controller, estimator : ready objects, or None for the defaults (EKF).
    control_rate : Hz.
    """

    def __init__(self, rig, model, tracker, scenario=None, controller=None, estimator=None,
                 control_rate: float = 200.0, method: str = "ekf",
                 controller_options: ControllerOptions | None = None):
        self.rig = rig
        self.tracker = tracker
        self.cfg = rig.cfg
        self.kin = TipKinematics.from_rig_config(model, self.cfg)
        self.estimator = estimator or make_estimator(model, self.cfg, method)
        clear = None
        if scenario is not None and controller is None:
            clear = clearance_function(self.kin, scenario)
        self.controller = controller or TipController(self.kin, self.cfg, controller_options,
                                                      clearance=clear)
        self.dt = 1.0 / control_rate
        self.gaps = 0
        self.max_em_age = 0.0
        #: tracker samples stamped after the rig's newest frame, used at a later tick
        self._pending: list = []
        self.deferred = 0
        self.too_early = 0
        self._cmd = None

    def _measured(self, tensions) -> np.ndarray:
        """(n_t,) N measured tension per model tendon (NaN without a sensor)."""
        out = np.full(self.kin.n_t, np.nan)
        names = list(self.kin.robot.tendon_names)
        for j, i in enumerate(self.cfg.sensor_axes):
            out[names.index(self.cfg.axes[i].target)] = float(tensions[j])
        return out

    def start(self, a0) -> None:
        """Reset the estimator at the rig's present state and drop stale tracker samples."""
        f = self.rig.read()
        self.estimator.reset(f.t, f.positions)
        self.estimator.update_tensions(f.t, f.tensions)
        self.controller.reset()
        self._cmd = np.asarray(a0, dtype=float)
        self.estimator.set_command(self._cmd)
        if self.tracker is not None:
            self.tracker.read()
        self._pending = []

    def _tracker_samples(self, t_rig: float) -> list:
        """New tracker samples up to rig time ``t_rig`` s, with those held from earlier
        ticks; a valid sample stamped after it waits for a later tick (at most
        :data:`MAX_AHEAD_S`, beyond that it is dropped and counted)."""
        held, self._pending = self._pending, []
        out = []
        for new, frames in ((False, held), (True, self.tracker.read())):
            for fr in frames:
                if not fr.valid or fr.t <= t_rig + 1e-9:
                    out.append(fr)
                elif fr.t - t_rig <= MAX_AHEAD_S:
                    self.deferred += new
                    self._pending.append(fr)
                else:
                    self.too_early += 1
        return out

    def sense(self) -> None:
        """Feed the newest rig frame and every tracker sample up to its time to the
        estimator (a sample stamped after the frame waits for a later tick: it used to be
        dropped, which on a loaded machine was most of them)."""
        est = self.estimator
        f = self.rig.read()
        if self.tracker is not None:
            for fr in self._tracker_samples(f.t):
                if fr.valid:
                    est.predict(max(est.t, fr.t), self._cmd) if fr.t > est.t else None
                    est.update_tip(fr.t, fr.position, getattr(fr, "quality", None))
                else:
                    self.gaps += 1
                    est.mark_tip_missing(max(est.t, fr.t))
        est.update_encoders(f.t, f.positions)
        est.update_tensions(f.t, f.tensions)
        self.controller.measured = self._measured(f.tensions)
        s = est.t - est._last_em
        self.max_em_age = max(self.max_em_age, s)

    def step(self, a_ff, p_ref, t_ref=None) -> np.ndarray:
        """Tracking tick: sense, then the command (n_axes,) for feed-forward and reference.

        The controller's gain and speed cap stay per nominal tick on a late loop: giving it
        the measured tick (gain compounded over the nominal ticks it stands for) changed
        nothing measurable under load (max 0.77 vs 0.78 mm on the typical phantom's 22.8 s
        plan with two CPU burners) and made OS-IN-L's max 0.14-0.18 mm against 0.13 mm on
        a quieter machine; the error under load came from the setpoint hold (see
        ``RunSetup.ahead`` in the run engine) and lost tracker samples."""
        self.sense()
        st = self.controller.track(a_ff, p_ref, self.estimator.bias, self.dt)
        self._cmd = st.command
        self.estimator.set_command(self._cmd)
        return st.command

    def velocity_step(self, v_tip, dt: float | None = None) -> np.ndarray:
        """Teleop tick: sense, then the command for a tip velocity (3,) m/s (base frame)
        over ``dt`` s (the time since the last tick; default the nominal ``1/control_rate``)."""
        self.sense()
        a = self._cmd if self._cmd is not None else self.estimator.x[self.estimator.ia]
        st = self.controller.velocity(a, v_tip, self.dt if dt is None else dt,
                                      bias=self.estimator.bias)
        self._cmd = st.command
        self.estimator.set_command(self._cmd)
        return st.command

    @property
    def command(self) -> np.ndarray:
        """(n_axes,) the last command sent (m / rad)."""
        return self._cmd.copy()

    def estimated_tip(self) -> np.ndarray:
        return self.estimator.tip()

    def notes(self) -> list[str]:
        e = self.estimator
        out = [f"EM samples used {e.accepted}, gated out {e.rejected}, gaps {self.gaps}; "
               f"longest EM silence {self.max_em_age * 1e3:.0f} ms"]
        if self.deferred or self.too_early:
            out.append(f"EM samples stamped after the rig's newest frame: {self.deferred} "
                       f"used at a later tick, {self.too_early} dropped (more than "
                       f"{MAX_AHEAD_S * 1e3:.0f} ms ahead: rig and tracker clocks apart)")
        if not math.isfinite(self.max_em_age):
            out.append("no EM sample was ever accepted")
        return out

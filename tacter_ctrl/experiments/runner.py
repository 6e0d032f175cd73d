"""Run a protocol on a rig with a tip tracker: step, settle, record, compare with the model.

::

    rig = SimulatedRig.from_robot_file(log="out/experiment.mcap")
    with rig:
        tracker = SimulatedTracker(rig, seed=1).connect()
        run = run_protocol(rig, tracker, robot, paper13(), "out/experiment.mcap")

Every tracker sample goes into the rig's telemetry log (``/tracker/frame``); the poses and the
series stops go into the steps file beside it (:mod:`tacter_ctrl.experiments.records`).
The model compared with is the *nominal* robot at the *measured* tensions and translation
(the paper's model takes tendon tension in).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tacter_ctrl.experiments.errors import ExperimentError
from tacter_ctrl.experiments.protocol import Configuration, Protocol
from tacter_ctrl.experiments.records import (
    SeriesStop,
    StepRecord,
    robot_fingerprint,
    save_steps,
)
from tacter_ctrl.robot import Robot


@dataclass(frozen=True)
class ExperimentRun:
    """Result of :func:`run_protocol`.

    protocol : Protocol; steps : tuple of StepRecord; stops : tuple of SeriesStop;
    log : Path of the telemetry log (or None); steps_file : Path (or None);
    notes : tuple of str (clamped translations, the inner-alone substitute, ...);
    sim_time : s of rig time the run took.
    """

    protocol: Protocol
    steps: tuple[StepRecord, ...]
    stops: tuple[SeriesStop, ...]
    log: Path | None
    steps_file: Path | None
    notes: tuple[str, ...]
    sim_time: float


class _Runner:
    def __init__(self, rig, tracker, robot: Robot, protocol: Protocol,
                 progress: Callable[[str], None] | None, tracker_to_base=None):
        from tacter_ctrl.model import TactModel

        self.rig, self.tracker, self.robot, self.p = rig, tracker, robot, protocol
        self.progress = progress or (lambda s: None)
        self.model = TactModel(robot)
        cfg = rig.cfg
        self.cfg = cfg
        self.axes = list(cfg.axis_names)
        self.tendon_names = robot.tendon_names
        by_target = {a.target: a.name for a in cfg.axes}
        missing = [n for n in self.tendon_names if n not in by_target]
        if missing:
            raise ExperimentError(f"rig has no axis for tendon(s) {', '.join(missing)} of "
                                  f"robot {robot.name!r}")
        self.tendon_axes = [by_target[n] for n in self.tendon_names]
        self.trans_axes = [None] + [by_target.get(t.name) for t in robot.tubes[1:]]
        if len(robot.tubes) != 2 or self.trans_axes[1] is None:
            raise ExperimentError("the paper13 protocol needs a two-tube robot whose inner "
                                  f"tube translates; {robot.name!r} has "
                                  f"{len(robot.tubes)} tube(s)")
        outer_tendons = [td.name for td in robot.tubes[0].tendons]
        inner_tendons = [td.name for td in robot.tubes[1].tendons]
        if len(outer_tendons) != 1 or len(inner_tendons) != 2:
            raise ExperimentError("paper13 needs one outer and two inner (left, right) "
                                  "tendons")
        self.outer_axis = by_target[outer_tendons[0]]
        self.inner_axis = {"L": by_target[inner_tendons[0]], "R": by_target[inner_tendons[1]]}
        self.trans_axis = self.trans_axes[1]
        ax = cfg.axes[cfg.axis_index(self.trans_axis)]
        #: stay this far inside the stage travel (a move onto the travel end can overshoot
        #: into the end stop; the simulated plant also refuses translations past the range)
        self.trans_margin = 0.1e-3
        self.trans_max = min(ax.max, robot.tubes[1].translation[1]) - self.trans_margin
        self.trans_min = max(ax.min, robot.tubes[1].translation[0]) + self.trans_margin
        self.ceiling = {a: cfg.tension_ceiling(a) for a in self.tendon_axes}
        self.direction = -np.ones(len(self.tendon_names))
        self.setpoint = {a: 0.0 for a in self.axes}
        self.steps: list[StepRecord] = []
        self.stops: list[SeriesStop] = []
        self.notes: list[str] = list(protocol.notes)
        self._buf = []                 # tracker frames read so far, (t, pos, valid)
        T = np.eye(4) if tracker_to_base is None else np.asarray(tracker_to_base, float)
        if T.shape != (4, 4):
            raise ExperimentError(f"tracker_to_base must be a 4x4 transform, got {T.shape}")
        self.tracker_to_base = T

    # -- plumbing -------------------------------------------------------------------------------
    def _pump(self) -> None:
        """Move tracker samples into the buffer (and the log)."""
        if self.tracker is None:
            return
        for f in self.tracker.read():
            if self.rig.recorder is not None and self.tracker.recorder is None:
                self.rig.recorder.tracker(f)
            p = self.tracker_to_base[:3, :3] @ np.asarray(f.position, dtype=float) \
                + self.tracker_to_base[:3, 3]
            self._buf.append((f.t, p, bool(f.valid)))
        if len(self._buf) > 4000:
            self._buf = self._buf[-2000:]

    def _wait(self, seconds: float, slice_s: float = 0.05) -> list:
        """Let time pass; returns the rig frames read at each slice."""
        frames = []
        left = seconds
        while left > 1e-9:
            dt = min(slice_s, left)
            self.rig.wait(dt)
            left -= dt
            frames.append(self.rig.read())
            self._pump()
        return frames

    def _command(self, positions: dict) -> None:
        self.rig.command(positions=positions)
        self.setpoint.update(positions)

    def _move(self, positions: dict) -> None:
        """Command and wait until every named axis is within 3 counts of its setpoint."""
        frame = self.rig.read()
        dist = max((abs(v - frame.position(a)) for a, v in positions.items()), default=0.0)
        self._command(positions)
        vmax = float(np.min(self.cfg.max_speed))
        timeout = dist / vmax * 1.5 + self.p.move_timeout
        tol = 3.0 / self.cfg.counts_per_meter
        t_end = self.rig.now() + timeout
        while True:
            self._wait(0.02, 0.02)
            if self.rig.fault is not None:
                return
            f = self.rig.read()
            if all(abs(f.position(a) - v) <= tol for a, v in positions.items()):
                return
            if self.rig.now() > t_end:
                raise ExperimentError(f"axes {', '.join(positions)} did not reach their "
                                      f"setpoints within {timeout:.1f} s (rig time); check "
                                      "the drive (stall, jam, tendon caught)")

    def _record(self, conf: Configuration, phase: str, index: int) -> StepRecord:
        self._wait(self.p.settle)
        t0 = self.rig.now()
        frames = self._wait(self.p.window, self.p.window / 10)
        t1 = self.rig.now()
        lat = getattr(getattr(self.tracker, "options", None), "latency", 0.05)
        self._wait(max(lat, 0.0) + 0.03, 0.05)     # let the window's samples arrive
        pos = np.mean([f.positions for f in frames], axis=0)
        ten = np.mean([f.tensions for f in frames], axis=0)
        sensor_axes = list(frames[0].sensor_axes)
        strokes = np.array([pos[self.axes.index(a)] for a in self.tendon_axes])
        tensions = np.array([ten[sensor_axes.index(a)] if a in sensor_axes else np.nan
                             for a in self.tendon_axes])
        trans = np.array([0.0 if a is None else pos[self.axes.index(a)]
                          for a in self.trans_axes])
        samples = [p for (t, p, v) in self._buf if v and t0 - 1e-9 <= t <= t1 + 1e-9]
        tip = np.median(samples, axis=0) if samples else np.full(3, np.nan)
        model_tip = self._model_tip(tensions, trans)
        rec = StepRecord(conf.name, phase, index, t0, t1,
                         np.array([self.setpoint[a] for a in self.axes]),
                         self.direction.copy(), strokes, tensions, trans, tip, len(samples),
                         model_tip)
        self.steps.append(rec)
        return rec

    def _model_tip(self, tensions, trans) -> np.ndarray:
        tl = self.robot.tubes[1].translation
        t_in = float(np.clip(trans[1], tl[0], tl[1]))
        lam = np.where(np.isfinite(tensions), np.maximum(tensions, 0.0), 0.0)
        act = self.model.actuation(tensions=dict(zip(self.tendon_names, lam, strict=True)),
                                   translations={self.robot.tubes[1].name: t_in})
        return np.asarray(self.model.solve(act, nodes=False).tip_position, dtype=float)

    # -- the protocol ---------------------------------------------------------------------------
    def _series(self, conf: Configuration, axis: str, target: float, phase: str) -> list:
        """Step ``axis`` toward ``target`` in protocol steps; stop at the ceiling."""
        j = self.tendon_axes.index(axis)
        ceiling = self.ceiling[axis] * self.p.ceiling_margin
        step = target / self.p.steps
        ia = self.axes.index(axis)
        # the pose the series starts from (tendon released): with the first step it gives the
        # first secant, so a series whose second step would pass the ceiling stops before it
        base = self.steps[-1] if self.steps else None
        recs, reason = [], "max stroke"
        for k in range(1, self.p.steps + 1):
            s = k * step
            pair = recs[-2:] if len(recs) >= 2 else [base, *recs]
            if len(pair) == 2 and pair[0] is None:
                pair = []
            if len(pair) == 2 and np.isfinite(pair[0].tensions[j]):
                a, b = pair
                ds = b.setpoints[ia] - a.setpoints[ia]
                slope = (b.tensions[j] - a.tensions[j]) / ds if ds > 0 else 0.0
                if b.tensions[j] + max(slope, 0.0) * step > ceiling:
                    reason = "tension ceiling"
                    break
            self.direction[j] = 1.0
            self._move({axis: s})
            if self.rig.fault is not None:
                reason = f"rig fault: {self.rig.fault.code.name}"
                self._recover(axis, recs)
                break
            rec = self._record(conf, phase, k)
            recs.append(rec)
            if self.rig.fault is not None:
                reason = f"rig fault: {self.rig.fault.code.name}"
                self.steps.pop()
                recs.pop()
                self._recover(axis, recs)
                break
            if rec.tensions[j] > ceiling:
                reason = "tension ceiling"
                break
        last = recs[-1] if recs else None
        reached = last.setpoints[self.axes.index(axis)] if last else 0.0
        self.stops.append(SeriesStop(conf.name, axis, target, float(reached),
                                     float(last.tensions[j]) if last else math.nan, reason,
                                     len(recs)))
        self.progress(f"  {conf.name} {axis}: {len(recs)} poses, stopped at "
                      f"{reached * 1e3:.3f} mm ({reason})")
        return recs

    def _recover(self, axis: str, recs: list) -> None:
        self.rig.events()
        self.rig.clear_faults()
        back = recs[-1].setpoints[self.axes.index(axis)] if recs else 0.0
        self._move({axis: back})
        if self.rig.fault is not None:
            f = self.rig.fault
            raise ExperimentError(f"the rig faulted again while backing {axis} off to "
                                  f"{back * 1e3:.3f} mm ({f.code.name}: {f.message}); "
                                  "check the drive and the tension sensor")

    def _unload(self, conf: Configuration, axis: str, recs: list, phase: str) -> None:
        j = self.tendon_axes.index(axis)
        self.direction[j] = -1.0
        ia = self.axes.index(axis)
        for k, r in reversed(list(enumerate(recs[:-1], start=1))):
            self._move({axis: float(r.setpoints[ia])})
            self._record(conf, phase, k)
        self._move({axis: 0.0})
        self._record(conf, phase, 0)

    def _release(self) -> None:
        self.direction[:] = -1.0
        self._move({a: 0.0 for a in self.tendon_axes})

    def run_configuration(self, conf: Configuration) -> None:
        self._release()
        t = conf.translation
        if t > self.trans_max + 1e-12:
            self.notes.append(f"{conf.name}: translation {t * 1e3:.2f} mm is beyond the stage "
                              f"travel; ran at {self.trans_max * 1e3:.2f} mm "
                              f"({self.trans_margin * 1e3:.1f} mm inside the travel end)")
            t = self.trans_max
        if t < self.trans_min:
            self.notes.append(f"{conf.name}: translation {t * 1e3:.2f} mm run at "
                              f"{self.trans_min * 1e3:.2f} mm ({self.trans_margin * 1e3:.1f} mm "
                              "inside the travel end: a move back onto the end can overshoot "
                              "into it)")
            t = self.trans_min
        self._move({self.trans_axis: t})
        self._record(conf, "start", 0)
        outer_recs = []
        if conf.outer_bent:
            outer_recs = self._series(conf, self.outer_axis, self.p.outer_max_stroke,
                                      "outer_load")
        axis = self.inner_axis[conf.tendon]
        inner_recs = self._series(conf, axis, self.p.inner_max_stroke, "inner_load")
        if self.p.unload:
            if inner_recs:
                self._unload(conf, axis, inner_recs, "inner_unload")
            if outer_recs:
                self._unload(conf, self.outer_axis, outer_recs, "outer_unload")

    def header(self) -> dict:
        return {"robot_name": self.robot.name, "robot_fingerprint": robot_fingerprint(self.robot),
                "robot_source": str(self.robot.source), "protocol": self.p.name,
                "axes": self.axes, "tendon_axes": self.tendon_axes,
                "tendon_names": list(self.tendon_names), "translation_axes": self.trans_axes,
                "rig": type(self.rig).__name__,
                "tracker_to_base": self.tracker_to_base.tolist()}


def run_protocol(rig, tracker, robot: Robot, protocol: Protocol, log: str | Path | None = None,
                 *, progress: Callable[[str], None] | None = None,
                 tracker_to_base=None) -> ExperimentRun:
    """Run ``protocol`` on a connected ``rig`` with a connected ``tracker``.

    Parameters
    ----------
    rig : a connected :class:`hardware.interfaces.Rig` (its log, if any, gets the tracker
        samples and the experiment metadata).
    tracker : a connected :class:`hardware.interfaces.Tracker` in the robot's base frame
        (register the field generator to the base first), or None (no tip data: the table
        is empty and calibration will refuse the log).
    robot : the nominal Robot (the model compared with).
    log : path of the rig's telemetry log; the steps file is written beside it.
    progress : called with one line per series.
    tracker_to_base : (4, 4) homogeneous transform, tracker frame -> robot base frame (from a
        registration; default identity). The log keeps the raw samples; the steps file keeps
        the transform, and calibration applies it again.
    """
    protocol.validate()
    if not rig.connected:
        raise ExperimentError("connect the rig before running a protocol")
    r = _Runner(rig, tracker, robot, protocol, progress, tracker_to_base)
    if rig.recorder is not None:
        rig.recorder.metadata({**{k: str(v) for k, v in r.header().items()
                                  if not isinstance(v, list)}, "experiment": protocol.name})
    r.progress(f"protocol {protocol.name}: {len(protocol.configurations)} configurations, "
               f"{protocol.steps} steps to {protocol.inner_max_stroke * 1e3:g} mm inner / "
               f"{protocol.outer_max_stroke * 1e3:g} mm outer")
    t_start = rig.now()
    for i, conf in enumerate(protocol.configurations, start=1):
        r.progress(f"[{i}/{len(protocol.configurations)}] {conf.name}")
        r.run_configuration(conf)
        if log is not None:
            save_steps(log, r.header(), r.steps, r.stops)
    r._release()
    r._move({r.trans_axis: r.trans_min})
    steps_file = save_steps(log, r.header(), r.steps, r.stops) if log is not None else None
    return ExperimentRun(protocol, tuple(r.steps), tuple(r.stops),
                         Path(log) if log is not None else None, steps_file,
                         tuple(dict.fromkeys(r.notes)), rig.now() - t_start)

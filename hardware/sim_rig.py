"""SimulatedRig: the default :class:`~hardware.interfaces.Rig` (seeded, faster than real time).

::

    rig = SimulatedRig.from_robot_file()                 # shipped TACTER, true robot perturbed
    with rig:
        rig.command(positions={"inner_translation": 15e-3, "outer": 0.6e-3})
        rig.wait(2.0)                                    # 2 s of simulated time (1 ms steps)
        f = rig.read()                                   # RigFrame: counts, tensions, flags
        p, R = rig.true_tip_pose()                       # ground truth, for trackers and tests

The mechanics and electronics are :class:`hardware.sim_device.SimDevice` (shared with the pty
emulator); the robot is a plant from :mod:`hardware.plants` (default: the Cosserat model of a
perturbed robot). Frames go through the same device-units -> SI conversion as the serial rig.
"""

from __future__ import annotations

import bisect
import collections
import time
from pathlib import Path

import numpy as np

from hardware.conversions import fault_event_from_wire, rig_frame_from_wire
from hardware.interfaces import Rig
from hardware.plants import ModelPlant, StiffnessPlant, TruthPerturbation
from hardware.protocol import AxisMode
from hardware.rig_config import RigConfig, rig_config
from hardware.sim_device import DEFAULT_SENSOR_ERRORS, SensorErrors, SimDevice


def make_plant(robot, truth: str = "model", perturbation: TruthPerturbation | None = None,
               gravity=None, model_rate_hz: float = 100.0):
    """Plant by name: ``"model"`` (Cosserat model of the perturbed robot) or ``"stiffness"``."""
    if truth == "model":
        return ModelPlant(robot, perturbation, gravity=gravity, model_rate_hz=model_rate_hz)
    if truth == "stiffness":
        return StiffnessPlant(robot, perturbation=perturbation)
    raise ValueError(f"unknown truth {truth!r}: 'model' or 'stiffness'")


class SimulatedRig(Rig):
    """A simulated TACTER rig on a simulated clock.

    Parameters
    ----------
    robot : Robot — the nominal robot (its ``rig:`` block gives the drive and sensors).
    cfg : RigConfig or None — default ``rig_config(robot)``.
    truth : ``"model"`` (default) or ``"stiffness"``; ignored when ``plant`` is given.
    perturbation : TruthPerturbation or None — default: inner E 30 % low, outer E 8 % high,
        tendon offsets 4-6 % off, base 1.5 deg roll, 1.6 deg tilt, 0.5 mm offset.
    seed : int — sensor noise and calibration errors.
    dt : s — simulation step (1 ms).
    gravity : (3,) m/s^2 in the base frame, or None (no load).
    model_rate_hz : Hz — full model solves when loaded (see :class:`ModelPlant`).
    sensor_errors : SensorErrors — true sensors vs the file's calibration.
    realtime : bool — ``wait()`` also sleeps so that simulated time tracks wall time.
    initial_positions : dict axis -> m at power-up (default all 0).
    plant : a ready plant (shares an already built model between rigs).
    log, policy : see :class:`Rig`.
    """

    def __init__(self, robot, cfg: RigConfig | None = None, *, truth: str = "model",
                 perturbation: TruthPerturbation | None = None, seed: int = 0,
                 dt: float = 1e-3, gravity=None, model_rate_hz: float = 100.0,
                 sensor_errors: SensorErrors = DEFAULT_SENSOR_ERRORS, realtime: bool = False,
                 initial_positions: dict[str, float] | None = None, plant=None,
                 log=None, policy: str | None = None, pose_history_s: float = 5.0):
        super().__init__(cfg if cfg is not None else rig_config(robot), log=log, policy=policy)
        if truth not in ("model", "stiffness"):
            raise ValueError(f"unknown truth {truth!r}: 'model' or 'stiffness'")
        self.robot = robot
        self.truth = truth
        self.perturbation = perturbation
        self.seed = seed
        self.dt = dt
        self.gravity = gravity
        self.model_rate_hz = model_rate_hz
        self.sensor_errors = sensor_errors
        self.realtime = realtime
        self.initial_positions = initial_positions
        self.plant = plant
        self.device: SimDevice | None = None
        self._frame = None
        self._hist_t: collections.deque = collections.deque()
        self._hist: collections.deque = collections.deque()
        self._hist_len = max(1, int(round(pose_history_s / dt)))
        self._pose_cache: dict[int, tuple] = {}
        self._wall0 = None

    @classmethod
    def from_robot_file(cls, path: str | Path | None = None, **kwargs) -> SimulatedRig:
        """Simulated rig of a robot file (default: the shipped TACTER)."""
        from tacter_ctrl.robot_file import load_robot

        return cls(load_robot(path), **kwargs)

    # -- Rig hooks ----------------------------------------------------------------------------
    def _open(self) -> None:
        if self.plant is None:
            self.plant = make_plant(self.robot, self.truth, self.perturbation, self.gravity,
                                    self.model_rate_hz)
        self.device = SimDevice(self.cfg, self.plant, seed=self.seed, dt=self.dt,
                                sensor_errors=self.sensor_errors,
                                initial_positions=self.initial_positions)
        self.device.hello()
        self._publish()
        self._wall0 = time.monotonic()

    def _close(self) -> None:
        if self.device is not None:
            self.device.stop()

    def _latest(self):
        return self._frame

    def _send_setpoint(self, command_id, modes, values, wait: bool = True) -> None:
        cpu = self.cfg.axis_counts_per_unit
        dev_vals = [0 if m == AxisMode.KEEP else int(round(v * c))
                    for m, v, c in zip(modes, values, cpu, strict=True)]
        self.device.setpoint(command_id, [int(m) for m in modes], dev_vals)
        self._refresh()
        self._take_device_faults()

    def _send_stop(self) -> None:
        self.device.stop()
        self._refresh()

    def _send_estop(self, reason: int) -> None:
        self.device.estop(reason)
        self._refresh()
        self._take_device_faults()

    def _send_clear(self) -> None:
        self.device.clear()
        self._refresh()

    def _refresh(self) -> None:
        """New frame at the same time after a state change (the device answers at once)."""
        self._frame = rig_frame_from_wire(self.device.frame(), self.cfg)
        if self.recorder is not None:
            self.recorder.frame(self._frame)

    def now(self) -> float:
        return self.device.t if self.device is not None else 0.0

    def wait(self, seconds: float) -> None:
        """Advance the simulation by ``seconds`` (rounded to whole steps)."""
        self._require()
        self.step(int(round(seconds / self.dt)))

    # -- simulation ---------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps of ``dt``; every step yields a frame (safety-checked, logged)."""
        self._require()
        for _ in range(n):
            self.device.step()
            self._publish()
            if self.realtime:
                lag = self.device.t - (time.monotonic() - self._wall0)
                if lag > 0.002:
                    time.sleep(lag)

    def _publish(self) -> None:
        d = self.device
        msg = d.frame()
        self._frame = rig_frame_from_wire(msg, self.cfg)
        trans = {self.cfg.axes[i].target: float(d.x[i]) for i in d.translation_axes}
        self._hist_t.append(d.t)
        self._hist.append((d.T_robot.copy(), trans, d.base_pose()))
        if len(self._hist_t) > self._hist_len:
            self._hist_t.popleft()
            self._hist.popleft()
            self._pose_cache.clear() if len(self._pose_cache) > 4 * self._hist_len else None
        self._take_device_faults()
        self._on_frame(self._frame, msg.state)

    def _take_device_faults(self) -> None:
        faults = self.device.pop_faults()
        if faults:
            self._take_events([fault_event_from_wire(f, self.cfg, "sim") for f in faults])

    def inject_fault(self, kind: str, axis: str) -> None:
        """Simulate a failure: ``"jam"`` (axis seizes: stall), ``"snap"`` (tendon breaks:
        slack), ``"repair"`` (undo)."""
        self._require()
        self.device.inject(kind, axis)

    @property
    def true_tensions(self) -> np.ndarray:
        """(n_tendons,) N at the robot, in ``robot.tendon_names`` order (ground truth)."""
        return self.device.T_robot.copy()

    @property
    def true_positions(self) -> np.ndarray:
        """(n_axes,) m: carriage positions before encoder quantisation (ground truth)."""
        return self.device.x.copy()

    def true_body(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth backbone at sim time ``t`` (default now): nodes (k, 3) m in the base
        frame and radii (k,) m (:class:`~hardware.capabilities.KnowsTrueBody`); the plant
        must have a backbone (the model plant; the stiffness surrogate has none)."""
        self._require()
        body = getattr(self.plant, "body", None)
        if body is None:
            raise NotImplementedError(f"the {getattr(self.plant, 'name', 'plant')} plant has "
                                      "no backbone")
        k = len(self._hist_t) - 1 if t is None else max(
            bisect.bisect_right(self._hist_t, t + 1e-12) - 1, 0)
        T, trans, base = self._hist[k]
        return body(T, trans, base)

    def true_tip_pose(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth tip (position (3,) m, rotation (3, 3)) at sim time ``t`` (default now;
        the newest step at or before ``t`` within the last ``pose_history_s``)."""
        self._require()
        if t is None:
            k = len(self._hist_t) - 1
        else:
            k = bisect.bisect_right(self._hist_t, t + 1e-12) - 1
            if k < 0:
                k = 0
        key = int(round(self._hist_t[k] / self.dt))
        hit = self._pose_cache.get(key)
        if hit is None:
            T, trans, base = self._hist[k]
            hit = self.plant.tip_pose(T, trans, base)
            self._pose_cache[key] = hit
        return hit[0].copy(), hit[1].copy()


def report_true_tip_in_mounted_base(rig: SimulatedRig) -> None:
    """Make ``rig.true_tip_pose`` (and so its simulated tracker) report in the base *as
    mounted*, what a registration recovers on the bench: the truth perturbation's base
    transform removed. For comparing an in-process run with a registered bench run."""
    Rb, pb = rig.plant.perturbation.base_transform()
    nominal = rig.true_tip_pose

    def mounted(t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        p, R = nominal(t)
        return Rb.T @ (p - pb), Rb.T @ R
    rig.true_tip_pose = mounted  # type: ignore[method-assign]

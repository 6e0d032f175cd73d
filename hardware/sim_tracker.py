"""SimulatedTracker: an Aurora-like EM tracker watching a :class:`SimulatedRig`'s true tip.

Samples at ``rate_hz`` (40 Hz) on the rig's simulated clock; each sample is the true tip pose
at its sample time mapped into the tracker frame, plus isotropic Gaussian noise
(``noise_rms`` is the 3-D RMS, 0.5 mm), delivered ``latency`` later. Samples drop out
(``dropout`` probability, bursts continue with ``dropout_burst``) and become explicit gaps.
Distortion bursts (metal near the field generator) start at ``distortion_rate`` per second,
last ``distortion_duration`` and add a smooth bias of up to ``distortion_magnitude``; the
quality indicator grows with it. Seeded and deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hardware.errors import TrackerError
from hardware.frames import TrackerFrame
from hardware.interfaces import Tracker


@dataclass(frozen=True)
class TrackerOptions:
    """Simulated tracker behaviour (SI: s, m, rad)."""

    rate_hz: float = 40.0
    noise_rms: float = 0.5e-3
    rotation_noise_rms: float = math.radians(0.3)
    latency: float = 0.025
    dropout: float = 0.01
    dropout_burst: float = 0.3
    distortion_rate: float = 0.02
    distortion_duration: float = 0.5
    distortion_magnitude: float = 3e-3
    tracker_rotation: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    tracker_translation: tuple = (0.0, 0.0, 0.0)


def _small_rotation(w: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(w))
    if th < 1e-15:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


class SimulatedTracker(Tracker):
    """EM tracker on a simulated rig.

    Parameters
    ----------
    rig : SimulatedRig (connected before this tracker connects).
    options : TrackerOptions. seed : int. tool : sensor name. log : see :class:`Tracker`.
    """

    def __init__(self, rig, options: TrackerOptions | None = None, *, seed: int = 0,
                 tool: str = "tip", log=None):
        super().__init__(log=log)
        self.rig = rig
        self.options = options or TrackerOptions()
        self.rate_hz = self.options.rate_hz
        self.seed = seed
        self.tool = tool
        self._R = np.array(self.options.tracker_rotation, dtype=float)
        self._p = np.array(self.options.tracker_translation, dtype=float)

    def _open(self) -> None:
        if not self.rig.connected:
            raise TrackerError("connect the simulated rig before its tracker")
        self.rng = np.random.default_rng(self.seed)
        self._k = 0
        self._t0 = self.rig.now()
        self._missing = False
        self._burst_end = -math.inf
        self._burst_start = -math.inf
        self._burst_dir = np.zeros(3)

    def _close(self) -> None:
        pass

    def _sample(self, k: int) -> TrackerFrame:
        o = self.options
        ts = self._t0 + k / o.rate_hz
        rng = self.rng
        drop_p = o.dropout_burst if self._missing else o.dropout
        self._missing = bool(rng.random() < drop_p)
        noise = rng.standard_normal(3) * (o.noise_rms / math.sqrt(3))
        rot_noise = rng.standard_normal(3) * (o.rotation_noise_rms / math.sqrt(3))
        if ts >= self._burst_end and rng.random() < o.distortion_rate / o.rate_hz:
            self._burst_start, self._burst_end = ts, ts + o.distortion_duration
            d = rng.standard_normal(3)
            self._burst_dir = d / np.linalg.norm(d)
        recv = ts + o.latency
        if self._missing:
            nan3 = np.full(3, np.nan)
            return TrackerFrame(ts, k, nan3, np.full((3, 3), np.nan), math.nan, valid=False,
                                tool=self.tool, received=recv)
        p, R = self.rig.true_tip_pose(ts)
        bias = np.zeros(3)
        if self._burst_start <= ts < self._burst_end:
            phase = (ts - self._burst_start) / o.distortion_duration
            bias = o.distortion_magnitude * math.sin(math.pi * phase) * self._burst_dir
        pos = self._R @ p + self._p + noise + bias
        rot = _small_rotation(rot_noise) @ self._R @ R
        quality = math.sqrt(o.noise_rms ** 2 + float(bias @ bias))
        return TrackerFrame(ts, k, pos, rot, quality, valid=True, tool=self.tool,
                            received=recv, extra={"distortion": float(np.linalg.norm(bias))})

    def _read(self) -> list[TrackerFrame]:
        now = self.rig.now()
        o = self.options
        out = []
        while self._t0 + self._k / o.rate_hz + o.latency <= now + 1e-12:
            out.append(self._sample(self._k))
            self._k += 1
        return out

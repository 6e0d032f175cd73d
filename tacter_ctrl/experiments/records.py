"""What an experiment records, and reading it back (steps file + mcap telemetry log).

An experiment writes two files side by side:

* ``<name>.mcap`` — the rig's telemetry log (:mod:`hardware.telemetry`): every rig frame,
  command and event, and every tracker sample on ``/tracker/frame`` (SI). Its metadata names
  the robot (``robot_name``, ``robot_fingerprint``) and the protocol.
* ``<name>_steps.json`` — the markers: one entry per recorded pose (configuration, phase,
  setpoints, the rig-time window the pose was recorded over) and one per series stop. Values
  in the file are mm / N / s (file convention); in memory they are SI.

:func:`load_recording` reads both and recomputes every pose from the log itself (means of the
rig frames and the median of the valid tracker samples inside each window), so the log is the
data and the steps file only says where the poses are.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tacter_ctrl.experiments.errors import CalibrationError
from tacter_ctrl.fileio import atomic_write
from tacter_ctrl.robot import Robot

STEPS_SUFFIX = "_steps.json"
FORMAT = "tacter-experiment-steps/1"


def robot_fingerprint(robot: Robot) -> str:
    """Short hash of what identifies a robot's structure: names, lengths, sections, tendons.

    Material constants and tendon offsets are left out on purpose: they are what calibration
    changes, and a calibrated robot file must still match the logs it came from.
    """
    parts = [robot.name]
    for t in robot.tubes:
        parts.append(f"{t.name}:{t.length:.6e}:{type(t.section).__name__}:"
                     f"{t.section.area:.6e}")
        for td in t.tendons:
            parts.append(f"{td.name}:{td.angle:.6f}:{td.end:.6e}")
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class StepRecord:
    """One recorded pose.

    config : configuration name; phase : ``outer_load``, ``inner_load``, ``inner_unload``,
    ``outer_unload``; index : step number within the series (1..steps, 0 = start);
    t0, t1 : s, rig clock, the recording window; setpoints : (n_axes,) m, commanded axis
    positions; direction : (n_t,) +1 / -1, last motion of each tendon (pulling in / letting
    out; friction sign); strokes : (n_t,) m, measured motor strokes (window mean);
    tensions : (n_t,) N, measured tensions (window mean); translations : (n_tubes,) m;
    tip : (3,) m, tracked tip (median of the valid samples; NaN if none); tip_samples : int;
    model_tip : (3,) m, nominal model at the measured tensions and translation.
    """

    config: str
    phase: str
    index: int
    t0: float
    t1: float
    setpoints: np.ndarray
    direction: np.ndarray
    strokes: np.ndarray
    tensions: np.ndarray
    translations: np.ndarray
    tip: np.ndarray
    tip_samples: int
    model_tip: np.ndarray

    @property
    def loading(self) -> bool:
        return self.phase.endswith("_load")

    @property
    def error(self) -> float:
        """Tip error |tip - model_tip|, m (NaN without tracker data)."""
        return float(np.linalg.norm(self.tip - self.model_tip))

    def to_json(self) -> dict:
        def mm(a):
            return [None if not np.isfinite(x) else round(float(x) * 1e3, 6) for x in a]
        return {"config": self.config, "phase": self.phase, "index": self.index,
                "t0_s": self.t0, "t1_s": self.t1, "setpoints_mm": mm(self.setpoints),
                "direction": [int(x) for x in self.direction], "strokes_mm": mm(self.strokes),
                "tensions_n": [round(float(x), 6) for x in self.tensions],
                "translations_mm": mm(self.translations), "tip_mm": mm(self.tip),
                "tip_samples": self.tip_samples, "model_tip_mm": mm(self.model_tip)}

    @classmethod
    def from_json(cls, d: dict) -> StepRecord:
        def si(a):
            return np.array([np.nan if x is None else x * 1e-3 for x in a], dtype=float)
        return cls(d["config"], d["phase"], int(d["index"]), float(d["t0_s"]), float(d["t1_s"]),
                   si(d["setpoints_mm"]), np.array(d["direction"], dtype=float),
                   si(d["strokes_mm"]), np.array(d["tensions_n"], dtype=float),
                   si(d["translations_mm"]), si(d["tip_mm"]), int(d["tip_samples"]),
                   si(d["model_tip_mm"]))


@dataclass(frozen=True)
class SeriesStop:
    """Where a stroke series stopped and why.

    config, axis : names; target : m, the protocol's maximum stroke; reached : m, the last
    recorded setpoint; tension : N measured there; reason : ``"max stroke"``,
    ``"tension ceiling"`` (predicted or measured above margin x ceiling), ``"rig fault: ..."``.
    steps : int, poses recorded in the series.
    """

    config: str
    axis: str
    target: float
    reached: float
    tension: float
    reason: str
    steps: int

    def to_json(self) -> dict:
        return {"config": self.config, "axis": self.axis, "target_mm": self.target * 1e3,
                "reached_mm": round(self.reached * 1e3, 6), "tension_n": round(self.tension, 4),
                "reason": self.reason, "steps": self.steps}

    @classmethod
    def from_json(cls, d: dict) -> SeriesStop:
        return cls(d["config"], d["axis"], d["target_mm"] * 1e-3, d["reached_mm"] * 1e-3,
                   d["tension_n"], d["reason"], d["steps"])


write_atomic = atomic_write  # the product's one atomic writer (tacter_ctrl.fileio)


def steps_path(log: str | Path) -> Path:
    """The steps file that goes with an mcap log."""
    log = Path(log)
    return log.with_name(log.stem + STEPS_SUFFIX)


def save_steps(log: str | Path, header: dict, steps, stops) -> Path:
    """Write the steps file of ``log`` (atomically)."""
    body = dict(header, format=FORMAT, steps=[s.to_json() for s in steps],
                stops=[s.to_json() for s in stops])
    return write_atomic(steps_path(log), json.dumps(body, indent=1))


@dataclass(frozen=True)
class Recording:
    """An experiment read back.

    log : Path of the mcap log; header : dict (robot name, fingerprint, protocol, axes, ...);
    steps : tuple of StepRecord (values recomputed from the log); stops : tuple of SeriesStop;
    tendon_names : tuple of str (order of ``strokes`` / ``tensions``).
    """

    log: Path
    header: dict
    steps: tuple[StepRecord, ...]
    stops: tuple[SeriesStop, ...]
    tendon_names: tuple[str, ...]


def resolve_log(path: str | Path) -> Path:
    """An mcap log from a path: the file itself, or the single ``*.mcap`` in a folder."""
    p = Path(path)
    if p.is_dir():
        logs = sorted(p.glob("*.mcap"))
        if len(logs) != 1:
            raise CalibrationError(f"{p}: expected one .mcap log in the folder, found "
                                   f"{len(logs)}; pass the log file itself")
        return logs[0]
    if not p.is_file():
        raise CalibrationError(f"{p}: no such log file")
    return p


def load_recording(path: str | Path, robot: Robot | None = None) -> Recording:
    """Read an experiment (mcap log + steps file) and recompute every pose from the log.

    Raises CalibrationError: no steps file, no tracker data, a log of another robot than
    ``robot`` (compared by :func:`robot_fingerprint`), a corrupt file.
    """
    from hardware.errors import TelemetryError
    from hardware.telemetry import read_log

    log_path = resolve_log(path)
    sp = steps_path(log_path)
    if not sp.is_file():
        raise CalibrationError(f"{log_path}: its steps file {sp.name} is missing (tacter "
                               "experiment writes it next to the log); calibration needs the "
                               "pose markers in it")
    try:
        body = json.loads(sp.read_text())
    except (OSError, ValueError) as exc:
        raise CalibrationError(f"{sp}: not a readable steps file ({exc})") from None
    if body.get("format") != FORMAT:
        raise CalibrationError(f"{sp}: format {body.get('format')!r}, expected {FORMAT!r}")
    try:
        log = read_log(log_path)
    except TelemetryError as exc:
        raise CalibrationError(str(exc)) from None
    meta = log.metadata
    if robot is not None:
        want = robot_fingerprint(robot)
        for where, d in (("log metadata", meta), ("steps file", body)):
            got_name, got_fp = d.get("robot_name"), d.get("robot_fingerprint")
            if got_fp is None:
                raise CalibrationError(f"{log_path}: the {where} does not name its robot "
                                       "(robot_fingerprint); record it with tacter experiment")
            if got_fp != want or got_name != robot.name:
                raise CalibrationError(
                    f"{log_path}: recorded with robot {got_name!r} (fingerprint {got_fp}), "
                    f"but the robot given is {robot.name!r} from {robot.source} (fingerprint "
                    f"{want}); pass the robot file the log was recorded with (--robot)")
    valid = [f for f in log.tracker if f.get("valid")]
    if not valid:
        raise CalibrationError(f"{log_path}: no tracker data (/tracker/frame has "
                               f"{len(log.tracker)} samples, none valid); the tip must be "
                               "tracked during the run (EM tracker in the tool channel)")
    if not log.frames:
        raise CalibrationError(f"{log_path}: no rig frames")
    axes = log.frames[0]["axes"]
    sensor_axes = log.frames[0]["sensor_axes"]
    tendon_axes = body["tendon_axes"]
    tendon_names = tuple(body["tendon_names"])
    trans_axes = body["translation_axes"]          # tube index -> axis name or None
    ft = np.array([f["t"] for f in log.frames])
    fp = np.array([f["positions"] for f in log.frames])
    fT = np.array([f["tensions"] for f in log.frames])
    tt = np.array([f["t"] for f in valid])
    tp = np.array([f["position"] for f in valid], dtype=float)
    reg = np.asarray(body.get("tracker_to_base", np.eye(4)), dtype=float)
    tp = tp @ reg[:3, :3].T + reg[:3, 3]
    i_pos = [axes.index(a) for a in tendon_axes]
    i_ten = [sensor_axes.index(a) if a in sensor_axes else None for a in tendon_axes]
    i_tr = [None if a is None else axes.index(a) for a in trans_axes]
    steps = []
    for d in body["steps"]:
        s = StepRecord.from_json(d)
        w = (ft >= s.t0 - 1e-9) & (ft <= s.t1 + 1e-9)
        if not np.any(w):
            raise CalibrationError(f"{log_path}: no rig frames in the window of "
                                   f"{s.config} {s.phase} step {s.index}")
        pos = fp[w].mean(0)
        ten = fT[w].mean(0)
        wt = (tt >= s.t0 - 1e-9) & (tt <= s.t1 + 1e-9)
        tip = np.median(tp[wt], axis=0) if np.any(wt) else np.full(3, np.nan)
        strokes = pos[i_pos]
        tensions = np.array([np.nan if k is None else ten[k] for k in i_ten])
        trans = np.array([0.0 if k is None else pos[k] for k in i_tr])
        steps.append(StepRecord(s.config, s.phase, s.index, s.t0, s.t1, s.setpoints,
                                s.direction, strokes, tensions, trans, tip, int(wt.sum()),
                                s.model_tip))
    stops = tuple(SeriesStop.from_json(d) for d in body.get("stops", []))
    return Recording(log_path, {k: v for k, v in body.items() if k not in ("steps", "stops")},
                     tuple(steps), stops, tendon_names)

"""Registration: tracker -> robot base (from the robot's own motion) and image -> tracker
(paired fiducials), one JSON file for both, and a tracker wrapper that applies it.

* **Point-set fit.** scikit-surgerycore's ``orthogonal_procrustes`` (Arun 1987, the SVD with
  the reflection fix) when it is installed (a core dependency); :func:`arun_fit` is our own
  implementation of the same method, tested against it, and the fallback.
* **Tracker -> base** (:func:`register_tracker`). The rig drives the robot *straight* (every
  tendon slack) through base insertions, inner translations and base rolls, where the model's
  tip is exact whatever the tubes' stiffness; the tip points then lie on one line, so the
  sensor's orientation (a 6-DoF sensor) fixes the rotation about it: each pose contributes its
  tip and two virtual points ``lever`` along the sensor's x and y axes. The fit finds the base
  frame *as the robot is mounted* (a tilted or shifted mount is absorbed, which is what the
  model-based controller needs). Held-out poses give the TRE; a fit whose FRE or TRE exceeds
  its threshold is refused. Optionally the sensor's offset from the tip (x, y in the tip frame;
  the offset along the shaft is indistinguishable from insertion on straight poses).
* **Image -> tracker** (:func:`register_fiducials`): fiducials from a 3D Slicer markups file
  (``.mrk.json``, LPS or RAS: :func:`read_markups` returns LPS, DICOM's patient frame) paired
  with the same points touched by a tracked pointer. FRE, per-fiducial errors and Fitzpatrick's
  TRE estimate (Fitzpatrick, West & Maurer 1998): ``<TRE^2(r)> = FLE^2 / N (1 + 1/3 sum_k
  d_k^2 / f_k^2)`` with ``FLE^2`` estimated from ``<FRE^2> = (1 - 2/N) FLE^2``.
* **File** (:func:`save_registration`, :func:`load_registration`): schema
  ``tacter-registration/1``, the robot's name and content hash, ``tracker_to_base`` (4 x 4,
  mm), FRE/TRE mm; loading refuses another robot's file and a non-rigid matrix.
"""

from __future__ import annotations

import collections
import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hardware.capabilities import KnowsHostClock
from hardware.errors import HardwareError
from hardware.frames import TrackerFrame
from hardware.interfaces import Tracker

SCHEMA = "tacter-registration/1"
#: Largest |R^T R - I| entry and |last row - (0 0 0 1)| accepted in a registration matrix
#: (JSON keeps 17 digits; a hand-edited or scaled matrix is far beyond this).
RIGID_TOLERANCE = 1e-6
#: Default refusal thresholds, m.
MAX_FRE = 1.0e-3
MAX_TRE = 1.5e-3


class RegistrationError(HardwareError):
    """A registration that cannot be computed, is out of tolerance, or a bad registration
    file (another robot's, a non-rigid matrix, a wrong schema)."""


# ------------------------------------------------------------------------------- geometry
def check_rigid(M, what: str = "matrix") -> np.ndarray:
    """``M`` as a (4, 4) float rigid transform, or a RegistrationError naming ``what``."""
    try:
        M = np.asarray(M, dtype=float)
    except (TypeError, ValueError):
        raise RegistrationError(f"{what}: not a 4x4 matrix of numbers") from None
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise RegistrationError(f"{what}: need a finite 4x4 matrix, got shape {M.shape}")
    R = M[:3, :3]
    if (np.max(np.abs(M[3] - [0, 0, 0, 1])) > RIGID_TOLERANCE
            or np.max(np.abs(R.T @ R - np.eye(3))) > RIGID_TOLERANCE
            or np.linalg.det(R) < 0):
        raise RegistrationError(f"{what}: not a rigid transform (rotation not orthonormal "
                                "with det +1, or last row not 0 0 0 1); re-run the "
                                "registration instead of editing the matrix")
    return M


def arun_fit(moving, fixed) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid fit ``fixed ~ R @ moving + t`` (Arun, Huang & Blostein 1987).

    moving, fixed : (n, 3) float, n >= 3 not collinear. Returns R (3, 3), t (3,).
    """
    P = np.asarray(moving, dtype=float)
    Q = np.asarray(fixed, dtype=float)
    if P.shape != Q.shape or P.ndim != 2 or P.shape[1] != 3 or len(P) < 3:
        raise RegistrationError(f"point sets must be (n, 3) with n >= 3 and equal shapes, "
                                f"got {P.shape} and {Q.shape}")
    pc, qc = P.mean(axis=0), Q.mean(axis=0)
    H = (P - pc).T @ (Q - qc)
    U, S, Vt = np.linalg.svd(H)
    if S[1] < 1e-12 * max(S[0], 1e-300):
        raise RegistrationError("points are collinear: the rotation about their line is "
                                "undetermined")
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, qc - R @ pc


def rigid_fit(moving, fixed) -> tuple[np.ndarray, np.ndarray]:
    """``fixed ~ R @ moving + t``: scikit-surgerycore's ``orthogonal_procrustes`` if
    installed, else :func:`arun_fit` (same method). (n, 3) each -> R (3, 3), t (3,)."""
    try:
        from sksurgerycore.algorithms.procrustes import orthogonal_procrustes
    except ImportError:
        return arun_fit(moving, fixed)
    P = np.asarray(moving, dtype=float)
    Q = np.asarray(fixed, dtype=float)
    if P.shape != Q.shape or P.ndim != 2 or P.shape[1] != 3 or len(P) < 3:
        raise RegistrationError(f"point sets must be (n, 3) with n >= 3 and equal shapes, "
                                f"got {P.shape} and {Q.shape}")
    try:
        R, t, _ = orthogonal_procrustes(Q, P)
    except ValueError as exc:
        raise RegistrationError(f"point-set fit failed: {exc}") from None
    return np.asarray(R, dtype=float), np.asarray(t, dtype=float).ravel()


def homogeneous(R, t) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = t
    return M


def apply(M, P) -> np.ndarray:
    """(4, 4) transform applied to (n, 3) or (3,) points."""
    P = np.asarray(P, dtype=float)
    return P @ M[:3, :3].T + M[:3, 3]


def fitzpatrick_tre(fiducials, targets, fle_rms: float) -> np.ndarray:
    """Expected RMS target registration error at each target (Fitzpatrick, West & Maurer 1998).

    fiducials : (n, 3) m; targets : (m, 3) m; fle_rms : 3-D RMS fiducial localisation error
    (m). Returns (m,) m: ``FLE sqrt((1 + 1/3 sum_k d_k^2 / f_k^2) / n)``, with ``d_k`` the
    target's distance from principal axis k and ``f_k`` the RMS fiducial distance from it.
    """
    F = np.asarray(fiducials, dtype=float)
    T = np.atleast_2d(np.asarray(targets, dtype=float))
    n = len(F)
    c = F.mean(axis=0)
    _, _, Vt = np.linalg.svd(F - c)
    Fp = (F - c) @ Vt.T
    Tp = (T - c) @ Vt.T
    ratio = np.zeros(len(T))
    for k in range(3):
        others = [j for j in range(3) if j != k]
        f2 = np.mean(np.sum(Fp[:, others] ** 2, axis=1))
        d2 = np.sum(Tp[:, others] ** 2, axis=1)
        ratio += d2 / f2
    return fle_rms * np.sqrt((1.0 + ratio / 3.0) / n)


def expected_fre(fle_rms: float, n: int) -> float:
    """Expected RMS FRE for ``n`` fiducials, m: ``FLE sqrt(1 - 2 / n)`` (3-D, rigid)."""
    return fle_rms * math.sqrt(1.0 - 2.0 / n)


# ------------------------------------------------------------------------------- markups
def read_markups(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Control points of a 3D Slicer markups file (``.mrk.json``), in **LPS**, m.

    Slicer writes ``coordinateSystem`` "LPS" (default since 4.11) or "RAS" and positions in
    ``coordinateUnits`` (mm). Returns (labels, (n, 3) m). Raises RegistrationError naming the
    field on anything else.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise RegistrationError(f"{path}: cannot read the markups file ({exc})") from None
    try:
        mk = data["markups"][0]
    except (KeyError, IndexError, TypeError):
        raise RegistrationError(f"{path}: markups[0]: no markup in the file (save a point "
                                "list from Slicer's Markups module)") from None
    system = str(mk.get("coordinateSystem", "LPS")).upper()
    if system not in ("LPS", "RAS"):
        raise RegistrationError(f"{path}: markups[0].coordinateSystem: {system!r}; need "
                                "LPS or RAS")
    units = str(mk.get("coordinateUnits", "mm"))
    if units != "mm":
        raise RegistrationError(f"{path}: markups[0].coordinateUnits: {units!r}; need mm")
    labels, pts = [], []
    for i, cp in enumerate(mk.get("controlPoints", [])):
        try:
            p = np.array(cp["position"], dtype=float)
        except (KeyError, TypeError, ValueError):
            raise RegistrationError(f"{path}: markups[0].controlPoints[{i}].position: need "
                                    "three numbers") from None
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise RegistrationError(f"{path}: markups[0].controlPoints[{i}].position: need "
                                    "three finite numbers")
        labels.append(str(cp.get("label", f"F-{i + 1}")))
        pts.append(p)
    if len(pts) < 3:
        raise RegistrationError(f"{path}: markups[0].controlPoints: {len(pts)} point(s); a "
                                "paired-point registration needs at least 3")
    P = np.array(pts) * 1e-3
    if system == "RAS":
        P[:, :2] *= -1.0
    return labels, P


@dataclass(frozen=True)
class FiducialRegistration:
    """Image (LPS) -> tracker rigid fit of paired fiducials (SI: m)."""

    tracker_from_image: np.ndarray                 # (4, 4), m
    fre: float                                     # RMS, m
    errors: np.ndarray                             # (n,) m, per fiducial
    labels: tuple[str, ...]
    fle_estimate: float                            # m, from FRE
    tre_centroid: float                            # m, Fitzpatrick's TRE at the centroid

    def tre_at(self, points_image) -> np.ndarray:
        """Fitzpatrick's expected TRE (m) at image points (m, 3) m."""
        F = apply(np.linalg.inv(self.tracker_from_image), self._tracker_points)
        return fitzpatrick_tre(F, points_image, self.fle_estimate)

    _tracker_points: np.ndarray = field(default=None, repr=False, compare=False)


def register_fiducials(image_points, tracker_points, labels=None) -> FiducialRegistration:
    """Paired-point registration image -> tracker.

    image_points, tracker_points : (n, 3) m (image in LPS, e.g. from :func:`read_markups`).
    """
    P = np.asarray(image_points, dtype=float)
    Q = np.asarray(tracker_points, dtype=float)
    R, t = rigid_fit(P, Q)
    M = homogeneous(R, t)
    err = np.linalg.norm(apply(M, P) - Q, axis=1)
    n = len(P)
    fre = float(np.sqrt(np.mean(err ** 2)))
    fle = fre / math.sqrt(1.0 - 2.0 / n) if n > 2 else math.nan
    tre_c = float(fitzpatrick_tre(P, P.mean(axis=0), fle)[0])
    return FiducialRegistration(M, fre, err, tuple(labels or (f"F-{i + 1}" for i in range(n))),
                                fle, tre_c, _tracker_points=Q)


# ---------------------------------------------------------------- tracker -> robot base
def robot_identity(robot) -> tuple[str, str]:
    """(name, sha256 of the robot description) a registration belongs to."""
    return robot.name, hashlib.sha256(repr(robot).encode()).hexdigest()


@dataclass(frozen=True)
class Registration:
    """tracker -> robot base (the result file). SI inside: ``base_from_tracker`` (4, 4) m."""

    base_from_tracker: np.ndarray
    robot: str
    robot_sha256: str
    fre: float                                 # m, RMS over the fit poses
    tre: float                                 # m, RMS over held-out poses (NaN if none)
    n_poses: int = 0
    n_held_out: int = 0
    tip_offset: tuple = (0.0, 0.0, 0.0)        # m, sensor from tip, tip frame
    per_pose_errors: tuple = ()                # m, every pose (fit and held out)
    image: dict | None = None                  # image -> tracker part, JSON-ready (mm)
    created: str = ""

    def to_dict(self) -> dict:
        M = self.base_from_tracker.copy()
        M[:3, 3] *= 1e3
        return {"schema": SCHEMA, "robot": self.robot, "robot_sha256": self.robot_sha256,
                "tracker_to_base_mm": M.tolist(),
                "fre_mm": round(self.fre * 1e3, 4),
                "tre_mm": None if not math.isfinite(self.tre) else round(self.tre * 1e3, 4),
                "n_poses": self.n_poses, "n_held_out": self.n_held_out,
                "tip_offset_mm": [round(x * 1e3, 4) for x in self.tip_offset],
                "per_pose_errors_mm": [round(x * 1e3, 4) for x in self.per_pose_errors],
                "image": self.image, "created": self.created}


def save_registration(reg: Registration, path: str | Path) -> Path:
    """Write the registration JSON atomically."""
    from tacter_ctrl.fileio import atomic_write

    return atomic_write(path, json.dumps(reg.to_dict(), indent=1) + "\n")


def load_registration(path: str | Path, robot=None) -> Registration:
    """Read a registration file; with ``robot``, refuse one made for another robot.

    Raises RegistrationError (one line, naming the field and the fix).
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise RegistrationError(f"{path}: registration file not found; make one with "
                                "tacter register") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise RegistrationError(f"{path}: not a registration JSON ({exc})") from None
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        raise RegistrationError(f"{path}: schema: need {SCHEMA!r}, got "
                                f"{data.get('schema') if isinstance(data, dict) else None!r}")
    if robot is not None:
        name, sha = robot_identity(robot)
        if data.get("robot") != name or data.get("robot_sha256") != sha:
            raise RegistrationError(f"{path}: robot: made for {data.get('robot')!r} "
                                    f"(sha256 {str(data.get('robot_sha256'))[:12]}), not this "
                                    f"robot {name!r} ({sha[:12]}); re-run tacter register "
                                    "with this robot file")
    M = check_rigid(data.get("tracker_to_base_mm"), f"{path}: tracker_to_base_mm").copy()
    M[:3, 3] *= 1e-3

    def num(key):
        v = data.get(key)
        return math.nan if v is None else float(v) * 1e-3
    return Registration(M, str(data.get("robot")), str(data.get("robot_sha256")),
                        num("fre_mm"), num("tre_mm"), int(data.get("n_poses", 0)),
                        int(data.get("n_held_out", 0)),
                        tuple(float(x) * 1e-3 for x in data.get("tip_offset_mm", (0, 0, 0))),
                        tuple(float(x) * 1e-3 for x in data.get("per_pose_errors_mm", ())),
                        data.get("image"), str(data.get("created", "")))


def default_poses(cfg, n_roll: int = 5, roll_span: float = math.radians(60.0),
                  translations=(0.0,), insertions=(0.0, 10e-3)) -> list[dict]:
    """Straight registration poses (axis -> m or rad), ordered to keep the moves short:
    rolls within +-``roll_span``/2, every inner translation and base insertion (the inner
    stage moves 1 mm/s: translations are slow to visit, insertions 5x faster)."""
    names = cfg.axis_names
    rolls = np.linspace(-roll_span / 2, roll_span / 2, n_roll) if n_roll > 1 else [0.0]
    poses = []
    for j, ins in enumerate(insertions):
        rr = list(rolls) if j % 2 == 0 else list(rolls)[::-1]
        for i, roll in enumerate(rr):
            tr = translations if (i + j) % 2 == 0 else translations[::-1]
            for x in tr:
                p = {n: 0.0 for n in names if cfg.axes[cfg.axis_index(n)].kind == "tendon"}
                if "inner_translation" in names:
                    p["inner_translation"] = float(x)
                if "base_insertion" in names:
                    p["base_insertion"] = float(ins)
                if "base_roll" in names:
                    p["base_roll"] = float(roll)
                poses.append(p)
    return poses


def _augment(p, R, lever: float) -> np.ndarray:
    """Tip and two virtual points ``lever`` along the sensor's x and y: (3, 3) m."""
    return np.array([p, p + lever * R[:, 0], p + lever * R[:, 1]])


def fit_tracker_to_base(tracked_p, tracked_R, model_p, model_R, *, lever: float = 0.02,
                        fit_offset: bool = False):
    """Fit base <- tracker from paired tip poses.

    tracked_p : (n, 3) m, tracked_R : (n, 3, 3) (tracker frame); model_p, model_R : the
    model's tips (base frame). Without ``fit_offset``: one point-set fit of each tip and two
    virtual points ``lever`` m along the sensor's x and y. With it: the rotation from the
    orientations alone (``R = polar(sum model_R tracked_R^T)``), then ``t`` and the offset
    ``d = (dx, dy, 0)`` (tip frame) from ``R q_i + t = p_i + R_i d`` by linear least squares
    (its conditioning grows with the roll span visited). Returns (M (4, 4) m, d (3,) m).
    """
    qp, qR = np.asarray(tracked_p, float), np.asarray(tracked_R, float)
    mp, mR = np.asarray(model_p, float), np.asarray(model_R, float)
    if not fit_offset:
        moving = np.concatenate([_augment(qp[i], qR[i], lever) for i in range(len(qp))])
        fixed = np.concatenate([_augment(mp[i], mR[i], lever) for i in range(len(mp))])
        return homogeneous(*rigid_fit(moving, fixed)), np.zeros(3)
    U, _, Vt = np.linalg.svd(np.einsum("nij,nkj->ik", mR, qR))
    R = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    n = len(qp)
    A = np.zeros((3 * n, 5))
    b = np.zeros(3 * n)
    for i in range(n):
        A[3 * i:3 * i + 3, :3] = np.eye(3)
        A[3 * i:3 * i + 3, 3:] = -mR[i][:, :2]
        b[3 * i:3 * i + 3] = mp[i] - R @ qp[i]
    x = np.linalg.lstsq(A, b, rcond=None)[0]
    return homogeneous(R, x[:3]), np.array([x[3], x[4], 0.0])


def model_tip(model, cfg, positions) -> tuple[np.ndarray, np.ndarray]:
    """The nominal model's tip (position (3,) m, rotation (3, 3), base frame) at rig axis
    ``positions`` (n_axes,) m/rad: tendon strokes through the model's stroke solve."""
    positions = np.asarray(positions, dtype=float)
    trans, ins, roll = {}, 0.0, 0.0
    strokes = dict.fromkeys(model.robot.tendon_names, 0.0)
    for i, a in enumerate(cfg.axes):
        if a.kind == "translation":
            trans[a.target] = float(positions[i])
        elif a.kind == "base_insertion":
            ins = float(positions[i])
        elif a.kind == "base_roll":
            roll = float(positions[i])
        elif a.kind == "tendon":
            strokes[a.target] = float(positions[i])
    act = model.actuation(translations=trans, base_insertion=ins, base_roll=roll)
    s = np.array([strokes[n] for n in model.robot.tendon_names])
    _, res = model.solve_strokes(s, act)
    return np.asarray(res.tip_position, float), np.asarray(res.tip_rotation, float)


def _collect_pose(rig, tracker, settle: float, record: float, timeout: float):
    """Wait ``settle`` s, then average ``record`` s of valid tracker samples (position mean,
    rotation projected mean). Returns (p (3,), R (3, 3), n samples)."""
    rig.wait(settle)
    tracker.read()
    t_end = time.monotonic() + record
    P, Rs = [], []
    while time.monotonic() < t_end or (not P and time.monotonic() < t_end + timeout):
        for f in tracker.read():
            if f.valid:
                P.append(f.position)
                Rs.append(f.rotation)
        rig.wait(0.01)
    if not P:
        raise RegistrationError("the tracker gave no valid sample at a registration pose: "
                                "is the sensor in the field and the tool name right?")
    U, _, Vt = np.linalg.svd(np.mean(Rs, axis=0))
    R = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    return np.mean(P, axis=0), R, len(P)


def _move_and_wait(rig, pose: dict, tol_counts: float = 3.0, timeout: float = 30.0) -> None:
    rig.command(positions=pose)
    names = list(pose)
    idx = [rig.cfg.axis_index(n) for n in names]
    want = np.array([pose[n] for n in names])
    tol = tol_counts / np.asarray(rig.cfg.axis_counts_per_unit, dtype=float)[idx]
    t_end = time.monotonic() + timeout
    while True:
        f = rig.read()
        if np.all(np.abs(f.positions[idx] - want) < tol):
            return
        if time.monotonic() > t_end and not hasattr(rig, "true_tip_pose"):
            raise RegistrationError(f"the rig did not reach a registration pose within "
                                    f"{timeout:g} s (stalled or blocked?)")
        rig.wait(0.02)


def register_tracker(rig, tracker, model, robot, *, poses=None, hold_out: int = 3,
                     settle: float = 0.3, record: float = 0.4, fit_offset: bool = False,
                     max_fre: float = MAX_FRE, max_tre: float = MAX_TRE,
                     progress=None) -> Registration:
    """Drive ``rig`` through straight ``poses`` (default :func:`default_poses`), record the
    tracked tip, fit base <- tracker; every ``hold_out``-th pose is held out for the TRE
    (0: none). Refuses (RegistrationError) a fit with FRE > ``max_fre`` or TRE > ``max_tre``.

    rig, tracker : connected. model : the nominal TactModel (``rig_model`` gives the tip at rig
    axis positions). robot : the Robot (its identity goes into the file).
    """
    poses = default_poses(rig.cfg) if poses is None else list(poses)
    if len(poses) < 3:
        raise RegistrationError(f"{len(poses)} registration pose(s); need at least 3")
    qp, qR, mp, mR = [], [], [], []
    for i, pose in enumerate(poses):
        _move_and_wait(rig, pose)
        p, R, _ = _collect_pose(rig, tracker, settle, record, timeout=2.0)
        tp, tR = model_tip(model, rig.cfg, rig.read().positions)
        qp.append(p)
        qR.append(R)
        mp.append(tp)
        mR.append(tR)
        if progress is not None:
            progress(i + 1, len(poses))
    qp, qR, mp, mR = map(np.array, (qp, qR, mp, mR))
    held = np.zeros(len(poses), bool)
    if hold_out and len(poses) >= 2 * hold_out:
        held[hold_out - 1::hold_out] = True
    fit = ~held
    M, d = fit_tracker_to_base(qp[fit], qR[fit], mp[fit], mR[fit], fit_offset=fit_offset)
    err = np.linalg.norm(apply(M, qp) - (mp + np.einsum("nij,j->ni", mR, d)), axis=1)
    fre = float(np.sqrt(np.mean(err[fit] ** 2)))
    tre = float(np.sqrt(np.mean(err[held] ** 2))) if held.any() else math.nan
    name, sha = robot_identity(robot)
    reg = Registration(M, name, sha, fre, tre, int(fit.sum()), int(held.sum()),
                       tuple(float(x) for x in d), tuple(float(e) for e in err), None,
                       time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    if fre > max_fre:
        raise RegistrationError(f"registration refused: FRE {fre * 1e3:.2f} mm > "
                                f"{max_fre * 1e3:.2f} mm (sensor loose, metal near the field "
                                "generator, or the wrong tool?)")
    if held.any() and tre > max_tre:
        raise RegistrationError(f"registration refused: held-out TRE {tre * 1e3:.2f} mm > "
                                f"{max_tre * 1e3:.2f} mm; add poses or check the setup")
    return reg


# ------------------------------------------------------------------- applying it at run time
class RegisteredTracker(Tracker):
    """A tracker seen in the robot base frame and, with ``rig``, on the rig's clock.

    Positions and rotations are mapped by ``registration.base_from_tracker``. A tracker that
    stamps samples on this host's ``time.monotonic()`` clock (:class:`IGTLTracker`) is put on
    the rig's clock with the offset ``frame.t - frame.host_time`` of the rig's frames (the
    largest over a short window of frames: the one with the least transport delay);
    rigs without host times (simulated) are left alone.
    """

    def __init__(self, tracker: Tracker, registration: Registration | np.ndarray | None = None,
                 *, rig=None, clock_window: int = 200):
        super().__init__()
        self.inner = tracker
        M = (registration.base_from_tracker if isinstance(registration, Registration)
             else registration)
        self.M = np.eye(4) if M is None else check_rigid(M, "registration")
        self.rig = rig
        self.rate_hz = getattr(tracker, "rate_hz", 40.0)
        self._offsets: collections.deque = collections.deque(maxlen=clock_window)

    def _open(self) -> None:
        self.inner.connect()

    def _close(self) -> None:
        self.inner.close()

    def clock_offset(self) -> float:
        """Rig time minus host monotonic time, s (0 without a rig with host times): the rig's
        own estimate over every frame when it :class:`~hardware.capabilities.KnowsHostClock`
        (the serial rig), else the largest over the frames seen at the last reads."""
        if self.rig is None:
            return 0.0
        if isinstance(self.rig, KnowsHostClock):
            off = self.rig.clock_offset()
            if math.isfinite(off):
                return off
        f = self.rig.read()
        if math.isfinite(f.host_time):
            self._offsets.append(f.t - f.host_time)
        return max(self._offsets) if self._offsets else 0.0

    def _read(self) -> list[TrackerFrame]:
        frames = self.inner.read()
        if not frames:
            return frames
        off = self.clock_offset()
        R, t = self.M[:3, :3], self.M[:3, 3]
        out = []
        for f in frames:
            pos = R @ f.position + t if f.valid else f.position
            rot = R @ f.rotation if f.valid else f.rotation
            out.append(TrackerFrame(f.t + off, f.frame_number, pos, rot, f.quality, f.valid,
                                    f.tool, f.received + off, f.extra))
        return out

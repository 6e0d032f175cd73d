"""Model calibration from recorded experiments: least squares on the CasADi closed form.

Problem: parameters theta (:mod:`tacter_ctrl.experiments.paramodel`: Young's modulus per
tube, tendon offsets, base offset / roll / tilt, tendon series compliance and friction; any
subset free) minimise

    sum_poses |p_model(theta; T, t) - p_tracked|^2 / sigma_tip^2
  + sum_poses,taut tendons (s_model(theta; T, t) - s_motor)^2 / sigma_stroke^2

where T are the measured tensions, t the measured translation, p_tracked the tracked tip and
s_motor the motor strokes. Method: Levenberg-Marquardt-type trust region
(``scipy.optimize.least_squares``, method ``"trf"``) with the exact Jacobian from CasADi AD,
in scaled unknowns ``z = (theta - nominal) / scale``, inside physical bounds, with weak
Gaussian priors around the nominal values (:data:`PRIORS`: rows ``(theta - nominal) /
sigma``). Uncertainty: ``cov = s^2 (J^T J)^-1`` at
the optimum (J of the weighted residuals w.r.t. theta, s^2 = SSR / (m - n)); standard errors
are its diagonal's square roots. Split: whole configurations are held out (default: one of
each L/R pair per group, alternating) and the before/after table is reported on them.

Tip-only data cannot separate tension, offset and stiffness (the curvature is
``lambda r / EI``): strokes separate offset from stiffness (the stroke goes with
``lambda r^2 / EI``), translations separate series compliance from bending, and unloading poses
separate sensor friction from everything else. Run the protocol with unloading (default).
"""

from __future__ import annotations

import copy
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from tacter_ctrl.experiments.errors import CalibrationError
from tacter_ctrl.experiments.paramodel import GROUPS, ParamModel
from tacter_ctrl.experiments.protocol import Configuration, get_protocol
from tacter_ctrl.experiments.records import Recording, write_atomic
from tacter_ctrl.experiments.table import ValidationTable, errors_table
from tacter_ctrl.robot import Robot

#: Parameter groups fitted by default (everything the model has).
DEFAULT_PARAMS = GROUPS

#: Configurations held out by default: one of each L/R pair, alternating.
DEFAULT_HOLDOUT = ("OS-IN-L", "OS-IH-R", "OS-IF-L", "OB-IN-R", "OB-IH-L", "OB-IF-R")


#: Weak priors (group -> sigma, theta units) around the nominal values. They matter only where
#: the data say little: with the outer stroke stopped at the tension ceiling (two poses per
#: series) the outer robot's modulus, offset and compliance are nearly degenerate.
PRIORS = (("youngs_modulus", 0.3), ("tendon_offset", 0.1), ("base_offset", 2e-3),
          ("base_roll", math.radians(5.0)), ("base_tilt", math.radians(5.0)),
          ("tendon_compliance", 20e-6), ("friction", 0.1))

#: Box bounds (group -> (lo, hi), theta units): physical ranges.
BOUNDS = {"youngs_modulus": (0.2, 5.0), "tendon_offset": (0.5, 1.5),
          "base_offset": (-20e-3, 20e-3), "base_roll": (-math.pi, math.pi),
          "base_tilt": (-0.5, 0.5), "tendon_compliance": (0.0, 1e-3), "friction": (0.0, 0.5)}


@dataclass(frozen=True)
class CalibrationOptions:
    """priors : (group, sigma) pairs, weak Gaussian priors around nominal (see PRIORS);
    sigma_tip : m, per-axis tip noise of one pose (median of ~10 EM samples);
    sigma_stroke : m, stroke residual scale (backlash, encoder); taut_tension : N, strokes of
    tendons below this tension are not used (slack); holdout : configuration names held out;
    max_nfev : solver evaluations."""

    sigma_tip: float = 0.25e-3
    sigma_stroke: float = 5e-6
    taut_tension: float = 0.3
    holdout: tuple[str, ...] = DEFAULT_HOLDOUT
    max_nfev: int = 200
    priors: tuple[tuple[str, float], ...] = PRIORS


@dataclass(frozen=True)
class CalibrationResult:
    """A calibration.

    Attributes
    ----------
    names : tuple of str — the fitted parameters (e.g. ``"youngs_modulus.inner"``).
    values : (n,) float — fitted values (SI; moduli and offsets as factors on the nominal).
    std_errors : (n,) float — standard errors, same units.
    nominal : (n,) float — starting (nominal) values.
    covariance : (n, n) float.
    physical : dict name -> (value, std, unit) in report units (GPa, mm, deg, um/N).
    theta : (n_theta,) float — the full parameter vector (fixed ones at nominal).
    before, after : ValidationTable — held-out loading poses, nominal vs fitted model (m).
    before_train, after_train : ValidationTable — the same on the training poses.
    train, test : tuple of str — configuration names.
    n_poses, n_residuals : int; cost : 0.5 SSR; s2 : residual variance (weighted units).
    success : bool; message : str; nfev : int; seconds : float.
    """

    names: tuple[str, ...]
    values: np.ndarray
    std_errors: np.ndarray
    nominal: np.ndarray
    covariance: np.ndarray
    physical: dict
    theta: np.ndarray
    before: ValidationTable
    after: ValidationTable
    before_train: ValidationTable
    after_train: ValidationTable
    train: tuple[str, ...]
    test: tuple[str, ...]
    n_poses: int
    n_residuals: int
    cost: float
    s2: float
    success: bool
    message: str
    nfev: int
    seconds: float

    def value(self, name: str) -> float:
        return float(self.values[self.names.index(name)])

    def std(self, name: str) -> float:
        return float(self.std_errors[self.names.index(name)])

    @property
    def held_out_reduction(self) -> float:
        """1 - after / before of the held-out mean tip error."""
        b, a = self.before.overall_mean, self.after.overall_mean
        return 1.0 - a / b if b > 0 else math.nan


@dataclass(frozen=True)
class _Data:
    tensions: np.ndarray       # (n, n_t) N
    h: np.ndarray              # (n, n_t)
    translations: np.ndarray   # (n, n_tubes) m
    tips: np.ndarray           # (n, 3) m
    strokes: np.ndarray        # (n, n_t) m
    configs: tuple[Configuration, ...]
    loading: np.ndarray        # (n,) bool


def _data(rec: Recording, robot: Robot) -> _Data:
    if tuple(rec.tendon_names) != robot.tendon_names:
        raise CalibrationError(f"{rec.log}: tendons {rec.tendon_names} differ from the robot's "
                               f"{robot.tendon_names}")
    try:
        confs = {c.name: c for c in get_protocol(rec.header.get("protocol", "")).configurations}
    except Exception:  # noqa: BLE001 - unknown protocol: every pose is its own group
        confs = {}
    steps = [s for s in rec.steps if np.all(np.isfinite(s.tip)) and s.tip_samples > 0
             and np.all(np.isfinite(s.tensions))]
    if not steps:
        raise CalibrationError(f"{rec.log}: no pose has tracker data inside its window "
                               "(tracker not in the base frame's clock, or all dropouts)")
    cf = [confs.get(s.config, Configuration(s.config, False, "IF", "L", 0.0)) for s in steps]
    # sensor noise around a slack tendon reads slightly negative; tendons cannot push
    return _Data(np.maximum(np.array([s.tensions for s in steps]), 0.0),
                 np.array([s.direction for s in steps]),
                 np.array([s.translations for s in steps]), np.array([s.tip for s in steps]),
                 np.array([s.strokes for s in steps]), tuple(cf),
                 np.array([s.loading for s in steps]))


def _subset(d: _Data, mask: np.ndarray) -> _Data:
    return _Data(d.tensions[mask], d.h[mask], d.translations[mask], d.tips[mask],
                 d.strokes[mask], tuple(c for c, m in zip(d.configs, mask, strict=True) if m),
                 d.loading[mask])


def nominal_compliance(robot: Robot) -> float:
    """Series compliance from the rig file's drive train, m/N (0 without a rig block)."""
    dt = (robot.rig or {}).get("drive_train", {}) or {}
    return float(dt.get("compliance_um_per_n", 0.0)) * 1e-6


def resolve_params(pm: ParamModel, params) -> np.ndarray:
    """Indices of the named parameters or groups (CalibrationError names the unknown one)."""
    try:
        return pm.layout.select(params)
    except KeyError as exc:
        bad = exc.args[0]
        raise CalibrationError(
            f"--params: unknown parameter {bad!r}; groups: {', '.join(GROUPS)}; names: "
            f"{', '.join(pm.layout.names)}") from None


class _Problem:
    """Weighted residuals and their Jacobian over one data set (CasADi)."""

    def __init__(self, pm: ParamModel, d: _Data, opts: CalibrationOptions):
        self.pm, self.d = pm, d
        groups = pm.data_rows(d.tensions, d.h, d.translations)
        self.f = pm.batch(groups)
        th = ca.SX.sym("theta", pm.n_theta)
        P, S = self.f(th)
        taut = d.tensions > opts.taut_tension                   # (n, n_t)
        rp = (P - ca.DM(d.tips.T)) / opts.sigma_tip
        parts = [ca.reshape(rp, -1, 1)]
        ii, jj = np.nonzero(taut.T)                             # tendon, pose
        if len(ii):
            rs = (S - ca.DM(d.strokes.T)) / opts.sigma_stroke
            parts.append(ca.vertcat(*[rs[int(a), int(b)] for a, b in zip(ii, jj, strict=True)]))
        r = ca.vertcat(*parts)
        self.res = ca.Function("r", [th], [r])
        self.jac = ca.Function("J", [th], [ca.jacobian(r, th)])
        self.m = int(r.size1())

    def tips(self, theta) -> np.ndarray:
        """(n, 3) m model tips."""
        P, _ = self.f(theta)
        return np.array(P).T


def _table(d: _Data, tips: np.ndarray) -> ValidationTable:
    m = d.loading
    err = np.linalg.norm(tips[m] - d.tips[m], axis=1)
    return errors_table([c for c, k in zip(d.configs, m, strict=True) if k], err)


def calibrate(recordings, robot: Robot, params=DEFAULT_PARAMS,
              options: CalibrationOptions | None = None,
              progress: Callable[[str], None] | None = None) -> CalibrationResult:
    """Fit ``params`` (group or parameter names) to ``recordings`` (Recording sequence).

    Raises CalibrationError on unknown parameters, empty splits or a failed fit.
    """
    from scipy.optimize import least_squares

    opts = options or CalibrationOptions()
    say = progress or (lambda s: None)
    t0 = time.perf_counter()
    pm = ParamModel(robot, nominal_compliance(robot))
    free = resolve_params(pm, params)
    parts = [_data(r, robot) for r in recordings]
    d = _Data(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                ("tensions", "h", "translations", "tips", "strokes")),
              tuple(c for p in parts for c in p.configs),
              np.concatenate([p.loading for p in parts]))
    names_all = {c.name for c in d.configs}
    bad = [h for h in opts.holdout if h not in names_all]
    if bad and len(bad) == len(opts.holdout) and opts.holdout:
        raise CalibrationError(f"held-out configuration(s) {', '.join(bad)} not in the data; "
                               f"recorded: {', '.join(sorted(names_all))}")
    test_mask = np.array([c.name in opts.holdout for c in d.configs])
    train_mask = ~test_mask
    if not train_mask.any():
        raise CalibrationError("every pose is held out; hold out fewer configurations")
    train, test = _subset(d, train_mask), _subset(d, test_mask)
    say(f"calibration: {train_mask.sum()} training poses, {test_mask.sum()} held out; "
        f"{len(free)} parameters")
    prob = _Problem(pm, train, opts)
    if prob.m <= len(free):
        raise CalibrationError(f"{prob.m} residuals for {len(free)} parameters: record more "
                               "poses or fit fewer parameters")
    lay = pm.layout
    nom = lay.nominal.copy()
    scale = lay.scale[free]

    def theta_of(z):
        th = nom.copy()
        th[free] = nom[free] + scale * z
        return th

    pri = dict(opts.priors)
    psig = np.array([pri.get(lay.group[i], np.inf) for i in free])
    pw = np.where(np.isfinite(psig), 1.0 / psig, 0.0)

    def fun(z):
        return np.concatenate([np.array(prob.res(theta_of(z))).ravel(), pw * scale * z])

    def jac(z):
        return np.vstack([np.array(prob.jac(theta_of(z)))[:, free] * scale,
                          np.diag(pw * scale)])

    lo = np.array([(BOUNDS[lay.group[i]][0] - nom[i]) / lay.scale[i] for i in free])
    hi = np.array([(BOUNDS[lay.group[i]][1] - nom[i]) / lay.scale[i] for i in free])
    z0 = np.clip(np.zeros(len(free)), lo + 1e-9, hi - 1e-9)
    sol = least_squares(fun, z0, jac=jac, bounds=(lo, hi), method="trf", x_scale=1.0,
                        max_nfev=opts.max_nfev, xtol=1e-10, ftol=1e-12, gtol=1e-10)
    theta = theta_of(sol.x)
    # covariance of the data + prior problem: J^T J includes the prior rows
    J = np.vstack([np.array(prob.jac(theta))[:, free], np.diag(pw)])
    m, n = prob.m, len(free)
    ssr = float(np.sum(sol.fun[:m] ** 2))
    s2 = ssr / max(m - n, 1)
    try:
        cov = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = s2 * np.linalg.pinv(J.T @ J)
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    names = tuple(lay.names[i] for i in free)
    physical = {}
    for k, i in enumerate(free):
        f = lay.factor[i]
        physical[lay.names[i]] = (float(theta[i] * f), float(std[k] * f), lay.unit[i])
    test_prob = _Problem(pm, test, opts) if test_mask.any() else None
    before = _table(test, test_prob.tips(nom)) if test_prob else ValidationTable({})
    after = _table(test, test_prob.tips(theta)) if test_prob else ValidationTable({})
    res = CalibrationResult(
        names, theta[free], std, nom[free], cov, physical, theta, before, after,
        _table(train, prob.tips(nom)), _table(train, prob.tips(theta)),
        tuple(sorted({c.name for c in train.configs})), tuple(sorted({c.name for c in
                                                                    test.configs})),
        int(len(d.tips)), m, float(sol.cost), s2, bool(sol.success), str(sol.message),
        int(sol.nfev), time.perf_counter() - t0)
    say(f"calibration: {sol.nfev} evaluations, {res.seconds:.2f} s, held-out mean tip error "
        f"{res.before.overall_mean * 1e3:.2f} -> {res.after.overall_mean * 1e3:.2f} mm")
    if not np.all(np.isfinite(theta)):
        raise CalibrationError(f"the fit diverged ({sol.message})")
    return res


def format_parameters(res: CalibrationResult) -> str:
    """Fitted parameters with standard errors, report units."""
    lines = [f"{'parameter':34s} {'value':>12s} {'std err':>10s}  unit"]
    for name in res.names:
        v, s, u = res.physical[name]
        lines.append(f"{name:34s} {v:12.5g} {s:10.2g}  {u}")
    return "\n".join(lines)


# -- the calibrated robot file ----------------------------------------------------------------
def calibrated_robot_dict(source_yaml: dict, robot: Robot, res: CalibrationResult) -> dict:
    """The robot file's YAML dict with the fitted values replaced.

    Young's modulus (``youngs_modulus_gpa``; ``shear_modulus_gpa`` scaled with it, the model
    treats both as the same material factor) and tendon ``offset_mm`` go in the tubes;
    compliance and friction (means over the tendons) in ``rig.drive_train``. Base offset,
    roll and tilt are not robot-file keys (the rig loader refuses unknown rig keys): they go
    in the sidecar JSON (:func:`write_calibrated_robot`) and an ``assumptions:`` line.
    """
    out = copy.deepcopy(source_yaml)
    th, lay = res.theta, ParamModel(robot, nominal_compliance(robot)).layout
    fitted = set(res.names)
    for k, t in enumerate(out.get("tubes", [])):
        tube = robot.tubes[k]
        name = f"youngs_modulus.{tube.name}"
        if name in fitted:
            f = th[lay.index(name)]
            t["youngs_modulus_gpa"] = round(float(tube.youngs_modulus * f * 1e-9), 6)
            t["shear_modulus_gpa"] = round(float(tube.shear_modulus * f * 1e-9), 6)
        for j, td in enumerate(t.get("tendons", [])):
            tdo = tube.tendons[j]
            name = f"tendon_offset.{tdo.name}"
            if name in fitted:
                td["offset_mm"] = round(float(tdo.offset * th[lay.index(name)] * 1e3), 6)
    rig = out.get("rig")
    if isinstance(rig, dict):
        drive = rig.setdefault("drive_train", {})
        comp = [th[lay.index(n)] for n in res.names if n.startswith("tendon_compliance.")]
        if comp:
            drive["compliance_um_per_n"] = round(float(np.mean(comp)) * 1e6, 4)
        fr = [th[lay.index(n)] for n in res.names if n.startswith("friction.")]
        if fr:
            drive["friction"] = round(float(np.mean(fr)), 5)
    base = {n: res.physical[n] for n in res.names if n.startswith("base_")}
    note = (f"calibrated by tacter calibrate ({len(res.names)} parameters, held-out mean tip "
            f"error {res.before.overall_mean * 1e3:.2f} -> {res.after.overall_mean * 1e3:.2f} "
            "mm); base pose and per-tendon values in the .calibration.json sidecar")
    if base:
        note += "; base " + ", ".join(f"{k} {v[0]:.4g} {v[2]}" for k, v in base.items())
    out["assumptions"] = list(out.get("assumptions", [])) + [note]
    return out


def sidecar_path(out: str | Path) -> Path:
    out = Path(out)
    return out.with_name(out.stem + ".calibration.json")


def write_calibrated_robot(robot: Robot, res: CalibrationResult, out: str | Path,
                           data=None) -> tuple[Path, Path]:
    """Write the calibrated robot file (atomically) and its sidecar JSON; check that the
    robot loader accepts the file. Returns (robot file, sidecar)."""
    import yaml

    from tacter_ctrl.robot_file import robot_from_dict

    src = Path(str(robot.source))
    if not src.is_file():
        raise CalibrationError(f"the robot came from {robot.source!r}, not a file; the "
                               "calibrated file is written from the original YAML")
    source_yaml = yaml.safe_load(src.read_text())
    new = calibrated_robot_dict(source_yaml, robot, res)
    try:
        robot_from_dict(new, str(out))
    except Exception as exc:   # noqa: BLE001 - report what the loader says
        raise CalibrationError(f"the calibrated robot file would not load: {exc}") from None
    head = (f"# {Path(out).name}: {src.name} calibrated by `tacter calibrate` "
            f"(see {sidecar_path(out).name})\n")
    path = write_atomic(out, head + yaml.safe_dump(new, sort_keys=False))
    side = {"robot_file": str(path), "source_robot": str(src),
            "data": [str(x) for x in (data or [])],
            "parameters": {n: {"value": v, "std_error": s, "unit": u}
                           for n, (v, s, u) in res.physical.items()},
            "held_out": list(res.test), "train": list(res.train),
            "held_out_mean_mm": {"before": res.before.overall_mean * 1e3,
                                 "after": res.after.overall_mean * 1e3},
            "note": "base_offset (mm), base_roll and base_tilt (deg): the true base in the "
                    "nominal base frame, p = Rx(tilt.x) Ry(tilt.y) Rz(roll) p_model + offset; "
                    "not robot-file keys"}
    sp = write_atomic(sidecar_path(out), json.dumps(side, indent=1))
    return path, sp

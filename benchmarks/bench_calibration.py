"""Calibration benchmark (issue 9): CasADi closed form + AD Jacobian vs a scipy baseline.

Run: ``python benchmarks/bench_calibration.py [--log experiment.mcap]``. Without ``--log`` it
first records the paper13 protocol on the simulated rig (default truth perturbation, 10 ms
steps; about a minute). Both fits use the same poses, parameters, weights, priors and bounds:

* tacter: :func:`tacter_ctrl.experiments.calibration.calibrate` (parameterised CasADi closed
  form, exact Jacobian by AD, ``least_squares`` trf);
* baseline: ``scipy.optimize.least_squares`` with 2-point finite differences, each residual
  evaluation rebuilding ``TactModel`` from a robot with the parameters replaced
  (``dataclasses.replace``) and calling ``TactModel.solve`` per pose, as one would without a
  parameterised model.

Prints time, evaluations and held-out mean tip error before/after for both, and the time
ratio baseline / tacter measured in this process.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from hardware.plants import TruthPerturbation
from tacter_ctrl.experiments.calibration import (
    BOUNDS,
    CalibrationOptions,
    _data,
    _subset,
    calibrate,
    nominal_compliance,
)
from tacter_ctrl.experiments.paramodel import ParamModel
from tacter_ctrl.experiments.records import load_recording
from tacter_ctrl.model import TactModel
from tacter_ctrl.robot_file import load_robot


def record(out: Path) -> Path:
    from tacter_ctrl.cli.main import main

    rc = main(["experiment", "--sim-dt-ms", "10", "--seed", "7", "-o", str(out)])
    if rc:
        sys.exit(rc)
    return out / "experiment.mcap"


def baseline_fit(robot, d, opts: CalibrationOptions):
    """Finite differences over TactModel.solve; returns (theta, nfev, seconds)."""
    pm = ParamModel(robot, nominal_compliance(robot))
    lay = pm.layout
    free = np.arange(len(lay.names))
    nom, scale = lay.nominal, lay.scale
    pri = dict(opts.priors)
    pw = np.array([1.0 / pri[g] for g in lay.group])
    taut = d.tensions > opts.taut_tension

    def model_of(th):
        tubes = []
        for t in robot.tubes:
            f = th[lay.index(f"youngs_modulus.{t.name}")]
            tds = tuple(dataclasses.replace(td, offset=td.offset * th[lay.index(
                f"tendon_offset.{td.name}")]) for td in t.tendons)
            tubes.append(dataclasses.replace(t, youngs_modulus=t.youngs_modulus * f,
                                             shear_modulus=t.shear_modulus * f, tendons=tds))
        return TactModel(dataclasses.replace(robot, tubes=tuple(tubes)))

    names = robot.tendon_names

    def residuals(z):
        th = nom + scale * z
        model = model_of(th)
        pert = TruthPerturbation((), (), th[lay.index("base_roll")],
                                 (th[lay.index("base_tilt.x")], th[lay.index("base_tilt.y")]),
                                 tuple(th[lay.index(f"base_offset.{a}")] for a in "xyz"))
        Rb, pb = pert.base_transform()
        fr = np.array([th[lay.index(f"friction.{n}")] for n in names])
        co = np.array([th[lay.index(f"tendon_compliance.{n}")] for n in names])
        rp, rs = [], []
        for i in range(len(d.tips)):
            lam = d.tensions[i] / (1 + fr * d.h[i])
            act = model.actuation(tensions=dict(zip(names, lam, strict=True)),
                                  translations={robot.tubes[1].name: d.translations[i, 1]})
            fk = model.solve(act, nodes=False)
            rp.append((Rb @ fk.tip_position + pb - d.tips[i]) / opts.sigma_tip)
            s = fk.tendon_strokes + co * lam
            rs.extend(((s - d.strokes[i]) / opts.sigma_stroke)[taut[i]])
        return np.concatenate([np.ravel(rp), rs, pw * scale * z])

    lo = np.array([(BOUNDS[lay.group[i]][0] - nom[i]) / scale[i] for i in free])
    hi = np.array([(BOUNDS[lay.group[i]][1] - nom[i]) / scale[i] for i in free])
    t0 = time.perf_counter()
    sol = least_squares(residuals, np.zeros(len(free)), jac="2-point", bounds=(lo, hi),
                        method="trf", max_nfev=opts.max_nfev, xtol=1e-10, ftol=1e-12,
                        gtol=1e-10)
    sec = time.perf_counter() - t0
    return nom + scale * sol.x, sol.nfev, sec, model_of


def held_out_error(robot, model_of, th, d) -> float:
    pm = ParamModel(robot, nominal_compliance(robot))
    fn = pm.batch(pm.data_rows(d.tensions, d.h, d.translations))
    P, _ = fn(th)
    m = d.loading
    return float(np.mean(np.linalg.norm(np.array(P).T[m] - d.tips[m], axis=1)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", default=None, help="experiment log (default: record one)")
    args = ap.parse_args()
    robot = load_robot(None)
    log = Path(args.log) if args.log else record(Path(tempfile.mkdtemp(prefix="bench_cal_")))
    rec = load_recording(log, robot)
    opts = CalibrationOptions()
    res = calibrate([rec], robot, options=opts)
    d = _data(rec, robot)
    test = np.array([c.name in opts.holdout for c in d.configs])
    train, held = _subset(d, ~test), _subset(d, test)
    th_b, nfev_b, sec_b, model_of = baseline_fit(robot, train, opts)
    lay = ParamModel(robot).layout
    err_b = held_out_error(robot, model_of, th_b, held)
    print(f"poses: {len(train.tips)} train, {len(held.tips)} held out; "
          f"{len(lay.names)} parameters")
    print(f"{'method':36s} {'time s':>8s} {'nfev':>5s} {'held-out mean mm':>18s}")
    print(f"{'nominal model':36s} {'':8s} {'':5s} {res.before.overall_mean * 1e3:18.3f}")
    print(f"{'tacter (CasADi closed form + AD)':36s} {res.seconds:8.2f} {res.nfev:5d} "
          f"{res.after.overall_mean * 1e3:18.3f}")
    print(f"{'baseline (FD on TactModel.solve)':36s} {sec_b:8.2f} {nfev_b:5d} "
          f"{err_b * 1e3:18.3f}")
    print(f"time ratio baseline / tacter: {sec_b / res.seconds:.1f}x; "
          f"held-out error reduction tacter {res.held_out_reduction * 100:.0f} %, baseline "
          f"{(1 - err_b / res.before.overall_mean) * 100:.0f} %")
    dmax = np.max(np.abs(th_b - res.theta) / lay.scale)
    print(f"max |theta_baseline - theta_tacter| / scale: {dmax:.3g}")
    return 0 if math.isfinite(sec_b) else 1


if __name__ == "__main__":
    sys.exit(main())

"""Estimator update time (EKF vs UKF), controller step time, closed-loop tick rate.

Run: ``TACTER_CODEGEN=0 python benchmarks/bench_control.py``. The closed loop uses the
closed-form Cosserat model (CasADi, exact without load) in the estimator and the controller;
the rate is control ticks per wall second with the simulated rig stepped in between (the rig's
own cost is included, so the controller-only rate is higher).
"""

from __future__ import annotations

import time

import numpy as np


def _time(fn, n):
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def main() -> None:
    from estimators.kalman import EKFTipEstimator, UKFTipEstimator
    from hardware.rig_config import rig_config
    from hardware.sim_rig import SimulatedRig
    from hardware.sim_tracker import SimulatedTracker
    from tacter_ctrl.control.controller import TipController
    from tacter_ctrl.control.loop import ClosedLoop
    from tacter_ctrl.model import TactModel
    from tacter_ctrl.robot_file import load_robot

    robot = load_robot(None)
    model = TactModel(robot)
    cfg = rig_config(robot)
    a = np.zeros(len(cfg.axes))
    a[cfg.axis_index("inner_left")] = 1.5e-3
    a[cfg.axis_index("inner_translation")] = 20e-3
    z = model.solve(model.actuation(translations={"inner": 20e-3}), nodes=False).tip_position
    res = {}
    for name, cls in (("EKF", EKFTipEstimator), ("UKF", UKFTipEstimator)):
        est = cls.for_rig(model, cfg)
        est.reset(0.0, a)
        clock = [0.0]

        def cycle(est=est, clock=clock):
            clock[0] += 0.005
            est.update_encoders(clock[0], a)
            est.update_tensions(clock[0], np.zeros(3))
            est.update_tip(clock[0], z)

        res[name] = _time(cycle, 200 if name == "EKF" else 40)
        print(f"{name} update cycle (encoders + tensions + EM): {res[name] * 1e3:.3f} ms")
    print(f"UKF / EKF time ratio: {res['UKF'] / res['EKF']:.1f}x")
    ctl = TipController(EKFTipEstimator.for_rig(model, cfg).kin, cfg)
    p_ref = z + 1e-4
    t_ctl = _time(lambda: ctl.track(a, p_ref, np.zeros(3), 0.005), 300)
    print(f"controller step (DLS on the CasADi Jacobian): {t_ctl * 1e3:.3f} ms")
    start = dict(zip(cfg.axis_names, a, strict=True))
    with SimulatedRig(robot, cfg, seed=0, initial_positions=start) as rig, \
            SimulatedTracker(rig, seed=1) as tr:
        loop = ClosedLoop(rig, model, tr)
        loop.start(a)
        n = 400
        t0 = time.perf_counter()
        t_loop = 0.0
        for _ in range(n):
            s = time.perf_counter()
            cmd = loop.step(a, z)
            t_loop += time.perf_counter() - s
            rig.command(positions=dict(zip(cfg.axis_names, cmd, strict=True)))
            rig.wait(0.005)
        wall = time.perf_counter() - t0
    print(f"closed loop, estimator + controller only: {n / t_loop:.0f} Hz "
          f"(target >= 200 Hz)")
    print(f"closed loop including the simulated rig (5 x 1 ms steps per tick): "
          f"{n / wall:.0f} ticks/s")


if __name__ == "__main__":
    main()

"""Estimator update time (EKF vs UKF), controller step time, closed-loop tick rate.

Run: ``TACTER_CODEGEN=0 python benchmarks/bench_control.py``. The closed loop uses the
closed-form Cosserat model (CasADi, exact without load) in the estimator and the controller;
the rate is control ticks per wall second with the simulated rig stepped in between (the rig's
own cost is included, so the controller-only rate is higher). The outer loop (roll re-plan,
:class:`~tacter_ctrl.control.reconfigure.RollScheduler`, 5 Hz) is timed on a 30-sample paper
configuration and a 400-sample phantom-sized trajectory; its cost per control tick is the
re-plan time / 40 (one re-plan every 40 ticks at 200 Hz); the re-timing runs once, in the
start hold, and is reported in re-plans. Baseline in the same run: the
colleague's first loop (fast DLS only, no outer loop) -> ratio.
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
    _anatomy_loop(robot, model, cfg, a, z, start)
    from tacter_ctrl.control.executor import plan_axis_targets
    from tacter_ctrl.control.reconfigure import RollScheduler
    from tacter_ctrl.experiments.trajectories import paper_configurations

    plan = paper_configurations(model, n_poses=30)["OB-IF-R"].trajectory
    tg, _ = plan_axis_targets(plan, cfg)
    bias = np.array([-0.85e-3, -1.34e-3, 0.47e-3])
    for n_s in (30, 400):
        idx = np.linspace(0, len(plan.t) - 1, n_s)
        t_s = np.linspace(0.0, plan.t[-1], n_s)
        rows = np.array([np.interp(idx, np.arange(len(plan.t)), tg[:, c])
                         for c in range(tg.shape[1])]).T
        tips = np.array([np.interp(idx, np.arange(len(plan.t)), plan.tip_base[:, c])
                         for c in range(3)]).T
        t_b = time.perf_counter()
        sch = RollScheduler(loop.kin, cfg, t_s, rows, tips,
                            max_delta=loop.controller.max_delta)
        t_build = time.perf_counter() - t_b
        t_plan = _time(lambda sch=sch: sch.plan(0.5, bias, 0.0, z_now=0.06), 10)
        print(f"outer loop roll re-plan, {n_s} samples: {t_plan * 1e3:.2f} ms "
              f"({t_plan / 40 * 1e3:.3f} ms per 200 Hz tick at 5 Hz); scheduler set-up "
              f"(reach, local reach) {t_build * 1e3:.0f} ms")
        t_re = _time(lambda sch=sch: sch.retime(-0.005, bias), 3)
        print(f"outer loop re-timing (once, in the start hold), {n_s} samples: "
              f"{t_re * 1e3:.1f} ms = {t_re / t_plan:.1f} re-plans; slow-down "
              f"{sch.slowdown:.2f}x, predicted max error {sch.plan_pace_error * 1e3:.2f} -> "
              f"{np.max(sch.errors(bias)) * 1e3:.2f} mm")
        if n_s == 400:
            per_tick = t_loop / n + t_plan / 40
            print(f"closed loop with the outer loop (400-sample plan): {1 / per_tick:.0f} Hz; "
                  f"baseline (inner loop only) {n / t_loop:.0f} Hz; ratio "
                  f"{(1 / per_tick) / (n / t_loop):.2f}")
    print(f"closed loop including the simulated rig (5 x 1 ms steps per tick): "
          f"{n / wall:.0f} ticks/s")


def _anatomy_loop(robot, model, cfg, a, z, start, n: int = 300) -> None:
    """Closed loop in the typical phantom, straight robot 0.4-0.7 mm from a margin (the virtual
    fixture evaluates the body clearance twice a tick): the combined slack grid against the
    per-structure exact field (the baseline, what the fixture used before)."""
    from hardware.sim_rig import SimulatedRig
    from hardware.sim_tracker import SimulatedTracker
    from tacter_ctrl.anatomy import load_scenario, shipped_scenario
    from tacter_ctrl.control.controller import TipController
    from tacter_ctrl.control.loop import ClosedLoop, clearance_function
    from tacter_ctrl.model.rig_space import TipKinematics

    kin = TipKinematics.from_rig_config(model, cfg)
    fast = clearance_function(kin, load_scenario(shipped_scenario("typical")))

    def exact(a, bias=None):
        return fast.field.body_clearance(*fast.body(a, bias)).binding.slack

    exact.accepts_bias = True
    rates = {}
    for name, fn in (("slack grid", fast), ("exact field (baseline)", exact)):
        with SimulatedRig(robot, cfg, seed=0, initial_positions=start) as rig, \
                SimulatedTracker(rig, seed=1) as tr:
            loop = ClosedLoop(rig, model, tr, controller=TipController(kin, cfg,
                                                                      clearance=fn))
            loop.start(a)
            t_loop = 0.0
            for k in range(n):
                s = time.perf_counter()
                # a reference 0.3 mm sideways keeps the controller stepping
                cmd = loop.step(a, z + np.array([0.3e-3 * np.sin(k / 20), 0.0, 0.0]))
                t_loop += time.perf_counter() - s
                rig.command(positions=dict(zip(cfg.axis_names, cmd, strict=True)))
                rig.wait(0.005)
        rates[name] = n / t_loop
        print(f"closed loop in anatomy (fixture {name}; slack "
              f"{loop.controller.last.clearance * 1e3:.2f} mm): {rates[name]:.0f} Hz")
    print(f"anatomy loop rate ratio slack grid / exact field: "
          f"{rates['slack grid'] / rates['exact field (baseline)']:.2f}x (target >= 200 Hz)")


if __name__ == "__main__":
    main()

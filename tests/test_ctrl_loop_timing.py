"""The closed loop on a late clock (a loaded machine): tracker samples stamped after the rig's
newest frame wait for a later tick, the controller's gain and speed cap follow the rig time a
tick stands for, and setpoints aim half the measured tick further ahead."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from tacter_ctrl.control.loop import MAX_AHEAD_S, ClosedLoop


class _Reads:
    """A tracker whose ``read()`` returns the given batches in turn."""

    def __init__(self, *batches):
        self.batches = list(batches)

    def read(self):
        return self.batches.pop(0) if self.batches else []


def _sample(t, valid=True):
    return SimpleNamespace(t=t, valid=valid, position=np.zeros(3))


def test_samples_after_the_newest_frame_wait_for_a_later_tick():
    loop = ClosedLoop.__new__(ClosedLoop)       # only the sample queue: no rig, no model
    loop._pending, loop.deferred, loop.too_early = [], 0, 0
    loop.tracker = _Reads([_sample(0.98), _sample(1.02), _sample(1.0, valid=False),
                           _sample(1.0 + MAX_AHEAD_S + 0.01)], [_sample(1.06)])
    got = loop._tracker_samples(1.0)            # rig frame at 1.00 s
    assert [(f.t, f.valid) for f in got] == [(0.98, True), (1.0, False)]
    assert loop.deferred == 1 and loop.too_early == 1
    got = loop._tracker_samples(1.05)           # the held one first, then the new ones
    assert [f.t for f in got] == [1.02]
    got = loop._tracker_samples(1.10)
    assert [f.t for f in got] == [1.06] and loop.deferred == 2 and not loop._pending


def test_a_late_tick_corrects_as_far_as_the_nominal_ticks_it_stands_for(model, rig_cfg):
    from tacter_ctrl.control.controller import ControllerOptions, TipController
    from tacter_ctrl.model.rig_space import TipKinematics

    kin = TipKinematics.from_rig_config(model, rig_cfg)
    a = np.array([0.5e-3, 0.2e-3, 0.0, 10e-3, 5e-3, 0.0])
    p_ref = kin.evaluate(a).p + np.array([0.2e-3, -0.1e-3, 0.1e-3])
    dt, k = 0.005, 4
    g = ControllerOptions().gain
    late = TipController(kin, rig_cfg).track(a, p_ref, np.zeros(3), k * dt, nominal_dt=dt)
    same = TipController(kin, rig_cfg, ControllerOptions(gain=1 - (1 - g) ** k)).track(
        a, p_ref, np.zeros(3), k * dt)
    np.testing.assert_allclose(late.command, same.command, rtol=0, atol=1e-15)
    once = TipController(kin, rig_cfg).track(a, p_ref, np.zeros(3), dt, nominal_dt=dt)
    d_late, d_once = late.command - a, once.command - a
    assert np.linalg.norm(d_late) > 2.0 * np.linalg.norm(d_once)   # 0.68 vs 0.25 of it
    # at the nominal tick nothing changes
    plain = TipController(kin, rig_cfg).track(a, p_ref, np.zeros(3), dt)
    np.testing.assert_array_equal(once.command, plain.command)


def test_setpoints_aim_half_the_measured_tick_further():
    from tacter_ctrl.control.engine import RunSetup

    s = RunSetup(rig=None, tracker=None, opts=None, targets=np.zeros((2, 1)),
                 t_plan=np.array([0.0, 1.0]), planned=np.zeros((2, 3)), dtc=0.005, lead=0.03)
    assert s.ahead(0.0) == pytest.approx(0.03 + 0.0025)
    tick = 0.005
    for i in range(1, 40):                      # 50 ms ticks: the running mean converges
        tick += 0.2 * (0.05 - tick)
        assert s.ahead(0.05 * i) == pytest.approx(0.03 + 0.5 * tick)
    assert s.ahead(2.0) == pytest.approx(0.03 + 0.025, abs=1e-4)

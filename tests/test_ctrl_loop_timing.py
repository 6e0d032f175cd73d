"""The closed loop on a late clock (a loaded machine): tracker samples stamped after the rig's
newest frame wait for a later tick, and setpoints aim half the measured tick further ahead."""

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

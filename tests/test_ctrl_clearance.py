"""The controller's anatomy clearance (virtual fixture): the combined slack grid against the
exact per-structure field. Its speed (it runs up to twice per control tick) is measured by
``benchmarks/bench_control.py`` (closed loop in anatomy, fixture vs exact field)."""

import numpy as np
import pytest
from tolerances_ctrl import FIXTURE_VS_EXACT_M

from tacter_ctrl.control.loop import clearance_function
from tacter_ctrl.model.rig_space import TipKinematics


@pytest.fixture(scope="module")
def env(model, rig_cfg, shipped_scenarios):
    kin = TipKinematics.from_rig_config(model, rig_cfg)
    return kin, clearance_function(kin, shipped_scenarios["narrow"])


def _configs(kin, n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        T = np.zeros(kin.n_t)
        T[0] = rng.uniform(0, 3)
        T[1 + int(rng.random() < 0.5)] = rng.uniform(0, 3)
        yield kin.axis_positions(T, {"inner": rng.uniform(0, 30e-3)},
                                 base_insertion=rng.uniform(0, 40e-3),
                                 base_roll=rng.uniform(-np.pi, np.pi))


def test_fast_clearance_matches_the_exact_field(env):
    kin, clear = env
    near = 0
    bias = np.array([0.3e-3, -0.2e-3, 0.1e-3])
    for a in _configs(kin, 150):
        pts, r = clear.body(a, bias)
        exact = clear.field.body_clearance(pts, r).binding.slack
        fast = clear(a, bias)
        if -1e-3 < exact < 4e-3:                     # where the fixture acts
            near += 1
            assert abs(fast - exact) <= FIXTURE_VS_EXACT_M, (fast, exact)
        roles = clear.roles(a, bias)
        assert min(v[0] for v in roles.values()) == pytest.approx(exact, abs=1e-12)
        assert all(isinstance(v[2], bool) for v in roles.values())
    assert near >= 30

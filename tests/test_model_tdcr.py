"""General tendon-driven continuum robots against an independent Rucker-Webster shooting solve.

Randomised single-backbone TDCRs (1-3 segments, 3-9 tendons on spacer disks up to 15 mm from
the backbone, tensions in several segments at once, tip force and moment) are solved by
``TactModel`` and by ``oracles.rucker_webster_shooting`` (scipy DOP853 + root on the
Rucker-Webster (p, R, v, u) equations; nothing shared with the model's strain solve).
Helical routing is not tested: robot files cannot express it (tendon offsets are constant).
"""

import math

import numpy as np
import pytest
from model_fixtures import issue17_tdcr, tdcr
from oracles import rucker_webster_shooting
from tolerances import GLOBAL_EQUILIBRIUM_REL, TDCR_ORACLE_M

from tacter_ctrl.model import TactModel
from tacter_ctrl.model.actuation import make_actuation_arrays


def random_tdcr(rng):
    """A random TDCR and a random loaded actuation of it: (robot, tensions, force, moment)."""
    n_seg = int(rng.integers(1, 4))
    length = rng.uniform(0.15, 0.4)
    ends = np.sort(rng.uniform(0.25, 0.95, n_seg - 1)) * length
    ends = [*ends.tolist(), length]
    n_tendons = int(rng.integers(max(3, n_seg), 10))
    seg_of = np.concatenate([np.arange(n_seg), rng.integers(0, n_seg, n_tendons - n_seg)])
    segments = [(end, []) for end in ends]
    for k in seg_of:
        segments[k][1].append((rng.uniform(2e-3, 15e-3), rng.uniform(-math.pi, math.pi)))
    radius = rng.uniform(0.5e-3, 1.0e-3)
    robot = tdcr(segments, backbone_radius=radius, youngs_modulus=rng.uniform(40e9, 80e9),
                 length=length)
    ei = robot.tubes[0].kbt[0, 0]
    tensions = np.zeros(len(robot.tendons))
    # Several segments pull at once; each pulling tendon bends its span by up to ~1.2 rad.
    for j, td in enumerate(robot.tendons):
        if rng.uniform() < 0.6 or j == 0:
            tensions[j] = rng.uniform(0.1, 1.2) * ei / (td.offset * td.end)
    force = rng.normal(size=3) * 0.3 * ei / length**2
    moment = rng.normal(size=3) * 0.3 * ei / length
    return robot, tensions, force, moment


def compare(robot, tensions, force, moment):
    """Tip position difference (m) between the model and the oracle, and the model result."""
    model = TactModel(robot, step=2e-3, use_codegen=False)
    act = make_actuation_arrays(tensions, [0.0], [0.0], tip_force=force, tip_moment=moment)
    fk = model.solve(act, nodes=False)
    assert fk.converged
    tube = robot.tubes[0]
    tendons = [(np.array([*td.position, 0.0]), lam, td.end)
               for td, lam in zip(robot.tendons, tensions, strict=True) if lam > 0]
    p_ref, r_ref = rucker_webster_shooting(tube.kse, tube.kbt, tendons, tube.length, force,
                                           moment, rtol=1e-8)
    return float(np.linalg.norm(fk.tip_position - p_ref)), fk, r_ref


@pytest.mark.parametrize("load", ["force", "moment"])
def test_issue17_two_segment_six_tendon_case(load):
    # One tendon pulling in each segment and a tip force or moment: the case that differed by
    # 0.03-0.5 mm from a textbook Rucker-Webster solve (its jump condition drops the kink
    # force of the tendon that runs on through the termination; see docs/model.md).
    robot = issue17_tdcr()
    tensions = np.array([1.5, 0.0, 0.0, 0.0, 1.0, 0.0])
    force = np.array([0.02, 0.05, 0.0]) if load == "force" else np.zeros(3)
    moment = np.zeros(3) if load == "force" else np.array([0.0, 0.003, 0.002])
    err, fk, r_ref = compare(robot, tensions, force, moment)
    assert np.linalg.norm(fk.tip_position) > 0.3  # a large deflection, not a trivial case
    assert err <= TDCR_ORACLE_M
    assert np.max(np.abs(fk.tip_rotation - r_ref)) <= TDCR_ORACLE_M / 0.1


@pytest.mark.parametrize("seed", [2])
def test_random_tdcr_matches_independent_shooting(seed):
    err, _, _ = compare(*random_tdcr(np.random.default_rng(seed)))
    assert err <= TDCR_ORACLE_M


@pytest.mark.slow
def test_random_tdcr_large_sample():
    # Guards the general-TDCR agreement over many random geometries and loads.
    rng = np.random.default_rng(1717)
    worst = 0.0
    for _ in range(40):
        err, _, _ = compare(*random_tdcr(rng))
        worst = max(worst, err)
    assert worst <= TDCR_ORACLE_M


@pytest.mark.parametrize("seed", range(2))
def test_model_is_in_global_equilibrium(seed):
    # Cut at the base: backbone plus tendon wrench must equal the tip load moved to the base.
    # (The textbook jump condition violates exactly this.)
    robot, tensions, force, moment = random_tdcr(np.random.default_rng(100 + seed))
    model = TactModel(robot, step=2e-3, use_codegen=False)
    act = make_actuation_arrays(tensions, [0.0], [0.0], tip_force=force, tip_moment=moment)
    fk = model.solve(act)
    n0, m0 = fk.internal_force[0], fk.internal_moment[0]
    nt, mt = n0.copy(), m0.copy()
    tube = robot.tubes[0]
    v = np.array([0, 0, 1.0]) + np.linalg.solve(tube.kse, n0)
    u = np.linalg.solve(tube.kbt, m0)
    for td, lam in zip(robot.tendons, tensions, strict=True):
        r = np.array([*td.position, 0.0])
        q = np.cross(u, r) + v
        q /= np.linalg.norm(q)
        nt += lam * q
        mt += lam * np.cross(r, q)
    want_m = moment + np.cross(fk.tip_position, force)
    scale = max(np.linalg.norm(want_m), max(lam * td.offset for td, lam in
                                           zip(robot.tendons, tensions, strict=True)))
    assert np.linalg.norm(nt - force) <= GLOBAL_EQUILIBRIUM_REL * max(np.linalg.norm(force),
                                                                     tensions.sum())
    assert np.linalg.norm(mt - want_m) <= GLOBAL_EQUILIBRIUM_REL * scale

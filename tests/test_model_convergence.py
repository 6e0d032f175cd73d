"""Convergence over the whole TACTER range (issue 2): seeded loaded samples, 50 in the
default run and the acceptance sweep of 1000 under -m slow (same generator, same seed: the
first 50 samples are the acceptance sweep's first 50)."""

import math
import time

import numpy as np
import pytest

from tacter_ctrl.model.actuation import make_actuation_arrays


@pytest.mark.parametrize("n", [pytest.param(50, id="50"),
                               pytest.param(1000, id="1000", marks=pytest.mark.slow)])
def test_loaded_sample_sweep_converges(model, capsys, n):
    rng = np.random.default_rng(2026)
    times, iters, failures = [], [], []
    fk = None
    for k in range(n):
        ten = np.zeros(3)
        ten[0] = rng.uniform(0, 7.7)
        ten[1 + rng.integers(2)] = rng.uniform(0, 7.7)  # signed inner tension: one side
        force = rng.normal(size=3)
        force *= rng.uniform(0, 0.05) / np.linalg.norm(force)
        act = make_actuation_arrays(
            ten, [0.0, rng.uniform(0, 0.03)], [0.0, rng.uniform(-math.pi, math.pi)],
            rng.uniform(0, 0.04), rng.uniform(-math.pi, math.pi), tip_force=force,
            gravity=(0.0, -9.81, 0.0) if k % 2 else None)
        t0 = time.perf_counter()
        try:
            fk = model.solve(act, nodes=False)
        except Exception as exc:  # recorded, then the assertion below fails with the list
            failures.append((k, repr(exc)))
            continue
        times.append(time.perf_counter() - t0)
        iters.append(fk.iterations)
        if not fk.converged:
            failures.append((k, f"residual {fk.residual}"))
    assert not failures, failures[:5]
    order = np.argsort(times)[::-1][:3]
    with capsys.disabled():
        print(f"\nsweep: {n} converged; iterations median {np.median(iters):.0f} max "
              f"{max(iters)}; slowest (ms): {[round(times[i] * 1e3, 1) for i in order]}")

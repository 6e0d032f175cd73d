"""The tension complementarity problem of strokes -> tensions (shared by model, rig, filter)."""

from __future__ import annotations

import itertools

import numpy as np


def solve_tension_lcp(C: np.ndarray, a: np.ndarray, eps: float = 1e-12) -> np.ndarray | None:
    """lambda >= 0, w = a + C lambda >= 0, lambda . w = 0, by enumerating active sets.

    With stroke map s(lambda) = s0 + C lambda and command c, ``a = s0 - c``: a tendon is taut
    (w = 0) or slack (lambda = 0, its path shorter than the paid-out wire). Tries the all-taut
    set first, then smaller sets (n <= 5 tendons: at most 32 small solves, usually one).
    Returns (n,) N, or None when no active set is consistent.
    """
    n = len(a)
    if n == 0:
        return np.zeros(0)
    scale = max(1.0, float(np.max(np.abs(a))))
    # the all-taut set first, without the subset bookkeeping (the common case in a run: one
    # solve; its w is zero, so only lambda >= 0 is checked)
    try:
        lam = np.linalg.solve(C, -a)
        if np.all(lam >= -eps):
            return np.maximum(lam, 0.0)
    except np.linalg.LinAlgError:
        pass
    for size in range(n - 1, -1, -1):
        for active in itertools.combinations(range(n), size):
            lam = np.zeros(n)
            idx = list(active)
            if idx:
                try:
                    lam[idx] = np.linalg.solve(C[np.ix_(idx, idx)], -a[idx])
                except np.linalg.LinAlgError:
                    continue
                if np.any(lam < -eps):
                    continue
            w = a + C @ lam
            w[idx] = np.inf                  # taut: w = 0 by construction, not checked
            if np.all(w >= -eps * scale):
                return np.maximum(lam, 0.0)
    return None

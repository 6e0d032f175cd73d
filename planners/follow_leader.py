"""Follow-the-leader deviation of a motion.

In an ideal follow-the-leader deployment every body point lies on the curve the tip has
already traced. The *swept path* here is the union of the entry line behind the base (where the
shaft runs), the body at the start of the motion (base to tip) and the tip's trajectory.
The deviation is the largest distance of any flexible-body node, over all samples, from the
swept path **up to that sample** (m). Distances are to the swept path resampled every
:data:`SWEEP_STEP` (error <= half of it).
"""

from __future__ import annotations

import numpy as np

#: Resampling step of the swept path, m.
SWEEP_STEP = 0.05e-3


def _resample(poly: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every <= step along a polyline (k, 3), and the index of the source vertex."""
    out, idx = [poly[:1]], [np.array([0])]
    for i in range(len(poly) - 1):
        d = float(np.linalg.norm(poly[i + 1] - poly[i]))
        n = max(1, int(np.ceil(d / step)))
        a = np.arange(1, n + 1) / n
        out.append(poly[i] + a[:, None] * (poly[i + 1] - poly[i]))
        idx.append(np.full(n, i + 1))
    return np.concatenate(out), np.concatenate(idx)


def follow_leader_deviation(tip: np.ndarray, nodes: np.ndarray, entry_point: np.ndarray,
                            entry_direction: np.ndarray, behind: float = 0.2) -> tuple[float,
                                                                                       np.ndarray]:
    """Largest distance of body nodes from the tip's swept path.

    Parameters
    ----------
    tip : (k, 3) float, m, anatomy frame — tip along the motion.
    nodes : (k, n, 3) float, m — backbone nodes along the motion.
    entry_point, entry_direction : (3,) — the entry line (the shaft's line).
    behind : float, m — length of entry line behind the entry point included.

    Returns
    -------
    deviation : float, m
    per_sample : (k,) float, m — deviation at each sample.
    """
    from scipy.spatial import cKDTree

    tip = np.asarray(tip, float)
    nodes = np.asarray(nodes, float)
    line = np.stack([entry_point - behind * entry_direction, nodes[0, 0]])
    fixed = np.concatenate([_resample(line, SWEEP_STEP)[0], _resample(nodes[0], SWEEP_STEP)[0]])
    trace, src = _resample(tip, SWEEP_STEP)
    pts = np.concatenate([fixed, trace])
    # a point of the trace is available from the sample whose tip reached it
    avail = np.concatenate([np.zeros(len(fixed), int), src])
    tree = cKDTree(pts)
    k, n, _ = nodes.shape
    per = np.zeros(k)
    flat = nodes.reshape(-1, 3)
    sample = np.repeat(np.arange(k), n)
    kq = min(16, len(pts))
    d, j = tree.query(flat, k=kq)
    d = np.atleast_2d(d)
    j = np.atleast_2d(j)
    ok = avail[j] <= sample[:, None]
    dd = np.where(ok, d, np.inf).min(axis=1)
    miss = ~np.isfinite(dd)
    if miss.any():  # nearest candidates not yet swept: brute force over the available set
        for r in np.nonzero(miss)[0]:
            m = avail <= sample[r]
            dd[r] = np.linalg.norm(pts[m] - flat[r], axis=1).min()
    per = dd.reshape(k, n).max(axis=1)
    return float(per.max()), per

"""Exact solution without external load: piecewise constant curvature.

With straight tendons (constant body-frame offsets r_j) and no distributed or tip load, the
total wrench (backbone plus tendons) is zero everywhere. Each tendon then runs parallel to the
backbone (its body tangent is e3), so in every region

    u = (sum Kbt)^-1 sum_j lambda_j (e3 x r_j),     v = e3 (1 - sum lambda_j / sum EA),

and the backbone is an exact circular arc per region (DESIGN.md, Mechanics). This module is
the fast path and the oracle the shooting solver is tested against.
"""

from __future__ import annotations

import numpy as np

from tacter_ctrl.model.layout import Topology
from tacter_ctrl.model.lie import exp_coefficients, rot_z, se3_exp_one
from tacter_ctrl.model.stack import StackConstants, region_values

E3 = np.array([0.0, 0.0, 1.0])


def node_fractions(topo: Topology) -> list[np.ndarray]:
    """Per region, the fractions of its length at which nodes sit (first region includes 0)."""
    out = []
    for i, reg in enumerate(topo.regions):
        k = np.arange(0 if i == 0 else 1, reg.steps + 1)
        out.append(k / reg.steps)
    return out


def base_transform(insertion: float, roll: float) -> tuple[np.ndarray, np.ndarray]:
    """Rotation and translation placing the model frame in the base frame."""
    return rot_z(roll), np.array([0.0, 0.0, insertion])


def _cross(a, b) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross is slow for one pair)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def arc_nodes(v: np.ndarray, u: np.ndarray, sigma: np.ndarray):
    """exp(sigma (v, u)) for one constant twist at many arc lengths.

    v, u : (3,); sigma : (n,) -> R (n, 3, 3), p (n, 3). Uses
    R = I + sigma a [u] + sigma^2 b [u]^2 and p = sigma v + sigma^2 b u x v
    + sigma^3 c u x (u x v), with a, b, c the exponential's coefficients at theta = sigma |u|.
    """
    a, b, c = exp_coefficients(sigma * sigma * float(u @ u))
    k = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    k2 = k @ k
    s2 = sigma * sigma
    rot = np.eye(3) + (sigma * a)[:, None, None] * k + (s2 * b)[:, None, None] * k2
    w1 = _cross(u, v)
    w2 = _cross(u, w1)
    pos = (sigma[:, None] * v + (s2 * b)[:, None] * w1 + (s2 * sigma * c)[:, None] * w2)
    return rot, pos


class ClosedFormPlan:
    """Everything of the closed form that depends only on the topology and tube rotations.

    Per call only the tensions and translations enter: u_r = U_r lambda (U_r precomputed),
    v3_r = 1 - a_r . lambda, region lengths affine in the translations.
    """

    def __init__(self, c: StackConstants, topo: Topology, rotations: np.ndarray):
        probe = np.zeros(len(c.lengths))
        rv = region_values(c, topo, probe, rotations)
        n_t = len(c.tendon_tube)
        r = rv.tendon_r
        e3xr = np.stack([-r[:, 1], r[:, 0], np.zeros(n_t)], -1)  # (n_t, 3)
        kinv = np.linalg.inv(rv.kbt)
        self.U = np.einsum("rij,tj,rt->rit", kinv, e3xr, rv.mask)  # (n_r, 3, n_t)
        self.A = rv.mask / rv.kse[:, 2, 2][:, None]  # (n_r, n_t)
        self.mask = rv.mask
        self.tendon_r = r
        self.kbt = rv.kbt
        ev = [topo.events[reg.end] for reg in topo.regions]
        self.end_offset = np.array([e.offset for e in ev])
        self.end_coeffs = np.array([e.coeffs for e in ev])  # (n_r, n_tubes)
        self.fractions = node_fractions(topo)
        self.n_regions = len(topo.regions)

    def solve(self, tensions: np.ndarray, translations: np.ndarray, nodes: bool):
        """Shape in the model frame (before base insertion and roll).

        Returns a dict with ``R_tip (3,3)``, ``p_tip (3,)``, ``lengths (n_t,)``, ``ends (n_r,)``,
        ``v, u (n_r, 3)`` and, when ``nodes``, ``P (n,3)``, ``R (n,3,3)``, ``s (n,)``,
        ``region (n,)`` and the body-frame internal wrench ``n_body``, ``m_body (n,3)``.
        """
        ends = self.end_offset + self.end_coeffs @ translations
        starts = np.concatenate(([0.0], ends[:-1]))
        length = np.maximum(ends - starts, 0.0)
        u = self.U @ tensions  # (n_r, 3)
        v = np.zeros_like(u)
        v[:, 2] = 1.0 - self.A @ tensions
        r = self.tendon_r
        rate = v[:, 2:3] + u[:, 0:1] * r[None, :, 1] - u[:, 1:2] * r[None, :, 0]
        lengths = (self.mask * rate * length[:, None]).sum(0)
        rot = np.eye(3)
        pos = np.zeros(3)
        out = {"ends": ends, "lengths": lengths, "v": v, "u": u}
        if nodes:
            P, Rs, S, idx = [], [], [], []
        for i in range(self.n_regions):
            if nodes:
                f = self.fractions[i] * length[i]
                nr, npos = arc_nodes(v[i], u[i], f)
                Rs.append(rot @ nr)
                P.append(pos + npos @ rot.T)
                S.append(starts[i] + f)
                idx.append(np.full(len(f), i))
            rr, pp = se3_exp_one(length[i] * v[i], length[i] * u[i])
            pos = pos + rot @ pp
            rot = rot @ rr
        out["R_tip"], out["p_tip"] = rot, pos
        if nodes:
            region = np.concatenate(idx)
            lam = self.mask * tensions
            n_body = np.zeros((len(region), 3))
            n_body[:, 2] = -lam.sum(1)[region]
            out.update(P=np.concatenate(P), R=np.concatenate(Rs), s=np.concatenate(S),
                       region=region, n_body=n_body,
                       m_body=np.einsum("nij,nj->ni", self.kbt[region], u[region]))
        return out

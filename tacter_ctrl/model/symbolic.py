"""CasADi expressions of the closed form (no external load), for IK and planners.

The same equations as :mod:`tacter_ctrl.model.closed_form`, written symbolically so that
IPOPT, Jacobians and constraint gradients come by AD from one graph. Loaded problems use the
shooting functions (:meth:`TactModel.functions`) instead.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from tacter_ctrl.model.actuation import unpack_slices
from tacter_ctrl.model.closed_form import node_fractions
from tacter_ctrl.model.layout import Topology
from tacter_ctrl.model.lie import ca_rot_z, ca_se3_exp
from tacter_ctrl.model.shooting import ca_strokes
from tacter_ctrl.model.stack import StackConstants, ca_region_values


def closed_form_expressions(c: StackConstants, topo: Topology, q, nodes: bool = False):
    """Tip pose, strokes (and node positions) of the closed form as CasADi expressions.

    Parameters
    ----------
    q : casadi MX or SX (n_q,) packed inputs (see :func:`tacter_ctrl.model.actuation.pack`);
        loads in q are ignored (the closed form is exact only without them).
    nodes : bool
        Also return the backbone nodes (3 x n, base frame) in the same order as FKResult.

    Returns
    -------
    dict with ``p_tip`` (3,), ``R_tip`` (3x3), ``strokes`` (n_t,), ``lengths`` (n_t,) and,
    with ``nodes``, ``P`` (3 x n).
    """
    n_t = len(c.tendon_tube)
    n_tubes = len(c.kbt)
    sl = unpack_slices(n_t, n_tubes)
    lam = q[sl["tensions"]]
    trans = q[sl["translations"]]
    rots = q[sl["rotations"]]
    base = q[sl["base"]]
    regions, tendon_r = ca_region_values(c, topo, trans, rots)
    rot = ca.DM.eye(3)
    pos = ca.DM.zeros(3)
    lengths = [0] * n_t
    pts = [ca.DM.zeros(3)]
    fracs = node_fractions(topo)
    for i, reg in enumerate(regions):
        length = ca.fmax(reg["end"] - reg["start"], 0)
        moment = ca.DM.zeros(3)
        total = 0
        for j in range(n_t):
            if reg["mask"][j]:
                moment = moment + lam[j] * ca.vertcat(-tendon_r[j][1], tendon_r[j][0], 0)
                total = total + lam[j]
        u = ca.mtimes(reg["kbt_inv"], moment)
        v = ca.vertcat(0, 0, 1 - total / reg["kse"][2, 2])
        for j in range(n_t):
            if reg["mask"][j]:
                rate = v[2] + u[0] * tendon_r[j][1] - u[1] * tendon_r[j][0]
                lengths[j] = lengths[j] + rate * length
        if nodes:
            for f in fracs[i]:
                if f == 0:
                    continue
                dr, dp = ca_se3_exp(f * length * v, f * length * u)
                pts.append(pos + ca.mtimes(rot, dp))
        dr, dp = ca_se3_exp(length * v, length * u)
        pos = pos + ca.mtimes(rot, dp)
        rot = ca.mtimes(rot, dr)
    rpsi = ca_rot_z(base[1])
    shift = ca.vertcat(0, 0, base[0])
    lengths_v = ca.vertcat(*lengths) if n_t else ca.DM.zeros(0)
    strokes = ca_strokes(c, trans, lam, [lengths_v[j] for j in range(n_t)], n_tubes)
    out = {"p_tip": shift + ca.mtimes(rpsi, pos), "R_tip": ca.mtimes(rpsi, rot),
           "strokes": ca.vertcat(*strokes) if n_t else ca.DM.zeros(0), "lengths": lengths_v}
    if nodes:
        P = ca.horzcat(*pts)
        out["P"] = ca.repmat(shift, 1, P.size2()) + ca.mtimes(rpsi, P)
    return out


def closed_form_function(c: StackConstants, topo: Topology, nodes: bool = False) -> ca.Function:
    """``f(q) -> (p_tip, R_tip, strokes[, P])`` over SX (fast to evaluate and differentiate)."""
    n_q = len(c.tendon_tube) + 2 * len(c.kbt) + 11
    q = ca.SX.sym("q", n_q)
    ex = closed_form_expressions(c, topo, q, nodes=nodes)
    outs = [ex["p_tip"], ex["R_tip"], ex["strokes"]] + ([ex["P"]] if nodes else [])
    names = ["p_tip", "R_tip", "strokes"] + (["P"] if nodes else [])
    return ca.Function("tact_closed_form", [q], outs, ["q"], names)


__all__ = ["closed_form_expressions", "closed_form_function", "np"]

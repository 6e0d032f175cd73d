"""The Cosserat rod equations of the stack, built once in CasADi (SX step function).

Formulation (Rucker & Webster 2011, rewritten in total wrenches). Cut the robot at s and let
N, M be the force and moment (global frame, about the centerline point p) that the distal
part transmits across the cut through backbone *and* tendons. Tendons are internal to that
system, so only external loads change the total wrench:

    N' = -f_ext,        M' = -p' x N - l_ext,        p' = R v,    R' = R [u].

The backbone's own wrench follows by removing the tendons' share,

    R^T N = Kse (v - e3) + sum_j lambda_j q_j,
    R^T M = Kbt u       + sum_j lambda_j r_j x q_j,      q_j = (u x r_j + v) / |u x r_j + v|,

which is solved for (v, u) by Newton iteration on u (v by substitution): from q_j = e3 (the exact
answer when the tendons run parallel to the backbone) at each region start, then from the
previous stage's strains inside a region. Tendon terminations need no jump conditions in this
form: the paper's point force and moment (eqs. boundary_n / boundary_m) are internal to the
total wrench, and so is the kink force of a tendon that runs on through a termination (its
tangent jumps with the strains there; a jump condition with only the ending tendons' load, as
in textbook Rucker-Webster implementations, drops it and breaks global equilibrium).
With no external load N = M = 0 and the solution is the closed form.

Integration: a 4th-order commutator-free Lie group method (CF4, Celledoni, Marthinsen & Owren
2003) on SE(3) x R^k, exact for constant strains, so the shooting solution reproduces the
closed form to round-off where both apply.
"""

from __future__ import annotations

import casadi as ca

from tacter_ctrl.model.lie import ca_se3_exp, ca_skew

#: Newton iterations of the strain solve inside a step, each started from the previous
#: stage's strains (warm). Newton converges quadratically, so two are at round-off on TACTER
#: and on general TDCRs with 15 mm tendon offsets (tests/test_model_tdcr.py).
STRAIN_ITERATIONS = 2
#: Newton iterations from the parallel-tendon guess at the start of each region (cold start).
STRAIN_ITERATIONS_COLD = 6


def _newton_update(v, u, nb, mb, kbt_inv, kse_inv, tendon_r, lam):
    """One strain update: v by substitution, u by a Newton step (3x3), from (v, u).

    With q_j = w_j / |w_j|, w_j = u x r_j + v, the moment residual
    g(u) = u - Kbt^-1 (mb - sum_j lam_j r_j x q_j) has the Jacobian
    I + Kbt^-1 dT/du, dT/du = -sum_j lam_j [r_j] P_j [r_j], P_j = (I - q_j q_j^T) / |w_j|.
    The shear/extension coupling (lambda / GA, ~1e-3 and smaller) is left to the substitution
    of v, which therefore converges at that rate.
    """
    e3 = ca.DM([0, 0, 1])
    sum_q = ca.DM.zeros(3)
    sum_rq = ca.DM.zeros(3)
    dt_du = ca.DM.zeros(3, 3)
    for j, r in enumerate(tendon_r):
        w = ca.cross(u, r) + v
        nw = ca.norm_2(w)
        q = w / nw
        sum_q += lam[j] * q
        sum_rq += lam[j] * ca.cross(r, q)
        rx = ca_skew(r)
        proj = (ca.DM.eye(3) - ca.mtimes(q, q.T)) / nw
        dt_du -= lam[j] * ca.mtimes([rx, proj, rx])
    v_new = e3 + ca.mtimes(kse_inv, nb - sum_q)
    g = u - ca.mtimes(kbt_inv, mb - sum_rq)
    jac = ca.DM.eye(3) + ca.mtimes(kbt_inv, dt_du)
    return v_new, u - ca.solve(jac, g)


def ca_strains(rot, moment, force, kbt_inv, kse_inv, tendon_r, lam, iterations=None,
               guess=None):
    """Solve the backbone strains (v, u) from the total wrench (CasADi).

    rot : 3x3; moment, force : 3x1 (global); kbt_inv, kse_inv : 3x3 (common frame);
    tendon_r : list of 3x1 tendon positions; lam : n_t x 1 tensions (zero where not routed);
    guess : optional (v, u) to start from (default: tendons parallel to the backbone, q = e3,
    with STRAIN_ITERATIONS_COLD iterations).

    Newton on the curvature (see :func:`_newton_update`). The earlier plain fixed point
    contracts by about sum lambda r^2 / GJ per iteration: fine for TACTER (0.3) but slow or
    divergent for disk-routed TDCRs (15 mm offsets, tens of newtons), where its truncation
    moved the tip by micrometres.
    """
    mb = ca.mtimes(rot.T, moment)
    nb = ca.mtimes(rot.T, force)
    e3 = ca.DM([0, 0, 1])
    n_t = len(tendon_r)
    if guess is None:
        iterations = STRAIN_ITERATIONS_COLD if iterations is None else iterations
        # Start: tendons parallel to the backbone (q_j = e3).
        sum_q = e3 * ca.sum1(lam) if n_t else ca.DM.zeros(3)
        sum_rq = ca.DM.zeros(3)
        for j in range(n_t):
            sum_rq += lam[j] * ca.cross(tendon_r[j], e3)
        v = e3 + ca.mtimes(kse_inv, nb - sum_q)
        u = ca.mtimes(kbt_inv, mb - sum_rq)
    else:
        iterations = STRAIN_ITERATIONS if iterations is None else iterations
        v, u = guess
        if not n_t:
            v = e3 + ca.mtimes(kse_inv, nb)
            u = ca.mtimes(kbt_inv, mb)
    for _ in range(iterations if n_t else 0):
        v, u = _newton_update(v, u, nb, mb, kbt_inv, kse_inv, tendon_r, lam)
    return v, u


def state_size(n_t: int) -> int:
    """Length of the stacked step state [p (3), vec R (9), M (3), ell (n_t), v (3), u (3)]."""
    return 21 + n_t


def build_step(n_t: int) -> ca.Function:
    """One CF4 step of length h on the stacked state X = [p, vec(R), M, ell].

    Inputs: X, h, N0(3) total force at the step start, dN(3) = dN/ds, kbt_inv(3x3),
    kse_inv(3x3), r(3 x n_t) tendon positions, lam(n_t) routed tensions, mask(n_t) 1 where the
    tendon is routed. Output: X after the step. Shaped for ``mapaccum`` (X accumulates).
    """
    X = ca.SX.sym("X", state_size(n_t))
    p = X[0:3]
    rot = ca.reshape(X[3:12], 3, 3)
    mom = X[12:15]
    ell = X[15:15 + n_t]
    vu0 = (X[15 + n_t:18 + n_t], X[18 + n_t:21 + n_t])
    h = ca.SX.sym("h")
    n0 = ca.SX.sym("N0", 3)
    dn = ca.SX.sym("dN", 3)
    kbt_inv = ca.SX.sym("kbt_inv", 3, 3)
    kse_inv = ca.SX.sym("kse_inv", 3, 3)
    rmat = ca.SX.sym("r", 3, max(n_t, 1))
    lam = ca.SX.sym("lam", n_t)
    mask = ca.SX.sym("mask", n_t)
    tendon_r = [rmat[:, j] for j in range(n_t)]

    def deriv(rot_k, mom_k, frac, guess):
        force = n0 + dn * (frac * h)
        v, u = ca_strains(rot_k, mom_k, force, kbt_inv, kse_inv, tendon_r, lam, guess=guess)
        dmom = -ca.cross(ca.mtimes(rot_k, v), force)
        dell = ca.vertcat(*[mask[j] * ca.norm_2(ca.cross(u, tendon_r[j]) + v)
                            for j in range(n_t)]) if n_t else ca.SX.zeros(0)
        return ca.vertcat(v, u), dmom, dell

    def move(p_k, rot_k, xi, scale):
        dr, dp = ca_se3_exp(scale * xi[:3], scale * xi[3:])
        return p_k + ca.mtimes(rot_k, dp), ca.mtimes(rot_k, dr)

    def split(k):
        return k[:3], k[3:]

    k1, a1, l1 = deriv(rot, mom, 0.0, vu0)
    p2, r2 = move(p, rot, k1, h / 2)
    k2, a2, l2 = deriv(r2, mom + h / 2 * a1, 0.5, split(k1))
    _, r3 = move(p, rot, k2, h / 2)
    k3, a3, l3 = deriv(r3, mom + h / 2 * a2, 0.5, split(k2))
    _, r4 = move(p2, r2, k3 - k1 / 2, h)
    k4, a4, l4 = deriv(r4, mom + h * a3, 1.0, split(k3))
    ph, rh = move(p, rot, (3 * k1 + 2 * k2 + 2 * k3 - k4) / 12, h)
    p1, r1 = move(ph, rh, (-k1 + 2 * k2 + 2 * k3 + 3 * k4) / 12, h)
    m1 = mom + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    ell1 = ell + h / 6 * (l1 + 2 * l2 + 2 * l3 + l4)
    X1 = ca.vertcat(p1, ca.reshape(r1, 9, 1), m1, ell1, k4)
    return ca.Function("cf4_step", [X, h, n0, dn, kbt_inv, kse_inv, rmat, lam, mask], [X1])


def build_region_start(n_t: int) -> ca.Function:
    """Cold strain solve at a region start: (R 3x3, M, N, kbt_inv, kse_inv, r, lam) -> (v, u)."""
    rot = ca.SX.sym("R", 3, 3)
    mom = ca.SX.sym("M", 3)
    force = ca.SX.sym("N", 3)
    kbt_inv = ca.SX.sym("kbt_inv", 3, 3)
    kse_inv = ca.SX.sym("kse_inv", 3, 3)
    rmat = ca.SX.sym("r", 3, max(n_t, 1))
    lam = ca.SX.sym("lam", n_t)
    v, u = ca_strains(rot, mom, force, kbt_inv, kse_inv, [rmat[:, j] for j in range(n_t)], lam)
    return ca.Function("region_start", [rot, mom, force, kbt_inv, kse_inv, rmat, lam],
                       [ca.vertcat(v, u)])


def build_node_wrench(n_t: int) -> ca.Function:
    """Backbone internal force and moment (global) at a node from the total wrench."""
    rot = ca.SX.sym("R", 3, 3)
    mom = ca.SX.sym("M", 3)
    force = ca.SX.sym("N", 3)
    kbt = ca.SX.sym("kbt", 3, 3)
    kse = ca.SX.sym("kse", 3, 3)
    rmat = ca.SX.sym("r", 3, max(n_t, 1))
    lam = ca.SX.sym("lam", n_t)
    v, u = ca_strains(rot, mom, force, ca.inv(kbt), ca.inv(kse),
                      [rmat[:, j] for j in range(n_t)], lam)
    n = ca.mtimes(rot, ca.mtimes(kse, v - ca.DM([0, 0, 1])))
    m = ca.mtimes(rot, ca.mtimes(kbt, u))
    return ca.Function("node_wrench", [rot, mom, force, kbt, kse, rmat, lam], [n, m])


__all__ = ["STRAIN_ITERATIONS", "STRAIN_ITERATIONS_COLD", "build_node_wrench",
           "build_region_start", "build_step", "ca_skew", "ca_strains", "state_size"]

"""Relative twist between the tubes (the paper's theta states), in the total-wrench form.

The paper lets each tube twist against the others, ``R_i = R_1 R_z(theta_i(s))``, with the
torsional equilibrium of each tube. Here (an option of :class:`TactModel`, ``twist=True``):

* The integrated frame R is a reference frame: at the base it is the base frame, and it turns
  about z with the *reference tube* of the region (the outermost tube present). Tube i's
  section frame is ``R Rz(phi_i)``, ``phi_i = alpha_i + theta_i(s)``, ``theta_i(0) = 0``
  (the rigid shaft is taken torsionally rigid; alpha_i is the tube's rotation input).
* Strains: a common bending curvature ``u_xy`` (shared centerline, reference-frame
  coordinates), one twist rate ``w_i`` per tube; tube i turns with ``(u_xy, w_i)`` and
  ``theta_i' = w_i - w_ref``.
* Torsion: ``tau_i`` is the z-moment carried across a cut by tube i and its own tendons. The
  tubes touch along the shared centerline only, so (neglecting the shear term (v x n_i)_z,
  of order n / GA ~ 1e-5 of the moment) ``tau_i' = -(u_i x M_i)_z`` with
  ``M_i = Rz K_i Rz^T u_i + sum_{j in i} lambda_j r_j x q_j``: zero for an isotropic tube
  without tendons; anisotropy (I_x != I_y) and tendons routed out of the bending plane twist
  a tube. The z-row of the total moment fixes the sum of the tau_i, so the last tube present
  takes the remainder.
* Boundary conditions: every tube that ends before the tip is torque-free there,
  ``tau_i(end_i) = 0``: extra shooting unknowns ``tau_i(0)``, extra residuals.

Without twist excitation (isotropic tubes, tendons in one plane) tau = theta = 0 and the
solution is the locked model's to round-off (tested).
"""

from __future__ import annotations

import casadi as ca

from tacter_ctrl.model.lie import ca_rot_z, ca_se3_exp

#: Newton iterations inside a step (warm) and at region starts (cold).
TWIST_ITERATIONS = 2
TWIST_ITERATIONS_COLD = 6


def state_size(n_t: int, n_tubes: int) -> int:
    """[p 3, vec R 9, M 3, ell n_t, v 3, u_xy 2, w n_tubes, theta n_tubes, tau n_tubes]."""
    return 20 + n_t + 3 * n_tubes


def _tube_r(rot, r0, tendon_tube):
    """Tendon positions in the reference frame: Rz(phi_tube) r0_j."""
    return [ca.mtimes(rot[tendon_tube[j]], r0[:, j]) for j in range(len(tendon_tube))]


def ca_twist_strains(rot, moment, force, theta, tau, c, guess=None, iterations=None):
    """Strains (v, u_xy, w) from the total wrench and the tube torsions (CasADi).

    c : dict of region symbols: ``kse_inv`` 3x3, ``kdiag`` 3 x n_tubes (E I_x, E I_y, G J per
    tube, own frame), ``alpha`` n_tubes, ``present`` n_tubes (1/0), ``last`` n_tubes one-hot
    (the last tube present), ``r0`` 3 x n_t, ``lam`` n_t (zero where not routed), and
    python ``tendon_tube`` (list of tube indices).
    """
    n_tubes = c["kdiag"].size2()
    n_t = len(c["tendon_tube"])
    mb = ca.mtimes(rot.T, moment)
    nb = ca.mtimes(rot.T, force)
    e3 = ca.DM([0, 0, 1])
    rz = [ca_rot_z(c["alpha"][i] + theta[i]) for i in range(n_tubes)]
    r = _tube_r(rz, c["r0"], c["tendon_tube"])
    kxy = []
    for i in range(n_tubes):
        k = ca.diag(c["kdiag"][:, i])
        kxy.append(c["present"][i] * ca.mtimes([rz[i], k, rz[i].T])[:2, :2])
    kxy_sum = sum(kxy[1:], kxy[0])
    gj = [c["kdiag"][2, i] for i in range(n_tubes)]
    lam = c["lam"]

    def residual(v, U):
        uxy = U[:2]
        w = U[2:]
        sum_q = ca.SX.zeros(3)
        m_xy = ca.mtimes(kxy_sum, uxy)
        tz = [gj[i] * w[i] for i in range(n_tubes)]
        for j in range(n_t):
            i = c["tendon_tube"][j]
            ui = ca.vertcat(uxy, w[i])
            qw = ca.cross(ui, r[j]) + v
            q = qw / ca.norm_2(qw)
            sum_q += lam[j] * q
            rq = ca.cross(r[j], q)
            m_xy += lam[j] * rq[:2]
            tz[i] += lam[j] * rq[2]
        rows = [m_xy - mb[:2]]
        total = 0
        for i in range(n_tubes):
            # Present, not last: own torsion; last: the total's z row; absent: w_i = 0.
            own = tz[i] - tau[i]
            total = total + c["present"][i] * (1 - c["last"][i]) * tau[i]
            rows.append(own)
        for i in range(n_tubes):
            last_row = tz[i] - (mb[2] - total)
            rows[1 + i] = (c["present"][i] * ((1 - c["last"][i]) * rows[1 + i]
                                              + c["last"][i] * last_row)
                           + (1 - c["present"][i]) * w[i])
        return ca.vertcat(*rows), sum_q

    U_sym = ca.SX.sym("U", 2 + n_tubes)
    v_sym = ca.SX.sym("v", 3)
    if guess is None:
        iterations = TWIST_ITERATIONS_COLD if iterations is None else iterations
        v = e3 + ca.mtimes(c["kse_inv"], nb - e3 * ca.sum1(lam)) if n_t else e3
        U = ca.SX.zeros(2 + n_tubes)
    else:
        iterations = TWIST_ITERATIONS if iterations is None else iterations
        v, U = guess
    # Newton on U (v by substitution), as in rod.ca_strains.
    F_sym, sq_sym = residual(v_sym, U_sym)
    J_sym = ca.jacobian(F_sym, U_sym)
    for _ in range(iterations):
        F = ca.substitute([F_sym, J_sym, sq_sym], [v_sym, U_sym], [v, U])
        U = U - ca.solve(F[1], F[0])
        sq = ca.substitute(sq_sym, ca.vertcat(v_sym, U_sym), ca.vertcat(v, U))
        v = e3 + ca.mtimes(c["kse_inv"], nb - sq)
    return v, U, rz, r, kxy


def tube_torsion_rates(U, rz, r, kdiag, present, lam, tendon_tube, v):
    """(tau_i') per tube: -(u_i x M_i)_z with M_i tube i's own moment (reference frame)."""
    n_tubes = kdiag.size2()
    out = []
    for i in range(n_tubes):
        ui = ca.vertcat(U[:2], U[2 + i])
        mi = ca.mtimes([rz[i], ca.diag(kdiag[:, i]), rz[i].T, ui])
        for j in range(len(tendon_tube)):
            if tendon_tube[j] != i:
                continue
            qw = ca.cross(ui, r[j]) + v
            mi += lam[j] * ca.cross(r[j], qw / ca.norm_2(qw))
        out.append(-present[i] * (ui[0] * mi[1] - ui[1] * mi[0]))
    return ca.vertcat(*out)


def _symbols(n_t: int, n_tubes: int):
    return {"kse_inv": ca.SX.sym("kse_inv", 3, 3), "kdiag": ca.SX.sym("kdiag", 3, n_tubes),
            "alpha": ca.SX.sym("alpha", n_tubes), "present": ca.SX.sym("present", n_tubes),
            "last": ca.SX.sym("last", n_tubes), "ref": ca.SX.sym("ref", n_tubes),
            "r0": ca.SX.sym("r0", 3, max(n_t, 1)), "lam": ca.SX.sym("lam", n_t),
            "mask": ca.SX.sym("mask", n_t)}


_ARGS = ("kse_inv", "kdiag", "alpha", "present", "last", "ref", "r0", "lam", "mask")


def build_twist_step(n_t: int, n_tubes: int, tendon_tube: tuple[int, ...]) -> ca.Function:
    """One CF4 step of the twist model: (X, h, N0, dN, *region) -> X (shaped for mapaccum)."""
    X = ca.SX.sym("X", state_size(n_t, n_tubes))
    c = _symbols(n_t, n_tubes)
    c["tendon_tube"] = list(tendon_tube)
    h = ca.SX.sym("h")
    n0 = ca.SX.sym("N0", 3)
    dn = ca.SX.sym("dN", 3)
    p = X[0:3]
    rot = ca.reshape(X[3:12], 3, 3)
    mom = X[12:15]
    o = 15
    ell = X[o:o + n_t]
    o += n_t
    v0 = X[o:o + 3]
    U0 = X[o + 3:o + 5 + n_tubes]
    o += 5 + n_tubes
    theta = X[o:o + n_tubes]
    tau = X[o + n_tubes:o + 2 * n_tubes]

    def deriv(rot_k, mom_k, th_k, tau_k, frac, guess):
        force = n0 + dn * (frac * h)
        v, U, rz, r, _ = ca_twist_strains(rot_k, mom_k, force, th_k, tau_k, c, guess=guess)
        w_ref = ca.dot(c["ref"], U[2:])
        u = ca.vertcat(U[:2], w_ref)
        dmom = -ca.cross(ca.mtimes(rot_k, v), force)
        dell = ca.vertcat(*[c["mask"][j] * ca.norm_2(
            ca.cross(ca.vertcat(U[:2], U[2 + tendon_tube[j]]), r[j]) + v)
            for j in range(n_t)]) if n_t else ca.SX.zeros(0)
        dth = c["present"] * (U[2:] - w_ref)
        dtau = tube_torsion_rates(U, rz, r, c["kdiag"], c["present"], c["lam"],
                                  tendon_tube, v)
        return ca.vertcat(v, u), (v, U), dmom, dell, dth, dtau

    def move(p_k, rot_k, xi, scale):
        dr, dp = ca_se3_exp(scale * xi[:3], scale * xi[3:])
        return p_k + ca.mtimes(rot_k, dp), ca.mtimes(rot_k, dr)

    k1, g1, a1, l1, t1, s1 = deriv(rot, mom, theta, tau, 0.0, (v0, U0))
    p2, r2 = move(p, rot, k1, h / 2)
    k2, g2, a2, l2, t2, s2 = deriv(r2, mom + h / 2 * a1, theta + h / 2 * t1, tau + h / 2 * s1,
                                   0.5, g1)
    _, r3 = move(p, rot, k2, h / 2)
    k3, g3, a3, l3, t3, s3 = deriv(r3, mom + h / 2 * a2, theta + h / 2 * t2, tau + h / 2 * s2,
                                   0.5, g2)
    _, r4 = move(p2, r2, k3 - k1 / 2, h)
    k4, g4, a4, l4, t4, s4 = deriv(r4, mom + h * a3, theta + h * t3, tau + h * s3, 1.0, g3)
    ph, rh = move(p, rot, (3 * k1 + 2 * k2 + 2 * k3 - k4) / 12, h)
    p1, r1 = move(ph, rh, (-k1 + 2 * k2 + 2 * k3 + 3 * k4) / 12, h)

    def rk(y, a, b, cc, d):
        return y + h / 6 * (a + 2 * b + 2 * cc + d)

    X1 = ca.vertcat(p1, ca.reshape(r1, 9, 1), rk(mom, a1, a2, a3, a4), rk(ell, l1, l2, l3, l4),
                    g4[0], g4[1], rk(theta, t1, t2, t3, t4), rk(tau, s1, s2, s3, s4))
    return ca.Function("twist_step", [X, h, n0, dn] + [c[k] for k in _ARGS], [X1])


def build_twist_start(n_t: int, n_tubes: int, tendon_tube: tuple[int, ...]) -> ca.Function:
    """Cold strain solve at a region start: (X, N, *region) -> X with (v, U) replaced."""
    X = ca.SX.sym("X", state_size(n_t, n_tubes))
    c = _symbols(n_t, n_tubes)
    c["tendon_tube"] = list(tendon_tube)
    force = ca.SX.sym("N", 3)
    o = 15 + n_t
    theta = X[o + 5 + n_tubes:o + 5 + 2 * n_tubes]
    tau = X[o + 5 + 2 * n_tubes:o + 5 + 3 * n_tubes]
    v, U, *_ = ca_twist_strains(ca.reshape(X[3:12], 3, 3), X[12:15], force, theta, tau, c)
    X1 = ca.vertcat(X[:o], v, U, X[o + 5 + n_tubes:])
    return ca.Function("twist_start", [X, force] + [c[k] for k in _ARGS], [X1])


def build_twist_wrench(n_t: int, n_tubes: int, tendon_tube: tuple[int, ...]) -> ca.Function:
    """Backbone force and moment (global) at a node: (X, N, kse, *region) -> (n, m)."""
    X = ca.SX.sym("X", state_size(n_t, n_tubes))
    c = _symbols(n_t, n_tubes)
    c["tendon_tube"] = list(tendon_tube)
    force = ca.SX.sym("N", 3)
    kse = ca.SX.sym("kse", 3, 3)
    rot = ca.reshape(X[3:12], 3, 3)
    o = 15 + n_t
    theta = X[o + 5 + n_tubes:o + 5 + 2 * n_tubes]
    tau = X[o + 5 + 2 * n_tubes:o + 5 + 3 * n_tubes]
    v, U, rz, _, kxy = ca_twist_strains(rot, X[12:15], force, theta, tau, c)
    mz = sum(c["present"][i] * c["kdiag"][2, i] * U[2 + i] for i in range(n_tubes))
    m_body = ca.vertcat(ca.mtimes(sum(kxy[1:], kxy[0]), U[:2]), mz)
    n = ca.mtimes(rot, ca.mtimes(kse, v - ca.DM([0, 0, 1])))
    return ca.Function("twist_wrench", [X, force, kse] + [c[k] for k in _ARGS],
                       [n, ca.mtimes(rot, m_body)])

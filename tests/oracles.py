"""Independent reference solutions for the model tests (no tacter model code inside)."""

import numpy as np
from scipy.integrate import solve_bvp
from scipy.optimize import brentq
from scipy.special import ellipe, ellipeinc, ellipk, ellipkinc


def elastica_tip(alpha: float) -> tuple[float, float]:
    """Cantilever of length L under a perpendicular dead tip load P, alpha = P L^2 / EI.

    Returns (tip deflection / L along the load, tip projection / L along the rod), from the
    elliptic-integral solution of Bisshopp & Drucker (1945).
    """
    def f(k):
        phi0 = np.arcsin(1 / (k * np.sqrt(2)))
        return ellipk(k**2) - ellipkinc(phi0, k**2) - np.sqrt(alpha)

    k = brentq(f, 1 / np.sqrt(2) + 1e-12, 1 - 1e-15, xtol=1e-15)
    phi0 = np.arcsin(1 / (k * np.sqrt(2)))
    along = 2 * k * np.cos(phi0) / np.sqrt(alpha)
    deflection = 1 - 2 * (ellipe(k**2) - ellipeinc(phi0, k**2)) / np.sqrt(alpha)
    return float(deflection), float(along)


def _hat(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def rucker_webster_bvp(kse, kbt, tendons, length, tip_force, tip_moment, tol=1e-8):
    """Tendon robot statics in Rucker & Webster's (2011) explicit form, by collocation.

    State per segment (p, R, v, u); the tendon loads enter as distributed loads through the
    6x6 system and as point loads at terminations (jump conditions: backbone plus tendon wrench
    continuous, see :func:`rucker_webster_shooting`). ``tendons`` is a list of
    (r (3,), tension N, end m). Returns tip position (3,) and rotation (3, 3).
    """
    e3 = np.array([0.0, 0.0, 1.0])
    ends = sorted({t[2] for t in tendons} | {length})
    bounds = [0.0] + ends
    K = len(ends)

    def active(k):
        return [t for t in tendons if t[2] >= bounds[k + 1] - 1e-15]

    def rhs_point(y, tds):
        R = y[3:12].reshape(3, 3)
        v, u = y[12:15], y[15:18]
        A = np.zeros((3, 3))
        B = np.zeros((3, 3))
        G = np.zeros((3, 3))
        H = np.zeros((3, 3))
        a = np.zeros(3)
        b = np.zeros(3)
        for r, lam, _ in tds:
            pb = np.cross(u, r) + v
            npb = np.linalg.norm(pb)
            Ai = -lam * _hat(pb) @ _hat(pb) / npb**3
            Bi = _hat(r) @ Ai
            A += Ai
            B += Bi
            G += -Ai @ _hat(r)
            H += -Bi @ _hat(r)
            ai = Ai @ np.cross(u, pb)
            a += ai
            b += np.cross(r, ai)
        c = -np.cross(u, kbt @ u) - np.cross(v, kse @ (v - e3)) - b
        d = -np.cross(u, kse @ (v - e3)) - a
        M = np.block([[kse + A, G], [B, kbt + H]])
        dvu = np.linalg.solve(M, np.concatenate([d, c]))
        dp = R @ v
        dR = R @ _hat(u)
        return np.concatenate([dp, dR.ravel(), dvu])

    def fun(tau, Y):
        out = np.zeros_like(Y)
        for k in range(K):
            seg = bounds[k + 1] - bounds[k]
            tds = active(k)
            for i in range(Y.shape[1]):
                out[18 * k:18 * k + 18, i] = seg * rhs_point(Y[18 * k:18 * k + 18, i], tds)
        return out

    def point_wrench(y, tds):
        v, u = y[12:15], y[15:18]
        f = np.zeros(3)
        m = np.zeros(3)
        for r, lam, _ in tds:
            q = np.cross(u, r) + v
            q = q / np.linalg.norm(q)
            f += lam * q
            m += lam * np.cross(r, q)
        return f, m

    def bc(ya, yb):
        res = [ya[0:3], ya[3:12] - np.eye(3).ravel()]
        for k in range(K):
            left = yb[18 * k:18 * k + 18]
            v, u = left[12:15], left[15:18]
            f, m = point_wrench(left, active(k))
            if k < K - 1:
                # Backbone + tendon wrench continuous (continuing tendons kink with the strains).
                right = ya[18 * (k + 1):18 * (k + 1) + 18]
                fr, mr = point_wrench(right, active(k + 1))
                res += [left[0:12] - right[0:12],
                        kse @ (v - e3) + f - kse @ (right[12:15] - e3) - fr,
                        kbt @ u + m - kbt @ right[15:18] - mr]
            else:
                R = left[3:12].reshape(3, 3)
                res += [kse @ (v - e3) + f - R.T @ tip_force, kbt @ u + m - R.T @ tip_moment]
        return np.concatenate(res)

    tau = np.linspace(0, 1, 41)
    Y = np.zeros((18 * K, len(tau)))
    for k in range(K):
        s = bounds[k] + (bounds[k + 1] - bounds[k]) * tau
        Y[18 * k + 2] = s
        Y[18 * k + 3:18 * k + 12] = np.eye(3).ravel()[:, None]
        Y[18 * k + 14] = 1.0
    sol = solve_bvp(fun, bc, tau, Y, tol=tol, max_nodes=20000)
    if not sol.success:
        raise RuntimeError(f"reference BVP failed: {sol.message}")
    tip = sol.sol(1.0)[18 * (K - 1):18 * K]
    return tip[0:3], tip[3:12].reshape(3, 3)


def point_mesh_distance(points, vertices, faces, chunk: int = 256):
    """Unsigned distance of points (m, 3) to a triangle mesh by brute force over every face
    (plane distance where the projection falls inside, else the nearest edge): the slow,
    independent check of the AABB-tree queries. Returns (m,) float."""
    P = np.asarray(points, float)
    V = np.asarray(vertices, float)
    F = np.asarray(faces, int)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)

    def seg(p, x, y):  # (m, 1, 3) to segments (1, F, 3)
        d = y - x
        t = np.clip(np.einsum("mfk,fk->mf", p - x, d) / np.einsum("fk,fk->f", d, d), 0, 1)
        return np.linalg.norm(p - (x + t[..., None] * d), axis=2)

    out = np.empty(len(P))
    for i in range(0, len(P), chunk):
        p = P[i:i + chunk, None, :]
        h = np.einsum("mfk,fk->mf", p - a, n)
        q = p - h[..., None] * n
        # inside test: same side of every edge
        s1 = np.einsum("mfk,fk->mf", np.cross(b - a, q - a), n)
        s2 = np.einsum("mfk,fk->mf", np.cross(c - b, q - b), n)
        s3 = np.einsum("mfk,fk->mf", np.cross(a - c, q - c), n)
        inside = (s1 >= 0) & (s2 >= 0) & (s3 >= 0)
        d = np.where(inside, np.abs(h), np.inf)
        d = np.minimum(d, np.minimum(seg(p, a, b), np.minimum(seg(p, b, c), seg(p, c, a))))
        out[i:i + chunk] = d.min(axis=1)
    return out


# --------------------------------------------------------------------------------------
# Independent Rucker-Webster shooting solver for general tendon-driven continuum robots.
#
# Written from Rucker & Webster (2011), "Statics and dynamics of continuum robots with
# general tendon routing and external loading", IEEE T-RO 27(6), eqs. (12)-(19): state
# (p, R, v, u) on each segment between tendon terminations, (v', u') from the 6x6 linear
# system [[Kse + A, G], [B, Kbt + H]] (v', u') = (d, c), point wrenches at terminations,
# tip boundary condition on the backbone wrench. Integration by scipy's DOP853, shooting
# on the backbone's base wrench by scipy.optimize.root. Nothing of tacter_ctrl.model is used.
# --------------------------------------------------------------------------------------

_E3 = np.array([0.0, 0.0, 1.0])


def _cross(a, b):
    """Cross product of two 3-vectors (np.cross is slow for one pair)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _rw_rhs(y, kse, kbt, rs, lams):
    """d/ds of y = [p (3), R (9, row-major), v (3), u (3)] on one segment (body-frame strains).

    rs : (k, 3) tendon offsets, lams : (k,) tensions of the tendons routed on the segment.
    Per tendon (Rucker & Webster 2011, eq. 17): A_i = -lam_i [pb]^2 / |pb|^3, B_i = [r_i] A_i,
    G = -sum A_i [r_i], H = -sum B_i [r_i], a = sum A_i (u x pb_i), b = sum r_i x a_i.
    """
    R = y[3:12].reshape(3, 3)
    v, u = y[12:15], y[15:18]
    M = np.zeros((6, 6))
    M[:3, :3] = kse
    M[3:, 3:] = kbt
    ne = kse @ (v - _E3)
    mb = kbt @ u
    c = -_cross(u, mb) - _cross(v, ne)
    d = -_cross(u, ne)
    for r, lam in zip(rs, lams, strict=True):
        pb = _cross(u, r) + v          # tendon tangent in the body frame (unnormalised)
        n2 = pb @ pb
        Ai = (lam / (n2 * np.sqrt(n2))) * (n2 * np.eye(3) - np.outer(pb, pb))  # -lam [pb]^2/|pb|^3
        hr = _hat(r)
        Bi = hr @ Ai
        M[:3, :3] += Ai
        M[3:, :3] += Bi
        M[:3, 3:] -= Ai @ hr
        M[3:, 3:] -= Bi @ hr
        ai = Ai @ _cross(u, pb)
        d -= ai
        c -= _cross(r, ai)
    dvu = np.linalg.solve(M, np.concatenate([d, c]))
    out = np.empty(18)
    out[0:3] = R @ v
    out[3:12] = (R @ _hat(u)).ravel()
    out[12:] = dvu
    return out


def _rw_point(v, u, rs, lams):
    """Body-frame force and moment of tendons ending here on the backbone (pulling back)."""
    f = np.zeros(3)
    m = np.zeros(3)
    for r, lam in zip(rs, lams, strict=True):
        q = np.cross(u, r) + v
        q = q / np.linalg.norm(q)
        f += lam * q
        m += lam * np.cross(r, q)
    return f, m


def _strains_from_total(nt, mt, kse, kbt, rs, ls, v, u):
    """Body strains (v, u) whose backbone plus tendon wrench is (nt, mt): Newton, FD Jacobian."""
    x = np.concatenate([v, u])

    def res(x):
        f, m = _rw_point(x[:3], x[3:], rs, ls)
        return np.concatenate([kse @ (x[:3] - _E3) + f - nt, kbt @ x[3:] + m - mt])

    scale = np.concatenate([np.diag(kse), np.diag(kbt)])
    for _ in range(30):
        r = res(x)
        if np.max(np.abs(r / scale)) < 1e-15:
            break
        J = np.empty((6, 6))
        for k in range(6):
            dx = np.zeros(6)
            dx[k] = 1e-7 * (1.0 if k != 2 else 1e-3)
            J[:, k] = (res(x + dx) - res(x - dx)) / (2 * dx[k])
        x = x - np.linalg.solve(J, r)
    return x[:3], x[3:]


def rucker_webster_shooting(kse, kbt, tendons, length, tip_force=(0, 0, 0), tip_moment=(0, 0, 0),
                            rtol=1e-10, nodes=False, jump="total"):
    """Tip pose of a single-backbone tendon robot by shooting (independent oracle).

    Parameters
    ----------
    kse, kbt : (3, 3) float, N and N m^2 (body frame, constant along the backbone).
    tendons : list of (r (3,) m body-frame offset with r[2] = 0, tension N, end m).
    length : float, m.
    tip_force, tip_moment : (3,) float, global (base) frame, N and N m.

    jump : {'total', 'terminating'}
        Condition where a tendon ends. 'total' (default): the backbone-plus-tendons wrench is
        continuous, so continuing tendons, whose tangent (u x r + v)/|u x r + v| jumps with
        the strains, press on the backbone with lam (q+ - q-) there. 'terminating': the
        textbook jump n(l-) = n(l+) + f_i(l_i) with the ending tendons' load only, which
        drops that kink force and breaks the robot's global equilibrium under twist/shear.

    Returns
    -------
    p_tip (3,), R_tip (3, 3); with ``nodes`` also the dense backbone (n, 3).

    Raises RuntimeError when the shooting fails (the caller's test then fails loudly).
    """
    from scipy.integrate import solve_ivp
    from scipy.optimize import root

    kse, kbt = np.asarray(kse, float), np.asarray(kbt, float)
    kse_inv, kbt_inv = np.linalg.inv(kse), np.linalg.inv(kbt)
    tip_force = np.asarray(tip_force, float)
    tip_moment = np.asarray(tip_moment, float)
    tendons = [(np.asarray(r, float), float(lam), float(end)) for r, lam, end in tendons]
    bounds = sorted({end for _, _, end in tendons if end < length} | {length})
    # Scales of the unknown base wrench (backbone force N, moment N m).
    f_scale = max(1e-3, sum(lam for _, lam, _ in tendons), float(np.linalg.norm(tip_force)))
    m_scale = max(1e-6, max([lam * np.linalg.norm(r) for r, lam, _ in tendons], default=0.0),
                  float(np.linalg.norm(tip_moment)) + float(np.linalg.norm(tip_force)) * length)

    def run(x, load, dense=False):
        n0 = x[:3] * f_scale
        m0 = x[3:] * m_scale
        y = np.concatenate([np.zeros(3), np.eye(3).ravel(), _E3 + kse_inv @ n0, kbt_inv @ m0])
        s0 = 0.0
        pts = []
        for s1 in bounds:
            act = [(r, lam) for r, lam, end in tendons if end >= s1 - 1e-15]
            rs = [a[0] for a in act]
            ls = [a[1] for a in act]
            sol = solve_ivp(lambda s, yy, rs=rs, ls=ls: _rw_rhs(yy, kse, kbt, rs, ls), (s0, s1), y,
                            method="DOP853", rtol=rtol, atol=rtol * 1e-3, dense_output=dense)
            if not sol.success:
                raise RuntimeError(f"oracle integration failed: {sol.message}")
            if dense:
                ss = np.linspace(s0, s1, max(2, int(round((s1 - s0) / 1e-3)) + 1))
                pts.append(sol.sol(ss)[0:3].T)
            y = sol.y[:, -1].copy()
            v, u = y[12:15], y[15:18]
            f, m = _rw_point(v, u, rs, ls)
            if s1 < length:
                # Total wrench (backbone + every tendon crossing the cut) is continuous: the
                # backbone takes the ending tendons' point load *and* the kink force of the
                # tendons that continue, whose tangent jumps with the strains.
                cont = [(r, lam) for r, lam, end in tendons if end > s1 + 1e-15]
                cr, cl = [c[0] for c in cont], [c[1] for c in cont]
                nt, mt = kse @ (v - _E3) + f, kbt @ u + m
                if jump == "terminating":  # textbook: continuing tendons do not kink
                    fc, mc = _rw_point(v, u, cr, cl)
                    y[12:15] = _E3 + kse_inv @ (nt - fc)
                    y[15:18] = kbt_inv @ (mt - mc)
                else:
                    y[12:15], y[15:18] = _strains_from_total(nt, mt, kse, kbt, cr, cl, v, u)
            ne, mb = kse @ (v - _E3) + f, kbt @ u + m
            s0 = s1
        R = y[3:12].reshape(3, 3)
        res = np.concatenate([(ne - R.T @ (tip_force * load)) / f_scale,
                              (mb - R.T @ (tip_moment * load)) / m_scale])
        return res, y, pts

    def guess(load):
        # Exact without tip load (tendons parallel to the backbone, zero total wrench); the
        # tip load then adds its wrench about the base of the unloaded shape.
        n0 = -sum(lam for _, lam, _ in tendons) * _E3
        m0 = -sum((lam * _cross(r, _E3) for r, lam, _ in tendons), np.zeros(3))
        x0 = np.concatenate([n0 / f_scale, m0 / m_scale])
        if load == 0.0:
            return x0
        p_tip = run(x0, 0.0)[1][0:3]
        n0 = n0 + load * tip_force
        m0 = m0 + load * (tip_moment + _cross(p_tip, tip_force))
        return np.concatenate([n0 / f_scale, m0 / m_scale])

    def solve(x0, load):
        sol = root(lambda x: run(x, load)[0], x0, method="hybr", options={"xtol": 1e-12})
        ok = np.max(np.abs(run(sol.x, load)[0])) < 1e-9
        return sol.x, ok

    x, ok = solve(guess(1.0), 1.0)
    if not ok:  # load continuation from the exact unloaded solution
        x = guess(0.0)
        for k in range(1, 9):
            x, ok = solve(x, k / 8)
        if not ok:
            raise RuntimeError("oracle shooting did not converge")
    _, y, pts = run(x, 1.0, dense=nodes)
    if nodes:
        return y[0:3], y[3:12].reshape(3, 3), np.concatenate(pts)
    return y[0:3], y[3:12].reshape(3, 3)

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
    6x6 system and as point loads at terminations (jump conditions). ``tendons`` is a list of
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
            ending = [t for t in active(k) if abs(t[2] - bounds[k + 1]) < 1e-15]
            f, m = point_wrench(left, ending)
            if k < K - 1:
                right = ya[18 * (k + 1):18 * (k + 1) + 18]
                res += [left[0:12] - right[0:12],
                        kse @ (v - e3) + f - kse @ (right[12:15] - e3),
                        kbt @ u + m - kbt @ right[15:18]]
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

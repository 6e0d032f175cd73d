"""Shooting on the total base moment, one compiled CasADi function set per topology.

Unknowns: x = M(0) / M_scale (3, dimensionless). The total force N(s) is known in closed form
(tip force plus the weight distal to s), so only the moment is shot; the residual is
r = (M(L) - M_tip) / M_scale. With no external load x = 0 is exact. Scaling the moment by a
characteristic tendon moment keeps the Newton Jacobian near the identity (DESIGN.md: choose
well-scaled unknowns; guessing (v0 - e3, u0) gives condition numbers near 1e10).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from tacter_ctrl.model import codegen
from tacter_ctrl.model.actuation import unpack_slices
from tacter_ctrl.model.layout import Topology
from tacter_ctrl.model.lie import ca_rot_z
from tacter_ctrl.model.rod import build_node_wrench, build_region_start, build_step
from tacter_ctrl.model.stack import StackConstants, ca_region_values


@dataclass
class ShootingFunctions:
    """Compiled functions of one topology.

    ``newton(x, q) -> (r, dr/dx)``; ``residual(x, q) -> r``;
    ``tip(x, q) -> (p_tip 3, R_tip 3x3, strokes n_t, lengths n_t)``;
    ``jac(x, q) -> (r_x, r_q, y_x, y_q)`` with y = [p_tip, vec(R_tip), strokes];
    ``nodes(x, q) -> (P 3xn, R 9xn, n 3xn, m 3xn, s 1xn)``. ``compiled`` says whether C code
    is behind them.
    """

    newton: ca.Function
    residual: ca.Function
    tip: ca.Function
    jac: ca.Function
    nodes: ca.Function
    symbolic: dict
    compilation: codegen.Compilation | None = None

    @property
    def compiled(self) -> bool:
        """True once the compiled C library is behind the functions."""
        return self.compilation is not None and self._done

    _done: bool = False

    def upgrade(self, wait: bool = False) -> bool:
        """Swap in the compiled functions if their build finished (``wait``: block for it)."""
        if self.compilation is None or self._done:
            return self._done
        funcs = self.compilation.poll(wait=wait)
        if funcs is None:
            if self.compilation.failed:
                self.compilation = None
            return False
        for k, f in funcs.items():
            setattr(self, k, f)
        self._done = True
        return True


def ca_strokes(c: StackConstants, translations, tensions, lengths, n_tubes: int):
    """Tendon strokes (CasADi or numpy inputs): path shortening + shaft compression + stretch.

    The stroke of tendon j is how much its actuator has pulled in relative to the straight,
    unloaded robot: the path along the flexible body is shorter by ``e_j - ell_j`` (e_j the
    termination's arc length in s >= 0), the tube inside the rigid shaft (s < 0) is shortened
    by its own tendons' compression, and the wire stretches by lambda (free + routed) / (E A).
    """
    l0 = float(c.lengths[0])
    tips = []
    acc = l0
    for k in range(n_tubes):
        if k > 0:
            acc = acc + translations[k]
        tips.append(acc)
    symbolic = any(isinstance(a, ca.MX | ca.SX) for a in (lengths, translations, tensions))
    fmax = ca.fmax if symbolic else np.maximum
    out = []
    for j in range(len(c.tendon_tube)):
        i = int(c.tendon_tube[j])
        base = tips[i] - float(c.lengths[i])
        end = base + float(c.tendon_end[j])
        routed = fmax(end, 0.0)
        shaft = fmax(fmax(-base, 0.0) - fmax(-end, 0.0), 0.0)
        own = sum(tensions[k] for k in range(len(c.tendon_tube)) if c.tendon_tube[k] == i)
        comp = shaft * own * float(c.axial_compliance[i])
        stretch = tensions[j] * float(c.wire_compliance[j] * (c.free_length[j] + c.tendon_end[j]))
        out.append(routed - lengths[j] + comp + stretch)
    return out


def moment_scale(c: StackConstants, max_tensions: np.ndarray) -> float:
    """Characteristic moment, N m: the largest tendon moment, or EI / L without tendons."""
    arm = np.linalg.norm(c.tendon_xy, axis=1) if len(c.tendon_xy) else np.zeros(0)
    tendon = float(np.max(max_tensions * arm)) if len(arm) else 0.0
    bending = float(np.min(c.kbt[:, 1, 1])) / float(np.sum(c.lengths[:1]))
    return max(tendon, bending)


def _inputs(n_t: int, n_tubes: int) -> tuple:
    """The packed model inputs q (symbol) and its parts: (q, tensions, translations,
    rotations, base, R_z(base roll), tip force, tip moment and gravity in the rolled base
    frame)."""
    sl = unpack_slices(n_t, n_tubes)
    q = ca.MX.sym("q", n_t + 2 * n_tubes + 11)
    base = q[sl["base"]]
    rpsi = ca_rot_z(base[1])
    return (q, q[sl["tensions"]], q[sl["translations"]], q[sl["rotations"]], base, rpsi,
            ca.mtimes(rpsi.T, q[sl["tip_force"]]), ca.mtimes(rpsi.T, q[sl["tip_moment"]]),
            ca.mtimes(rpsi.T, q[sl["gravity"]]))


def _distal_weights(regions) -> list:
    """Weight distal to each region's end, kg (per unit reference length densities)."""
    distal = [0] * len(regions)
    acc = 0
    for i in range(len(regions) - 1, -1, -1):
        distal[i] = acc
        acc = acc + regions[i]["density"] * (regions[i]["end"] - regions[i]["start"])
    return distal


def _region_forces(reg: dict, length, h, force_m, grav_m, distal):
    """Internal force along a region of ``length`` in steps of ``h``: (dn/ds, n at its start,
    n at its steps + 1 nodes), the tip force plus the weight distal to each node (rolled base
    frame)."""
    steps = reg["steps"]
    dn = -reg["density"] * grav_m
    n_start = force_m + grav_m * (distal + reg["density"] * length)
    ks = ca.DM(np.arange(steps + 1)).T * h
    return dn, n_start, ca.repmat(n_start, 1, steps + 1) + ca.mtimes(dn, ks)


def _assemble(prefix: str, c: StackConstants, regions, x, q, resid, tip_state, trans, lam,
              traj, node_wrenches, use_codegen: bool) -> ShootingFunctions:
    """The five functions of a shooting formulation (``{prefix}_newton`` ... ``_nodes``) from
    its residual and the state at the tip; ``tip_state`` is (base, R_z(roll), p, R, tendon
    path lengths) in the rolled base frame, ``node_wrenches`` (n, m) at every node."""
    base, rpsi, p, rot, ell = tip_state
    nodes_n, nodes_m = node_wrenches
    n_t = len(c.tendon_tube)
    s_nodes = []
    for i, reg in enumerate(regions):
        length = reg["end"] - reg["start"]
        first = 0 if i == 0 else 1
        for k in range(first, reg["steps"] + 1):
            s_nodes.append(reg["start"] + length * (k / reg["steps"]))
    p_tip = ca.vertcat(0, 0, base[0]) + ca.mtimes(rpsi, p)
    r_tip = ca.mtimes(rpsi, rot)
    strokes = ca_strokes(c, trans, lam, ell, len(c.kbt))
    strokes = ca.vertcat(*strokes) if n_t else ca.MX.zeros(0)
    y = ca.vertcat(p_tip, ca.reshape(r_tip, 9, 1), strokes)
    funcs = {
        "newton": ca.Function(f"{prefix}_newton", [x, q], [resid, ca.jacobian(resid, x), p_tip,
                                                           r_tip, strokes, ell]),
        "residual": ca.Function(f"{prefix}_residual", [x, q], [resid]),
        "tip": ca.Function(f"{prefix}_tip", [x, q], [p_tip, r_tip, strokes, ell]),
        "jac": ca.Function(f"{prefix}_jac", [x, q], [
            ca.jacobian(resid, x), ca.jacobian(resid, q), ca.jacobian(y, x),
            ca.jacobian(y, q)]),
        "nodes": ca.Function(f"{prefix}_nodes", [x, q], [
            traj[0:3, :], traj[3:12, :], nodes_n, nodes_m, ca.horzcat(*s_nodes)]),
    }
    sym = {"x": x, "q": q, "resid": resid, "p_tip": p_tip, "r_tip": r_tip, "strokes": strokes}
    out = ShootingFunctions(funcs["newton"], funcs["residual"], funcs["tip"], funcs["jac"],
                            funcs["nodes"], sym, codegen.start(funcs) if use_codegen else None)
    out.upgrade()
    return out


def build_functions(c: StackConstants, topo: Topology, m_scale: float,
                    use_codegen: bool = True) -> ShootingFunctions:
    """Build (and compile, when a C compiler is available) the functions of ``topo``."""
    n_t = len(c.tendon_tube)
    n_tubes = len(c.kbt)
    x = ca.MX.sym("x", 3)
    q, lam, trans, rots, base, rpsi, force_m, tipm_m, grav_m = _inputs(n_t, n_tubes)
    regions, tendon_r = ca_region_values(c, topo, trans, rots)
    rmat = ca.horzcat(*tendon_r) if n_t else ca.DM.zeros(3, 1)
    step = build_step(n_t)
    wrench = build_node_wrench(n_t)
    distal = _distal_weights(regions)
    start_fn = build_region_start(n_t)
    X = ca.vertcat(ca.MX.zeros(3), ca.reshape(ca.MX.eye(3), 9, 1), x * m_scale,
                   ca.MX.zeros(n_t), ca.MX.zeros(6))
    states, forces, lams, kbts, kses = [X], [], [], [], []
    accum: dict[int, ca.Function] = {}
    for i, reg in enumerate(regions):
        length = reg["end"] - reg["start"]
        steps = reg["steps"]
        h = length / steps
        lam_k = lam * ca.DM(reg["mask"]) if n_t else ca.MX.zeros(0)
        dn, n_start, n_nodes = _region_forces(reg, length, h, force_m, grav_m, distal[i])
        if steps not in accum:
            accum[steps] = step.mapaccum(f"cf4_{steps}", steps)
        # Cold strain solve where the region (stiffness, tendon set) begins.
        vu = start_fn(ca.reshape(X[3:12], 3, 3), X[12:15], n_start, reg["kbt_inv"],
                      reg["kse_inv"], rmat, lam_k)
        X = ca.vertcat(X[:15 + n_t], vu)
        traj = accum[steps](X, h, n_nodes[:, :steps], dn, reg["kbt_inv"], reg["kse_inv"],
                            rmat, lam_k, ca.DM(reg["mask"]))
        X = traj[:, -1]
        states.append(traj)
        first = 0 if i == 0 else 1
        count = steps + 1 - first
        forces.append(n_nodes[:, first:])
        lams.append(ca.repmat(lam_k, 1, count))
        kbts.append(ca.repmat(ca.reshape(reg["kbt"], 9, 1), 1, count))
        kses.append(ca.repmat(ca.reshape(reg["kse"], 9, 1), 1, count))
    p, mom, ell = X[0:3], X[12:15], X[15:15 + n_t]
    rot = ca.reshape(X[3:12], 3, 3)
    traj = ca.horzcat(*states)
    n_nodes = traj.size2()
    xs = ca.MX.sym("X", X.size1())
    fs = ca.MX.sym("N", 3)
    kb = ca.MX.sym("kbt", 9)
    ke = ca.MX.sym("kse", 9)
    ls = ca.MX.sym("lam", n_t)
    rs = ca.MX.sym("r", 3, max(n_t, 1))
    n_k, m_k = wrench(ca.reshape(xs[3:12], 3, 3), xs[12:15], fs, ca.reshape(kb, 3, 3),
                      ca.reshape(ke, 3, 3), rs, ls)
    node_fn = ca.Function("node_wrench_x", [xs, fs, kb, ke, ls, rs], [n_k, m_k]).map(n_nodes)
    nodes_n, nodes_m = node_fn(traj, ca.horzcat(*forces), ca.horzcat(*kbts),
                               ca.horzcat(*kses), ca.horzcat(*lams), rmat)
    resid = (mom - tipm_m) / m_scale
    return _assemble("tact", c, regions, x, q, resid, (base, rpsi, p, rot, ell), trans, lam,
                     traj, (nodes_n, nodes_m), use_codegen)


@dataclass(frozen=True)
class NewtonOutcome:
    """Result of :func:`damped_newton`; ``tip`` holds (p_tip, R_tip, strokes, lengths) at x."""

    x: np.ndarray
    residual: float
    iterations: int
    converged: bool
    tip: tuple | None = None


def damped_newton(fn: ShootingFunctions, x0: np.ndarray, q: np.ndarray, tol: float,
                  max_iter: int = 30) -> NewtonOutcome:
    """Newton on the scaled base moment with backtracking on the residual norm."""
    x = np.array(x0, dtype=float)
    r, jac, *tip = fn.newton(x, q)
    r = np.asarray(r).ravel()
    norm = float(np.max(np.abs(r)))
    it = 0
    while norm > tol and it < max_iter:
        it += 1
        try:
            dx = np.linalg.solve(np.asarray(jac), -r)
        except np.linalg.LinAlgError:
            return NewtonOutcome(x, norm, it, False, tuple(tip))
        alpha = 1.0
        accepted = False
        while alpha > 1e-3:
            x_new = x + alpha * dx
            r_new, jac_new, *tip_new = fn.newton(x_new, q)
            r_new = np.asarray(r_new).ravel()
            n_new = float(np.max(np.abs(r_new)))
            if np.isfinite(n_new) and n_new < norm * (1 - 1e-4 * alpha) + 1e-300:
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            return NewtonOutcome(x, norm, it, False, tuple(tip))
        x, r, jac, norm, tip = x_new, r_new, jac_new, n_new, tip_new
    return NewtonOutcome(x, norm, it, norm <= tol, tuple(tip))


def build_twist_functions(c: StackConstants, topo: Topology, m_scale: float,
                          use_codegen: bool = True) -> ShootingFunctions:
    """:func:`build_functions` with relative twist between the tubes (:mod:`.twist`).

    Unknowns x = [M(0) / M_scale (3), tau_i(0) / M_scale for every tube but the innermost];
    residual = [(M(L) - M_tip) / M_scale, tau_i(end of tube i) / M_scale].
    """
    from tacter_ctrl.model import twist as tw

    n_t = len(c.tendon_tube)
    n_tubes = len(c.kbt)
    x = ca.MX.sym("x", 3 + n_tubes - 1)
    q, lam, trans, alpha, base, rpsi, force_m, tipm_m, grav_m = _inputs(n_t, n_tubes)
    regions, _ = ca_region_values(c, topo, trans, alpha)
    tendon_tube = tuple(int(k) for k in c.tendon_tube)
    kdiag = ca.DM(np.array([np.diag(k) for k in c.kbt]).T)
    r0 = ca.DM(np.vstack([c.tendon_xy.T, np.zeros((1, n_t))])) if n_t else ca.DM.zeros(3, 1)
    step = tw.build_twist_step(n_t, n_tubes, tendon_tube)
    start_fn = tw.build_twist_start(n_t, n_tubes, tendon_tube)
    wrench = tw.build_twist_wrench(n_t, n_tubes, tendon_tube)
    distal = _distal_weights(regions)
    tau0 = ca.vertcat(x[3:] * m_scale, 0) if n_tubes > 1 else ca.MX.zeros(1)
    X = ca.vertcat(ca.MX.zeros(3), ca.reshape(ca.MX.eye(3), 9, 1), x[:3] * m_scale,
                   ca.MX.zeros(n_t), ca.DM([0, 0, 1]), ca.MX.zeros(2 + n_tubes),
                   ca.MX.zeros(n_tubes), tau0)
    o_tau = 20 + n_t + 2 * n_tubes
    states, forces, args_nodes = [X], [], []
    tau_end: dict[int, ca.MX] = {}
    accum: dict[int, ca.Function] = {}
    for i, (reg, treg) in enumerate(zip(regions, topo.regions, strict=True)):
        length = reg["end"] - reg["start"]
        steps = reg["steps"]
        h = length / steps
        lam_k = lam * ca.DM(reg["mask"]) if n_t else ca.MX.zeros(0)
        present = np.zeros(n_tubes)
        present[list(treg.tubes)] = 1.0
        last = np.zeros(n_tubes)
        last[max(treg.tubes)] = 1.0
        ref = np.zeros(n_tubes)
        ref[min(treg.tubes)] = 1.0
        rargs = [reg["kse_inv"], kdiag, alpha, ca.DM(present), ca.DM(last), ca.DM(ref), r0,
                 lam_k, ca.DM(reg["mask"])]
        dn, n_start, n_nodes = _region_forces(reg, length, h, force_m, grav_m, distal[i])
        if steps not in accum:
            accum[steps] = step.mapaccum(f"twist_{steps}", steps)
        X = start_fn(X, n_start, *rargs)
        traj = accum[steps](X, h, n_nodes[:, :steps], dn, *rargs)
        X = traj[:, -1]
        states.append(traj)
        for k in treg.tubes:
            tau_end[k] = X[o_tau + k]
        first = 0 if i == 0 else 1
        count = steps + 1 - first
        forces.append(n_nodes[:, first:])
        args_nodes.append((count, reg["kse"], rargs))
    mom = X[12:15]
    p, ell = X[0:3], X[15:15 + n_t]
    rot = ca.reshape(X[3:12], 3, 3)
    traj = ca.horzcat(*states)
    # Node wrenches: one mapped call per region (region constants differ).
    n_list: list = []
    m_list: list = []
    col = 0
    for count, kse, rargs in args_nodes:
        cols = traj[:, col:col + count]
        col += count
        fmap = wrench.map(count)
        nn, mm = fmap(cols, forces[len(n_list)], kse, *rargs)
        n_list.append(nn)
        m_list.append(mm)
    nodes_n, nodes_m = ca.horzcat(*n_list), ca.horzcat(*m_list)
    resid = ca.vertcat((mom - tipm_m) / m_scale,
                       *[tau_end[k] / m_scale for k in range(n_tubes - 1)])
    return _assemble("twist", c, regions, x, q, resid, (base, rpsi, p, rot, ell), trans, lam,
                     traj, (nodes_n, nodes_m), use_codegen)

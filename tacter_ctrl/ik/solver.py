"""IK on IPOPT (through CasADi) over the model's own Cosserat equations.

Formulation
-----------
Decision variables are the free coordinates of :mod:`tacter_ctrl.ik.problem`, divided by
nominal scales (tensions by max tension, translations by their range, roll by pi) so that they
are O(1); residuals are in millimetres.

* **No external load**: the closed form of the Cosserat statics (piecewise constant
  curvature, exact without load; :meth:`TactModel.closed_form_function`) is an explicit SX
  expression q -> tip, so the NLP has only the coordinates as variables and IPOPT gets exact
  second derivatives of a small graph.
* **External load** (tip wrench, gravity): the shooting unknowns x (3, scaled base moment of
  :mod:`tacter_ctrl.model.shooting`) are extra NLP variables and the boundary residual
  ``r(x, q) = 0`` is an equality constraint (simultaneous approach). Chosen over the implicit
  function of an inner Newton solve because IPOPT then needs no nested solve and its
  derivatives are plain AD of the same MX graph FK uses; the unloaded solution (x from FK
  with load) is the start.

Two phases per start:

* **A, exact with redundancy resolution**: minimise the redundancy cost
  ``C(q) = w_T sum_j (lambda_j / lambda_max_j)^2 + w_c sum_k ((t_k - t_mid_k) / (t_half_k))^2
  + w_d (1 - d . d3_tip)`` subject to ``p_tip(q) = p*`` (mm), strokes <= max_stroke,
  clearance, bounds. Among the exact solutions this prefers low tendon tension (w_T, default
  1), a translation centred in its range (w_c, default 0.1) and, when a direction d is given,
  the tip tangent d3 along it (w_d). The position is a hard constraint; the direction is soft.
* **B, closest point**: when no start of A converges, minimise ``|p_tip(q) - p*|^2`` (mm^2)
  + 1e-6 C(q) under the same limits; the result is the closest reachable tip (success False
  unless it is within tolerance, in which case A is rerun from it).

Signed pair tensions: one coordinate per antagonistic pair; in the NLP the pair is split into
two smooth *branches* (v >= 0 loads the first tendon, v <= 0 the second), so the model stays
exact (its axial strain depends on |v|) and at most one tendon of a pair is ever loaded.

Starts: a table of forward-kinematics samples of the free coordinates (roll and insertion
excluded: for each sample the roll that brings it to the target's azimuth and the insertion
that matches its height are computed, then clipped to their bounds) gives the nearest
samples; phase A runs from the best sample of every branch and keeps the lowest cost, then
from further samples while none succeeds. A warm start (previous solution) is tried first and
returned at once when it converges (controller / planner loops).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from tacter_ctrl.errors import InputError, SolverError
from tacter_ctrl.ik.problem import IKProblem, Layout, resolve, tendon_pairs
from tacter_ctrl.ik.result import IKResult
from tacter_ctrl.model import TactModel
from tacter_ctrl.model.actuation import Actuation, make_actuation_arrays, pack, unpack_slices

MM = 1e3  # m -> mm for residual scaling

#: Weight of the redundancy cost in the closest-point phase (mm^2 units of the error).
CLOSEST_REG = 1e-6

#: Exact Hessians of the loaded (MX, shooting) NLP cost far more than they save: L-BFGS.
EXACT_HESSIAN_LOADED = False


@dataclass(frozen=True)
class IKOptions:
    """Solver settings.

    Attributes
    ----------
    tol : float, m — success threshold on the tip error (checked by forward kinematics).
    n_starts : int — most starts per phase (multi-start).
    table_size : int — forward-kinematics samples of the seed table (about).
    max_iter : int — IPOPT iterations per start.
    limit_tol : float — allowed violation of bounds and strokes, relative to their scale.
    branch_gap : float, m — a signed-pair branch gets its own phase-A start only when its
        nearest table sample is within this of the overall nearest (else it is a later start).
    """

    tol: float = 1e-6
    n_starts: int = 4
    table_size: int = 3000
    max_iter: int = 150
    limit_tol: float = 1e-7
    branch_gap: float = 2e-3

    def __post_init__(self):
        if not (self.tol > 0 and math.isfinite(self.tol)):
            raise InputError(f"tol: must be > 0 m, got {self.tol}")
        for name in ("n_starts", "table_size", "max_iter"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise InputError(f"{name}: must be an integer >= 1, got {v}")


_IPOPT = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
          "ipopt.tol": 1e-10, "ipopt.constr_viol_tol": 1e-9, "ipopt.acceptable_tol": 1e-7,
          "ipopt.acceptable_constr_viol_tol": 1e-6, "ipopt.acceptable_iter": 5,
          "ipopt.mu_strategy": "monotone", "ipopt.mu_init": 1e-4,
          "ipopt.bound_relax_factor": 0.0,
          "ipopt.honor_original_bounds": "yes"}


@dataclass
class _Nlp:
    solver: ca.Function
    n_free: int
    n_x: int  # extra shooting variables (0 or 3)
    lbg: np.ndarray
    ubg: np.ndarray
    n_clear: int


@dataclass
class _Start:
    z: np.ndarray  # (n_free,) SI coordinate values
    signs: tuple[int, ...]  # per free pair: +1 / -1
    x: np.ndarray | None = None  # shooting state


@dataclass
class _Outcome:
    z: np.ndarray
    x: np.ndarray | None
    signs: tuple[int, ...]
    cost: float
    error_mm: float
    ok: bool
    iterations: int


class IKSolver:
    """Inverse kinematics of a :class:`TactModel` on IPOPT.

    Parameters
    ----------
    model : TactModel
    options : IKOptions, optional

    The solver caches one IPOPT instance per (topology, free set, phase, load, clearance) and
    one seed table per (free set, fixed inputs); reuse one solver for many targets.
    """

    def __init__(self, model: TactModel, options: IKOptions | None = None):
        self.model = model
        self.robot = model.robot
        self.options = options or IKOptions()
        self._nlps: dict[tuple, _Nlp] = {}
        self._tables: dict[tuple, tuple] = {}
        self.n_t = len(self.robot.tendons)
        self.n_tubes = len(self.robot.tubes)
        self._sl = unpack_slices(self.n_t, self.n_tubes)
        self._max_stroke = np.array([td.max_stroke for td in self.robot.tendons])
        self._pairs = tendon_pairs(self.robot)

    # ------------------------------------------------------------------ public
    def solve(self, problem: IKProblem, warm_start: Actuation | IKResult | None = None
              ) -> IKResult:
        """Solve ``problem``; never raises for an unreachable target (success False).

        Parameters
        ----------
        problem : IKProblem
        warm_start : Actuation or IKResult, optional — start from this configuration first.

        Raises
        ------
        InputError
            Problem inconsistent with the robot (names, bounds).
        """
        t0 = time.perf_counter()
        if not isinstance(problem, IKProblem):
            raise InputError(f"problem: expected an IKProblem, got {type(problem).__name__}")
        layout = resolve(self.robot, problem)
        coords = layout.free_coordinates
        lo = np.array([c.lo for c in coords])
        hi = np.array([c.hi for c in coords])
        act0 = self._actuation(layout.q_fixed, layout, problem)
        topo = self.model.topology(act0)
        iterations = 0
        starts = 0
        outcomes: list[_Outcome] = []
        ws = None
        if warm_start is None and problem.has_load:
            # the unloaded solution is the start of the loaded problem (the load bends the
            # robot by a fraction of the tendons' effect on TACTER)
            unloaded = dataclasses.replace(problem, tip_force=None, tip_moment=None,
                                           gravity=None)
            first = self.solve(unloaded)
            iterations += first.iterations
            starts += first.starts
            warm_start = first.actuation
        if warm_start is not None:
            ws = self._warm(warm_start, layout, lo, hi)
        if len(coords) < 3:
            # fewer free inputs than tip coordinates: an exact solve (phase A, three
            # equalities) is overdetermined (IPOPT refuses it, with a garbage iteration
            # count); the closest point (phase B) is the answer, a success when it is exact
            return self._closest(problem, layout, topo, self._seeds(problem, layout, lo, hi),
                                 t0, iterations, starts, ws)
        # --- phase A from the warm start
        if ws is not None:
            out = self._run("A", problem, layout, topo, ws)
            iterations += out.iterations
            starts += 1
            if out.ok:
                return self._finish(problem, layout, out, t0, iterations, starts)
            outcomes.append(out)
        seeds = self._seeds(problem, layout, lo, hi)
        # --- phase A: best seed of every branch, then more while none succeeds
        tried = 0
        best_a = None
        for seed, first_of_branch in seeds:
            if tried >= self.options.n_starts:
                break
            if best_a is not None and not first_of_branch:
                break
            out = self._run("A", problem, layout, topo, seed)
            iterations += out.iterations
            starts += 1
            tried += 1
            outcomes.append(out)
            if out.ok and (best_a is None or out.cost < best_a.cost):
                best_a = out
        if best_a is not None:
            return self._finish(problem, layout, best_a, t0, iterations, starts)
        # --- phase B: closest reachable point
        best_b, iterations, starts = self._phase_b(
            problem, layout, topo, [s for s, _ in seeds[: self.options.n_starts]], iterations,
            starts)
        if best_b is None:  # n_starts >= 1 and seeds is never empty: a bug if reached
            raise RuntimeError("IK phase B ran no start")
        if best_b.error_mm * 1e-3 <= self.options.tol:
            out = self._run("A", problem, layout, topo, _Start(best_b.z, best_b.signs, best_b.x))
            iterations += out.iterations
            starts += 1
            if out.ok:
                return self._finish(problem, layout, out, t0, iterations, starts)
        return self._finish(problem, layout, best_b, t0, iterations, starts, closest=True)

    def _closest(self, problem, layout, topo, seeds, t0, iterations, starts, ws=None
                 ) -> IKResult:
        """Phase B only (closest reachable point), from the warm start and the seeds."""
        starts_list = ([ws] if ws is not None else []) + [s for s, _ in
                                                          seeds[: self.options.n_starts]]
        best, iterations, starts = self._phase_b(problem, layout, topo, starts_list,
                                                 iterations, starts)
        if best is None:
            raise SolverError("IK: no start to solve from (empty seed table)")
        return self._finish(problem, layout, best, t0, iterations, starts, closest=True)

    def _phase_b(self, problem, layout, topo, starts_list, iterations: int, starts: int
                 ) -> tuple[_Outcome | None, int, int]:
        """Phase B (closest reachable point) from each start in turn, until one is within the
        tolerance: (best outcome or None when ``starts_list`` is empty, iterations, starts)."""
        best: _Outcome | None = None
        for seed in starts_list:
            out = self._run("B", problem, layout, topo, seed)
            iterations += out.iterations
            starts += 1
            if best is None or out.error_mm < best.error_mm:
                best = out
            if best.error_mm * 1e-3 <= self.options.tol:
                break
        return best, iterations, starts

    # ------------------------------------------------------------------ helpers
    def _actuation(self, q: np.ndarray, layout: Layout, problem: IKProblem) -> Actuation:
        sl = self._sl
        return make_actuation_arrays(
            np.maximum(q[sl["tensions"]], 0.0), q[sl["translations"]], q[sl["rotations"]],
            q[sl["base"]][0], q[sl["base"]][1], problem.tip_force, problem.tip_moment,
            problem.gravity)

    def _warm(self, warm, layout: Layout, lo, hi) -> _Start:
        if isinstance(warm, IKResult):
            warm = warm.actuation
        if not isinstance(warm, Actuation):
            raise InputError("warm_start: expected an Actuation or IKResult")
        q = pack(warm)
        vals = layout.coordinate_values(q)[list(layout.free)]
        z = np.clip(vals, lo, hi)
        signs = tuple(1 if z[k] >= 0 else -1 for k in layout.pairs)
        return _Start(z, signs)

    def _branch_bounds(self, layout: Layout, signs, lo, hi):
        lo, hi = lo.copy(), hi.copy()
        for k, s in zip(layout.pairs, signs, strict=True):
            if s > 0:
                lo[k] = max(lo[k], 0.0)
            else:
                hi[k] = min(hi[k], 0.0)
        return lo, hi

    # ------------------------------------------------------------------ seed table
    def _table(self, layout: Layout):
        """FK samples of the free coordinates other than roll / insertion (cached)."""
        key = (layout.free, tuple(np.round(layout.q_fixed[: self._sl["base"].stop], 12)),
               tuple((c.lo, c.hi) for c in layout.free_coordinates))
        hit = self._tables.get(key)
        if hit is not None:
            return hit
        coords = layout.free_coordinates
        inner = [k for k, c in enumerate(coords)
                 if c.kind not in ("base_roll", "base_insertion") and c.hi > c.lo]
        n_in = max(1, len(inner))
        per = max(3, int(round(self.options.table_size ** (1.0 / n_in))))
        axes = []
        for k in inner:
            c = coords[k]
            m = per if c.kind != "pair" else 2 * per - 1
            axes.append(np.linspace(c.lo, c.hi, m) if c.hi > c.lo else np.array([c.lo]))
        if axes:
            grid = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
        else:
            grid = np.zeros((1, 0))
        n = len(grid)
        Z = np.zeros((n, len(coords)))
        for k, c in enumerate(coords):
            Z[:, k] = c.lo
        for j, k in enumerate(inner):
            Z[:, k] = grid[:, j]
        for k, c in enumerate(coords):  # roll / insertion sampled at 0 (or their lower bound)
            if c.kind in ("base_roll", "base_insertion"):
                Z[:, k] = min(max(0.0, c.lo), c.hi)
        Q = np.stack([layout.q_fixed for _ in range(n)], axis=1)
        for k, i in enumerate(layout.free):
            c = layout.coordinates[i]
            if c.kind == "pair":
                Q[c.indices[0]] = np.maximum(Z[:, k], 0.0)
                Q[c.indices[1]] = np.maximum(-Z[:, k], 0.0)
            else:
                Q[c.indices[0]] = Z[:, k]
        Q[self._sl["tip_force"].start:] = 0.0
        act0 = self._actuation(layout.q_fixed, layout, IKProblem(target=np.zeros(3)))
        f = self.model.closed_form_function(self.model.topology(act0)).map(n)
        p, _, strokes = f(Q)
        P = np.asarray(p).T
        S = np.asarray(strokes).T
        ok = np.all(S <= self._max_stroke[None, :] * (1 + 1e-9), axis=1)
        table = (Z[ok], P[ok])
        self._tables[key] = table
        return table

    def _seeds(self, problem: IKProblem, layout: Layout, lo, hi) -> list[tuple[_Start, bool]]:
        """Starts ordered by the distance of their (rolled, inserted) tip to the target."""
        Z, P = self._table(layout)
        Z = Z.copy()
        coords = layout.free_coordinates
        target = problem.target
        tips = P.copy()
        for k, c in enumerate(coords):
            if c.kind == "base_roll":
                need = math.atan2(target[1], target[0]) - np.arctan2(P[:, 1], P[:, 0])
                need = (need + math.pi) % (2 * math.pi) - math.pi
                psi = np.clip(need, c.lo, c.hi)
                cs, sn = np.cos(psi), np.sin(psi)
                tips = np.stack([cs * P[:, 0] - sn * P[:, 1], sn * P[:, 0] + cs * P[:, 1],
                                 P[:, 2]], axis=1)
                Z[:, k] = psi
        for k, c in enumerate(coords):
            if c.kind == "base_insertion":
                dz = np.clip(target[2] - tips[:, 2] + Z[:, k], c.lo, c.hi)
                tips[:, 2] += dz - Z[:, k]
                Z[:, k] = dz
        dist = np.linalg.norm(tips - target[None, :], axis=1)
        k = min(len(dist), max(50, 10 * self.options.n_starts))
        top = np.argpartition(dist, k - 1)[:k] if k < len(dist) else np.arange(len(dist))
        top = top[np.argsort(dist[top], kind="stable")]
        Zt = np.clip(Z[top], lo, hi)
        pairs = list(layout.pairs)
        sign = np.where(Zt[:, pairs] < 0, -1, 1) if pairs else np.ones((len(top), 0), int)
        gap = self.options.branch_gap
        firsts: list = []
        rest: list = []
        seen: set[tuple] = set()
        for row, i in enumerate(top):
            signs = tuple(int(v) for v in sign[row])
            st = _Start(Zt[row], signs)
            if signs not in seen:
                seen.add(signs)
                # a branch whose nearest sample is far from the target (while another branch
                # has one nearer) is unlikely to hold the cheapest exact solution: it is only
                # tried later, as an ordinary start
                if not firsts or dist[i] <= dist[top[0]] + gap:
                    firsts.append(st)
                    continue
            rest.append(st)
        return [(s, True) for s in firsts] + [(s, False) for s in rest]

    # ------------------------------------------------------------------ the NLP
    def _nlp(self, phase: str, problem: IKProblem, layout: Layout, topo) -> _Nlp:
        clear = problem.clearance
        loaded = problem.has_load
        key = (phase, topo.key, layout.free, loaded, None if clear is None else id(clear),
               layout.q_fixed.tobytes() if clear is not None else None)
        nlp = self._nlps.get(key)
        if nlp is not None:
            return nlp
        coords = layout.free_coordinates
        n_free = len(coords)
        n_q = len(layout.q_fixed)
        use_mx = loaded or clear is not None
        S = ca.MX if use_mx else ca.SX
        z = S.sym("z", n_free)
        x = S.sym("x", 3) if loaded else S.zeros(0)
        qf = S.sym("q_fixed", n_q)
        br = S.sym("branch", 2 * n_free)
        tgt = S.sym("target_mm", 3)
        dvec = S.sym("direction", 3)
        w = S.sym("weights", 3)  # direction, tension, centre
        scale = np.array([c.scale for c in coords])
        v = z * ca.DM(scale)
        q = [qf[i] for i in range(n_q)]
        reg_t = 0
        reg_c = 0
        for k, c in enumerate(coords):
            if c.kind == "pair":
                a, b = c.indices
                q[a] = br[2 * k] * v[k]
                q[b] = br[2 * k + 1] * v[k]
                reg_t = reg_t + (v[k] / c.scale) ** 2
            else:
                q[c.indices[0]] = v[k]
                if c.kind == "tension":
                    reg_t = reg_t + (v[k] / c.scale) ** 2
                elif c.kind == "translation":
                    rlo, rhi = self.robot.tubes[c.indices[0] - self.n_t].translation
                    half = max((rhi - rlo) / 2, 1e-6)
                    reg_c = reg_c + ((v[k] - (rlo + rhi) / 2) / half) ** 2
        qv = ca.vertcat(*q)
        g, lbg, ubg = [], [], []
        if loaded:
            fn = self.model.functions(topo)
            sym = fn.symbolic
            tip_fn = ca.Function("ik_loaded", [sym["x"], sym["q"]],
                                 [sym["resid"], sym["p_tip"], sym["r_tip"], sym["strokes"]])
            resid, p_tip, r_tip, strokes = tip_fn(x, qv)
            g.append(resid)
            lbg += [0.0] * 3
            ubg += [0.0] * 3
        else:
            cf = self.model.closed_form_function(topo, nodes=False)
            p_tip, r_tip, strokes = cf(qv)
        err = p_tip * MM - tgt
        cost = w[1] * reg_t + w[2] * reg_c + w[0] * (1 - ca.dot(dvec, r_tip[:, 2]))
        if phase == "A":
            f = cost
            g.append(err)
            lbg += [0.0] * 3
            ubg += [0.0] * 3
        else:
            f = ca.sumsqr(err) + CLOSEST_REG * cost
        if self.n_t:
            g.append(strokes / ca.DM(self._max_stroke))
            lbg += [-np.inf] * self.n_t
            ubg += [1.0] * self.n_t
        n_clear = 0
        if clear is not None:
            gc = self._clearance_expr(clear, problem, layout, topo, qv, x, loaded)
            n_clear = gc.size1()
            g.append(gc)
            lbg += [0.0] * n_clear
            ubg += [np.inf] * n_clear
        opts = dict(_IPOPT)
        opts["ipopt.max_iter"] = self.options.max_iter
        if use_mx and not (loaded and EXACT_HESSIAN_LOADED):
            opts["ipopt.hessian_approximation"] = "limited-memory"
        prob = {"x": ca.vertcat(z, x), "p": ca.vertcat(qf, br, tgt, dvec, w), "f": f,
                "g": ca.vertcat(*g)}
        solver = ca.nlpsol(f"ik_{phase}", "ipopt", prob, opts)
        nlp = _Nlp(solver, n_free, 3 if loaded else 0, np.array(lbg), np.array(ubg), n_clear)
        self._nlps[key] = nlp
        return nlp

    def _clearance_nodes(self, clear, layout: Layout, problem: IKProblem, topo):
        """Indices of the sampled backbone nodes and their radii (m)."""
        act = self._actuation(layout.q_fixed, layout, problem).replace(
            tip_force=np.zeros(3), tip_moment=np.zeros(3), gravity=np.zeros(3))
        fk = self.model.solve(act, nodes=True, method="closed_form")
        s = fk.arc_length
        idx = [i for i in range(0, len(s), int(clear.stride)) if s[i] >= clear.skip_proximal]
        if len(s) - 1 not in idx:
            idx.append(len(s) - 1)
        rad = fk.radius[idx] if clear.body_radius else np.zeros(len(idx))
        return np.array(idx), rad

    def _clearance_expr(self, clear, problem, layout, topo, qv, x, loaded):
        idx, rad = self._clearance_nodes(clear, layout, problem, topo)
        if loaded:
            fn = self.model.functions(topo)
            P = fn.nodes(x, qv)[0]
            rb = ca.vertcat(ca.horzcat(ca.cos(qv[self._sl["base"].start + 1]),
                                       -ca.sin(qv[self._sl["base"].start + 1]), 0),
                            ca.horzcat(ca.sin(qv[self._sl["base"].start + 1]),
                                       ca.cos(qv[self._sl["base"].start + 1]), 0),
                            ca.horzcat(0, 0, 1))
            P = ca.mtimes(rb, P) + ca.repmat(ca.vertcat(0, 0, qv[self._sl["base"].start]), 1,
                                             P.size2())
        else:
            P = self.model.closed_form_function(topo, nodes=True)(qv)[3]
        pose = problem.base_pose
        cols = [P[:, int(i)] for i in idx]
        Ps = ca.horzcat(*cols)
        Pa = ca.mtimes(ca.DM(pose[:3, :3]), Ps) + ca.repmat(ca.DM(pose[:3, 3]), 1, len(idx))
        d = clear.field.map(len(idx))(Pa)
        need = ca.DM((clear.margin + rad).reshape(1, -1))
        return ((d - need) * MM).T

    def _run(self, phase: str, problem: IKProblem, layout: Layout, topo, start: _Start
             ) -> _Outcome:
        nlp = self._nlp(phase, problem, layout, topo)
        coords = layout.free_coordinates
        lo = np.array([c.lo for c in coords])
        hi = np.array([c.hi for c in coords])
        blo, bhi = self._branch_bounds(layout, start.signs, lo, hi)
        scale = np.array([c.scale for c in coords])
        br = np.zeros(2 * nlp.n_free)
        for k, s in zip(layout.pairs, start.signs, strict=True):
            br[2 * k: 2 * k + 2] = (1.0, 0.0) if s > 0 else (0.0, -1.0)
        z0 = np.clip(start.z, blo, bhi) / scale
        x0 = np.zeros(0)
        if nlp.n_x:
            x0 = start.x if start.x is not None else self._shooting_guess(layout, problem,
                                                                          start, z0 * scale)
        d = problem.direction if problem.direction is not None else np.zeros(3)
        wd = problem.direction_weight if problem.direction is not None else 0.0
        p = np.concatenate([layout.q_fixed, br, problem.target * MM, d,
                            [wd, problem.tension_weight, problem.centre_weight]])
        lbx = np.concatenate([blo / scale, -np.inf * np.ones(nlp.n_x)])
        ubx = np.concatenate([bhi / scale, np.inf * np.ones(nlp.n_x)])
        try:
            sol = nlp.solver(x0=np.concatenate([z0, x0]), p=p, lbx=lbx, ubx=ubx,
                             lbg=nlp.lbg, ubg=nlp.ubg)
            stats = nlp.solver.stats()
            xs = np.asarray(sol["x"]).ravel()
            gval = np.asarray(sol["g"]).ravel()
            fval = float(sol["f"])
        except RuntimeError:
            return _Outcome(z0 * scale, x0 if nlp.n_x else None, start.signs, np.inf, np.inf,
                            False, 0)
        iters = int(stats.get("iter_count", 0))
        zv = np.clip(xs[: nlp.n_free] * scale, blo, bhi)
        xv = xs[nlp.n_free:] if nlp.n_x else None
        # the tip error from the constraint values (A) or the objective (B)
        off = 3 if nlp.n_x else 0
        if phase == "A":
            err = float(np.linalg.norm(gval[off: off + 3]))
            cost = fval
        else:
            err = math.sqrt(max(fval, 0.0))
            cost = fval
        viol = np.concatenate([np.maximum(nlp.lbg - gval, 0), np.maximum(gval - nlp.ubg, 0)])
        feasible = bool(np.all(viol <= 1e-6)) and np.all(np.isfinite(gval))
        ok = feasible and err * 1e-3 <= self.options.tol and phase == "A" and bool(
            stats.get("success", False) or stats.get("return_status") in (
                "Solve_Succeeded", "Solved_To_Acceptable_Level"))
        if phase == "B":
            ok = feasible
            if not feasible:
                err = np.inf
        return _Outcome(zv, xv, start.signs, cost, err, bool(ok), iters)

    def _shooting_guess(self, layout, problem, start, zv) -> np.ndarray:
        q = layout.q_from_free(zv)
        act = self._actuation(q, layout, problem)
        try:
            return np.asarray(self.model.solve(act, nodes=False).shooting_state, dtype=float)
        except Exception:  # noqa: BLE001 - any shooting failure: fall back to x = 0
            return np.zeros(3)

    # ------------------------------------------------------------------ result
    def _finish(self, problem: IKProblem, layout: Layout, out: _Outcome, t0: float,
                iterations: int, starts: int, closest: bool = False) -> IKResult:
        q = layout.q_from_free(out.z)
        act = self._actuation(q, layout, problem)
        fk = self.model.solve(act, nodes=problem.clearance is not None,
                              warm_start=out.x if out.x is not None else None)
        tip = np.asarray(fk.tip_position)
        err = float(np.linalg.norm(tip - problem.target))
        strokes = np.asarray(fk.tendon_strokes)
        reasons = []
        stroke_ok = bool(np.all(strokes <= self._max_stroke * (1 + self.options.limit_tol)))
        if not stroke_ok:
            reasons.append("stroke limit exceeded")
        min_clear = None
        if problem.clearance is not None:
            clear = problem.clearance
            topo = self.model.topology(act)
            idx, rad = self._clearance_nodes(clear, layout, problem, topo)
            T = problem.base_pose if problem.base_pose is not None else np.eye(4)
            pts = fk.backbone[idx] @ T[:3, :3].T + T[:3, 3]
            d = np.asarray(clear.field.map(len(idx))(pts.T)).ravel()
            min_clear = float(np.min(d - clear.margin - rad))
            if min_clear < -1e-7:
                reasons.append(f"clearance violated by {-min_clear * 1e3:.4f} mm")
        reach = err <= self.options.tol
        if not reach:
            reasons.insert(0, f"unreachable: closest tip {err * 1e3:.4f} mm from the target"
                           if closest else f"not converged: tip {err * 1e3:.4f} mm off")
        success = reach and not reasons
        dir_err = None
        if problem.direction is not None:
            c = float(np.clip(np.dot(fk.tip_rotation[:, 2], problem.direction), -1, 1))
            dir_err = math.acos(c)
        coords = {layout.coordinates[i].name: float(v)
                  for i, v in zip(layout.free, out.z, strict=True)}
        allv = layout.coordinate_values(q)
        for i, coord in enumerate(layout.coordinates):
            coords.setdefault(coord.name, float(allv[i]))
        cost = self._cost(problem, layout, q, fk)
        return IKResult(actuation=act, coordinates=coords, tip_position=tip,
                        tip_rotation=np.asarray(fk.tip_rotation), target=problem.target,
                        tip_error=err, direction_error=dir_err, success=success,
                        reason="converged" if success else "; ".join(reasons),
                        iterations=iterations, starts=starts,
                        solve_time=time.perf_counter() - t0, strokes=strokes, cost=cost,
                        min_clearance=min_clear)

    def cost(self, problem: IKProblem, act: Actuation) -> float:
        """Redundancy cost C(q) of ``act`` for ``problem`` (see the module docstring)."""
        layout = resolve(self.robot, problem)
        fk = self.model.solve(act, nodes=False)
        return self._cost(problem, layout, pack(act), fk)

    def _cost(self, problem: IKProblem, layout: Layout, q: np.ndarray, fk) -> float:
        reg_t = reg_c = 0.0
        for i in layout.free:
            c = layout.coordinates[i]
            if c.kind == "pair":
                reg_t += ((q[c.indices[0]] - q[c.indices[1]]) / c.scale) ** 2
            elif c.kind == "tension":
                reg_t += (q[c.indices[0]] / c.scale) ** 2
            elif c.kind == "translation":
                rlo, rhi = self.robot.tubes[c.indices[0] - self.n_t].translation
                half = max((rhi - rlo) / 2, 1e-6)
                reg_c += ((q[c.indices[0]] - (rlo + rhi) / 2) / half) ** 2
        out = problem.tension_weight * reg_t + problem.centre_weight * reg_c
        if problem.direction is not None:
            out += problem.direction_weight * (1 - float(
                np.dot(problem.direction, fk.tip_rotation[:, 2])))
        return float(out)

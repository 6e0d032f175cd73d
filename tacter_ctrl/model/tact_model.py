"""The TACT statics model: one object per robot, with FK, Jacobians and strokes <-> tensions."""

from __future__ import annotations

import time
from collections.abc import Mapping

import numpy as np

from tacter_ctrl.errors import InputError, SolverError
from tacter_ctrl.model.actuation import (
    Actuation,
    actuation_from_names,
    input_names,
    pack,
)
from tacter_ctrl.model.closed_form import (
    ClosedFormPlan,
    base_transform,
    node_fractions,
)
from tacter_ctrl.model.layout import Topology, stack_events, topology_for
from tacter_ctrl.model.lcp import solve_tension_lcp
from tacter_ctrl.model.result import FKResult, TipJacobian
from tacter_ctrl.model.shooting import (
    NewtonOutcome,
    ShootingFunctions,
    build_functions,
    build_twist_functions,
    damped_newton,
    moment_scale,
)
from tacter_ctrl.model.stack import event_positions, stack_constants
from tacter_ctrl.model.symbolic import closed_form_function
from tacter_ctrl.robot import Robot

#: Newton tolerance on the scaled moment residual. 1e-10 of the characteristic tendon
#: moment moves the tip by well under a nanometre on TACTER.
SHOOTING_TOL = 1e-10


class TactModel:
    """Cosserat statics of a stack of concentric tendon robots.

    Parameters
    ----------
    robot : Robot
    step : float, m
        Largest distance between backbone nodes (and integration step), default 1 mm.
    use_codegen : bool
        Compile the CasADi functions to C (cached on disk) when a compiler is present.
    twist : bool
        Let the tubes twist against each other (the paper's theta states with each tube's
        torsional equilibrium, :mod:`tacter_ctrl.model.twist`). Off by default: the closed
        form (and everything built on it: IK, planners, control) is the locked model, and
        with twist every solve goes through the shooting (see docs/model.md for the cost).
        Single-tube robots are unaffected.
    """

    def __init__(self, robot: Robot, step: float = 1e-3, use_codegen: bool = True,
                 twist: bool = False):
        if not step > 0:
            raise InputError(f"step: must be > 0 m, got {step}")
        self.robot = robot
        self.step = float(step)
        self.use_codegen = use_codegen
        self.twist = bool(twist) and len(robot.tubes) > 1
        #: Length of the shooting unknown (base moment, plus one torsion per outer tube).
        self.n_shoot = 3 + (len(robot.tubes) - 1 if self.twist else 0)
        self.constants = stack_constants(robot)
        self._events = stack_events(robot)
        self._functions: dict[tuple, ShootingFunctions] = {}
        self._topologies: dict[tuple, Topology] = {}
        self._plans: dict[tuple, ClosedFormPlan] = {}
        self._cf_functions: dict[tuple, object] = {}
        self._fixed_topology = self._single_topology()
        tt = self.constants.tendon_tube
        self._same_tube = (tt[:, None] == tt[None, :]).astype(float)
        self.m_scale = moment_scale(self.constants,
                                    np.array([td.max_tension for td in robot.tendons]))
        self.input_names = input_names(robot)
        self.n_t = len(robot.tendons)
        self.n_tubes = len(robot.tubes)

    # ------------------------------------------------------------------ inputs
    def actuation(self, tensions: Mapping[str, float] | None = None,
                  translations: Mapping[str, float] | None = None,
                  rotations: Mapping[str, float] | None = None, base_insertion: float = 0.0,
                  base_roll: float = 0.0, tip_force=None, tip_moment=None,
                  gravity=None) -> Actuation:
        """Actuation from name -> value mappings (SI, missing names are 0)."""
        return actuation_from_names(self.robot, tensions, translations, rotations,
                                    base_insertion, base_roll, tip_force, tip_moment, gravity)

    def _check(self, act: Actuation) -> None:
        if act.tensions.shape != (self.n_t,) or act.translations.shape != (self.n_tubes,):
            raise InputError(f"actuation does not fit robot {self.robot.name!r}: expected "
                             f"{self.n_t} tensions and {self.n_tubes} translations")
        if act.translations[0] != 0:
            raise InputError("translations[0]: the outermost tube does not translate")
        for k, tube in enumerate(self.robot.tubes[1:], start=1):
            lo, hi = tube.translation
            t = act.translations[k]
            if t < lo - 1e-12 or t > hi + 1e-12:
                raise InputError(f"translation of {tube.name!r}: {t * 1e3:.3f} mm is outside "
                                 f"its range [{lo * 1e3:g}, {hi * 1e3:g}] mm")
        if act.has_load and act.gravity.any():
            missing = [t.name for t in self.robot.tubes if t.linear_density is None]
            if missing:
                raise InputError(f"gravity needs linear_density_kg_per_m for tube(s) "
                                 f"{', '.join(missing)} in {self.robot.source}")

    def _single_topology(self) -> Topology | None:
        """The topology when no translation in range can reorder the events (TACTER)."""
        import itertools

        corners = [np.array(c) for c in itertools.product(*[t.translation
                                                            for t in self.robot.tubes])]
        keys = set()
        for t in corners:
            pos = [e.position(t) for e in self._events]
            order = tuple(sorted(range(len(pos)), key=lambda i: (round(pos[i], 12), i)))
            keys.add(order + tuple(p > 0.0 for p in pos))
        # Affine positions: if every corner of the box gives the same order, so does the box,
        # unless two events tie somewhere inside; ties of distinct affine events are broken by
        # index consistently, and the shape is continuous there.
        if len(keys) != 1:
            return None
        return topology_for(self.robot, self._events, corners[0], self.step)

    def topology(self, act: Actuation) -> Topology:
        """Region topology for ``act``'s translations (cached per event order)."""
        if self._fixed_topology is not None:
            return self._fixed_topology
        pos = [e.position(act.translations) for e in self._events]
        key = tuple(sorted(range(len(pos)), key=lambda i: (round(pos[i], 12), i))) + tuple(
            p > 0.0 for p in pos)
        topo = self._topologies.get(key)
        if topo is None:
            topo = topology_for(self.robot, self._events, act.translations, self.step)
            self._topologies[key] = topo
        return topo

    def functions(self, topo: Topology) -> ShootingFunctions:
        """Compiled shooting functions for ``topo`` (built on first use, then cached)."""
        fn = self._functions.get(topo.key)
        if fn is None:
            build = build_twist_functions if self.twist else build_functions
            fn = build(self.constants, topo, self.m_scale, self.use_codegen)
            self._functions[topo.key] = fn
        else:
            fn.upgrade()
        return fn

    def closed_form_function(self, topo: Topology, nodes: bool = False):
        """CasADi ``f(q) -> (p_tip, R_tip, strokes[, P 3 x n])`` of the closed form (cached).

        Exact without external load; the graph IK and planners differentiate (see
        :mod:`tacter_ctrl.model.symbolic`).
        """
        key = (topo.key, nodes)
        fn = self._cf_functions.get(key)
        if fn is None:
            fn = closed_form_function(self.constants, topo, nodes)
            self._cf_functions[key] = fn
        return fn

    def _cf_jacobian(self, topo: Topology):
        """CasADi q -> d[p_tip, vec R_tip, strokes]/dq of the closed form (cached)."""
        key = (topo.key, "jac")
        fn = self._cf_functions.get(key)
        if fn is None:
            import casadi as ca

            f = self.closed_form_function(topo)
            q = ca.SX.sym("q", f.size1_in(0))
            p, rot, strokes = f(q)
            y = ca.vertcat(p, ca.reshape(rot, 9, 1), strokes)
            fn = ca.Function("tact_cf_jac", [q], [ca.jacobian(y, q)])
            self._cf_functions[key] = fn
        return fn

    def wait_compiled(self, act: Actuation) -> bool:
        """Block until the compiled code for ``act``'s topology is in use (False: none)."""
        return self.functions(self.topology(act)).upgrade(wait=True)

    # ------------------------------------------------------------------ forward kinematics
    def solve(self, act: Actuation, warm_start: FKResult | np.ndarray | None = None,
              method: str = "auto", nodes: bool = True) -> FKResult:
        """Forward kinematics.

        Parameters
        ----------
        act : Actuation
        warm_start : FKResult or (3,) array, optional
            Start the shooting from a nearby solution.
        method : {'auto', 'closed_form', 'shooting'}
            'auto' uses the exact closed form when there is no external load.
        nodes : bool
            False computes only the tip, strokes and tendon lengths (faster).

        Raises
        ------
        SolverError
            When the shooting does not converge even with load continuation.
        """
        t0 = time.perf_counter()
        self._check(act)
        if method not in ("auto", "closed_form", "shooting"):
            raise InputError(f"method: unknown {method!r}; use auto, closed_form or shooting")
        if method == "closed_form" and act.has_load:
            raise InputError("method closed_form is exact only without tip load and gravity")
        topo = self.topology(act)
        if method == "closed_form" or (method == "auto" and not act.has_load
                                       and not self.twist):
            return self._closed_form(act, topo, nodes, t0)
        return self._shooting(act, topo, warm_start, nodes, t0)

    def _strokes(self, act: Actuation, lengths: np.ndarray) -> np.ndarray:
        """Vectorised numpy twin of :func:`ca_strokes` (tested against it)."""
        c = self.constants
        tips = c.lengths[0] + np.cumsum(act.translations) - act.translations[0]
        base = tips[c.tendon_tube] - c.lengths[c.tendon_tube]
        end = base + c.tendon_end
        shaft = np.maximum(np.maximum(-base, 0.0) - np.maximum(-end, 0.0), 0.0)
        own = self._same_tube @ act.tensions
        comp = shaft * own * c.axial_compliance[c.tendon_tube]
        stretch = act.tensions * c.wire_compliance * (c.free_length + c.tendon_end)
        return np.maximum(end, 0.0) - lengths + comp + stretch

    def _node_region(self, topo: Topology) -> np.ndarray:
        return np.concatenate([np.full(len(f), i) for i, f in enumerate(node_fractions(topo))])

    def _finish(self, act, topo, P, R, s, n, m, ends, lengths, strokes, tip_p, tip_r, x,
                converged, iterations, residual, method, t0) -> FKResult:
        rb, tb = base_transform(act.base_insertion, act.base_roll)
        radius_by_region = np.array([self.robot.tubes[r.tubes[0]].section.envelope_radius
                                     for r in topo.regions])
        if P is not None:
            region = self._node_region(topo)
            P = tb + P @ rb.T
            R = np.einsum("ij,njk->nik", rb, R)
            n, m = n @ rb.T, m @ rb.T
            radius = radius_by_region[region]
        else:
            P = R = n = m = np.zeros((0, 3))
            R = np.zeros((0, 3, 3))
            s = radius = np.zeros(0)
        rigid = self.robot.tubes[0].rigid_length
        shaft = tb + np.array([[0.0, 0.0, -rigid], [0.0, 0.0, 0.0]]) @ rb.T
        return FKResult(
            actuation=act, tip_position=tip_p, tip_rotation=tip_r, backbone=P, frames=R,
            arc_length=s, radius=radius, region_boundaries=np.asarray(ends, dtype=float),
            internal_force=n, internal_moment=m, tendon_lengths=lengths,
            tendon_strokes=strokes, tensions=act.tensions.copy(), shaft=shaft,
            converged=converged, iterations=iterations, residual=residual,
            solve_time=time.perf_counter() - t0, method=method, shooting_state=x)

    def _closed_form(self, act: Actuation, topo: Topology, nodes: bool, t0: float) -> FKResult:
        out = self._plan(topo, act.rotations).solve(act.tensions, act.translations, nodes)
        rb, tb = base_transform(act.base_insertion, act.base_roll)
        lengths = out["lengths"]
        strokes = self._strokes(act, lengths)
        if nodes:
            R = out["R"]
            n = np.einsum("nij,nj->ni", R, out["n_body"])
            m = np.einsum("nij,nj->ni", R, out["m_body"])
            P, s = out["P"], out["s"]
        else:
            P = R = s = n = m = None
        return self._finish(act, topo, P, R, s, n, m, out["ends"], lengths, strokes,
                            tb + rb @ out["p_tip"], rb @ out["R_tip"], np.zeros(3), True, 0,
                            0.0, "closed_form", t0)

    def _plan(self, topo: Topology, rotations: np.ndarray) -> ClosedFormPlan:
        key = (topo.key, rotations.tobytes())
        plan = self._plans.get(key)
        if plan is None:
            if len(self._plans) > 64:
                self._plans.clear()
            plan = ClosedFormPlan(self.constants, topo, rotations)
            self._plans[key] = plan
        return plan

    def _initial_guess(self, act: Actuation, topo: Topology) -> np.ndarray:
        """Base moment of the unloaded shape under the loads (model frame, scaled)."""
        out = self._plan(topo, act.rotations).solve(act.tensions, act.translations, True)
        rb, _ = base_transform(act.base_insertion, act.base_roll)
        force = rb.T @ act.tip_force
        moment = rb.T @ act.tip_moment + np.cross(out["p_tip"], force)
        if np.any(act.gravity):
            g = rb.T @ act.gravity
            dens = np.array([self.constants.density[list(r.tubes)].sum() for r in topo.regions])
            ds = np.gradient(out["s"]) if len(out["s"]) > 1 else np.zeros(1)
            w = dens[self._node_region(topo)] * ds
            moment = moment + np.cross(out["P"], g[None, :] * w[:, None]).sum(0)
        return moment / self.m_scale

    def _shooting(self, act: Actuation, topo: Topology, warm_start, nodes: bool,
                  t0: float) -> FKResult:
        fn = self.functions(topo)
        q = pack(act)
        if isinstance(warm_start, FKResult):
            x0 = warm_start.shooting_state
        elif warm_start is not None:
            x0 = np.asarray(warm_start, dtype=float).reshape(self.n_shoot)
        else:
            x0 = self._initial_guess(act, topo)
        if x0.shape != (self.n_shoot,):  # e.g. a warm start from a model without twist
            x0 = np.concatenate([x0[:3], np.zeros(self.n_shoot - 3)])
        res = damped_newton(fn, x0, q, SHOOTING_TOL)
        iterations = res.iterations
        if not res.converged:
            res, extra = self._continuation(fn, act, topo)
            iterations += extra
        if not res.converged:
            raise SolverError(f"shooting did not converge (residual {res.residual:.2e} after "
                              f"{iterations} iterations with load continuation); reduce the "
                              "tip load or check the robot file's stiffness values")
        return self._outputs(fn, act, topo, res.x, q, nodes, True, iterations, res.residual, t0,
                             res.tip)

    def _outputs(self, fn, act, topo, x, q, nodes, converged, iterations, residual, t0,
                 tip=None):
        p_tip, r_tip, strokes, lengths = tip if tip is not None else fn.tip(x, q)
        if nodes:
            P, R, n, m, s = (np.asarray(a) for a in fn.nodes(x, q))
            P, n, m, s = P.T, n.T, m.T, s.ravel()
            R = R.T.reshape(-1, 3, 3).transpose(0, 2, 1)
        else:
            P = R = s = n = m = None
        ends = np.array(event_positions(topo, act.translations), dtype=float)
        # P, R are in the model frame; _finish places them with insertion and roll, but the
        # tip from the CasADi function is already in the base frame.
        return self._finish(act, topo, P, R, s, n, m, ends, np.asarray(lengths).ravel(),
                            np.asarray(strokes).ravel(), np.asarray(p_tip).ravel(),
                            np.asarray(r_tip), np.asarray(x, dtype=float), converged,
                            iterations, residual, "shooting", t0)

    def _continuation(self, fn, act, topo):
        """Ramp the external loads from zero (exact start x = 0) to their full value."""
        total = 0
        x = np.zeros(self.n_shoot)
        done, inc = 0.0, 0.25
        res = None
        while done < 1.0 and inc > 1e-4:
            target = min(1.0, done + inc)
            step_act = act.replace(tip_force=act.tip_force * target,
                                   tip_moment=act.tip_moment * target,
                                   gravity=act.gravity * target)
            res = damped_newton(fn, x, pack(step_act), SHOOTING_TOL)
            total += res.iterations
            if res.converged:
                x, done, inc = res.x, target, inc * 1.5
            else:
                inc *= 0.5
        if res is None or done < 1.0:
            return NewtonOutcome(x, float("inf") if res is None else res.residual, total,
                                 False), total
        return res, total

    # ------------------------------------------------------------------ derivatives
    def jacobian(self, act: Actuation, warm_start: FKResult | None = None,
                 nodes: bool = False, actuation_only: bool = False) -> TipJacobian:
        """Tip pose and stroke derivatives w.r.t. every input, by AD through the solve.

        Uses the implicit function theorem on the shooting residual:
        dy/dq = y_q - y_x r_x^-1 r_q. ``nodes`` also computes the backbone of ``.fk``.

        ``actuation_only``: without external load, differentiate the closed form instead
        (microseconds; exact there). The load columns (tip force, moment, gravity) are then
        zero and must not be used; everything else is identical to the shooting Jacobian.
        """
        fk = self.solve(act, warm_start=warm_start, nodes=nodes)
        topo = self.topology(act)
        q = pack(act)
        if actuation_only and not act.has_load and not self.twist:
            fn = self._cf_jacobian(topo)
            dy = np.asarray(fn(q))
        else:
            fn = self.functions(topo)
            r_x, r_q, y_x, y_q = (np.asarray(a) for a in fn.jac(fk.shooting_state, q))
            dy = y_q - y_x @ np.linalg.solve(r_x, r_q)
        dpos = dy[:3]
        dR = dy[3:12]  # vec(R) column-major
        rot = fk.tip_rotation
        omega = np.zeros((3, dy.shape[1]))
        for k in range(dy.shape[1]):
            w = dR[:, k].reshape(3, 3, order="F") @ rot.T
            omega[:, k] = [0.5 * (w[2, 1] - w[1, 2]), 0.5 * (w[0, 2] - w[2, 0]),
                           0.5 * (w[1, 0] - w[0, 1])]
        return TipJacobian(dpos, omega, dy[12:], self.input_names, fk)

    # ------------------------------------------------------------------ strokes -> tensions
    def solve_strokes(self, strokes, act: Actuation, commanded=None, tol: float = 1e-9,
                      max_iter: int = 30) -> tuple[np.ndarray, FKResult]:
        """Tensions that produce the commanded strokes (slack tendons carry zero tension).

        Parameters
        ----------
        strokes : (n_t,) float, m — commanded actuator strokes.
        act : Actuation — the other inputs; its tensions are the start, and stay fixed for
            tendons that are not commanded.
        commanded : (n_t,) bool, optional — which tendons are stroke-commanded (default all).

        Returns
        -------
        tensions : (n_t,) float, N
        fk : FKResult at those tensions.

        Solves the complementarity problem tension >= 0, stroke(tension) >= command, one of
        them tight per tendon (a slack tendon is longer than its path), by Newton on the
        active set. Without load the stroke map is linear in the tensions: one step is exact.
        """
        cmd = np.asarray(strokes, dtype=float)
        if cmd.shape != (self.n_t,) or not np.all(np.isfinite(cmd)):
            raise InputError(f"strokes: expected {self.n_t} finite values, got {cmd.tolist()}")
        sel = np.ones(self.n_t, bool) if commanded is None else np.asarray(commanded, bool)
        if sel.shape != (self.n_t,):
            raise InputError(f"commanded: expected {self.n_t} flags")
        idx = np.flatnonzero(sel)
        lam = np.maximum(np.asarray(act.tensions, dtype=float), 0.0)
        fk = None
        for _ in range(max_iter):
            act_k = act.replace(tensions=lam)
            if act.has_load:
                jac = self.jacobian(act_k, warm_start=fk)
                fk, C = jac.fk, jac.strokes[:, :self.n_t]
            else:
                fk = self.solve(act_k, nodes=False)
                C = self._stroke_matrix(act_k)
            Cs = C[np.ix_(idx, idx)]
            a = fk.tendon_strokes[idx] - Cs @ lam[idx] - cmd[idx]
            sub = solve_tension_lcp(Cs, a)
            if sub is None:
                raise SolverError("no tension set produces these strokes (stroke map not "
                                  "monotone here); check the commanded strokes")
            new = lam.copy()
            new[idx] = sub
            done = np.max(np.abs(new - lam), initial=0.0) <= tol * max(1.0, np.max(np.abs(new)))
            lam = new
            if done:
                break
        fk = self.solve(act.replace(tensions=lam), warm_start=fk)
        return lam, fk

    def _stroke_matrix(self, act: Actuation) -> np.ndarray:
        """(n_t, n_t) d stroke / d tension of the closed form (exactly linear there)."""
        cols = []
        base = self.solve(act.replace(tensions=np.zeros(self.n_t)), nodes=False).tendon_strokes
        for j in range(self.n_t):
            e = np.zeros(self.n_t)
            e[j] = 1.0
            cols.append(self.solve(act.replace(tensions=e), nodes=False).tendon_strokes - base)
        return np.array(cols).T

"""Actuator positions -> tendon tensions and tip position, with Jacobians (closed form, CasADi).

The rig commands carriage positions, not tensions. :class:`TipKinematics` maps the rig's axis
positions ``a`` (rig axis order: tendon strokes at the carriage, tube translations, base
insertion, base roll; m or rad) to the tendon tensions the nominal model predicts and to the
tip position in the base frame at zero insertion (the tracker's frame on the simulated rig).

Unloaded, the model's stroke map is exactly affine in the tensions, ``s = s0(q) + C(q) T``
(q: translations); the carriage adds the drive-train compliance ``c T``. Tensions come from the
small complementarity problem (T >= 0, slack tendons at zero tension), and the Jacobians follow
by the chain rule through the taut set:

    dT_A/da_A = (C + c I)_AA^-1          (taut tendon strokes)
    dT_A/dq   = -(C + c I)_AA^-1 ds_A/dq  (translations)
    dp/da     = dp/dT dT/da + dp/dq        (the closed form's CasADi Jacobian)

One CasADi SX function ``q -> (p, s, dp/dq, ds/dq)`` is built per model topology (cached);
an evaluation costs microseconds. The closed form is the Cosserat solution without external
load, so this is the model in the loop, not a surrogate.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from tacter_ctrl.errors import InputError
from tacter_ctrl.model.lcp import solve_tension_lcp

__all__ = ["KinematicsEval", "TipKinematics"]

BASE_INSERTION = "base_insertion"
BASE_ROLL = "base_roll"


@dataclass(frozen=True)
class KinematicsEval:
    """One evaluation of :class:`TipKinematics` at axis positions ``a``.

    p : (3,) m, tip, base frame at zero insertion; R : (3, 3) tip rotation;
    tensions : (n_t,) N, model order; taut : (n_t,) bool;
    J : (3, n_axes) m per axis unit, dp/da; JT : (n_t, n_axes) N per axis unit, dT/da;
    q : (n_q,) packed model inputs.
    """

    p: np.ndarray
    R: np.ndarray
    tensions: np.ndarray
    taut: np.ndarray
    J: np.ndarray
    JT: np.ndarray
    q: np.ndarray


class TipKinematics:
    """Nominal-model kinematics of the rig's axes.

    Parameters
    ----------
    model : TactModel (nominal robot).
    axes : sequence of (name, kind, target) per rig axis, kind ``"tendon"``, ``"translation"``,
        ``"base_insertion"`` or ``"base_roll"``; build it with :meth:`from_rig_config`.
    compliance : m/N, drive-train compliance between carriage and robot (0 for none).
    """

    def __init__(self, model, axes, compliance: float = 0.0):
        self.model = model
        self.robot = model.robot
        self.axes = tuple(axes)
        self.n_axes = len(self.axes)
        self.n_t = model.n_t
        self.n_tubes = model.n_tubes
        self.n_q = self.n_t + 2 * self.n_tubes + 11
        self.compliance = float(compliance)
        #: m: a slack tendon this close to taut counts as taut in the Jacobian (one-sided)
        self.taut_tolerance = 20e-6
        tnames = list(self.robot.tendon_names)
        self.tendon_axes = []     # (axis index, tendon index)
        self.trans_axes = []      # (axis index, tube index)
        self.base_axes = {}       # kind -> axis index
        for i, (name, kind, target) in enumerate(self.axes):
            if kind == "tendon":
                self.tendon_axes.append((i, tnames.index(target)))
            elif kind == "translation":
                self.trans_axes.append((i, self.robot.tube_index(target)))
            elif kind in (BASE_INSERTION, BASE_ROLL):
                self.base_axes[kind] = i
            else:
                raise InputError(f"axis {name!r}: unknown kind {kind!r}")
        if len(self.tendon_axes) != self.n_t:
            raise InputError(f"the rig drives {len(self.tendon_axes)} of the robot's {self.n_t} "
                             "tendons; every tendon needs an axis for closed-loop control")
        self._ti = np.array([k for _, k in self.tendon_axes], dtype=int)
        self._ta = np.array([i for i, _ in self.tendon_axes], dtype=int)
        self._fns: dict[tuple, ca.Function] = {}
        self._fns_nodes: dict[tuple, ca.Function] = {}

    @classmethod
    def from_rig_config(cls, model, cfg) -> TipKinematics:
        """Kinematics of a :class:`hardware.rig_config.RigConfig`'s axes."""
        axes = [(a.name, a.kind, a.target) for a in cfg.axes]
        return cls(model, axes, compliance=cfg.drive_train.compliance)

    # -- packing -------------------------------------------------------------------------------
    def pack(self, a: np.ndarray, tensions: np.ndarray | None = None) -> np.ndarray:
        """(n_q,) model inputs for axis positions ``a`` (n_axes,) and tensions (n_t,) N."""
        q = np.zeros(self.n_q)
        if tensions is not None:
            q[:self.n_t] = tensions
        for i, k in self.trans_axes:
            q[self.n_t + k] = a[i]
        nb = self.n_t + 2 * self.n_tubes
        if BASE_INSERTION in self.base_axes:
            q[nb] = a[self.base_axes[BASE_INSERTION]]
        if BASE_ROLL in self.base_axes:
            q[nb + 1] = a[self.base_axes[BASE_ROLL]]
        return q

    def _topology_key(self, q: np.ndarray):
        act = self.model.actuation(translations={self.robot.tubes[k].name: float(q[self.n_t + k])
                                                 for k in range(1, self.n_tubes)})
        return self.model.topology(act)

    def function(self, q: np.ndarray, nodes: bool = False) -> ca.Function:
        """CasADi ``q -> (p, R, s, dp/dq, ds/dq)`` (or the backbone ``P`` with ``nodes``)."""
        topo = self._topology_key(q)
        cache = self._fns_nodes if nodes else self._fns
        fn = cache.get(topo.key)
        if fn is None:
            f = self.model.closed_form_function(topo, nodes=nodes)
            qs = ca.SX.sym("q", self.n_q)
            out = f(qs)
            if nodes:
                fn = ca.Function("tact_nodes", [qs], [out[3]])
            else:
                p, R, s = out[0], out[1], out[2]
                fn = ca.Function("tact_kin", [qs],
                                 [p, R, s, ca.jacobian(p, qs), ca.jacobian(s, qs)])
            cache[topo.key] = fn
        return fn

    # -- evaluation ----------------------------------------------------------------------------
    def tensions(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(T (n_t,) N, C_eff (n_t, n_t) m/N, s0 (n_t,) m) for axis positions ``a``."""
        q0 = self.pack(a)
        fn = self.function(q0)
        _, _, s, _, js = fn(q0)
        js = np.asarray(js)
        C = js[:, :self.n_t] + self.compliance * np.eye(self.n_t)
        s0 = np.asarray(s).ravel()
        cmd = np.zeros(self.n_t)
        cmd[self._ti] = a[self._ta]
        T = solve_tension_lcp(C, s0 - cmd)
        return (np.zeros(len(cmd)) if T is None else T), C, s0

    def evaluate(self, a, pull: bool = False) -> KinematicsEval:
        """Tip, tensions and Jacobians at axis positions ``a`` (n_axes,) m / rad.

        pull : the Jacobian columns of slack tendons are those of pulling them once taut
            (the one-sided derivative a controller needs to take up slack; ``taut`` still
            tells which are slack). Default: a slack tendon's column is zero."""
        a = np.asarray(a, dtype=float)
        if a.shape != (self.n_axes,):
            raise InputError(f"axis positions must have shape ({self.n_axes},), got {a.shape}")
        T, C, _ = self.tensions(a)
        q = self.pack(a, T)
        fn = self.function(q)
        p, R, s, jp, js = fn(q)
        jp, js = np.asarray(jp), np.asarray(js)
        # taut, or slack by less than ``taut_tolerance``: pulling it would act at once
        cmd = np.zeros(self.n_t)
        cmd[self._ti] = a[self._ta]
        s_now = np.asarray(s).ravel() + self.compliance * T
        taut = (T > 1e-9) | (cmd >= s_now - self.taut_tolerance)
        n_t = self.n_t
        JT_q = np.zeros((n_t, self.n_q))        # dT/dq (non-tension inputs)
        JT_s = np.zeros((n_t, n_t))             # dT/d(carriage stroke), model tendon order
        idx = np.flatnonzero(taut)
        if idx.size:
            Cinv = np.linalg.inv(C[np.ix_(idx, idx)])
            JT_s[np.ix_(idx, idx)] = Cinv
            js_other = js.copy()
            js_other[:, :n_t] = 0.0
            JT_q[idx] = -Cinv @ js_other[idx]
        jp_T = jp[:, :n_t]
        J = np.zeros((3, self.n_axes))
        JT = np.zeros((n_t, self.n_axes))
        for i, k in self.tendon_axes:
            JT[:, i] = JT_s[:, k]
        nb = self.n_t + 2 * self.n_tubes
        cols = [(i, self.n_t + k) for i, k in self.trans_axes]
        if BASE_INSERTION in self.base_axes:
            cols.append((self.base_axes[BASE_INSERTION], nb))
        if BASE_ROLL in self.base_axes:
            cols.append((self.base_axes[BASE_ROLL], nb + 1))
        for i, c in cols:
            JT[:, i] = JT_q[:, c]
            J[:, i] = jp[:, c]
        J += jp_T @ JT
        if pull:
            # a slack tendon's column: pulling it once taut, with the taut ones (the other
            # columns stay those of the actual taut set)
            for i, k in self.tendon_axes:
                if taut[k]:
                    continue
                sub = np.flatnonzero(taut | (np.arange(n_t) == k))
                col = np.zeros(n_t)
                col[sub] = np.linalg.inv(C[np.ix_(sub, sub)])[:, int(np.flatnonzero(sub == k)[0])]
                JT[:, i] = col
                J[:, i] = jp_T @ col
        return KinematicsEval(np.asarray(p).ravel(), np.asarray(R), T, taut, J, JT, q)

    def tip(self, a) -> np.ndarray:
        """(3,) m tip position only."""
        return self.evaluate(a).p

    def backbone(self, a) -> np.ndarray:
        """(n, 3) m backbone nodes (base frame at zero insertion) at axis positions ``a``."""
        a = np.asarray(a, dtype=float)
        T, _, _ = self.tensions(a)
        q = self.pack(a, T)
        return np.asarray(self.function(q, nodes=True)(q)).T

    def axis_positions(self, tensions, translations=None, base_insertion: float = 0.0,
                       base_roll: float = 0.0) -> np.ndarray:
        """Carriage positions (n_axes,) that produce these model inputs (inverse map).

        tensions : (n_t,) N; translations : dict tube -> m; base_insertion : m; base_roll : rad.
        Strokes come from the model plus the drive-train compliance ``c T``.
        """
        T = np.asarray(tensions, dtype=float)
        a = np.zeros(self.n_axes)
        translations = translations or {}
        for i, k in self.trans_axes:
            a[i] = float(translations.get(self.robot.tubes[k].name, 0.0))
        if BASE_INSERTION in self.base_axes:
            a[self.base_axes[BASE_INSERTION]] = base_insertion
        if BASE_ROLL in self.base_axes:
            a[self.base_axes[BASE_ROLL]] = base_roll
        q = self.pack(a, T)
        _, _, s, _, _ = self.function(q)(q)
        s = np.asarray(s).ravel() + self.compliance * T
        for i, k in self.tendon_axes:
            a[i] = s[k]
        return a
